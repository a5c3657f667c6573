"""`squidctl sim run SCENARIO --target`: the same schedule through the vehicle interface."""

import json

import pytest

pytestmark = pytest.mark.slow  # starts board emulate (tests/conftest.py)

SCENARIO = """
name = "brake"
dt = 0.01
[[segment]]
duration = 20.0
freq_hz = 1.0
right = { freq_hz = 1.0 }
left = { freq_hz = 0.5 }
[[segment]]
until = "u <= 0"
max_duration = 20.0
freq_hz = -1.0
[[segment]]
duration = 2.0
freq_hz = 0.0
"""


def _run(cli, path, *extra):
    result = cli("sim", "run", str(path), "--format", "json", *extra)
    assert result.exit_code == 0, result.stderr
    return json.loads(result.stdout)


def test_targets_follow_the_model(cli, tmp_path):
    path = tmp_path / "brake.toml"
    path.write_text(SCENARIO.replace('freq_hz = 1.0\nright', 'right'))
    model = _run(cli, path)
    in_process = _run(cli, path, "--target", "sim")
    emulator = _run(cli, path, "--target", "loop://")
    for run in (in_process, emulator):
        # whole steps on the wire: the until-segment ends within one step of the model's
        assert run["segments"][1]["duration_s"] == pytest.approx(
            model["segments"][1]["duration_s"], abs=0.0101)
        for key in ("X_m", "Y_m", "psi_deg"):
            assert run["final_state"][key] == pytest.approx(model["final_state"][key],
                                                            rel=0.01, abs=1e-3)
    # float32 on the wire is the only difference between the in-process and emulated vehicle
    assert emulator["final_state"]["X_m"] == pytest.approx(in_process["final_state"]["X_m"],
                                                           abs=1e-5)
