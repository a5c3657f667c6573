"""Cost of one PISO time step on the thesis grid (Table 2.2: 90 x 40 x 51 points, 173,550 cells).

Prints µs per cell per time step (momentum predictor, two PISO correctors and the pressure
solves to the stated tolerances included), the share of the pressure solve, and the peak
resident memory.  In the same run, when the Debian package ``openfoam`` is installed, times
pimpleFoam on the same grid and case (``squidctl cfd export-foam --case blasius --grid GRID``:
our vertices, PISO) and prints the ratio, then runs both codes to steady state on the
``--cf-grid`` plate grid and prints their C_F; otherwise says it was skipped.  A benchmark,
not a test.

    python benchmarks/cfd_step.py [--steps 10] [--grid thesis] [--warm 3] [--foam-steps 100]
        [--first-rtol 1e-2] [--serial]

``--first-rtol`` sets the non-final correctors' CG tolerance (the solver's default otherwise;
pimpleFoam's anchor uses relTol 0.01 there), ``--serial`` runs every kernel on one thread
(``Solver.parallel_min_cells``): on this busy 2-core machine numba's parallel launches cost
more than they gain (see docs/notes/cfd.md).
"""

from __future__ import annotations

import argparse
import os
import re
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def ours(grid: str, steps: int, warm: int, first_rtol: float | None = None,
         serial: bool = False) -> dict:
    import numba

    from cfd.blasius import make_plate_solver

    g, s = make_plate_solver(grid, 1.0e4, 0.01, t_ramp=1.0)
    if first_rtol is not None:
        s.p_rtol = first_rtol
    if serial:
        s.parallel_min_cells = 1 << 62
    # start from a developed field: run the ramp a little so the pressure solve does real work
    for _ in range(warm):
        s.step()
    times, ptimes, pits = [], [], []
    solve = s.psolver.solve

    def timed_solve(*a, **k):
        t0 = time.perf_counter()
        r = solve(*a, **k)
        ptimes[-1] += time.perf_counter() - t0
        pits[-1] += s.psolver.last_iterations
        return r

    s.psolver.solve = timed_solve
    for _ in range(steps):
        ptimes.append(0.0)
        pits.append(0)
        t0 = time.perf_counter()
        info = s.step()
        times.append(time.perf_counter() - t0)
    n = g.n_cells
    t = float(np.median(times))
    return {"grid": grid, "cells": n, "s_per_step": t, "us_per_cell_step": 1e6 * t / n,
            "pressure_share": float(np.median(ptimes)) / t, "pressure_iterations": int(np.median(pits)),
            "pressure_method": "direct LU" if s.psolver.direct else "AMG-PCG",
            "p_rtol": (s.p_rtol, s.p_final_rtol), "continuity": info.continuity,
            "threads": 1 if s.geom.V.size < s.parallel_min_cells else numba.get_num_threads(),
            "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0}


def _foam_env() -> dict:
    return dict(os.environ, WM_PROJECT_DIR=os.environ.get("WM_PROJECT_DIR",
                                                           "/usr/share/openfoam"))


def openfoam(grid: str, steps: int) -> dict | None:
    """pimpleFoam on the very grid and case of ``ours``: ``squidctl cfd export-foam --case
    blasius --grid GRID`` (our vertices, Δt 0.01, PISO: one outer pass, two correctors, no
    non-orthogonal corrector, as ours), from rest, ``steps`` steps, no function objects."""
    if shutil.which("pimpleFoam") is None:
        return None
    from cfd.foam import export_case

    work = Path(tempfile.mkdtemp())
    info = export_case(work, case="blasius", grid=grid, steps=steps, dt=0.01)
    shutil.copytree(work / "0.orig", work / "0")
    t0 = time.perf_counter()
    r = subprocess.run(["pimpleFoam", "-noFunctionObjects"], cwd=work, env=_foam_env(),
                       capture_output=True, text=True, check=True)
    wall = time.perf_counter() - t0
    shutil.rmtree(work, ignore_errors=True)
    # per step from OpenFOAM's own CPU clock, steps 2..N (the first carries the setup)
    ex = [float(x) for x in re.findall(r"ExecutionTime = ([0-9.eE+-]+) s", r.stdout)]
    cpu = (ex[-1] - ex[0]) / (len(ex) - 1)
    n = info["cells"]
    return {"cells": n, "s_per_step": cpu, "us_per_cell_step": 1e6 * cpu / n,
            "wall_incl_startup_s_per_step": wall / steps}


def blasius_both(grid: str, t_end: float) -> dict:
    """C_F of the plate of ``cfd blasius --grid GRID`` from ours (run to steady state) and from
    pimpleFoam on the exported case to ``t_end`` (viscous x force on the plate, both sides,
    per unit span, as ours)."""
    from cfd.blasius import run_blasius
    from cfd.foam import export_case, read_forces

    r = run_blasius(grid, re=1.0e4)
    out = {"grid": grid, "ours": r.friction_coefficient, "ours_time": r.time,
           "blasius_te": r.blasius_te, "cells": r.cells}
    if shutil.which("pimpleFoam") is None:
        return out
    work = Path(tempfile.mkdtemp())
    export_case(work, case="blasius", grid=grid, t_end=t_end)
    subprocess.run(["./Allrun"], cwd=work, env=_foam_env(), capture_output=True, check=True)
    f = read_forces(work / "postProcessing" / "forces_plate" / "0" / "force.dat")
    span = 3.0
    out.update(foam=float(f[-1, 7]) / span, foam_time=float(f[-1, 0]),
               foam_change_last_unit=float(abs(f[-1, 7] - f[-101, 7]) / abs(f[-1, 7])))
    shutil.rmtree(work, ignore_errors=True)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grid", default="thesis")
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--warm", type=int, default=3)
    ap.add_argument("--foam-steps", type=int, default=100)
    ap.add_argument("--first-rtol", type=float, default=None,
                    help="CG tolerance of the non-final PISO correctors (default: the solver's)")
    ap.add_argument("--serial", action="store_true", help="all kernels on one thread")
    ap.add_argument("--cf-grid", default="coarse",
                    help="also C_F of both codes, each run to steady state, on this Blasius grid "
                         "('' to skip; the thesis grid takes an hour)")
    ap.add_argument("--cf-t-end", type=float, default=10.0)
    a = ap.parse_args()
    r = ours(a.grid, a.steps, a.warm, a.first_rtol, a.serial)
    print(f"squidctl cfd, grid {r['grid']} ({r['cells']} cells), {a.steps} steps after {a.warm} "
          f"warm-up, {r['threads']} thread(s), load average {os.getloadavg()[0]:.2f}:")
    print(f"  {r['s_per_step']:.3f} s/step = {r['us_per_cell_step']:.2f} us/cell/step "
          f"(pressure {100 * r['pressure_share']:.0f} %, {r['pressure_method']}, "
          f"{r['pressure_iterations']} CG iterations/step to rtol {r['p_rtol'][0]:g} then "
          f"{r['p_rtol'][1]:g}; continuity {r['continuity']:.1e})")
    print(f"  peak RSS {r['peak_rss_mib']:.0f} MiB (goal <= 2048)   one step <= 1 s goal: "
          f"{'met' if r['s_per_step'] <= 1.0 else 'NOT met'}")
    f = openfoam(a.grid, a.foam_steps)
    if f is None:
        print("pimpleFoam: skipped (OpenFOAM is not installed: apt-get install openfoam, "
              "then WM_PROJECT_DIR=/usr/share/openfoam)")
    else:
        print(f"pimpleFoam on the same grid and case (`cfd export-foam --case blasius --grid "
              f"{a.grid}`, {f['cells']} cells, {a.foam_steps} steps from rest, PISO, serial): "
              f"{f['s_per_step']:.3f} s/step = {f['us_per_cell_step']:.2f} us/cell/step (CPU, "
              f"steps 2..N; wall incl. start-up {f['wall_incl_startup_s_per_step']:.3f} s/step)")
        print(f"ratio squidctl / pimpleFoam per cell-step: "
              f"{r['us_per_cell_step'] / f['us_per_cell_step']:.2f}")
    if a.cf_grid:
        c = blasius_both(a.cf_grid, a.cf_t_end)
        line = (f"Blasius C_F on grid {c['grid']} ({c['cells']} cells, Re 1e4): ours "
                f"{c['ours']:.5f} (t = {c['ours_time']:.1f}), Blasius + trailing edge "
                f"{c['blasius_te']:.5f}")
        if "foam" in c:
            line += (f", pimpleFoam {c['foam']:.5f} (t = {c['foam_time']:.1f}, last-unit change "
                     f"{100 * c['foam_change_last_unit']:.2f} %); ours/OpenFOAM "
                     f"{c['ours'] / c['foam']:.4f}")
        print(line)

if __name__ == "__main__":
    main()
