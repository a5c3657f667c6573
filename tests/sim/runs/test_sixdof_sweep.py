"""Batch sweeps: the parallel kernel gives each run's summary exactly as a single run does."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from sim.core.errors import InputError
from sim.core.resultfile import END_LINE
from sim.core.states import IR, IU, IV, IZ
from sim.model.charts import load_chart
from sim.model.params import load_preset
from sim.runs.runner import builtin_scenario, run_scenario
from sim.runs.sweep import RESULT_COLUMNS, design, parse_grid, parse_range, run_sweep

PARAMS = load_preset()
CHART = load_chart("ch4")


def test_sweep_rows_equal_single_runs():
    names, values = design(grid=[parse_grid("right_freq=0.8,1.2"), parse_grid("center=0,15"),
                                 parse_grid("lift_yuv_kg_m=0,20")])
    assert values.shape == (8, 3)
    result = run_sweep(names, values, PARAMS, CHART, "circle", duration_s=20.0, dt=0.01, chunks=3)
    for row, (right, center, c_yuv) in zip(result.rows(), values, strict=False):
        params = PARAMS.replace(lift_yuv_kg_m=float(c_yuv))
        single = run_scenario(builtin_scenario("circle", right_hz=right, center_deg=center,
                                               duration_s=20.0), params=params)
        final = single.summary()["final_state"]
        for column in RESULT_COLUMNS[:12]:
            assert row[column] == pytest.approx(final[column], rel=1e-12, abs=1e-12)
        state = single.states[-1]
        diameter = 2 * math.hypot(state[IU], state[IV]) / abs(state[IR])
        assert row["turning_diameter_m"] == pytest.approx(diameter, rel=1e-12)
        # the final window is 10 s or a quarter of the run: 5 s here
        z_before = np.interp(15.0, single.time_s, single.states[:, 2])
        assert row["depth_rate_m_s"] == pytest.approx((state[IZ] - z_before) / 5.0,
                                                      rel=1e-9, abs=1e-12)
        speed = np.linalg.norm(single.states[single.time_s > 15.0 - 1e-9][1:, 6:9], axis=1)
        assert row["steady_speed_m_s"] == pytest.approx(speed.mean(), rel=1e-12)


def test_random_draws_are_seeded_and_within_range():
    names, first = design(ranges=[parse_range("freq=0.5:1.5"), parse_range("caudal=-10:10")],
                          draws=50, seed=7)
    _, again = design(ranges=[parse_range("freq=0.5:1.5"), parse_range("caudal=-10:10")],
                      draws=50, seed=7)
    assert names == ["freq", "caudal"] and np.array_equal(first, again)
    assert first[:, 0].min() >= 0.5 and first[:, 0].max() <= 1.5
    result = run_sweep(names, first[:4], PARAMS, CHART, "straight", duration_s=5.0, dt=0.02)
    rows = result.rows()
    assert len(rows) == 4 and all(r["turning_diameter_m"] is None for r in rows)  # straight
    assert result.vehicle_steps_per_s > 0


@pytest.mark.parametrize("call, message", [
    (lambda: parse_grid("wobble=1:2:3"), "unknown sweep variable"),
    (lambda: parse_grid("freq=1:2"), "start:stop:count"),
    (lambda: parse_range("freq=2:1"), "low <= high"),
    (lambda: design(), "nothing to sweep"),
    (lambda: design(ranges=[parse_range("freq=0:1")], draws=0), "random"),
])
def test_sweep_input_errors(call, message):
    with pytest.raises(InputError, match=message):
        call()


def test_sweep_cli_writes_csv_and_json(cli, tmp_path):
    csv, js = tmp_path / "s.csv", tmp_path / "s.json"
    result = cli("sim", "sweep", "--grid", "left_freq=0.5:1.0:3", "--duration", "5", "--dt",
                 "0.02", "--out", str(csv), "--json", str(js))
    assert result.exit_code == 0, result.stderr
    lines = csv.read_text().splitlines()
    assert lines[0].startswith("run,left_freq,X_m") and len(lines) == 5
    assert lines[-1] == END_LINE  # streamed, and complete like every result file
    data = json.loads(js.read_text())
    assert data["runs"] == 3 and [r["left_freq"] for r in data["rows"]] == [0.5, 0.75, 1.0]
    assert data["end"] == END_LINE and data["chart"] == "ch4" and data["backend"] == "local"
    bad = cli("sim", "sweep", "--grid", "wobble=1:2:2")
    assert bad.exit_code == 2 and "unknown sweep variable" in bad.stderr


def _batch_inputs(runs=12):
    from sim.model import sixdof

    rng = np.random.default_rng(3)
    base = sixdof.pack_params(PARAMS, CHART)
    commands = np.zeros((runs, sixdof.N_COMMAND))
    commands[:, sixdof.C_NR] = rng.uniform(-1.5, 1.5, runs)
    commands[:, sixdof.C_NL] = rng.uniform(-1.5, 1.5, runs)
    commands[:, [sixdof.C_AMP_R, sixdof.C_AMP_L]] = np.radians(rng.uniform(20, 45, (runs, 2)))
    commands[:, [sixdof.C_CEN_R, sixdof.C_CEN_L]] = np.radians(rng.uniform(-30, 30, (runs, 2)))
    commands[:, sixdof.C_CAUDAL] = np.radians(rng.uniform(-30, 30, runs))
    commands[:, sixdof.C_BG] = PARAMS.bg_m
    params = np.tile(base, (runs, 1))
    params[:, sixdof.P_CX] *= rng.uniform(0.7, 1.3, runs)
    return commands, params


def test_parallel_sweep_kernel_equals_serial_kernel():
    from sim.runs.sweep import sweep_kernel, sweep_kernel_serial

    commands, params = _batch_inputs()
    parallel, serial = np.empty((12, 15)), np.empty((12, 15))
    sweep_kernel(commands, params, 0.01, 500, 100, parallel)
    sweep_kernel_serial(commands, params, 0.01, 500, 100, serial)
    assert np.array_equal(parallel, serial, equal_nan=True)


def test_replay_kernel_equals_serial_and_the_scenario_integrator():
    """A replay of logged rows at 10 steps per row is the scenario integrator's run, and the
    parallel batch is the serial one bit for bit."""
    from sim.model import sixdof
    from sim.runs.sweep import replay_kernel, replay_kernel_serial

    commands, params = _batch_inputs(6)
    rows = 40
    log_commands = np.repeat(commands, rows, axis=0)  # segment s holds command s
    starts = np.arange(6) * rows
    stops = starts + rows
    x0 = np.zeros((12, sixdof.N_STATE))  # 2 parameter sets × 6 segments
    x0[:, sixdof.IU] = 0.1
    run_set = np.repeat([0, 1], 6)
    run_segment = np.tile(np.arange(6), 2)
    parallel = np.empty((2, 6 * rows, sixdof.N_STATE))
    serial = np.empty_like(parallel)
    replay_kernel(x0, starts, stops, log_commands, params[:2], run_set, run_segment, 0.01, 10,
                  parallel)
    replay_kernel_serial(x0, starts, stops, log_commands, params[:2], run_set, run_segment,
                         0.01, 10, serial)
    assert np.array_equal(parallel, serial)
    for s in range(6):
        state = x0[s].copy()
        logged = np.empty((rows - 1, sixdof.N_STATE))
        sixdof.integrate(state, commands[s], params[1], 0.01, (rows - 1) * 10, sixdof.STOP_NONE,
                         0.0, logged, np.empty((rows - 1, 4)), 0, 10, np.empty(sixdof.N_STATE))
        np.testing.assert_allclose(parallel[1, starts[s] + 1:stops[s]], logged, rtol=1e-12,
                                   atol=1e-12)


def test_a_sweep_beyond_its_limits_is_refused_before_anything_is_drawn():
    """issue 24, item 4: --random 1000000000 grew memory ~350 MB/s until the machine ran out."""
    import time

    from sim.runs.sweep import MAX_RUNS, check_sweep_size

    started = time.perf_counter()
    with pytest.raises(InputError, match="more than one sweep runs"):
        design(ranges=[parse_range("freq=0.5:1")], draws=10**9)
    with pytest.raises(InputError, match="more than one sweep runs"):
        design(grid=[parse_grid("freq=0.5:1:1001"), parse_grid("amplitude=20:40:1001")])
    assert time.perf_counter() - started < 0.5  # nothing was drawn
    with pytest.raises(InputError, match="vehicle steps"):
        check_sweep_size(MAX_RUNS, 100_000, 1, 100)
    with pytest.raises(InputError, match="without --format json"):
        check_sweep_size(MAX_RUNS, 500, 1, 100, rows_in_memory=True)
    check_sweep_size(MAX_RUNS, 500, 1, 100)  # 10⁶ runs of 5 s: within every limit


def test_a_sweep_streams_its_rows_chunk_by_chunk(tmp_path):
    from sim.runs.sweep import SweepFiles

    seen = []

    class Spy(SweepFiles):
        def rows(self, start, values, results):
            seen.append((start, len(values), (tmp_path / "s.csv.partial").exists()))
            super().rows(start, values, results)

    names, values = design(grid=[parse_grid("left_freq=0.5:1.0:6")])
    result = run_sweep(names, values, PARAMS, CHART, "circle", 2.0, 0.02, chunks=3,
                       files=Spy(tmp_path / "s.csv"))
    assert [s[:2] for s in seen] == [(0, 2), (2, 2), (4, 2)] and all(s[2] for s in seen)
    lines = (tmp_path / "s.csv").read_text().splitlines()
    assert len(lines) == 1 + 6 + 1 and lines[-1] == END_LINE
    assert float(lines[3].split(",")[1]) == pytest.approx(result.values[2, 0])
