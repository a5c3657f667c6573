"""`squidctl cfd export-foam`: an OpenFOAM case on our own vertices (issue 17).  The mesh is
checked here without OpenFOAM (closed cells, face orientation, baffles, volumes equal ours);
where the `openfoam` package is installed, checkMesh and a few pimpleFoam steps run too."""

import json
import os
import re
import shutil
import subprocess

import numpy as np
import pytest

from cfd.foam import export_case, read_foam_points, read_forces

HAVE_FOAM = shutil.which("pimpleFoam") is not None and shutil.which("checkMesh") is not None


def _labels(path):
    text = path.read_text()
    body = text[text.index("\n(", text.index("}")) + 2:text.rindex(")")]
    return np.array(body.split(), dtype=np.int64)


def _faces(path):
    text = path.read_text()
    return np.array([[int(v) for v in m.split()] for m in re.findall(r"4\(([^)]*)\)", text)])


def _mesh(case):
    d = case / "constant" / "polyMesh"
    pts = read_foam_points(d / "points")
    faces = _faces(d / "faces")
    own, nei = _labels(d / "owner"), _labels(d / "neighbour")
    bnd = {m.group(1): (int(m.group(3)), int(m.group(2))) for m in re.finditer(
        r"(\w+)\s*\{[^}]*?nFaces (\d+);\s*startFace (\d+);", (d / "boundary").read_text())}
    return pts, faces, own, nei, bnd


def _check_mesh(case, n_cells):
    pts, faces, own, nei, bnd = _mesh(case)
    q = pts[faces]
    S = 0.5 * np.cross(q[:, 2] - q[:, 0], q[:, 3] - q[:, 1])       # area vectors
    fc = q.mean(1)
    assert own.max() == n_cells - 1 and len(own) == len(faces)
    # closed cells: the outward area vectors of every cell sum to zero
    tot = np.zeros((n_cells, 3))
    np.add.at(tot, own, S)
    np.add.at(tot, nei, -S[:len(nei)])
    assert np.abs(tot).max() < 1e-12
    # cell volumes (⅓ Σ x_f·S_f) all positive: every face points out of its owner
    vol = np.zeros(n_cells)
    np.add.at(vol, own, (fc * S).sum(1) / 3)
    np.add.at(vol, nei, -(fc[:len(nei)] * S[:len(nei)]).sum(1) / 3)
    assert vol.min() > 0
    # internal faces in upper-triangular order
    assert (own[:len(nei)] < nei).all()
    key = own[:len(nei)] * n_cells + nei
    assert (np.diff(key) > 0).all()
    # patches contiguous after the internal faces, covering every boundary face
    starts = sorted(bnd.values())
    assert starts[0][0] == len(nei) and sum(n for _, n in starts) == len(faces) - len(nei)
    return vol, bnd, pts


def test_flat_fin_case_mesh_baffles_and_fin_motion(tmp_path):
    from cfd.fin_grid import fin_grid
    from cfd.fin_motion import FinMotion
    from cfd.metrics import Geometry

    info = export_case(tmp_path, case="flat", grid="tiny", theta=30.0, steps_per_period=8,
                       periods=1)
    g = fin_grid("tiny", 0.1)
    vol, bnd, pts = _check_mesh(tmp_path, info["cells"])
    assert info["cells"] == g.n_cells
    # the same cells as ours, in blockMesh's order (i fastest)
    ours = Geometry.from_vertices(g.X).V[1:-1, 1:-1, 1:-1].transpose(2, 1, 0).ravel()
    np.testing.assert_allclose(vol, ours, rtol=1e-12)
    # the plate and fin as baffles: two wall faces per blocked face
    nb = int(g.blocked_k().sum())
    assert bnd["body"][1] + bnd["fin"][1] == 2 * nb
    jr, jt = g.meta["fin_j"]
    assert bnd["fin"][1] == 2 * (g.plate_i[1] - g.plate_i[0]) * (jt - jr)
    # the fin's tabulated displacement is Eqs. 2.1–2.3's rotation
    m = FinMotion(g, 4.0, 30.0)
    bd = tmp_path / "constant" / "boundaryData" / "fin"
    times = sorted(float(p.name) for p in bd.iterdir() if p.is_dir())
    assert len(times) == info["steps"] + 1 == 17
    t = times[5]
    disp = read_foam_points(bd / (f"{t:.10g}") / "pointDisplacement")
    fin0 = read_foam_points(bd / "points")
    np.testing.assert_allclose(fin0 + disp, m.fin_vertices(t).reshape(-1, 3), atol=1e-12)
    for f in ("Allrun", "system/fvSchemes", "system/fvSolution", "system/controlDict",
              "0.orig/U", "0.orig/p", "0.orig/pointDisplacement", "constant/dynamicMeshDict"):
        assert (tmp_path / f).exists(), f
    assert os.access(tmp_path / "Allrun", os.X_OK)
    ctl = (tmp_path / "system" / "controlDict").read_text()
    assert "forces_fin" in ctl and "forces_body" in ctl
    assert "movingWallVelocity" in (tmp_path / "0.orig" / "U").read_text()


def test_model4_drops_the_body_cells_and_bdf2_is_backward(tmp_path):
    from cfd.model4 import model4_grid

    info = export_case(tmp_path, case="model4", grid="tiny", time_scheme="bdf2",
                       outer_correctors=2, steps=2)
    g = model4_grid("tiny")
    assert info["cells"] == g.n_cells - int(g.solid_cells().sum())
    vol, bnd, pts = _check_mesh(tmp_path, info["cells"])
    assert bnd["body"][1] > 0 and bnd["fin"][1] > 0
    assert len(pts) < g.X[..., 0].size               # the points inside the body are gone
    assert "backward" in (tmp_path / "system" / "fvSchemes").read_text()
    assert "nOuterCorrectors 2" in (tmp_path / "system" / "fvSolution").read_text()
    assert json.loads((tmp_path / "squidctl_case.json").read_text())["cells"] == info["cells"]


def test_cli_export_foam_json_and_bad_input(tmp_path):
    from typer.testing import CliRunner

    from squidctl.cli import app

    r = CliRunner().invoke(app, ["cfd", "export-foam", "--case", "blasius", "--grid", "coarse",
                                 "--steps", "3", "--out", str(tmp_path / "b"),
                                 "--format", "json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    assert d["patches"]["plate"] == 2 * 20 and "fin" not in d["patches"]
    assert d["steps"] == 3 and d["moving"] is False
    import sys

    bad = subprocess.run([sys.executable, "-m", "squidctl", "cfd", "export-foam", "--case",
                          "nope", "--out", str(tmp_path / "x")], capture_output=True, text=True)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "nope" in bad.stderr


@pytest.mark.skipif(not HAVE_FOAM, reason="OpenFOAM (Debian package openfoam) not installed")
@pytest.mark.parametrize("case,grid", [("flat", "tiny"), ("model4", "tiny"),
                                       ("blasius", "coarse")])
def test_checkmesh_clean_and_pimplefoam_runs(tmp_path, case, grid):
    info = export_case(tmp_path, case=case, grid=grid, steps=3)
    env = dict(os.environ, WM_PROJECT_DIR=os.environ.get("WM_PROJECT_DIR",
                                                          "/usr/share/openfoam"))
    p = subprocess.run(["./Allrun"], cwd=tmp_path, env=env, capture_output=True, text=True,
                       timeout=300)
    log = (tmp_path / "log.checkMesh").read_text()
    assert "Mesh OK." in log and "***" not in log, log[-2000:]
    assert p.returncode == 0, (tmp_path / "log.pimpleFoam").read_text()[-3000:]
    assert (tmp_path / "log.pimpleFoam").read_text().rstrip().endswith("End")
    wall = "plate" if case == "blasius" else "fin"
    f = read_forces(tmp_path / "postProcessing" / f"forces_{wall}" / "0" / "force.dat")
    assert f.shape == (info["steps"], 10) and np.isfinite(f).all()


def test_stokes_case_moves_every_point_as_ours(tmp_path):
    """`export-foam --case stokes`: the heaving Stokes plate at coarse's wall spacing — every
    point is on a patch (one cell in x), each patch's tabulated displacement is ours, and the
    plate's tabulated w is its faces' Euler motion."""
    from cfd.foam_stokes import stokes_case

    info = export_case(tmp_path, case="stokes", grid="coarse", periods=1, steps_per_period=8)
    case = stokes_case("coarse")
    assert info["cells"] == 2 * case.nz_half and info["dz_wall"] == pytest.approx(0.006)
    vol, bnd, pts = _check_mesh(tmp_path, info["cells"])
    np.testing.assert_allclose(vol, np.diff(case.X0[0, 0, :, 2]), rtol=1e-12)   # 1 x 1 x dz
    assert bnd["plate"][1] == 2
    t = 3 * info["dt"]
    moved = case.vertices(t).transpose(2, 1, 0, 3).reshape(-1, 3)
    assert len(pts) == len(moved)                                  # no point dropped
    covered = set()
    for patch in ("inlet", "outlet", "top", "plate"):
        bd = tmp_path / "constant" / "boundaryData" / patch
        p0 = read_foam_points(bd / "points")
        disp = read_foam_points(bd / f"{t:.10g}" / "pointDisplacement")
        idx = [int(np.argmin(np.abs(pts - q).sum(1))) for q in p0]
        np.testing.assert_allclose(pts[idx], p0, atol=1e-14)
        np.testing.assert_allclose(p0 + disp, moved[idx], atol=1e-12)
        covered.update(idx)
    assert len(covered) == len(pts)                                # every point is on a patch
    u = (tmp_path / "0.orig" / "U").read_text()
    u3, w3 = case.plate_velocity(t, info["dt"])
    assert f"({t:.12g} ({u3:.15g} 0 {w3:.15g}))" in u


@pytest.mark.skipif(not HAVE_FOAM, reason="OpenFOAM (Debian package openfoam) not installed")
def test_stokes_plate_openfoam_equals_ours_at_coarse_wall_spacing(tmp_path):
    """Issue 17's exact moving-wall case in both codes on the same vertices and motion, at the
    coarse fin grid's first cell (0.006, twice the Stokes layer): both miss the exact shear by
    the same ~38 % amplitude and ~29° phase — measured: ours (3 outer) −37.97 %, −28.57°, rms
    0.3906; OpenFOAM (3 outer + 1 non-orthogonal) −37.91 %, −28.73°, rms 0.3915."""
    from cfd.foam_stokes import foam_stokes_result
    from cfd.stokes import oscillating_plate

    export_case(tmp_path, case="stokes", grid="coarse", outer_correctors=3,
                nonorthogonal_correctors=1)
    env = dict(os.environ, WM_PROJECT_DIR=os.environ.get("WM_PROJECT_DIR",
                                                          "/usr/share/openfoam"))
    p = subprocess.run(["./Allrun"], cwd=tmp_path, env=env, capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 0, (tmp_path / "log.pimpleFoam").read_text()[-3000:]
    of = foam_stokes_result(tmp_path)
    ours = oscillating_plate(wall_grid="coarse", n_outer=3)
    assert -45 < of["amplitude_error_pct"] < -30                   # the grid's error, not 0
    assert abs(of["amplitude_error_pct"] - ours.amplitude_error_pct) < 0.5
    assert abs(of["phase_error_deg"] - ours.phase_error_deg) < 0.5
    assert abs(of["rms_error_over_amplitude"] - ours.rms_error_over_amplitude) < 0.005
    assert abs(of["mean_over_amplitude"] - ours.mean_over_amplitude) < 0.005
