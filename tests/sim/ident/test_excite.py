"""Excitation plans: legal commands, inside the tank on the base model, runnable scenarios."""

from __future__ import annotations

import numpy as np
import pytest

from sim.core.errors import InputError
from sim.ident.excite import KINDS, SAMPLE_S, check_command, parse_box, plan_excitation
from sim.model.charts import load_chart
from sim.model.params import load_preset
from sim.runs.runner import run_scenario
from sim.runs.scenario import load_scenario

PARAMS = load_preset()
CHART = load_chart("ch4")


def test_plan_is_legal_inside_the_box_and_runs_as_written(tmp_path):
    plan = plan_excitation(PARAMS, CHART, duration_s=90.0, seed=3, box_m=(8.0, 4.0, 4.0))
    assert plan.duration_s == pytest.approx(90.0)
    for seg in plan.segments:
        check_command(seg.command, PARAMS)  # raises on anything out of the envelope
        assert round(seg.duration_s / SAMPLE_S) == pytest.approx(seg.duration_s / SAMPLE_S)
    # every model of the plan (base, fast and slow variants) stays inside the box
    assert plan.min_margin_m > 0.0
    assert len({s.kind for s in plan.segments}) >= 5 and {s.kind for s in plan.segments} <= set(KINDS)
    path = tmp_path / "plan.toml"
    path.write_text(plan.to_toml())
    scenario = load_scenario(path)
    assert scenario.log_every == 10 and len(scenario.segments) == len(plan.segments)
    run = run_scenario(scenario, params=PARAMS, chart=CHART)
    assert np.all(np.abs(run.states[:, :3]) <= np.array([4.0, 2.0, 2.0]) - plan.min_margin_m)
    # the file's run is the plan's base-model track, row for row at 10 Hz
    np.testing.assert_allclose(run.states, plan.track, rtol=1e-9, atol=1e-9)


def test_same_seed_same_plan_other_seed_other_plan():
    first = plan_excitation(PARAMS, CHART, duration_s=30.0, seed=5)
    again = plan_excitation(PARAMS, CHART, duration_s=30.0, seed=5)
    other = plan_excitation(PARAMS, CHART, duration_s=30.0, seed=6)
    assert first.to_toml() == again.to_toml() != other.to_toml()


@pytest.mark.parametrize("text", ["8,4", "8,4,-1", "a,b,c", "8,4,inf"])
def test_bad_box(text):
    with pytest.raises(InputError, match="--box"):
        parse_box(text)


def test_excite_cli(cli, tmp_path):
    out = tmp_path / "plan.toml"
    result = cli("sim", "excite", "--duration", "40", "--seed", "2", "--out", str(out),
                 "--format", "json")
    assert result.exit_code == 0, result.stderr
    import json

    data = json.loads(result.stdout)
    assert data["duration_s"] == pytest.approx(40.0) and out.exists()
    assert set(data["predicted_ci95_at_5mm_0.5deg"]) >= {"drag_x_kg_m", "lift_zuw_kg_m"}
    bad = cli("sim", "excite", "--box", "8,4", "--out", str(out))
    assert bad.exit_code == 2 and "--box" in bad.stderr
