"""The command envelope (sim.model.envelope): one set of limits, from the parameter set, refused alike
by every path that builds a command."""

import warnings

import numpy as np
import pytest

from sim.core.commands import FinCommand, FinWave
from sim.core.errors import InputError
from sim.model.envelope import DEFAULT, MAX_RUN_STEPS, EnvelopeWarning, envelope_for
from sim.model.params import load_preset
from sim.runs.runner import builtin_scenario
from sim.runs.scenario import check_scenario, scenario_from_mapping


def test_default_envelope_is_the_model4_parameter_set():
    assert envelope_for(load_preset()) == DEFAULT
    p = load_preset().replace(max_freq_hz=2.0, servo_range_deg=75.0)
    env = envelope_for(p)
    assert env.max_freq_hz == 2.0 and env.servo_range_deg == 75.0


@pytest.mark.parametrize("command, words", [
    (FinCommand.both(100.0), "exceeds the limit 5 Hz"),
    (FinCommand.both(1.0, amplitude_deg=120.0), "outside 0..89"),
    (FinCommand.both(1.0, amplitude_deg=-1.0), "outside 0..89"),
    (FinCommand.both(1.0, amplitude_deg=60.0, center_deg=-31.0), "exceeds the servo range ±90"),
    (FinCommand.both(1.0, caudal_deg=46.0), "caudal angle 46° exceeds the range ±45°"),
    (FinCommand.both(1.0, bg_m=5.0), "BG 5000 mm outside the adjustable range 0.2–3 mm"),
    (FinCommand.both(1.0, bg_m=0.0001), "outside the adjustable range"),
    (FinCommand(right=FinWave(1.0, 45.0, 0.0, 0.0)), "wave number 0 outside"),
])
def test_refused_commands_name_the_limit(command, words):
    assert words in DEFAULT.command_problem(command)
    with pytest.raises(InputError, match="seg 1"):
        DEFAULT.check_command(command, "seg 1")


def test_legal_commands_pass_and_a_too_fast_wave_warns_once():
    assert DEFAULT.command_problem(FinCommand.both(2.0, 45.0, 45.0, caudal_deg=45.0)) is None
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        DEFAULT.check_command(FinCommand.both(2.0, 45.0))  # 565°/s < 600°/s
        assert not caught
        DEFAULT.check_command(FinCommand.both(3.0, 45.0))  # 848°/s
    assert len(caught) == 2 and all(issubclass(w.category, EnvelopeWarning) for w in caught)
    assert "848°/s, above the servo rate 600°/s" in str(caught[0].message)


def test_dt_and_duration_bounds():
    with pytest.raises(InputError, match="outside 0.0001..0.1 s"):
        DEFAULT.check_dt(1e-7)
    with pytest.raises(InputError, match="must be finite"):
        DEFAULT.check_duration(float("nan"))
    with pytest.raises(InputError, match="> 0 s"):
        DEFAULT.check_duration(-5.0)
    with pytest.raises(InputError, match="24 h"):
        DEFAULT.check_duration(1e9)
    with pytest.raises(InputError, match="steps, above the limit"):
        DEFAULT.check_duration(MAX_RUN_STEPS * 0.01 * 1.5, 0.01)
    assert DEFAULT.check_duration(60.0, 0.01) == 60.0


def _scenario(**segment):
    return scenario_from_mapping({"segment": [{"duration": 5.0, "freq_hz": 1.0, **segment}]},
                                 "test.toml")


def test_scenarios_are_held_against_the_envelope_of_their_parameters():
    params = load_preset()
    with pytest.raises(InputError, match="segment 1: right fin amplitude 120"):
        check_scenario(_scenario(amplitude_deg=120.0), params)
    with pytest.raises(InputError, match="24 h"):
        check_scenario(_scenario(duration=1e9), params)
    check_scenario(_scenario(freq_hz=4.0), params.replace(max_freq_hz=5.0))
    with pytest.raises(InputError, match="exceeds the limit 3 Hz"):
        check_scenario(_scenario(freq_hz=4.0), params.replace(max_freq_hz=3.0))
    with pytest.raises(InputError, match="--duration"):
        builtin_scenario("straight", duration_s=1e9)


def test_a_sweep_is_refused_like_the_same_command_alone():
    from sim.model.charts import load_chart
    from sim.runs.sweep import design, run_sweep

    names, values = design(ranges=[("amplitude", 40.0, 112.0)], draws=20, seed=1)
    first_bad = int(np.argmax(values[:, 0] > 89.0)) + 1
    with pytest.raises(InputError, match=f"sweep run {first_bad}: right fin amplitude"):
        run_sweep(names, values, load_preset(), load_chart("ch4"), "circle", 1.0, 0.01)
    names, values = design(grid=[("center", np.array([0.0, 50.0]))])
    with pytest.raises(InputError, match="sweep run 2: .*exceeds the servo range"):
        run_sweep(names, values, load_preset(), load_chart("ch4"), "circle", 1.0, 0.01)
