"""Fin points for the closing figures: Kx, thrust, the fin's pressure part (kx_pressure) and the
friction and its rise over the flat fins', mean forces, |mean Fz|/peak, η, the ratio of the 2nd to the 1st harmonic of X_P over
the last period, per (AR, Θ, n).

Usage: python benchmarks/cfd_fins_points.py GRID STEPS_PER_PERIOD PERIODS '[[0.1, 30, 4], ...]'
(the flat-fin reference is computed once per (AR, n) and shared).
"""

import json
import sys

import numpy as np

from cfd.fins import run_fins


def main():
    grid, spp, periods = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    cache = {}
    for ar, th, n in json.loads(sys.argv[4]):
        r = run_fins(ar=ar, theta=th, n=n, grid=grid, periods=periods, steps_per_period=spp,
                     _flat_cache=cache)
        xp = np.asarray(r.history["xp"][-spp:])
        a = np.abs(np.fft.rfft(xp - xp.mean()))
        xf = float(np.mean(r.history["xf"][-spp:]))
        print(f"AR {ar} Θ {th} n {n}: Kx {r.kx:.5g} T {r.thrust:.5g} mean_fx {r.mean_fx:.5g} "
              f"Kx_pressure {r.kx_pressure:.5g} pressure_thrust {r.pressure_thrust:.5g} "
              f"friction X_F {xf:.5g} friction_rise {r.friction_rise:.5g} "
              f"flat {r.flat_fx:.5g} fz {r.mean_fz:.3g}/{r.peak_fz:.3g}="
              f"{abs(r.mean_fz) / r.peak_fz:.3f} fy {r.mean_fy:.4g} eta {r.efficiency:.4g} "
              f"h2/h1 {a[2] / a[1]:.2f} cells {r.cells} wall {r.wall_time_s:.1f}", flush=True)


if __name__ == "__main__":
    main()
