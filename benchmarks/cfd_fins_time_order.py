"""Second-order time on moving grids (issue 17): the temporal order on the heaving Stokes
plate (cfd.stokes, exact solution on a moving, deforming grid) and the fin's Kx at 20/40/80
steps per period, Euler against BDF2.

    python benchmarks/cfd_fins_time_order.py [--grid tiny] [--steps 20,40,80]

Kx of AR 0.1, Θ 30°, n 4, ramp + 3 periods (the flat-fin reference on the same steps and
scheme); each row's change against the finest.  BDF2 runs with 2 PIMPLE outer passes (its
default in ``cfd run``: the first pass alone measures order 1.75 on the Stokes plate), and,
for comparison, one.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cfd.fins import run_fins  # noqa: E402
from cfd.stokes import temporal_order  # noqa: E402

VARIANTS = (("euler", 1), ("bdf2", 2), ("bdf2", 1))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grid", default="tiny")
    ap.add_argument("--steps", default="20,40,80")
    ap.add_argument("--skip-stokes", action="store_true")
    a = ap.parse_args()
    steps = [int(v) for v in a.steps.split(",")]
    if not a.skip_stokes:
        print("Stokes plate on the heaving grid (Re 1e4, n 4, heave 0.05, stream 1), "
              "rms of successive differences over the last period:")
        for scheme, outer in VARIANTS:
            r = temporal_order(scheme, tuple(steps), n_outer=outer)
            errs = ", ".join(f"{e:.4f}" for e in r["rms_error_over_amplitude"])
            print(f"  {scheme:5} outer {outer}: order {r['order']:.2f}   rms error/amplitude "
                  f"at {steps}: {errs}")
    print(f"\nFin Kx, grid {a.grid}, AR 0.1, Θ 30°, n 4, ramp + 3 periods")
    print(f"{'scheme':7} {'outer':>5} {'spp':>4} {'Kx':>11} {'vs finest':>9} {'dX_F':>9} "
          f"{'Tp':>9} {'s':>6}")
    for scheme, outer in VARIANTS:
        res = {}
        for m in steps:
            t0 = time.perf_counter()
            sch = {"time_scheme": scheme, "n_outer": outer}
            r = run_fins(ar=0.1, theta=30.0, n=4.0, grid=a.grid, periods=3,
                         steps_per_period=m, scheme=sch)
            res[m] = (r.kx, r.friction_rise, r.pressure_thrust, time.perf_counter() - t0)
        ref = res[steps[-1]][0]
        for m in steps:
            kx, dxf, tp, sec = res[m]
            print(f"{scheme:7} {outer:5d} {m:4d} {kx:11.5e} {100 * (kx / ref - 1):+8.2f}% "
                  f"{dxf:9.6f} {tp:9.6f} {sec:6.1f}", flush=True)


if __name__ == "__main__":
    main()
