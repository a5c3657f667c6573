"""The 3-D thesis grid (Table 2.2, 173,550 cells, plate over the whole span) against its x-z
plane (``thesis2d``): for the spanwise-uniform flat-plate flow both must give the same friction
history, so the thesis2d run to steady state stands for the 3-D one.  Outside CI.

    python benchmarks/cfd_thesis3d.py [--steps 40]
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def history(grid: str, steps: int):
    from cfd.blasius import make_plate_solver

    g, s = make_plate_solver(grid, 1.0e4, 0.01)
    span = g.X[0, -1, 0, 1] - g.X[0, 0, 0, 1]
    t0 = time.perf_counter()
    cf = [s.step().friction_x / span for _ in range(steps)]
    spread = np.ptp(s.u[0, 1:-1, 1:-1, 1:-1], axis=1).max()   # spanwise non-uniformity
    return np.array(cf), time.perf_counter() - t0, g.n_cells, spread


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=40)
    a = ap.parse_args()
    c2, w2, n2, _ = history("thesis2d", a.steps)
    c3, w3, n3, spread = history("thesis", a.steps)
    rel = np.abs(c3 - c2).max() / np.abs(c2).max()
    print(f"thesis2d {n2} cells: C_F(t={a.steps * 0.01:g}) = {c2[-1]:.6f}  ({w2:.1f} s)")
    print(f"thesis   {n3} cells: C_F(t={a.steps * 0.01:g}) = {c3[-1]:.6f}  ({w3:.1f} s, "
          f"{w3 / a.steps:.2f} s/step)")
    print(f"max relative difference of the C_F histories: {rel:.2e}; "
          f"max spanwise spread of u in 3-D: {spread:.2e}")


if __name__ == "__main__":
    main()
