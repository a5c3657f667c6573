"""Where the moving fin's friction rise lives: the fin's own faces against the rest of the plate,
ours beside OpenFOAM's on the same vertices (issue 17).

    python benchmarks/cfd_fins_friction_split.py [--grids coarse,medium,fine,finer] [--ar 0.1]
        [--foam-cases DIR]

ΔX_F = X_F(Θ 30°) − X_F(flat fin) at n 4, Δt = T/40, ramp + 3 periods, means over the last
period, split into the fin's faces and the body's.  Ours: ``run_fins`` with the fin faces'
x force recorded (the flat case's ``xt_fin`` history column, off in ``cfd run`` so its
histories keep their columns), friction = that minus the fin's pressure part.  OpenFOAM: the
``forces_fin`` and ``forces_body`` function objects of the exported runs in ``--foam-cases``
(``<grid>_pts_ar<AR>_t30`` or ``<grid>_ar<AR>_t30``, and ``<grid>_ar<AR>_t0``: those of
``cfd_fins_foam_table.py --run-foam``), else, for coarse and medium, the anchor's table.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cfd import fin_cases  # noqa: E402
from cfd.fins import run_fins  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from cfd_fins_foam_table import ANCHOR, SPP, anchor_rows, foam_case_row  # noqa: E402


def foam_rise(grid: str, ar: float, cases: Path | None):
    """OpenFOAM's ΔX_F of the fin and of the body, from the exported runs or the anchor."""
    rows = {}
    if cases is not None:
        moving = cases / f"{grid}_pts_ar{ar:g}_t30"
        if not moving.exists():
            moving = cases / f"{grid}_ar{ar:g}_t30"
        rows = {"this run": (foam_case_row(moving), foam_case_row(cases / f"{grid}_ar{ar:g}_t0"))}
    table = ANCHOR / "results_foam.jsonl"
    if table.exists():
        anchor = anchor_rows(table)
        rows["anchor"] = (anchor.get(f"{grid}_ar{ar:g}_t30"), anchor.get(f"{grid}_ar{ar:g}_t0"))
    for source, (m, f) in rows.items():
        if m and f:
            return m["XF_fin"] - f["XF_fin"], m["XF_body"] - f["XF_body"], source
    return None


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grids", default="coarse,medium,fine,finer")
    ap.add_argument("--ar", type=float, default=0.1)
    ap.add_argument("--foam-cases", type=Path, default=None)
    a = ap.parse_args()
    flat = fin_cases.fin_case("flat")
    fin_cases.CASES["flat"] = dataclasses.replace(flat, history_keys=("xt_fin",))
    print(f"{'grid':7} {'code':20} {'dX_F fin':>9} {'dX_F body':>9} {'total':>9}")
    for grid in a.grids.split(","):
        r = run_fins(ar=a.ar, theta=30.0, n=4.0, grid=grid, periods=3, steps_per_period=SPP)
        r0 = run_fins(ar=a.ar, theta=0.0, n=4.0, grid=grid, periods=3, steps_per_period=SPP)
        fin = (r.mean_fx_fin + r.pressure_thrust) - r0.mean_fx_fin
        print(f"{grid:7} {'ours':20} {fin:9.6f} {r.friction_rise - fin:9.6f} "
              f"{r.friction_rise:9.6f}", flush=True)
        of = foam_rise(grid, a.ar, a.foam_cases)
        if of is None:
            print(f"{grid:7} OpenFOAM: no run (see --foam-cases)")
            continue
        print(f"{grid:7} {'OpenFOAM (' + of[2] + ')':20} {of[0]:9.6f} {of[1]:9.6f} "
              f"{of[0] + of[1]:9.6f}", flush=True)


if __name__ == "__main__":
    main()
