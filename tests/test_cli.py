"""Every foundation command through the real entry point, as a user would type it."""

import json
import subprocess
import sys

import pytest

from sim.model.params import load_params, load_preset


def test_version_and_help(cli):
    from squidctl import __version__

    result = cli("--version")
    assert result.exit_code == 0 and __version__ in result.stdout
    for args in (["--help"], ["params", "--help"], ["fin", "rays", "--help"],
                 ["brake", "translational", "--help"], ["brake", "rotational", "--help"]):
        result = cli(*args)
        assert result.exit_code == 0, args
        assert "Usage" in result.stdout


@pytest.mark.slow  # starts a process
def test_help_imports_no_heavy_modules():
    code = ("import sys; from squidctl.cli import main\n"
            "try:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
            "heavy = [m for m in ('numba', 'scipy', 'pymavlink', 'numpy', 'matplotlib') if m in sys.modules]\n"
            "sys.stderr.write(repr(heavy))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stderr == "[]"


def test_params_show_formats(cli):
    table = cli("params", "show")
    assert table.exit_code == 0 and "mass_kg" in table.stdout and "Table 2.1" in table.stdout
    data = json.loads(cli("params", "show", "--format", "json").stdout)
    assert data["parameters"]["body"]["mass_kg"] == {
        "value": 62.8, "unit": "kg", "source": "Table 2.1; §3.3.2 (M)", "description": "total mass M"}
    assert "[hydro]" in cli("params", "show", "--format", "toml").stdout


def test_params_export_round_trip(cli, tmp_path):
    result = cli("params", "export", "--preset", "model4")
    assert result.exit_code == 0
    path = tmp_path / "my.toml"
    path.write_text(result.stdout)
    assert load_params(path) == load_preset("model4")
    again = cli("params", "show", "--params", str(path), "--format", "toml")
    assert again.stdout == result.stdout


def test_fin_rays_json_and_table(cli):
    data = json.loads(cli("fin", "rays", "--freq", "1", "--amplitude", "45", "--center", "0",
                          "--time", "0.25", "--format", "json").stdout)
    angles = data["samples"][0]["angles_deg"]
    assert len(angles) == 17
    assert angles[8] == pytest.approx(45.0) and angles[0] == pytest.approx(-33.1703, abs=1e-3)
    table = cli("fin", "rays", "--time", "0", "--time", "0.5")
    assert table.exit_code == 0 and "θ(t=0.5 s)" in table.stdout and "s [m]" in table.stdout


def test_brake_translational_json(cli, tmp_path):
    plot = tmp_path / "brake.png"
    result = cli("brake", "translational", "--format", "json", "--plot", str(plot))
    assert result.exit_code == 0, result.stderr
    data = json.loads(result.stdout)
    assert data["chart"] == "ch4" and data["steady_speed_m_s"] == pytest.approx(0.22998, abs=1e-5)
    assert [r["brake_freq_hz"] for r in data["rows"]] == [0.5, 1.0, 1.25, 1.5, 2.0]
    for row in data["rows"]:
        assert set(row) >= {"brake_freq_hz", "stop_time_s", "distance_cm", "thesis_stop_time_s",
                            "thesis_distance_cm"}
        assert abs(row["distance_dev_pct"]) < 1.0
    assert plot.stat().st_size > 10_000


def test_brake_rotational_table_all_strategies(cli):
    result = cli("brake", "rotational", "--strategy", "all", "--brake-freq", "1,2")
    assert result.exit_code == 0, result.stderr
    text = " ".join(result.stdout.split())  # the caption may wrap
    for word in ("reverse", "coast", "min-time", "Table 3.2", "ch4", "deg/s"):
        assert word in text
    data = json.loads(cli("brake", "rotational", "--brake-freq", "2", "--format", "json").stdout)
    assert set(data["rows"][0]) >= {"heading_change_deg", "thesis_heading_change_deg"}
    assert "steady_yaw_rate_deg_s" in data


def test_brake_strategies_listed(cli):
    result = cli("brake", "strategies", "--format", "json")
    assert [s["name"] for s in json.loads(result.stdout)] == ["reverse", "coast", "min-time"]


def _assert_one_line_error(result, *words):
    assert result.exit_code == 2, (result.stdout, result.stderr)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert "Traceback" not in result.stderr and lines[0].startswith("squidctl: error:")
    for word in words:
        assert word in lines[0]


@pytest.mark.parametrize(
    "args,words",
    [
        (["brake", "translational", "--brake-freq", ""], ["empty"]),
        (["brake", "translational", "--brake-freq", "0"], ["positive"]),
        (["brake", "translational", "--brake-freq", "-1,1"], ["positive"]),
        (["brake", "translational", "--brake-freq", "1,fast"], ["'fast'", "not a number"]),
        (["brake", "translational", "--chart", "ch3"], ["no equilibrium", "ch3"]),
        (["brake", "translational", "--amplitude", "95"], ["amplitude"]),
        (["brake", "rotational", "--strategy", "anchor"], ["anchor"]),
        (["params", "show", "--preset", "model9"], ["model9"]),
        (["fin", "rays", "--amplitude", "70", "--center", "30"], ["servo range"]),
        (["fin", "rays", "--amplitude", "abc"], ["--amplitude"]),
        (["brake", "translational", "--chart", "nochart.toml"], ["nochart.toml"]),
        (["brake", "nonsense"], ["nonsense"]),
    ],
)
def test_bad_input_is_one_line_exit_2(cli, args, words):
    _assert_one_line_error(cli(*args), *words)


@pytest.mark.parametrize(
    "text,words",
    [
        ("[hydro]\ndrag_x_kg_m = 'x'\n", ["drag_x_kg_m", "bad.toml"]),
        ("[hydro\n", ["malformed", "bad.toml"]),
        ("[hydro]\nwarp_factor = 9\n", ["warp_factor", "bad.toml"]),
    ],
)
def test_bad_params_file_is_one_line_exit_2(cli, tmp_path, text, words):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    _assert_one_line_error(cli("brake", "translational", "--params", str(path)), *words)
    _assert_one_line_error(cli("params", "show", "--params", str(path)), *words)


@pytest.mark.slow  # starts the console script
def test_console_script_errors_without_traceback(tmp_path):
    out = subprocess.run(["squidctl", "brake", "translational", "--chart", "ch3"],
                         capture_output=True, text=True)
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1


def test_a_failed_run_is_one_line_exit_1(cli, monkeypatch):
    """A library failure that is not bad input (a diverging solver) is one line, exit 1."""
    import typer

    from sim.core.errors import SquidError
    from squidctl import cli as cli_module

    probe = typer.Typer()

    @probe.command()
    def explode() -> None:
        raise SquidError("the solution diverged at step 46 (last good checkpoint kept)")

    monkeypatch.setattr(cli_module, "app", probe)
    result = cli()
    assert result.exit_code == 1
    assert result.stderr.strip() == ("squidctl: failed: the solution diverged at step 46 "
                                     "(last good checkpoint kept)")


def test_an_unwritable_output_path_is_one_line_before_any_work(cli, tmp_path):
    """A plot or CSV path under a regular file: refused before the sweep runs, one line."""
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    result = cli("cfd", "sweep", "--grid", "tiny", "--n", "4", "--periods", "1",
                 "--out", str(tmp_path / "points.csv"), "--plot", str(blocker / "kxj.png"))
    _assert_one_line_error(result, str(blocker))
    assert not (tmp_path / "points.csv").exists()  # nothing was run


@pytest.mark.slow  # a board on the wall clock
def test_a_wrong_signing_key_is_named_as_such():
    """issue 24, item 10: with a key the board does not share, `board wave` said "no answer
    (is the board running there?)"; the board answers, signed, and our check fails."""
    from protocols.board.emulator import BoardEmulator
    from protocols.client.vehicle import BoardVehicle, LoopPair
    from protocols.wire import codec
    from sim.core.errors import InputError

    pair = LoopPair()
    emulator = BoardEmulator(pair.b, signing=codec.Signing(bytes(range(32)))).start()
    vehicle = BoardVehicle(pair.a, signing=codec.Signing(bytes(range(1, 33))))
    try:
        with pytest.raises(InputError, match="the --key is wrong"):
            vehicle.arm()
    finally:
        vehicle.close()
        emulator.stop()
        pair.close()


def test_help_speaks_plainly(cli):
    """issue 24's --help lines: no Python types or braces in metavars, teleop without a
    phantom COMMAND, the top-level list read from the groups, --format saying what it is."""
    for args in (["sim", "identify", "--help"], ["sim", "run", "--help"], ["fin", "rays", "--help"],
                 ["sim", "sweep", "--help"], ["teleop", "--help"]):
        text = cli(*args).stdout
        assert "list[" not in text and "{" not in text.split("\n", 1)[0], (args, text)
    assert "Usage: squidctl sim run [OPTIONS] SCENARIO_FILE" in cli("sim", "run", "--help").stdout
    assert "COMMAND" not in cli("teleop", "--help").stdout.split("\n", 1)[0]
    top = " ".join(cli("--help").stdout.split())
    assert "disarm, stop, wave, serve, conformance, servo-test, calibrate" in top
    assert "show, export, presets" in top
    assert "table or json." not in cli("sim", "maneuver", "--help").stdout


def test_params_export_carries_the_control_table(cli, tmp_path):
    from sim.model.params import ControlGains, load_control_gains

    out = cli("params", "export").stdout
    assert "[control]" in out
    path = tmp_path / "p.toml"
    path.write_text(out)
    assert [c.value for c in load_control_gains(path).coefficients()] == \
        [c.value for c in ControlGains().coefficients()]
    shown = cli("params", "show", "--params", str(path), "--format", "json").stdout
    assert "brake_freq_hz" in shown
