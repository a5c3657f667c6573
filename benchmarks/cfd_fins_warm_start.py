"""Diagnostic (not a test): do the Θ and AR ratios of Kx change when the fins start from the
developed flat-fin flow, as §2.5.1 does for Model-4, instead of the impulsive start of run_fins?

Runs the flat-fin flow to t0, then forms the fins (Eqs. 2.1-2.3, ramp over the first period)
with the same grid motion and wall velocities as ``cfd.fins.run_fins`` (at t0 = 0 it reproduces
run_fins' figures exactly), and prints T, Kx, the fin's pressure thrust and the friction per
point, then the ratios.  n = 4.

    python benchmarks/cfd_fins_warm_start.py GRID STEPS_PER_PERIOD PERIODS T0 '[[AR, Θ], ...]'
    python benchmarks/cfd_fins_warm_start.py tiny 20 2 5 '[[0.1,30],[0.1,45],[0.075,30]]'
"""
import json
import sys

import numpy as np

from cfd.fins import WallVelocity, make_fin_solver

grid, spp, periods, t0 = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4])
pts = json.loads(sys.argv[5])
n = 4.0


def run(ar, theta):
    g, motion, s = make_fin_solver(grid, ar, theta, n, spp)
    if t0 > 0:
        g0, m0, s0 = make_fin_solver(grid, ar, 0.0, n, spp)
        while s0.t < t0 - 1e-12:
            s0.step()
        s.load_state({k: np.array(v, copy=True) for k, v in s0.state().items()})
    ts = s.t
    total = (periods + 1) * spp
    wall = WallVelocity(motion.X_prev, bdf2=False)  # run_fins' no-slip velocities (Euler)
    xt, xp, xf = [], [], []
    for _ in range(total):
        X = motion.grid_at(s.t + s.dt - ts)
        wall.set(s, X)
        s.step(X)
        _, _, _, fv, fp = s.face_forces()
        xf.append(fv[0].sum())
        xp.append(fp[0].sum())
        xt.append(fv[0].sum() + fp[0].sum())
    last = slice(total - spp, total)
    return np.mean(xt[last]), np.mean(xp[last]), np.mean(xf[last])


res = {}
for ar in sorted({p[0] for p in pts}):
    flat = run(ar, 0.0)[0]
    for a, th in [p for p in pts if p[0] == ar]:
        mt, mp, mf = run(a, th)
        T = -(mt - flat)
        res[(a, th)] = (T, -mp)
        print(f"t0 {t0} AR {a} Θ {th}: T {T:.5f} Kx {T/16:.4e} pressure thrust {-mp:.5f} friction {mf:.5f} flat {flat:.5f}", flush=True)
k = list(res)
print("Θ ratio net", res[(0.1,45)][0]/res[(0.1,30)][0] if (0.1,45) in res else None,
      "pressure", res[(0.1,45)][1]/res[(0.1,30)][1] if (0.1,45) in res else None)
if (0.075, 30) in res:
    print("AR ratio net", res[(0.1,30)][0]/res[(0.075,30)][0], "pressure", res[(0.1,30)][1]/res[(0.075,30)][1])
