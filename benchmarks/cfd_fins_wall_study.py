"""Near-wall resolution study of the undulating fin's friction and of the Θ / AR thrust ratios
(issue 8's Kx(45°)/Kx(30°) and Kx(AR 0.1)/Kx(AR 0.075)).

The x and y point distributions of one fin-grid preset are kept and only the wall-normal (z)
spacing at the plate/fin is refined, with the number of z points grown so that the spacing ratio
stays at or below 1.3 (about the thesis grid's).  Per wall spacing it prints, at AR 0.1 and 0.075, Θ 30° and 45°:
the friction X_F (moving and flat fins), the fin's pressure thrust and the net thrust
T = X_T,flat − X_T, and the two ratios of the net Kx and of its pressure part.  The oscillating
boundary layer on the fin is √(2ν/ω) thick (0.0028 at n 4, Re 10⁴): the study shows whether
the friction and the ratios converge once it spans several cells.

Usage: python benchmarks/cfd_fins_wall_study.py [PRESET] [N] [SPP] [PERIODS] [DZ ...]
(defaults: coarse 4 40 2 0.006 0.003 0.0015 0.00075)
"""

import sys
import time

import numpy as np

from cfd.fin_cases import register_preset
from cfd.fin_grid import FIN_PRESETS
from cfd.fins import run_fins
from cfd.grid import fit_vinokur


def max_ratio(nzh: int, dz: float, z1: float = 3.0) -> float:
    d = np.diff(fit_vinokur(nzh, z1, dz, None))
    return float(np.max(d[1:] / d[:-1]))


def z_points(dz: float, ratio: float, z1: float = 3.0) -> int:
    """The fewest points on one side of the plate whose Vinokur stretching from dz keeps the
    largest spacing ratio at or below ``ratio`` (the preset's own)."""
    n = 4
    while True:
        try:
            if max_ratio(n, dz, z1) <= ratio:
                return n
        except ValueError:          # too few points for this spacing: no Vinokur solution
            pass
        n += 1


WALL_RATIO = 1.3    # the thesis grid's z stretching is 1.33 (coarse's 1.84)


def wall_preset(preset: str, dz: float, name: str | None = None) -> str:
    """Register (``cfd.fin_cases.register_preset``) ``preset`` with wall spacing ``dz`` and as
    many z points as keep the stretching at or below ``WALL_RATIO``; returns the new name."""
    name = name or f"_wall_{preset}_{dz:g}"
    register_preset("flat", name, FIN_PRESETS[preset]._replace(
        nz_half=z_points(dz, WALL_RATIO), dz_min=dz))
    return name


def main():
    args = sys.argv[1:]
    preset = args[0] if args else "coarse"
    n = float(args[1]) if len(args) > 1 else 4.0
    spp = int(args[2]) if len(args) > 2 else 40
    periods = int(args[3]) if len(args) > 3 else 2
    dzs = [float(a) for a in args[4:]] or [0.006, 0.003, 0.0015, 0.00075]
    ratio = WALL_RATIO
    print(f"preset {preset} (x/y points kept), n {n}, {spp} steps/period, ramp + {periods} "
          f"periods; z stretching <= {ratio:.3f}; Stokes layer sqrt(2 nu/omega) = {np.sqrt(2e-4 / (2 * np.pi * n)):.4f}")
    print("dz        nz  cells | X_F flat  X_F 30   X_F 45   | Tp 30    Tp 45    T 30     T 45"
          "     | Θ net  Θ p   | AR net AR p  | wall s")
    for dz in dzs:
        name = wall_preset(preset, dz)
        nzh = FIN_PRESETS[name].nz_half
        t0 = time.perf_counter()
        cache = {}
        r = {}
        for ar, th in ((0.1, 30), (0.1, 45), (0.075, 30)):
            r[ar, th] = run_fins(ar=ar, theta=th, n=n, grid=name, periods=periods,
                                 steps_per_period=spp, _flat_cache=cache)
        xf = {k: float(np.mean(v.history["xf"][-spp:])) for k, v in r.items()}
        a, b, c = r[0.1, 30], r[0.1, 45], r[0.075, 30]
        print(f"{dz:<9g} {2 * nzh - 2:3d} {a.cells:6d} | {a.flat_fx:.5f}  {xf[0.1, 30]:.5f}  "
              f"{xf[0.1, 45]:.5f}  | {a.pressure_thrust:.5f}  {b.pressure_thrust:.5f}  "
              f"{a.thrust:.5f}  {b.thrust:.5f}  | {b.kx / a.kx:.3f}  "
              f"{b.kx_pressure / a.kx_pressure:.3f} | {a.kx / c.kx:.3f}  "
              f"{a.kx_pressure / c.kx_pressure:.3f} | {time.perf_counter() - t0:.0f}", flush=True)


if __name__ == "__main__":
    main()
