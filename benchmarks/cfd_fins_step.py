"""Cost of one moving-fin time step on a fin grid (default: the thesis point counts, Table 2.2).

Times the grid motion (blending + TTM smoother) and the solver step separately over --steps
steps after --warm steps, reports the peak RSS and the extrapolated wall time of one full point
(ramp + 3 periods at 40 steps per period, plus the flat-fin reference run at its own measured
rate).  Usage: python benchmarks/cfd_fins_step.py --grid thesis --steps 6 --warm 2
"""

from __future__ import annotations

import argparse
import json
import resource
import time

import numpy as np

from cfd.fins import WallVelocity, make_fin_solver


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--grid", default="thesis")
    ap.add_argument("--steps", type=int, default=6)
    ap.add_argument("--warm", type=int, default=2)
    ap.add_argument("--sweeps", type=int, default=0, help="TTM sweeps per step (0: the blended grid, the default of run_fins)")
    ap.add_argument("--refresh-every", type=int, default=40, help="AMG hierarchy rebuilt every K moving steps, and when CG slows (run_fins: gcd(steps per period, checkpoint interval) = 40); 1 = every step")
    a = ap.parse_args()
    g, m, s = make_fin_solver(a.grid, 0.1, 30.0, 4.0, 40, smooth_sweeps=a.sweeps)
    s.precond_refresh_every = a.refresh_every
    tg, ts = [], []
    wall = WallVelocity(m.X_prev, bdf2=False)  # run_fins' no-slip velocities (Euler)
    for k in range(a.warm + a.steps):
        t0 = time.perf_counter()
        X = m.grid_at(s.t + s.dt)
        wall.set(s, X)
        t1 = time.perf_counter()
        info = s.step(X)
        t2 = time.perf_counter()
        if k >= a.warm:
            tg.append(t1 - t0)
            ts.append(t2 - t1)
    # the flat reference: fixed grid, AMG built once
    _, _, f = make_fin_solver(a.grid, 0.1, 0.0, 4.0, 40, smooth_sweeps=0)
    for _ in range(a.warm):
        f.step()
    t0 = time.perf_counter()
    for _ in range(a.steps):
        f.step()
    tf = (time.perf_counter() - t0) / a.steps
    per = float(np.mean(tg) + np.mean(ts))
    out = {"grid": g.name, "cells": g.n_cells, "grid_motion_s": float(np.mean(tg)),
           "solver_step_s": float(np.mean(ts)), "moving_step_s": per, "flat_step_s": tf,
           "pressure_iterations_last": info.pressure_iterations,
           "continuity_last": info.continuity,
           "full_point_s_estimate": 160 * per + 160 * tf,
           "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
