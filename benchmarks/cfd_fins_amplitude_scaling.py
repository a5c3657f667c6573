"""How the fin's thrust scales with the maximum fin angle Θ: Eq. 2.22's small-amplitude law
(Kx ∝ Θ², from the pressure integral) against the computed pressure thrust, friction rise and
net thrust, from small Θ (where the linear law must hold) to Θ 45°.

Per Θ it prints the fin's pressure thrust Tp, the friction rise ΔX_F = X_F − X_F,flat, the net
thrust T = X_T,flat − X_T, and each divided by Θ² (radians) and by sin²Θ (the fin's
displacement is r·sin θ_m, Eq. 2.2) relative to the smallest Θ: a flat row means that part
follows the law.  The ratio columns at the end are Kx(Θ)/Kx(Θ_0) for the net and the pressure
part (Eq. 2.22: (Θ/Θ_0)²).

Usage: python benchmarks/cfd_fins_amplitude_scaling.py [--grid G] [--n N] [--spp K]
[--periods P] [--ar AR] [--re RE] [THETA ...]   (defaults: coarse, 4, 40, 2, 0.1, 1e4,
10 15 20 30 45; G may be wNNNN: the coarse grid with wall spacing 0.NNNN, e.g. w0015, as in
benchmarks/cfd_fins_wall_study.py)
"""

import argparse
import sys
import time

import numpy as np

from cfd.fins import run_fins


def grid_name(arg: str) -> str:
    if arg.startswith("w") and arg[1:].isdigit():
        from cfd_fins_wall_study import wall_preset  # same folder

        wall_preset("coarse", float("0." + arg[1:]), name=arg)
    return arg


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grid", default="coarse")
    ap.add_argument("--n", type=float, default=4.0)
    ap.add_argument("--spp", type=int, default=40)
    ap.add_argument("--periods", type=int, default=2)
    ap.add_argument("--ar", type=float, default=0.1)
    ap.add_argument("--re", type=float, default=1.0e4)
    ap.add_argument("thetas", nargs="*", type=float, default=[10.0, 15.0, 20.0, 30.0, 45.0])
    a = ap.parse_args()
    grid, n, spp, periods, ar, thetas = (grid_name(a.grid), a.n, a.spp, a.periods, a.ar,
                                         a.thetas)
    cache: dict = {}
    rows = []
    print(f"grid {grid}, AR {ar}, n {n}, Re {a.re:g}, {spp} steps/period, ramp + {periods} "
          "periods")
    print("Θ     Tp        ΔX_F      T         | Tp/Θ²  ΔX_F/Θ²  T/Θ²  | Tp/sin²  ΔX_F/sin²"
          "  | Kx/Kx0 net  p    (Θ/Θ0)²  | wall s")
    for th in thetas:
        t0 = time.perf_counter()
        r = run_fins(ar=ar, theta=th, n=n, grid=grid, periods=periods, steps_per_period=spp,
                     re=a.re, _flat_cache=cache)
        xf = float(np.mean(r.history["xf"][-spp:]))
        # the flat run's X_T is all friction except its tiny pressure drag at the fin edges
        rows.append((th, r.pressure_thrust, xf - r.flat_fx, r.thrust, r.kx, r.kx_pressure,
                     time.perf_counter() - t0))
        th0, tp0, df0, t0_, kx0, kp0, _ = rows[0]
        s0, q0 = np.radians(th0) ** 2, np.sin(np.radians(th0)) ** 2
        s, q = np.radians(th) ** 2, np.sin(np.radians(th)) ** 2
        tp, df, t = r.pressure_thrust, xf - r.flat_fx, r.thrust
        print(f"{th:<5g} {tp:.5f}  {df:+.5f}  {t:+.5f}  | {tp / s / (tp0 / s0):.3f}  "
              f"{df / s / (df0 / s0):.3f}    {t / s / (t0_ / s0):.3f} | {tp / q / (tp0 / q0):.3f}"
              f"    {df / q / (df0 / q0):.3f}      | {r.kx / kx0:.3f}  {r.kx_pressure / kp0:.3f}"
              f"  {s / s0:.3f}    | {rows[-1][-1]:.0f}", flush=True)


if __name__ == "__main__":
    sys.path.insert(0, __file__.rsplit("/", 1)[0])
    main()
