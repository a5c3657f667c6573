"""``squidctl sim``: what a user sees — exit codes, JSON, files written, one-line errors."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from sim.model.params import load_params


@pytest.mark.slow  # starts a process
def test_help_lists_sim_without_loading_the_numerics():
    code = ("import sys, squidctl.cli; "
            "print(any(m in sys.modules for m in ('numba', 'scipy', 'matplotlib', 'sim.model.sixdof')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_sim_help(cli):
    result = cli("sim", "--help")
    assert result.exit_code == 0
    for command in ("run", "maneuver", "plot", "calibrate"):
        assert command in result.stdout


def test_circle_maneuver_json(cli, tmp_path):
    csv = tmp_path / "circle.csv"
    png = tmp_path / "circle.png"
    result = cli("sim", "maneuver", "circle", "--format", "json", "--out", str(csv),
                 "--plot", str(png))
    assert result.exit_code == 0, result.stderr
    summary = json.loads(result.stdout)
    assert summary["turning_diameter_m"] == pytest.approx(1.34, rel=0.03)
    assert summary["chart"] == "ch4" and summary["depth_rate_m_s"] == pytest.approx(0.0, abs=1e-12)
    assert set(summary["final_state"]) >= {"X_m", "psi_deg", "r_deg_s"}
    assert 0.0 < summary["wall_time_s"] < 30.0  # measured around the run, not a placeholder
    header = csv.read_text().splitlines()[0].split(",")
    assert header[0] == "time_s" and "right_fx_n" in header and "left_center_deg" in header
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    replot = tmp_path / "again.png"
    result = cli("sim", "plot", str(csv), "--out", str(replot))
    assert result.exit_code == 0 and replot.read_bytes()[:4] == b"\x89PNG"


def test_maneuver_options_change_the_run(cli):
    result = cli("sim", "maneuver", "vertical", "--center", "-30", "--duration", "10",
                 "--dt", "0.02", "--format", "json")
    assert result.exit_code == 0, result.stderr
    summary = json.loads(result.stdout)
    assert summary["depth_rate_m_s"] > 0  # θc −30° climbs
    assert summary["dt_s"] == 0.02 and summary["duration_s"] == pytest.approx(10.0)
    table = cli("sim", "maneuver", "brake")
    assert table.exit_code == 0 and "until u <= 0: met" in table.stdout


@pytest.mark.parametrize("args, expected", [
    (("sim", "maneuver", "loop"), "unknown maneuver 'loop'"),
    (("sim", "maneuver", "circle", "--dt", "0"), "dt"),
    (("sim", "maneuver", "circle", "--amplitude", "80", "--center", "30"), "servo range"),
    (("sim", "maneuver", "circle", "--chart", "nochart.toml"), "unknown chart"),
    (("sim", "run", "missing.toml"), "no such scenario file"),
    (("sim", "plot", "missing.csv"), "no such run file"),
    (("sim", "calibrate", "--goal", "vertical_depth_rate_m_s"), "has no thesis value"),
    (("sim", "calibrate", "--goal", "nonsense"), "unknown calibration goal"),
    (("sim", "calibrate", "--coefficient", "rays_per_fin"), "cannot calibrate"),
])
def test_errors_are_one_line_with_exit_code_2(cli, args, expected):
    result = cli(*args)
    assert result.exit_code == 2
    assert expected in result.stderr
    assert result.stderr.count("\n") == 1 and result.stderr.startswith("squidctl: error:")


def test_run_scenario_file_and_bad_file(cli, tmp_path):
    good = tmp_path / "turn.toml"
    good.write_text('dt = 0.02\n[[segment]]\nduration = 4.0\nright = { freq_hz = 1.0 }\n'
                    'left = { freq_hz = -1.0 }\n[[segment]]\nuntil = "r <= 0"\n'
                    'max_duration = 10.0\nright = { freq_hz = -1.0 }\nleft = { freq_hz = 1.0 }\n')
    result = cli("sim", "run", str(good), "--format", "json")
    assert result.exit_code == 0, result.stderr
    summary = json.loads(result.stdout)
    assert summary["segments"][1]["stopped_by_condition"] is True
    assert abs(summary["final_state"]["r_deg_s"]) < 1e-9
    bad = tmp_path / "bad.toml"
    bad.write_text("dt = 0.01\n[[segment]]\nduration = 5.0\nwobble = 1\n")
    result = cli("sim", "run", str(bad))
    assert result.exit_code == 2
    assert str(bad) in result.stderr and "wobble" in result.stderr


def test_calibrate_writes_a_parameter_file_the_simulator_reads(cli, tmp_path):
    out = tmp_path / "calibrated.toml"
    result = cli("sim", "calibrate", "--coefficient", "lift_yuv_kg_m", "--goal",
                 "circle_diameter_m=1.40", "--out", str(out), "--format", "json")
    assert result.exit_code == 0, result.stderr
    data = json.loads(result.stdout)
    assert data["targets"]["circle_diameter_m"]["achieved"] == pytest.approx(1.40, rel=1e-4)
    fitted = data["coefficients"]["lift_yuv_kg_m"]["value"]
    assert fitted > 0
    params = load_params(out)
    assert params.lift_yuv_kg_m == pytest.approx(fitted)
    assert params.coefficient("lift_yuv_kg_m").source.startswith("calibrated:")
    rerun = cli("sim", "maneuver", "circle", "--params", str(out), "--format", "json")
    assert json.loads(rerun.stdout)["turning_diameter_m"] == pytest.approx(1.40, rel=1e-3)


def test_chart_fit_and_show(cli, tmp_path):
    data = tmp_path / "points.csv"
    rows = ["J,Kx,theta_deg,source"]
    for theta in (30, 45):
        for j in (-1.0, -0.5, 0.0, 0.5, 1.0):
            kx = 0.5 * (0.0132 * j * j - 0.015 * j + 0.005) * (theta / 30) ** 2
            rows.append(f"{j},{kx},{theta},Eq. 4.22 points")
    data.write_text("\n".join(rows) + "\n")
    chart_file = tmp_path / "fitted.toml"
    png = tmp_path / "fit.png"
    result = cli("chart", "fit", str(data), "--out", str(chart_file), "--plot", str(png),
                 "--format", "json")
    assert result.exit_code == 0, result.stderr
    fitted = json.loads(result.stdout)
    assert fitted["kx"]["r2"] == pytest.approx(1.0, abs=1e-9)
    assert fitted["chart"]["kx"] == pytest.approx([0.0066, -0.0075, 0.0025], rel=1e-9)
    assert png.read_bytes()[:4] == b"\x89PNG"
    table = cli("chart", "fit", str(data))
    assert table.exit_code == 0 and "Residuals" in table.stdout
    shown = cli("chart", "show", str(chart_file), "--theta", "45", "--format", "json")
    assert shown.exit_code == 0, shown.stderr
    rows = json.loads(shown.stdout)["rows"]
    assert min(r["J"] for r in rows) < 0 < max(r["J"] for r in rows)  # both quadrants
    preset = cli("chart", "show", "ch4", "--theta", "45", "--format", "json")
    assert [r["Kx"] for r in json.loads(preset.stdout)["rows"]] == pytest.approx(
        [r["Kx"] for r in rows], rel=1e-9)
    run = cli("sim", "maneuver", "straight", "--chart", str(chart_file), "--duration", "5",
              "--format", "json")
    assert run.exit_code == 0 and json.loads(run.stdout)["chart"] == "points"  # named after the data
    brake = cli("brake", "translational", "--chart", str(chart_file), "--brake-freq", "1",
                "--format", "json")
    assert brake.exit_code == 0, brake.stderr
    bad = cli("chart", "fit", str(tmp_path / "none.csv"))
    assert bad.exit_code == 2 and "no such data file" in bad.stderr


def test_listings(cli):
    listed = cli("sim", "maneuvers")
    assert listed.exit_code == 0
    for name in ("straight", "turn-in-place", "circle", "vertical", "spiral", "brake"):
        assert name in listed.stdout
    targets = cli("sim", "calibrate", "--list-goals")
    assert targets.exit_code == 0 and "circle_diameter_m" in targets.stdout
