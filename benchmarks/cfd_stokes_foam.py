"""Stokes' second problem on the heaving grid, ours and OpenFOAM's on the same vertices and the
same point motion, against the exact wall shear (issue 17: which code's fin friction to trust
where the fin's Stokes layer, δ = 0.0028, is thinner than the first cell).

    python benchmarks/cfd_stokes_foam.py [--grids coarse,medium,thesis,resolved] [--work DIR]

Each grid is a fin preset's wall-normal faces above the fin (``resolved``: ``cfd validate``'s
column, δ/4 at the wall); Re 10⁴, n 4, heave 0.05 through a unit stream, 40 Euler steps a
period, 3 periods from the exact start, the last one scored (cfd.stokes.StokesPlate.score).
OpenFOAM: ``squidctl cfd export-foam --case stokes`` + its Allrun (pimpleFoam, the fin export's
schemes), PIMPLE 3 outer + 1 non-orthogonal corrector as the fin anchor, and PISO (1 outer).
Needs the ``openfoam`` package (pimpleFoam on PATH).
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cfd.foam import export_case  # noqa: E402
from cfd.foam_stokes import foam_stokes_result  # noqa: E402
from cfd.stokes import oscillating_plate  # noqa: E402

KEYS = ("amplitude_error_pct", "phase_error_deg", "mean_over_amplitude",
        "rms_error_over_amplitude")


def run_foam(work: Path, grid: str, outer: int, nonorth: int) -> tuple[dict, float]:
    case = work / f"stokes_{grid}_outer{outer}"
    shutil.rmtree(case, ignore_errors=True)
    export_case(case, case="stokes", grid=grid, outer_correctors=outer,
                nonorthogonal_correctors=nonorth)
    t0 = time.perf_counter()
    subprocess.run(["./Allrun"], cwd=case, check=True, capture_output=True)
    return foam_stokes_result(case), time.perf_counter() - t0


def run_ours(grid: str, outer: int) -> tuple[dict, float]:
    kw = {"cells_per_delta": 4.0} if grid == "resolved" else {"wall_grid": grid}
    r = oscillating_plate(n_outer=outer, **kw)
    return r.to_dict(), r.wall_time_s


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grids", default="coarse,medium,thesis,resolved")
    ap.add_argument("--work", default=None, help="where the OpenFOAM cases go (default: a temp dir)")
    a = ap.parse_args()
    if shutil.which("pimpleFoam") is None:
        sys.exit("pimpleFoam not found: install the openfoam package")
    work = Path(a.work) if a.work else Path(tempfile.mkdtemp(prefix="stokes_foam_"))
    work.mkdir(parents=True, exist_ok=True)
    print(f"OpenFOAM cases in {work}")
    print(f"{'grid':9} {'dz wall':>8} {'cells':>5} {'code':22} {'amplitude':>9} {'phase':>7} "
          f"{'mean/amp':>9} {'rms/amp':>8} {'s':>5}")
    for grid in a.grids.split(","):
        rows = [("ours, 1 pass", *run_ours(grid, 1)), ("ours, 3 outer", *run_ours(grid, 3)),
                ("OpenFOAM PISO", *run_foam(work, grid, 1, 0)),
                ("OpenFOAM 3 outer + 1 no", *run_foam(work, grid, 3, 1))]
        for label, r, sec in rows:
            print(f"{grid:9} {r['dz_wall']:8.4f} {r['cells']:5d} {label:22} "
                  f"{r['amplitude_error_pct']:+8.2f}% {r['phase_error_deg']:+6.2f}° "
                  f"{r['mean_over_amplitude']:+9.4f} {r['rms_error_over_amplitude']:8.4f} "
                  f"{sec:5.1f}", flush=True)


if __name__ == "__main__":
    main()
