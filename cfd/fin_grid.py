"""Grids of the flat body with its undulating fin (thesis §2.3.3.1, Table 2.2).

The flat body is the zero-thickness plate x in [0, 1], |y| <= b/2 (half domain: y >= 0 with the
symmetry plane y = 0, so one fin).  The fin is the outer strip y in [b/2, b/2 + AR] of the
blocked plate faces (AR = fin width / L).  A grid line lies exactly on the fin root, the plate
and fin edges are clustered (Vinokur stretching of ``cfd.grid``), z is symmetric about the plate.
The presets are named tuples in one registry (``FIN_PRESETS``); a study that needs a grid of its
own adds one with ``cfd.fin_cases.register_preset("flat", name, preset)``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from sim.core.errors import InputError

from .grid import Grid, fit_vinokur, segments, tensor_grid


class FlatFinPreset(NamedTuple):
    """Point counts per segment and the smallest spacings of a flat-body fin grid."""
    nx_upstream: int      # x: inflow boundary to the leading edge
    nx_plate: int         # x: along the plate and fin (x in [0, 1])
    nx_wake: int          # x: trailing edge to the outflow boundary
    ny_body: int          # y: symmetry plane to the fin root (the plate body)
    ny_fin: int           # y: fin root to tip (the fin's width AR)
    ny_outside: int       # y: fin tip to the side boundary
    nz_half: int          # z: plate plane to the top (the grid is mirrored below)
    dz_min: float         # first z spacing at the plate (fin lengths)
    dx_edge: float        # x spacing at the leading and trailing edges


FIN_PRESETS: dict[str, FlatFinPreset] = {
    "tiny": FlatFinPreset(6, 11, 7, 3, 4, 5, 8, 0.01, 0.04),      # tests: 22 x 10 x 14 cells
    "coarse": FlatFinPreset(8, 17, 11, 4, 6, 7, 12, 0.006, 0.03),
    "medium": FlatFinPreset(11, 25, 17, 5, 8, 10, 17, 0.004, 0.015),
    # medium, fine, finer: ×1.25 in cells per direction each (32,000 / 63,000 / 122,450 cells;
    # wall spacing 0.004 / 0.003 / 0.0022): the family on which the codes were compared side by
    # side (issue 17).  OpenFOAM's Laplacian motion of `cfd export-foam` keeps every cell valid
    # on these at Θ 30°; it folds cells at the fin tip on the thesis grid and on fine's counts
    # with a 0.0025 wall spacing (the tip's in-plane cells must shrink with the wall spacing).
    "fine": FlatFinPreset(14, 31, 21, 6, 10, 12, 21, 0.003, 0.012),
    "finer": FlatFinPreset(17, 39, 26, 7, 12, 15, 26, 0.0022, 0.0096),
    # Table 2.2: 90 x 40 x 51 points
    "thesis": FlatFinPreset(16, 41, 35, 7, 10, 25, 26, 0.0015, 0.005),
}
DEFAULT_AR = 0.1
DOMAIN = ((-1.0, 4.0), (0.0, 3.0), (-3.0, 3.0))


def fin_grid(preset: str = "coarse", ar: float = DEFAULT_AR, body_half_width: float = 0.2,
             domain: tuple = DOMAIN) -> Grid:
    """Algebraic grid of the flat body with its fin: plate vertices j = 0 .. j_tip, the fin's
    vertices j_root .. j_tip (meta ``fin_j``), a grid line exactly on the fin root."""
    if preset not in FIN_PRESETS:
        raise InputError(f"unknown fin grid {preset!r}; choose one of {', '.join(FIN_PRESETS)}")
    if not (0.0 < ar <= 0.5):
        raise InputError(f"--ar must be in (0, 0.5], got {ar}")
    nxu, nxp, nxw, nyb, nyf, nyo, nzh, dz, dx = FIN_PRESETS[preset]
    (x0, x1), (y0, y1), (z0, z1) = domain
    yr, yt = body_half_width, body_half_width + ar
    x = segments([x0, 0.0, 1.0, x1], [nxu, nxp, nxw], [None, dx, dx, None])
    dy_fin = min(ar / (nyf - 1), dx)          # the fin edges clustered like the plate edges
    y = segments([y0, yr, yt, y1], [nyb, nyf, nyo], [None, dy_fin, dy_fin * 0.5, None])
    zu = fit_vinokur(nzh, z1, dz, None)
    z = np.concatenate([-zu[::-1], zu[1:]])
    jr, jt = nyb - 1, nyb - 1 + nyf - 1
    return Grid(X=tensor_grid(x, y, z), plate_i=(nxu - 1, nxu - 1 + nxp - 1), plate_j=(0, jt),
                plate_k=nzh - 1, name=f"fin-{preset}",
                meta={"fin_j": (jr, jt), "ar": ar, "body_half_width": body_half_width})
