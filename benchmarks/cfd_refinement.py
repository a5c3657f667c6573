"""Three-grid refinement study of the flat-plate friction coefficient (Re = 10⁴), outside CI.

The grids are one mapping refined systematically (``flat_plate_grid(base, scale=s)``: the
intervals times s, the end spacings divided by s), so the observed order
p = ln((f1 − f2)/(f2 − f3)) / ln r and the Richardson estimate f3 + (f3 − f2)/(r^p − 1) mean
what they say.  Prints each grid's C_F against Blasius + trailing-edge term (0.01412).

    python benchmarks/cfd_refinement.py [--base medium] [--ratio 1.5] [--t-end 10]
"""

from __future__ import annotations

import argparse
import math
import time


def run(base: str, scale: float, t_end: float, dt: float) -> tuple[float, int, float, bool]:
    from cfd.grid import flat_plate_grid
    from cfd.metrics import Geometry
    from cfd.solver import Solver, flat_plate_bcs

    g = flat_plate_grid(base, scale=scale)
    s = Solver(Geometry.from_vertices(g.X), g.blocked_k(), flat_plate_bcs("symmetry"), re=1e4,
               dt=dt, t_ramp=1.0)
    s.set_uniform(0.0)
    span = g.X[0, -1, 0, 1] - g.X[0, 0, 0, 1]
    per_unit = int(round(1.0 / dt))
    hist = []
    t0 = time.perf_counter()
    converged = False
    while s.t < t_end - 1e-12:
        hist.append(s.step().friction_x / span)
        if s.t > 3.0 and len(hist) > per_unit and abs(hist[-1] - hist[-1 - per_unit]) < 2e-4 * hist[-1]:
            converged = True
            break
    return hist[-1], g.n_cells, time.perf_counter() - t0, converged


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", default="medium")
    ap.add_argument("--ratio", type=float, default=1.5)
    ap.add_argument("--t-end", type=float, default=10.0)
    ap.add_argument("--dt", type=float, default=0.01)
    a = ap.parse_args()
    from cfd.blasius import blasius

    b, bte = blasius(1e4)
    f = []
    for lev in range(3):
        cf, n, wall, conv = run(a.base, a.ratio ** lev, a.t_end, a.dt)
        f.append(cf)
        print(f"grid {a.base} x {a.ratio ** lev:.3g}: {n:6d} cells  C_F = {cf:.6f}  "
              f"vs Blasius {100 * (cf / b - 1):+.2f} %  vs Blasius+TE {100 * (cf / bte - 1):+.2f} %  "
              f"({wall:.0f} s{'' if conv else ', not converged'})", flush=True)
    d1, d2 = f[0] - f[1], f[1] - f[2]
    if d1 * d2 > 0:
        p = math.log(d1 / d2) / math.log(a.ratio)
        ext = f[2] + (f[2] - f[1]) / (a.ratio ** p - 1.0)
        print(f"observed order p = {p:.2f}; Richardson extrapolate C_F = {ext:.6f} "
              f"({100 * (ext / bte - 1):+.2f} % vs {bte:.5f})")
    else:
        print(f"non-monotone convergence (differences {d1:.2e}, {d2:.2e}): no observed order")


if __name__ == "__main__":
    main()
