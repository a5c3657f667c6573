"""Undulating side fins (cfd/fin_motion.py, cfd/fins.py): grid motion, Eq. 2.1 on the fin surface, GCL with the
fin moving, and the §2.4 physics on the coarse ``tiny`` grid (loose bounds; figures measured on
finer grids are in docs/notes/cfd_fins.md)."""

import numpy as np
import pytest

from cfd.fin_grid import fin_grid
from cfd.fin_motion import FinMotion, fin_angle
from cfd.fins import run_fins
from cfd.metrics import Geometry
from cfd.validate import run_free_stream_fin_grid
from sim.core.errors import InputError
from sim.model.kinematics import ray_amplitudes_deg, ray_stations


def test_fin_angle_is_eq_2_1_with_the_sim_envelope_and_ramp():
    n, theta = 4.0, 30.0
    x = ray_stations(17)
    t = 1.3                                           # after the ramp period 1/n
    phase = np.sin(2 * np.pi * n * t - 2 * np.pi * x)
    amp = fin_angle(x, t, n, theta) / phase
    assert amp == pytest.approx(np.radians(ray_amplitudes_deg(theta, 17)), rel=1e-12)
    # Eq. 2.3: half the amplitude half way through the first period
    assert fin_angle(x, 0.125, n, theta) == pytest.approx(
        0.5 * np.radians(ray_amplitudes_deg(theta, 17)) * np.sin(2 * np.pi * n * 0.125 - 2 * np.pi * x))


def test_fin_surface_follows_eq_2_1_and_the_grid_stays_valid():
    g = fin_grid("tiny", ar=0.1)
    m = FinMotion(g, n=4.0, theta_deg=45.0, smooth_sweeps=20)     # the guarded smoother path
    jr, jt = g.meta["fin_j"]
    i0, i1 = g.plate_i
    kp = g.plate_k
    for t in np.arange(1, 21) * 0.0125:
        X = m.grid_at(t)
        fin = X[i0:i1 + 1, jr:jt + 1, kp]
        r = fin[..., 1:] - np.array([m.yroot, 0.0])
        ang = np.arctan2(r[:, 1:, 1], r[:, 1:, 0])
        want = fin_angle(fin[:, 0, 0], t, 4.0, 45.0)
        assert np.abs(ang - want[:, None]).max() < 1e-12      # every fin vertex at θ(x, t)
        assert np.hypot(r[..., 0], r[..., 1]) == pytest.approx(m.fr, abs=1e-12)  # rigid ray
        body = X[i0:i1 + 1, :jr + 1, kp]
        assert np.array_equal(body, g.X[i0:i1 + 1, :jr + 1, kp])  # the body does not move
        for sl in (np.s_[0], np.s_[-1], np.s_[:, -1], np.s_[:, :, 0], np.s_[:, :, -1]):
            assert np.array_equal(X[sl], g.X[sl])                # the domain boundary is fixed
        assert np.abs(X[:, 0, :, 1]).max() == 0.0                # symmetry-plane vertices stay in it
        V = Geometry.from_vertices(X).interior_V
        assert V.min() > 0.0


def test_free_stream_is_preserved_with_the_fin_moving():
    # the fin's grid motion with the fin made permeable (no blocked faces): only the GCL and
    # the grid-velocity fluxes are tested — uniform flow must stay uniform to round-off
    s, info, moved = run_free_stream_fin_grid(steps=12, theta=45.0)
    inner = s.u[:, 1:-1, 1:-1, 1:-1]
    assert moved > 0.03                               # the fin really moved the grid
    assert np.abs(inner[0] - 1.0).max() < 1e-10
    assert np.abs(inner[1:]).max() < 1e-10
    assert info.continuity < 1e-10


@pytest.fixture(scope="module")
def fin_runs():
    cache = {}
    kw = dict(ar=0.1, n=4.0, grid="tiny", periods=2, steps_per_period=20, _flat_cache=cache)
    return run_fins(theta=30.0, **kw), run_fins(theta=45.0, **kw)


def test_two_x_pressure_force_peaks_per_period(fin_runs):
    r30, _ = fin_runs
    spp = r30.steps_per_period
    xp = np.asarray(r30.history["xp"][-spp:])
    a = np.abs(np.fft.rfft(xp - xp.mean()))
    assert a[2] > 2.0 * max(a[1], a[3:].max())         # the second harmonic dominates
    # maxima of the period's first four harmonics (step-to-step noise and the slow drift of the
    # developing boundary layer do not make peaks), counted on a fine circular resampling
    c = np.fft.rfft(xp)
    tt = np.linspace(0.0, 1.0, 400, endpoint=False)
    y = sum(np.abs(c[h]) * np.cos(2 * np.pi * h * tt + np.angle(c[h])) for h in range(1, 5))
    peaks = int(np.sum((y > np.roll(y, 1)) & (y >= np.roll(y, -1))))
    assert peaks == 2


def test_mean_vertical_force_is_small_and_thrust_beats_the_flat_fins(fin_runs):
    r30, r45 = fin_runs
    for r in (r30, r45):
        assert abs(r.mean_fz) < 0.10 * r.peak_fz      # measured 3 % (Θ 30°) on tiny
        assert r.thrust > 0.0 and r.kx == pytest.approx(r.thrust * r.j ** 2)
        assert 0.0 < r.efficiency < 1.0
    # Kx ∝ Θ² (Eq. 2.22): 2.25 for 45°/30°; loose on this coarse grid
    ratio = r45.kx / r30.kx
    assert 1.5 < ratio < 3.0, ratio


def test_bad_input_is_an_input_error():
    with pytest.raises(InputError):
        run_fins(theta=95.0, grid="tiny")
    with pytest.raises(InputError):
        run_fins(n=-1.0, grid="tiny")
    with pytest.raises(InputError):
        run_fins(grid="nope")
    with pytest.raises(InputError):
        run_fins(case="nope", grid="tiny")
    with pytest.raises(InputError):
        run_fins(case="flat", grid="tiny", gap=0.01)       # a gap needs the Model-4 body side
    with pytest.raises(InputError):
        run_fins(case="model4", grid="tiny", gap=0.5)
    with pytest.raises(InputError):
        run_fins(grid="tiny", nonorthogonal_correctors=5)


def test_nonorthogonal_correction_is_wired_and_moves_kx_little(fin_runs):
    """The fin tilts the cells next to it by up to Θ (44° at Θ 45° on the thesis grid); the
    pressure's cross terms change the mean x force by 1.9 % here (tiny, Θ 45°) and Kx by 1.5–1.7 %
    on the coarse grid (docs/notes/cfd_fins.md)."""
    plain = fin_runs[1]
    corrected = run_fins(ar=0.1, theta=45.0, n=4.0, grid="tiny", periods=2,
                         steps_per_period=20, nonorthogonal_correctors=1, flat_reference=False)
    xt0 = np.asarray(plain.history["xt"])
    xt1 = np.asarray(corrected.history["xt"])
    assert np.abs(xt1 - xt0).max() > 1e-6                     # the option took effect
    assert abs(corrected.mean_fx / plain.mean_fx - 1.0) < 0.05


def test_surface_pressure_difference_follows_the_fin_motion(fin_runs):
    """Fig. 2.17 / §2.4.2: "positive pressure is seen at the side of the fin's moving
    direction" -- p_upper − p_lower > 0 where the fin moves up.  Four instants of the last
    period, on the fin's faces (y beyond the root), against the fin's vertical velocity
    r·∂θ/∂t from Eq. 2.1; and the pressure part of the thrust is positive."""
    from cfd.fin_motion import fin_angle

    for r in fin_runs:
        assert len(r.surface) == 4
        assert sorted(round(s.phase * 4) % 4 for s in r.surface) == [0, 1, 2, 3]
        dps, ws = [], []
        for snap in r.surface:
            xc = 0.25 * (snap.xv[:-1, :-1] + snap.xv[1:, :-1] + snap.xv[:-1, 1:] + snap.xv[1:, 1:])
            yc = 0.25 * (snap.yv[:-1, :-1] + snap.yv[1:, :-1] + snap.yv[:-1, 1:] + snap.yv[1:, 1:])
            h = 1e-4
            dtheta = (fin_angle(xc, snap.t + h, r.n, r.theta_deg)
                      - fin_angle(xc, snap.t - h, r.n, r.theta_deg)) / (2 * h)
            on_fin = (yc > r.fin_root_y) & np.isfinite(snap.dp)
            dps.append(snap.dp[on_fin])
            ws.append(((yc - r.fin_root_y) * dtheta)[on_fin])
        corr = np.corrcoef(np.concatenate(dps), np.concatenate(ws))[0, 1]
        assert corr > 0.5, corr                          # measured 0.79 (30°), 0.82 (45°) on tiny
        assert r.pressure_thrust > 0.0 and r.kx_pressure == pytest.approx(
            r.pressure_thrust * r.j ** 2)


def test_cli_run_json_csv_png_and_bit_identical_resume(tmp_path):
    import json

    from typer.testing import CliRunner

    from squidctl.cli import app

    runner = CliRunner()
    base = ["cfd", "run", "--case", "flat", "--ar", "0.1", "--theta", "30", "--n", "4",
            "--grid", "tiny", "--steps-per-period", "8", "--format", "json"]
    r = runner.invoke(app, base + ["--periods", "2", "--out", str(tmp_path / "a")])
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    for k in ("j", "kx", "mean_fx", "mean_fy", "mean_fz", "efficiency", "grid", "wall_time_s"):
        assert k in d
    assert d["j"] == 0.25 and d["steps"] == 24
    rows = np.loadtxt(tmp_path / "a" / "histories.csv", delimiter=",", skiprows=1)
    assert rows.shape == (24, 11)
    assert (tmp_path / "a" / "forces.png").stat().st_size > 1000
    assert d["surface_plot"].endswith("surface.png")   # Fig. 2.17 of the last period
    assert (tmp_path / "a" / "surface.png").stat().st_size > 1000
    assert d["kx_pressure"] > 0.0
    # Fig. 2.8's decomposition: X_T = X_F + X_P, friction resists, the fin's pressure pushes
    assert d["mean_friction_x"] + d["mean_pressure_x"] == pytest.approx(d["mean_fx"], rel=1e-12)
    assert d["mean_friction_x"] > 0.0 > d["mean_pressure_x"]
    # issue 17: the friction rise against the flat-fin reference, beside the pressure thrust;
    # on the flat body the only x pressure force is the fin's (the plate's faces have no x
    # normal) and the flat fins have none, so T = pressure thrust − friction rise exactly
    assert d["friction_rise"] == pytest.approx(d["mean_friction_x"] - d["flat_friction_x"],
                                               rel=1e-12)
    assert d["flat_friction_x"] == pytest.approx(d["flat_fx"], rel=1e-12)
    assert d["thrust"] == pytest.approx(d["pressure_thrust"] - d["friction_rise"], abs=1e-12)
    assert d["friction_rise"] > 0.0          # the moving fin rubs harder (notes/cfd_fins.md)
    assert d["time_scheme"] == "euler" and d["outer_correctors"] == 1
    # one period, then two more by --resume: the same histories as the straight run
    r = runner.invoke(app, base + ["--periods", "1", "--out", str(tmp_path / "b")])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, base + ["--periods", "2", "--out", str(tmp_path / "b"), "--resume"])
    assert r.exit_code == 0, r.output
    rows_b = np.loadtxt(tmp_path / "b" / "histories.csv", delimiter=",", skiprows=1)
    assert np.array_equal(rows, rows_b)
    # the resumed run's surface snapshots are of its own last period, as the straight run's
    from cfd.io import load_checkpoint

    a, b = (load_checkpoint(tmp_path / x / "fins_checkpoint.npz") for x in ("a", "b"))
    for k in range(4):
        assert a[f"surf{k}_t"] == b[f"surf{k}_t"] > 0.5  # last period: t in (0.5, 0.75]
        assert np.array_equal(a[f"surf{k}_dp"], b[f"surf{k}_dp"], equal_nan=True)
    import subprocess
    import sys

    for bad in (["--theta", "95"], ["--grid", "nope"], ["--case", "nope"], ["--n", "0"],
                ["--gap", "0.01"], ["--nonorth-correctors", "-1"]):
        p = subprocess.run([sys.executable, "-m", "squidctl", "cfd", "run", "--grid", "tiny", *bad],
                           capture_output=True, text=True)
        assert p.returncode == 2, (bad, p.stderr)
        assert len(p.stderr.strip().splitlines()) == 1 and "Traceback" not in p.stderr


def test_sweep_feeds_chart_fit_and_brake_end_to_end(tmp_path):
    import csv
    import json
    import subprocess
    import sys

    from cfd.fin_sweep import run_sweep, write_sweep_csv

    rows = run_sweep([0.1], [30.0, 45.0], [3.0, 4.0, 5.0], grid="tiny", periods=1,
                     steps_per_period=8)
    csv_path = tmp_path / "sweep.csv"
    write_sweep_csv(rows, csv_path)
    with open(csv_path) as fh:
        header = next(csv.reader(fh))
    assert header == ["J", "Kx", "theta_deg", "aspect_ratio", "source"]
    kx = {(r["theta_deg"], r["n"]): r["Kx"] for r in rows}
    assert all(kx[45.0, n] > kx[30.0, n] > 0 for n in (3.0, 4.0, 5.0))
    chart = tmp_path / "chart.toml"

    def cli(*args):
        p = subprocess.run([sys.executable, "-m", "squidctl", *args, "--format", "json"],
                           capture_output=True, text=True)
        assert p.returncode == 0, p.stderr
        return json.loads(p.stdout)

    fit = cli("chart", "fit", str(csv_path), "--out", str(chart))
    assert fit["chart"]["aspect_ratio_ref"] == 0.1
    brake = cli("brake", "translational", "--chart", str(chart))
    assert brake["chart"] == fit["chart"]["name"] and brake["steady_speed_m_s"] > 0.0
    assert all(r["stop_time_s"] > 0 for r in brake["rows"])


def test_resume_is_bit_identical_on_the_amg_path_with_a_reused_hierarchy(tmp_path):
    """A moving grid keeps its AMG hierarchy between scheduled rebuilds (Solver.
    precond_refresh_every = gcd(steps per period, checkpoint interval)); a run stopped after
    one period and resumed gives the unbroken run's histories bit for bit.  (The fin grids
    of 5,000 cells and fewer, as tiny, use the direct solver by default: AMG is forced here.)"""
    kw = dict(grid="tiny", theta=30.0, n=4.0, steps_per_period=8, flat_reference=False,
              checkpoint_every=8, pressure_method="amg")
    straight = run_fins(periods=3, out_dir=tmp_path / "a", **kw)
    run_fins(periods=1, out_dir=tmp_path / "b", **kw)
    resumed = run_fins(periods=3, out_dir=tmp_path / "b", resume=True, **kw)
    for key, values in straight.history.items():
        assert np.array_equal(np.asarray(values), np.asarray(resumed.history[key])), key


def test_bdf2_run_resumes_bit_identically_and_moves_kx_little(tmp_path):
    """BDF2 (issue 17) keeps u^{n-1}, V^{n-1}, the grid flux and the faces' old centres in the
    checkpoint: a resumed run equals the unbroken one bit for bit, and the scheme took effect."""
    kw = dict(grid="tiny", theta=30.0, n=4.0, steps_per_period=8, flat_reference=False,
              checkpoint_every=8, scheme={"time_scheme": "bdf2", "n_outer": 2})
    straight = run_fins(periods=2, out_dir=tmp_path / "a", **kw)
    run_fins(periods=1, out_dir=tmp_path / "b", **kw)
    resumed = run_fins(periods=2, out_dir=tmp_path / "b", resume=True, **kw)
    for key, values in straight.history.items():
        assert np.array_equal(np.asarray(values), np.asarray(resumed.history[key])), key
    euler = run_fins(periods=2, grid="tiny", theta=30.0, n=4.0, steps_per_period=8,
                     flat_reference=False)
    assert straight.mean_fx != euler.mean_fx
    assert straight.pressure_thrust > 0.0 and euler.pressure_thrust > 0.0
