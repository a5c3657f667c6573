"""The Model-4 body with its undulating side fin (thesis §2.3.3.2, Tables 2.1 and 2.3, §2.5).

Case (b) of issue 8: a thick body, slightly asymmetric about the xy-plane, with a fin shorter
than the body (AR 0.09), half domain y >= 0.  The body is a blocked index box of solid cells
(``Grid.boxes``; the solver makes its cells identity rows and its faces no-slip walls), the fin
the strip of blocked k-faces on the z = 0 vertex plane beside it, moved by the same
Eqs. 2.1–2.3 as the flat case (``cfd.fin_motion.FinMotion``).  An optional spanwise gap between the
body side and the fin root is open to flow (§2.5.3, Fig. 2.37).

Non-dimensionalisation (a choice; the thesis is ambiguous): lengths over the fin (root)
length L_f = 0.833 m, so the fin is x in [0, 1] as in Eq. 2.1 and the flat case, n = N L_f / U,
J = 1/n, Kx = T J² with T over ρU²L_f² — the definitions of Chapter 3 (Kx = T/(ρN²L⁴),
J = U/(NL), "L: length of the fin") and of ``sim``'s fin chart, and what §2.5.3 implies ("the fin
length of the present computation is shorter ...; so the actual frequency of the present case
was larger" at the same n).  Re = U L_f/ν = 10⁴ as every thesis run.  The body-length figures
J_b = J L_f/L_b and Kx_b = Kx (L_f/L_b)⁴ are reported too.

Geometry (Table 2.1, in L_f): body 1.3/0.833 = 1.561 long, half-width 0.714/2/0.833 = 0.429,
thick 0.1/0.833 = 0.120; fin width 0.075/0.833 = 0.090 (AR 0.09), root length 1 (the 0.874 m
outer edge of the trapezoidal fin is not modelled: the fin is a grid-aligned rectangle).
Assumed (the thesis gives only Fig. 2.6): the fin is centred on the body length (body
x in [−0.280, 1.280]); the body is a rectangular box (its slightly curved side is straight) whose
top is 55 % and bottom 45 % of its thickness from the fin plane (z in [−0.054, +0.066]): the
"little asymmetric with respect to xy plane" body.

Grids: ``thesis`` has Table 2.3's 126 × 50 × 50 points on x in [−2, 3], y in [0, 2], z in [−3, 3]
(domain in L_f), the body on 74 × 16 points and the fin on 34 × 10 in x and y (§2.3.3.2),
minimum spacing 0.005 in x and 0.0015 in y and z; ``tiny`` (tests), ``coarse``, ``medium``.
"""

from __future__ import annotations

from typing import NamedTuple

from sim.core.errors import InputError
from sim.model.params import VehicleParams, load_preset

from .grid import Grid, segments, tensor_grid


def body_dimensions_m(params: VehicleParams) -> tuple[float, float, float]:
    """(length, breadth, thickness) of the body in metres, from a vehicle parameter set (the
    same ``body_length_m``, ``body_breadth_m``, ``body_thickness_m`` the 6-DOF model reads)."""
    return params.body_length_m, params.body_breadth_m, params.body_thickness_m


# Table 2.1 (m): the body from the Model-4 parameter set (1.3 x 0.714 x 0.1 m).  The fin's
# dimensions stay here: the CFD's unit length is Table 2.1's inside (root) length 0.833 m and its
# width 0.075 m, while the parameter set's fin_length_m (0.87) and fin_breadth_m (0.12) are the
# §3.3.2 values the braking and 6-DOF models use (see sim/model/params.py's sources).
BODY_LENGTH_M, BODY_WIDTH_M, BODY_THICKNESS_M = body_dimensions_m(load_preset("model4"))
FIN_LENGTH_INSIDE_M = 0.833
FIN_LENGTH_OUTSIDE_M = 0.874
FIN_WIDTH_M = 0.075
L_FIN = FIN_LENGTH_INSIDE_M           # the unit length
BODY_LENGTH = BODY_LENGTH_M / L_FIN                 # 1.561
BODY_HALF_WIDTH = 0.5 * BODY_WIDTH_M / L_FIN        # 0.429
BODY_THICKNESS = BODY_THICKNESS_M / L_FIN           # 0.120
MODEL4_AR = FIN_WIDTH_M / L_FIN                     # 0.0900
BODY_TOP_FRACTION = 0.55      # assumed: the body's top is 55 % of its thickness above the fin

# points per segment.  x: upstream, nose (body ahead of the fin), fin, tail, wake;
# y: body, gap (only with a gap: nyg − 1 more points), fin, outside; z: below, body below the fin plane,
# body above it, above; then the minimum spacings dz (y, z) and dx (x).
class Model4Preset(NamedTuple):
    """Points per segment (x, y, z as above) and the smallest spacings of a Model-4 grid."""
    x: tuple[int, int, int, int, int]      # upstream, nose, fin, tail, wake
    y: tuple[int, int, int, int]           # body, gap, fin, outside
    z: tuple[int, int, int, int]           # below, body below the fin plane, body above, above
    dz_min: float                          # smallest y and z spacing (fin lengths)
    dx_edge: float                         # smallest x spacing


MODEL4_PRESETS: dict[str, Model4Preset] = {
    "tiny": Model4Preset((5, 3, 9, 3, 6), (4, 3, 4, 5), (6, 3, 3, 6), 0.01, 0.04),
    "coarse": Model4Preset((7, 5, 13, 5, 9), (5, 3, 6, 7), (9, 5, 5, 9), 0.006, 0.03),
    "medium": Model4Preset((11, 9, 21, 9, 17), (9, 3, 7, 13), (12, 8, 8, 12), 0.003, 0.012),
    # Table 2.3: 126 x 50 x 50 points, body 74 x 16, fin 34 x 10 (x, y)
    "thesis": Model4Preset((20, 21, 34, 21, 34), (16, 4, 10, 26), (16, 10, 11, 16), 0.0015, 0.005),
}
DOMAIN = ((-2.0, 3.0), (0.0, 2.0), (-3.0, 3.0))      # Table 2.3, in fin lengths


def _feasible(breaks, counts, want):
    """End spacings per break: the wanted one, or less than the mean spacing of each
    neighbouring segment (a short segment with few points cannot have the wanted spacing);
    a segment of at most 4 points is left nearly uniform (clustering both ends of 2–3 cells
    gives stretching ratios of 7–20: measured)."""
    out = []
    for m, w in enumerate(want):
        if w is None:
            out.append(None)
            continue
        caps = []
        for s in (m - 1, m):
            if 0 <= s < len(counts):
                mean = (breaks[s + 1] - breaks[s]) / (counts[s] - 1)
                caps.append(mean if counts[s] <= 4 else 0.6 * mean)
        out.append(min([w] + caps))
    return out


def model4_grid(preset: str = "coarse", ar: float = MODEL4_AR, gap: float = 0.0,
                body_half_width: float = BODY_HALF_WIDTH, thickness: float = BODY_THICKNESS,
                top_fraction: float = BODY_TOP_FRACTION, body_length: float = BODY_LENGTH,
                domain: tuple = DOMAIN) -> Grid:
    """Algebraic grid of the Model-4 half body with its fin (module docstring).

    Grid lines lie on every body face, on the fin root and tip and the fin's leading and
    trailing edges.  Returns a :class:`Grid` whose plate (blocked k-faces) is the fin alone
    (meta ``fin_j`` its root and tip vertex indices) and whose ``boxes`` holds the body."""
    if preset not in MODEL4_PRESETS:
        raise InputError(f"unknown model4 grid {preset!r}; choose one of {', '.join(MODEL4_PRESETS)}")
    if not (0.0 < ar <= 0.5):
        raise InputError(f"--ar must be in (0, 0.5], got {ar}")
    if not (0.0 <= gap <= 0.1):
        raise InputError(f"--gap must be in [0, 0.1] fin lengths, got {gap}")
    (nxu, nxn, nxf, nxt, nxw), (nyb, nyg, nyf, nyo), (nzb, nzl, nzh, nza), dz, dx = \
        MODEL4_PRESETS[preset]
    (x0, x1), (y0, y1), (z0, z1) = domain
    over = 0.5 * (body_length - 1.0)              # body beyond the fin at each end
    xb = [x0, -over, 0.0, 1.0, 1.0 + over, x1]
    xc = [nxu, nxn, nxf, nxt, nxw]
    x = segments(xb, xc, _feasible(xb, xc, [None, dx, dx, dx, dx, None]))
    yr = body_half_width + gap
    if gap > 0.0:
        yb = [y0, body_half_width, yr, yr + ar, y1]
        # the gap gets points of its own: the rest of the y distribution stays nearly that of
        # the grid without a gap, so a gap/no-gap comparison changes only the gap
        yc = [nyb, nyg, nyf, nyo]
        ys = [None, dz, dz, dz, None]
    else:
        yb = [y0, body_half_width, body_half_width + ar, y1]
        yc = [nyb, nyf, nyo]
        ys = [None, dz, dz, None]
    y = segments(yb, yc, _feasible(yb, yc, ys))
    zt, zl = top_fraction * thickness, -(1.0 - top_fraction) * thickness
    zb = [z0, zl, 0.0, zt, z1]
    zc = [nzb, nzl, nzh, nza]
    z = segments(zb, zc, _feasible(zb, zc, [None, dz, dz, dz, None]))
    X = tensor_grid(x, y, z)
    ib0 = nxu - 1
    if0 = ib0 + nxn - 1
    if1 = if0 + nxf - 1
    ib1 = if1 + nxt - 1
    jb = nyb - 1
    jr = jb + (nyg - 1 if gap > 0.0 else 0)
    jt = jr + nyf - 1
    kb0 = nzb - 1
    kp = kb0 + nzl - 1
    kb1 = kp + nzh - 1
    name = f"model4-{preset}" + (f"-gap{gap:g}" if gap > 0.0 else "")
    return Grid(X=X, plate_i=(if0, if1), plate_j=(jr, jt), plate_k=kp, name=name,
                meta={"fin_j": (jr, jt), "ar": ar, "gap": gap, "body_half_width": body_half_width,
                      "body_i": (ib0, ib1), "body_j": (0, jb), "body_k": (kb0, kb1),
                      "body_length": body_length, "thickness": thickness,
                      "z_top": zt, "z_bottom": zl},
                boxes=[((ib0, ib1), (0, jb), (kb0, kb1))])
