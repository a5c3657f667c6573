"""``export-foam --case stokes``: Stokes' second problem on the heaving, deforming grid of
:mod:`cfd.stokes` as an OpenFOAM case, and its result scored against the exact wall shear.

The moving-wall case with an exact answer run in both codes on the same vertices and the same
point motion — issue 17's test of which code's fin friction to trust on a grid whose first
cell is thicker than the fin's Stokes layer (δ = 0.0028 at Re 10⁴, n 4; coarse's first cell
0.006).  What OpenFOAM is given:

* the polyMesh of our column (one cell in x and y, the plate a baffle: patch ``plate``), with
  the wall-normal faces of a fin preset (``--grid coarse|medium|thesis``) or the resolved
  column of ``cfd validate`` (``--grid resolved``, δ/4 at the wall);
* every point's displacement, ours (heave A sin ωt times 1 + β sin(π z₀/H)), as
  ``timeVaryingMappedFixedValue`` on every patch: with one cell in x every point is a boundary
  point, so OpenFOAM's mesh equals ours at every step (displacementLaplacian only carries it);
* the plate's velocity as a table at the step times: u = U_f + U₀ cos ωt exact, w the faces'
  Euler motion (z^{n+1} − zⁿ)/Δt, so the wall moves with its swept volume as in ours;
* the exact solution at t = 0 (u from Stokes, w = Aω), x sides zero-gradient (the flow is
  uniform in x), y sides symmetry, z = ±H: u, v fixed, w free, p = 0; the fin export's schemes
  and PIMPLE settings (:func:`cfd.foam._write_system`);
* a forces function object on ``plate`` (full deviatoric viscous stress).

:func:`foam_stokes_result` reads that back and scores the last period as
:meth:`cfd.stokes.StokesPlate.score` scores ours.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from sim.core.errors import InputError

from .foam import (
    _CaseSetup,
    _vlist,
    _write,
    _write_allrun,
    _write_system,
    poly_mesh,
    read_forces,
    write_poly_mesh,
)
from .stokes import WALL_GRIDS, StokesPlate, stokes_plate

STOKES_GRIDS = WALL_GRIDS + ("resolved",)


def stokes_case(grid: str, re: float = 1.0e4, n: float = 4.0) -> StokesPlate:
    """The set-up ``--grid`` names: a fin preset's wall spacing or ``resolved`` (validate's)."""
    if grid not in STOKES_GRIDS:
        raise InputError(f"unknown grid {grid!r} for the stokes case; choose one of "
                         f"{', '.join(STOKES_GRIDS)}")
    return stokes_plate(re=re, n=n, wall_grid=None if grid == "resolved" else grid)


def export_stokes_case(out_dir, grid: str = "coarse", n: float = 4.0, re: float = 1.0e4,
                       periods: int = 3, steps_per_period: int = 40, time_scheme: str = "euler",
                       outer_correctors: int = 1, nonorthogonal_correctors: int = 0,
                       steps: int | None = None, write_format: str = "ascii") -> dict:
    """Write the case of the module docstring; the dict says what was written."""
    if time_scheme != "euler":
        raise InputError("the stokes case is exported with Euler only (its plate velocity is "
                         "the faces' Euler motion)")
    if steps_per_period < 4 or periods < 1:
        raise InputError("the stokes case needs --steps-per-period >= 4 and --periods >= 1")
    case = stokes_case(grid, re, n)
    out = Path(out_dir)
    dt = 1.0 / (n * steps_per_period)
    nsteps = periods * steps_per_period if steps is None else min(int(steps),
                                                                  periods * steps_per_period)
    mesh = poly_mesh(case.X0, case.blocked, None, lambda i, j: "plate")
    names = [p[0] for p in mesh["patches"]]
    write_poly_mesh(out, mesh, {"sym": "symmetryPlane", "side": "symmetryPlane",
                                "plate": "wall"})
    _write_stokes_fields(out, case, mesh, dt, nsteps, 1.0 / re)
    _write_stokes_motion(out, case, mesh, names, dt, nsteps)
    setup = _CaseSetup(None, dt, nsteps, steps_per_period, True, ("plate",), None)
    _write_system(out, setup, names, time_scheme, outer_correctors, nonorthogonal_correctors,
                  write_format, small_mesh=True)          # a column of 12–50 cells
    _write_allrun(out)
    info = {"case": "stokes", "dir": str(out), "grid": grid, "cells": mesh["n_cells"],
            "faces": len(mesh["faces"]), "internal_faces": len(mesh["neighbour"]),
            "points": len(mesh["points"]),
            "patches": {nm: cnt for nm, _, cnt in mesh["patches"]}, "dt": dt, "steps": nsteps,
            "steps_per_period": steps_per_period, "time_scheme": time_scheme,
            "outer_correctors": outer_correctors, "moving": True, "nu": 1.0 / re, "re": re,
            "n": n, "dz_wall": case.dz_wall, "delta": case.delta}
    (out / "squidctl_case.json").write_text(json.dumps(info, indent=1))
    return info


def _write_stokes_fields(out: Path, case: StokesPlate, mesh: dict, dt: float, nsteps: int,
                         nu: float) -> None:
    X = case.X0
    ijk = mesh["cell_ijk"]
    zc = 0.5 * (X[0, 0, ijk[:, 2], 2] + X[0, 0, ijk[:, 2] + 1, 2])   # box cells: mid-height
    u0 = case.initial_velocity(zc).T
    rows = [f"({t:.12g} ({u:.15g} 0 {w:.15g}))" for t, u, w in
            ((0.0, case.frame_velocity + case.u_osc, case.heave * case.omega),
             *((k * dt, *case.plate_velocity(k * dt, dt)) for k in range(1, nsteps + 2)))]
    uf = f"({case.frame_velocity:.15g} 0 0)"
    body = (f"dimensions [0 1 -1 0 0 0 0];\ninternalField nonuniform List<vector> {_vlist(u0)};\n"
            "boundaryField\n{\n"
            "    inlet  { type zeroGradient; }\n    outlet { type zeroGradient; }\n"
            "    sym    { type symmetryPlane; }\n    side   { type symmetryPlane; }\n"
            f"    top    {{ type directionMixed; refValue uniform {uf}; refGradient uniform "
            f"(0 0 0); valueFraction uniform (1 0 0 1 0 0); value uniform {uf}; }}\n"
            "    bottom { $top; }\n"
            "    plate  { type uniformFixedValue; uniformValue table (\n        "
            + "\n        ".join(rows) + "\n    ); value uniform (0 0 0); }\n}\n")
    _write(out / "0.orig" / "U", "volVectorField", "U", body)
    _write(out / "0.orig" / "p", "volScalarField", "p",
           "dimensions [0 2 -2 0 0 0 0];\ninternalField uniform 0;\nboundaryField\n{\n"
           "    inlet { type zeroGradient; }\n    outlet { type zeroGradient; }\n"
           "    sym { type symmetryPlane; }\n    side { type symmetryPlane; }\n"
           "    top { type fixedValue; value uniform 0; }\n    bottom { $top; }\n"
           "    plate { type zeroGradient; }\n}\n")
    _write(out / "constant" / "transportProperties", "dictionary", "transportProperties",
           f"transportModel Newtonian;\nnu {nu:.10g};\n")
    _write(out / "constant" / "turbulenceProperties", "dictionary", "turbulenceProperties",
           "simulationType laminar;\n")


def _write_stokes_motion(out: Path, case: StokesPlate, mesh: dict, names: list[str],
                         dt: float, nsteps: int) -> None:
    """Every point's displacement, ours, tabulated per patch and step."""
    _write(out / "constant" / "dynamicMeshDict", "dictionary", "dynamicMeshDict",
           "dynamicFvMesh dynamicMotionSolverFvMesh;\nmotionSolverLibs (fvMotionSolvers);\n"
           "motionSolver displacementLaplacian;\n"
           "displacementLaplacianCoeffs { diffusivity uniform; }\n")
    pts0 = case.X0.transpose(2, 1, 0, 3).reshape(-1, 3)            # P(i, j, k) order
    faces_of = {nm: mesh["faces"][s:s + c] for nm, s, c in mesh["patches"]}
    mapped = [nm for nm in names if nm not in ("sym", "side")]
    glob = {nm: mesh["point_index"][np.unique(faces_of[nm].ravel())] for nm in mapped}
    for nm in mapped:
        bd = out / "constant" / "boundaryData" / nm
        bd.mkdir(parents=True, exist_ok=True)
        (bd / "points").write_text(_vlist(pts0[glob[nm]]))
    for k in range(nsteps + 2):
        disp = case.vertices(k * dt).transpose(2, 1, 0, 3).reshape(-1, 3) - pts0
        for nm in mapped:
            d = out / "constant" / "boundaryData" / nm / f"{k * dt:.10g}"
            d.mkdir(exist_ok=True)
            (d / "pointDisplacement").write_text(_vlist(disp[glob[nm]]))
    pd = "".join(f"    {nm} {{ type symmetryPlane; }}\n" if nm not in glob else
                 f"    {nm} {{ type timeVaryingMappedFixedValue; mapMethod nearest; "
                 "setAverage false; offset (0 0 0); value uniform (0 0 0); }\n" for nm in names)
    _write(out / "0.orig" / "pointDisplacement", "pointVectorField", "pointDisplacement",
           "dimensions [0 1 0 0 0 0 0];\ninternalField uniform (0 0 0);\nboundaryField\n"
           "{\n" + pd + "}\n")


def foam_stokes_result(case_dir) -> dict:
    """The exported case's last whole period of plate x friction (OpenFOAM's viscous force)
    against the exact answer: the keys of :meth:`StokesPlate.score`, plus the run's size."""
    case_dir = Path(case_dir)
    info = json.loads((case_dir / "squidctl_case.json").read_text())
    files = sorted(case_dir.glob("postProcessing/forces_plate/*/force.dat"))
    if not files:
        raise InputError(f"{case_dir}: no postProcessing/forces_plate/*/force.dat (run ./Allrun)")
    rows = read_forces(files[-1])
    spp = int(info["steps_per_period"])
    if len(rows) < spp:
        raise InputError(f"{case_dir}: {len(rows)} force rows, less than one period ({spp})")
    last = rows[-spp:]
    case = stokes_case(info["grid"], info["re"], info["n"])
    return {"code": "OpenFOAM", "grid": info["grid"], "cells": info["cells"],
            "dz_wall": info["dz_wall"], "steps_per_period": spp,
            "outer_correctors": info["outer_correctors"],
            **case.score(last[:, 0], last[:, 7])}
