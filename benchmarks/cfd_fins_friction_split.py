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
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cfd import fin_cases  # noqa: E402
from cfd.fins import run_fins  # noqa: E402
from cfd.foam import read_forces  # noqa: E402

ANCHOR = Path(__file__).resolve().parents[2] / "shared" / "anchors" / "openfoam-fin"
SPP = 40


def foam_split(case: Path) -> tuple[float, float] | None:
    """Last-period mean viscous x force on the fin and on the body, or None if not run."""
    try:
        f = read_forces(case / "postProcessing" / "forces_fin" / "0" / "force.dat")
        b = read_forces(case / "postProcessing" / "forces_body" / "0" / "force.dat")
    except FileNotFoundError:
        return None
    return float(f[-SPP:, 7].mean()), float(b[-SPP:, 7].mean())


def foam_rise(grid: str, ar: float, cases: Path | None):
    if cases is not None:
        moving = cases / f"{grid}_pts_ar{ar:g}_t30"
        if not moving.exists():
            moving = cases / f"{grid}_ar{ar:g}_t30"
        m, f = foam_split(moving), foam_split(cases / f"{grid}_ar{ar:g}_t0")
        if m and f:
            return m[0] - f[0], m[1] - f[1], "this run"
    table = ANCHOR / "results_foam.jsonl"
    if table.exists():
        rows = {json.loads(line)["case"].split("/")[-1]: json.loads(line)
                for line in table.read_text().splitlines()}
        a, a0 = rows.get(f"{grid}_ar{ar:g}_t30"), rows.get(f"{grid}_ar{ar:g}_t0")
        if a and a0:
            return a["XF_fin"] - a0["XF_fin"], a["XF_body"] - a0["XF_body"], "anchor"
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
