"""Case (b): the Model-4 body (cfd/model4.py) with its undulating fin, on the ``tiny`` grid:
geometry of Table 2.1 in fin lengths, the body fixed while the fin moves, the body–fin gap open
to flow, thrust against the same body with flat fins, and the CLI/sweep with ``--case model4``."""

import json

import numpy as np
import pytest

from cfd.fin_motion import FinMotion, fin_angle
from cfd.fin_sweep import run_sweep
from cfd.fins import run_fins
from cfd.metrics import Geometry
from cfd.model4 import (
    BODY_HALF_WIDTH,
    BODY_LENGTH,
    BODY_THICKNESS,
    MODEL4_AR,
    MODEL4_PRESETS,
    model4_grid,
)


def test_model4_geometry_is_table_2_1_in_fin_lengths():
    assert BODY_LENGTH == pytest.approx(1.3 / 0.833)
    assert MODEL4_AR == pytest.approx(0.09, abs=5e-4)        # 0.075 / 0.833
    for preset in MODEL4_PRESETS:
        g = model4_grid(preset)
        X = g.X
        (i0, i1), (j0, j1), (k0, k1) = g.boxes[0]
        x, y, z = X[:, 0, 0, 0], X[0, :, 0, 1], X[0, 0, :, 2]
        assert x[i1] - x[i0] == pytest.approx(BODY_LENGTH, rel=1e-12)
        assert (j0, y[j1]) == (0, pytest.approx(BODY_HALF_WIDTH, rel=1e-12))
        assert z[k1] - z[k0] == pytest.approx(BODY_THICKNESS, rel=1e-12)
        # slightly asymmetric about the fin plane z = 0, the fin inside the body's thickness
        assert z[g.plate_k] == 0.0 and z[k0] < 0.0 < z[k1] and z[k1] > -z[k0]
        # the fin shorter than the body, on x in [0, 1] (Eq. 2.1), at the body side
        fi0, fi1 = g.plate_i
        assert (x[fi0], x[fi1]) == (0.0, 1.0) and x[i0] < 0.0 and x[i1] > 1.0
        jr, jt = g.meta["fin_j"]
        assert jr == j1 and y[jt] - y[jr] == pytest.approx(MODEL4_AR, rel=1e-12)
    g = model4_grid("thesis")
    assert g.shape_points == (126, 50, 50)                  # Table 2.3
    (i0, i1), (_, j1), _ = g.boxes[0]
    assert (i1 - i0 + 1, j1 + 1) == (74, 16)                # the body on 74 x 16 points
    fi0, fi1 = g.plate_i
    jr, jt = g.meta["fin_j"]
    assert (fi1 - fi0 + 1, jt - jr + 1) == (34, 10)         # the fin on 34 x 10


def test_gap_is_open_to_flow_and_the_body_stays_fixed_while_the_fin_moves():
    g = model4_grid("tiny", gap=0.012)
    (i0, i1), (_, jb), (k0, k1) = g.boxes[0]
    jr, jt = g.meta["fin_j"]
    y = g.X[0, :, 0, 1]
    assert y[jr] - y[jb] == pytest.approx(0.012, rel=1e-12)
    blocked = g.blocked_k()
    solid = g.solid_cells()
    fi0, fi1 = g.plate_i
    kp = g.plate_k
    assert not blocked[fi0:fi1, jb:jr, kp].any()            # the gap's faces are open ...
    assert not solid[:, jb:jr].any()                        # ... and fluid on both sides
    assert blocked[fi0:fi1, jr:jt, kp].all()
    m = FinMotion(g, n=3.18, theta_deg=45.0)
    for t in np.arange(1, 13) * 0.03:
        X = m.grid_at(t)
        assert np.array_equal(X[i0:i1 + 1, :jb + 1, k0:k1 + 1], g.X[i0:i1 + 1, :jb + 1, k0:k1 + 1])
        fin = X[fi0:fi1 + 1, jr:jt + 1, kp]
        r = fin[..., 1:] - np.array([y[jr], 0.0])
        ang = np.arctan2(r[:, 1:, 1], r[:, 1:, 0])
        assert np.abs(ang - fin_angle(fin[:, 0, 0], t, 3.18, 45.0)[:, None]).max() < 1e-12
        assert Geometry.from_vertices(X).interior_V.min() > 0.0


@pytest.fixture(scope="module")
def model4_runs():
    cache = {}
    kw = dict(case="model4", n=3.18, grid="tiny", periods=2, steps_per_period=20,
              _flat_cache=cache)
    return run_fins(theta=30.0, **kw), run_fins(theta=45.0, **kw), \
        run_fins(theta=45.0, gap=0.012, **kw)


def test_model4_fin_gives_thrust_against_the_same_body_with_flat_fins(model4_runs):
    r30, r45, rgap = model4_runs
    for r in (r30, r45, rgap):
        assert r.ar == MODEL4_AR and r.case == "model4"
        assert r.thrust > 0.0 and r.kx == pytest.approx(r.thrust * r.j ** 2)
        assert 0.0 < r.efficiency < 1.0
        # the thick body's own forces are in the totals: its resistance is most of X_T
        assert r.mean_fx_body > 0.0
        assert r.mean_fx == pytest.approx(r.mean_fx_fin + r.mean_fx_body, abs=1e-12)
        assert r.j_body_length == pytest.approx(r.j / BODY_LENGTH)
        assert r.kx_body_length == pytest.approx(r.kx / BODY_LENGTH ** 4)
    assert r45.kx > r30.kx
    # the flat-fin reference is the same body: equal for equal n and grid, and much more
    # than the flat plate's resistance (pressure drag of the blunt body)
    assert r30.flat_fx == r45.flat_fx and r30.flat_fx > 0.02
    assert rgap.flat_fx != r45.flat_fx                      # its own reference (other grid)


def test_cli_model4_run_and_sweep(tmp_path):
    from typer.testing import CliRunner

    from squidctl.cli import app

    runner = CliRunner()
    r = runner.invoke(app, ["cfd", "run", "--case", "model4", "--theta", "30", "--n", "4",
                            "--grid", "tiny", "--steps-per-period", "8", "--periods", "1",
                            "--gap", "0.01", "--out", str(tmp_path / "m"), "--format", "json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    assert d["case"] == "model4" and d["gap"] == 0.01 and d["ar"] == MODEL4_AR
    for k in ("kx", "mean_fx_fin", "mean_fx_body", "j_body_length", "kx_body_length"):
        assert np.isfinite(d[k])
    rows = np.loadtxt(tmp_path / "m" / "histories.csv", delimiter=",", skiprows=1)
    assert rows.shape == (16, 12)                           # + the fin-only x force
    # a resumed Model-4 run (the body's wall metrics rebuilt on the checkpointed grid) is the
    # straight run, bit for bit
    base = ["cfd", "run", "--case", "model4", "--theta", "30", "--n", "4", "--grid", "tiny",
            "--steps-per-period", "8", "--gap", "0.01", "--no-flat", "--format", "json"]
    r = runner.invoke(app, base + ["--periods", "2", "--out", str(tmp_path / "a")])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, base + ["--periods", "2", "--out", str(tmp_path / "m"), "--resume"])
    assert r.exit_code == 0, r.output
    a = np.loadtxt(tmp_path / "a" / "histories.csv", delimiter=",", skiprows=1)
    b = np.loadtxt(tmp_path / "m" / "histories.csv", delimiter=",", skiprows=1)
    assert a.shape == (24, 12) and np.array_equal(a, b)
    rows = run_sweep(None, [30.0], [4.0], case="model4", grid="tiny", periods=1,
                     steps_per_period=8)
    assert rows[0]["aspect_ratio"] == MODEL4_AR and "Model-4" in rows[0]["source"]
