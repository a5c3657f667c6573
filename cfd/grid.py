"""Single-block structured grids of the half domain (thesis §2.3.3, Table 2.2).

The domain is the half space y >= 0 (symmetry plane y = 0); x runs downstream, z up.  The
flat plate of length 1 lies on the z = 0 vertex plane, x in [0, 1], y in [0, span].  It has
zero thickness: it is a set of internal k-faces blocked to flow, with fluid on both sides.

* Algebraic generation: a tensor product of 1-D distributions, each a chain of segments
  with the two-sided tanh stretching of Vinokur (1983) so that the spacing at walls and at
  the plate's leading/trailing edges equals a given minimum (0.0015 in the thesis).
* Elliptic smoothing (Thompson–Thames–Mastin): sum_ij a_ij r_{xi_i xi_j} + sum_k a_kk P_k
  r_{xi_k} = 0 with a_ij = J^2 g^ij (the thesis's g^ij of Eq. 2.19).  The control functions
  P_k are computed from the algebraic grid so that it is an exact solution: the Poisson
  solve then keeps the wall spacing and the near-wall orthogonality of the algebraic grid and
  only redistributes the interior when the body (later: the fins, Eqs. 2.1–2.3) moves.  It is
  rerun every time step from the previous grid (warm start, a handful of sweeps).

Arrays: vertices ``X[i, j, k, c]`` with c = x, y, z, shape (ni, nj, nk, 3) in points.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numba import njit
from scipy.optimize import brentq

from sim.core.errors import InputError


# ----------------------------------------------------------------------------- 1-D stretching
def vinokur(n: int, length: float, ds0: float | None, ds1: float | None) -> np.ndarray:
    """n points on [0, length] with first spacing ds0 and last spacing ds1 (None = free).

    Vinokur's (1983) tanh stretching; the spacings are met to a few per cent (the formula
    is exact in the continuum limit, the discrete first spacing differs slightly).  A free end
    gives the one-sided law.
    """
    if n < 2:
        raise InputError(f"a grid segment needs at least 2 points, got {n}")
    xi = np.linspace(0.0, 1.0, n)
    h = 1.0 / (n - 1)
    if ds0 is None and ds1 is None:
        return xi * length
    s0 = length * h / ds0 if ds0 is not None else None
    s1 = length * h / ds1 if ds1 is not None else None

    def _delta(b: float) -> float:
        if b <= 1.0 + 1e-9:
            return 0.0
        return brentq(lambda d: np.sinh(d) / d - b, 1e-9, 50.0)

    if s0 is not None and s1 is not None:
        b = np.sqrt(s0 * s1)
        a = np.sqrt(s0 / s1)
        d = _delta(b)
        u = xi if d == 0.0 else 0.5 * (1.0 + np.tanh(d * (xi - 0.5)) / np.tanh(0.5 * d))
        s = u / (a + (1.0 - a) * u)
    elif s0 is not None:
        d = _delta(s0)
        s = xi if d == 0.0 else 1.0 + np.tanh(0.5 * d * (xi - 1.0)) / np.tanh(0.5 * d)
    else:
        d = _delta(s1)
        s = xi if d == 0.0 else np.tanh(0.5 * d * xi) / np.tanh(0.5 * d)
    s[0], s[-1] = 0.0, 1.0
    return s * length


def fit_vinokur(n: int, length: float, ds0: float | None, ds1: float | None) -> np.ndarray:
    """Like :func:`vinokur` but with the discrete end spacings corrected to the requested ones.

    A secant correction on the nominal spacings (two or three passes) removes the few-per-cent
    discrete error so that "minimum spacing 0.0015" means what it says.
    """
    t0, t1 = ds0, ds1
    pts = vinokur(n, length, t0, t1)
    for _ in range(30):
        e0 = (pts[1] - pts[0]) / ds0 if ds0 else 1.0
        e1 = (pts[-1] - pts[-2]) / ds1 if ds1 else 1.0
        if abs(e0 - 1.0) < 1e-6 and abs(e1 - 1.0) < 1e-6:
            break
        t0 = t0 / e0 if ds0 else None
        t1 = t1 / e1 if ds1 else None
        pts = vinokur(n, length, t0, t1)
    return pts


def segments(breaks: list[float], counts: list[int], spacing: list[float | None]) -> np.ndarray:
    """Chain of stretched segments: breaks b0<b1<..., counts[s] points in segment s (ends
    shared), spacing[m] the wanted spacing at break m (None = free)."""
    out = [np.array([breaks[0]])]
    for s, n in enumerate(counts):
        seg = fit_vinokur(n, breaks[s + 1] - breaks[s], spacing[s], spacing[s + 1])
        out.append(breaks[s] + seg[1:])
    x = np.concatenate(out)
    if np.any(np.diff(x) <= 0.0):
        raise InputError("grid distribution is not monotone: too few points for the spacing")
    return x


# ----------------------------------------------------------------------------- grid object
@dataclass
class Grid:
    """Vertices plus the index ranges of the zero-thickness plate (blocked k-faces)."""

    X: np.ndarray                      # (ni, nj, nk, 3) vertex coordinates
    plate_i: tuple[int, int]           # plate cells i0 <= i < i1 (vertex indices i0..i1)
    plate_j: tuple[int, int]           # plate cells j0 <= j < j1
    plate_k: int                       # vertex plane index k of the plate (z = 0)
    name: str = "custom"
    meta: dict = field(default_factory=dict)
    # thick bodies: blocked index boxes of solid cells, ((i0, i1), (j0, j1), (k0, k1)) each
    # (cells i0 <= i < i1 ...; Model-4's body, issue 7)
    boxes: list = field(default_factory=list)

    @property
    def shape_points(self) -> tuple[int, int, int]:
        return self.X.shape[:3]

    @property
    def shape_cells(self) -> tuple[int, int, int]:
        ni, nj, nk = self.X.shape[:3]
        return ni - 1, nj - 1, nk - 1

    @property
    def n_cells(self) -> int:
        a, b, c = self.shape_cells
        return a * b * c

    def blocked_k(self) -> np.ndarray:
        """Boolean mask of the k-faces (ni-1, nj-1, nk) that are the plate (no flow)."""
        ni, nj, nk = self.shape_cells
        m = np.zeros((ni, nj, nk + 1), dtype=np.bool_)
        if self.plate_k >= 0:
            m[self.plate_i[0]:self.plate_i[1], self.plate_j[0]:self.plate_j[1], self.plate_k] = True
        return m

    def solid_cells(self) -> np.ndarray | None:
        """Boolean mask (ni-1, nj-1, nk-1) of the cells inside the thick bodies (None if none)."""
        if not self.boxes:
            return None
        m = np.zeros(self.shape_cells, dtype=np.bool_)
        for (i0, i1), (j0, j1), (k0, k1) in self.boxes:
            m[i0:i1, j0:j1, k0:k1] = True
        return m

    def fixed_vertices(self) -> np.ndarray:
        """Vertices the elliptic smoother must not move: the domain boundary, the plate and
        the thick bodies (their surface and inside)."""
        ni, nj, nk = self.shape_points
        f = np.zeros((ni, nj, nk), dtype=np.bool_)
        f[0], f[-1], f[:, 0], f[:, -1], f[:, :, 0], f[:, :, -1] = (True,) * 6
        if self.plate_k >= 0:
            i0, i1 = self.plate_i
            j0, j1 = self.plate_j
            f[i0:i1 + 1, j0:j1 + 1, self.plate_k] = True
        for (i0, i1), (j0, j1), (k0, k1) in self.boxes:
            f[i0:i1 + 1, j0:j1 + 1, k0:k1 + 1] = True
        return f


def tensor_grid(x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
    X = np.empty((x.size, y.size, z.size, 3))
    X[..., 0] = x[:, None, None]
    X[..., 1] = y[None, :, None]
    X[..., 2] = z[None, None, :]
    return X


# Presets.  Points per direction; x: upstream / plate / wake, z: half-height each side.
# "thesis" is Table 2.2 (90 x 40 x 51 points, body on 41 x 16, minimum spacing 0.0015).
PRESETS = {
    #           nx_up nx_plate nx_wake ny  ny_body nz_half dz_min dx_edge
    "coarse": (9, 21, 15, 2, 2, 17, 0.004, 0.02),
    "medium": (13, 31, 23, 2, 2, 23, 0.0025, 0.01),
    "fine": (17, 41, 33, 2, 2, 30, 0.0015, 0.005),
    "thesis": (16, 41, 35, 40, 16, 26, 0.0015, 0.005),
    "thesis2d": (16, 41, 35, 2, 2, 26, 0.0015, 0.005),  # Table 2.2's x-z plane, one cell spanwise
    "small3d": (7, 13, 9, 12, 6, 10, 0.005, 0.02),   # a cheap 3-D grid for tests
}


def flat_plate_grid(preset: str = "coarse", full_span: bool = True, span: float = 0.3,
                    domain: tuple = ((-1.0, 4.0), (0.0, 3.0), (-3.0, 3.0)),
                    scale: float = 1.0) -> Grid:
    """Algebraic grid around the flat plate (Table 2.2 for ``thesis``).

    ``scale`` refines the preset systematically (grid-convergence studies).
    ``full_span``: the plate covers the whole y range (a spanwise-uniform, quasi-2-D flow: the
    setting of the Blasius check, friction per unit span).  Otherwise the plate covers
    y in [0, span] on ``ny_body`` points, clustered at its side edge.
    """
    if preset not in PRESETS:
        raise InputError(f"unknown grid preset {preset!r}; choose one of {', '.join(PRESETS)}")
    nxu, nxp, nxw, ny, nyb, nzh, dz, dx = PRESETS[preset]
    if scale != 1.0:
        # systematic refinement of the same mapping: intervals x scale, end spacings / scale
        def sc(n):
            return int(round((n - 1) * scale)) + 1
        nxu, nxp, nxw, nzh = sc(nxu), sc(nxp), sc(nxw), sc(nzh)
        if ny > 2:
            ny, nyb = sc(ny), sc(nyb)
        dz, dx = dz / scale, dx / scale
    (x0, x1), (y0, y1), (z0, z1) = domain
    x = segments([x0, 0.0, 1.0, x1], [nxu, nxp, nxw], [None, dx, dx, None])
    if full_span or ny <= 2:
        y = np.linspace(y0, y1, ny)
        pj = (0, ny - 1)
    else:
        y = segments([y0, span, y1], [nyb, ny - nyb + 1], [None, dz, None])
        pj = (0, nyb - 1)
    zu = fit_vinokur(nzh, z1, dz, None)
    z = np.concatenate([-zu[::-1], zu[1:]]) if z0 < 0 else zu
    X = tensor_grid(x, y, z)
    return Grid(X=X, plate_i=(nxu - 1, nxu - 1 + nxp - 1), plate_j=pj, plate_k=nzh - 1,
                name=preset, meta={"dz_min": dz, "dx_edge": dx, "full_span": full_span})


def box_grid(n: tuple[int, int, int], lengths=(1.0, 1.0, 1.0)) -> Grid:
    """Uniform box of n cells (no plate): the cavity and Taylor–Green cases."""
    x, y, z = (np.linspace(0.0, L, m + 1) for m, L in zip(n, lengths, strict=False))
    return Grid(X=tensor_grid(x, y, z), plate_i=(0, 0), plate_j=(0, 0), plate_k=-1, name="box")


# ----------------------------------------------------------------------------- elliptic smoother
def _coeffs_np(X):
    """Central differences and a_ij = J^2 g^ij at the interior vertices (numpy reference)."""
    c = X[1:-1, 1:-1, 1:-1]
    r1 = 0.5 * (X[2:, 1:-1, 1:-1] - X[:-2, 1:-1, 1:-1])
    r2 = 0.5 * (X[1:-1, 2:, 1:-1] - X[1:-1, :-2, 1:-1])
    r3 = 0.5 * (X[1:-1, 1:-1, 2:] - X[1:-1, 1:-1, :-2])
    r11 = X[2:, 1:-1, 1:-1] - 2 * c + X[:-2, 1:-1, 1:-1]
    r22 = X[1:-1, 2:, 1:-1] - 2 * c + X[1:-1, :-2, 1:-1]
    r33 = X[1:-1, 1:-1, 2:] - 2 * c + X[1:-1, 1:-1, :-2]
    r12 = 0.25 * (X[2:, 2:, 1:-1] - X[2:, :-2, 1:-1] - X[:-2, 2:, 1:-1] + X[:-2, :-2, 1:-1])
    r13 = 0.25 * (X[2:, 1:-1, 2:] - X[2:, 1:-1, :-2] - X[:-2, 1:-1, 2:] + X[:-2, 1:-1, :-2])
    r23 = 0.25 * (X[1:-1, 2:, 2:] - X[1:-1, 2:, :-2] - X[1:-1, :-2, 2:] + X[1:-1, :-2, :-2])
    # contravariant base vectors times J: b^1 = r2 x r3 etc. (Eq. 2.18); a_ij = b^i . b^j
    b1, b2, b3 = np.cross(r2, r3), np.cross(r3, r1), np.cross(r1, r2)
    a = {(1, 1): (b1 * b1).sum(-1), (2, 2): (b2 * b2).sum(-1), (3, 3): (b3 * b3).sum(-1),
         (1, 2): (b1 * b2).sum(-1), (1, 3): (b1 * b3).sum(-1), (2, 3): (b2 * b3).sum(-1)}
    second = (a[1, 1][..., None] * r11 + a[2, 2][..., None] * r22 + a[3, 3][..., None] * r33
              + 2 * (a[1, 2][..., None] * r12 + a[1, 3][..., None] * r13 + a[2, 3][..., None] * r23))
    return (r1, r2, r3), a, second


def control_functions(X: np.ndarray) -> np.ndarray:
    """P_k (interior vertices, shape (ni-2, nj-2, nk-2, 3)) that make X an exact solution.

    Solves sum_k a_kk P_k r_{xi_k} = -sum_ij a_ij r_{xi_i xi_j} pointwise (a 3x3 system).
    """
    (r1, r2, r3), a, second = _coeffs_np(X)
    M = np.stack([a[1, 1][..., None] * r1, a[2, 2][..., None] * r2, a[3, 3][..., None] * r3], -1)
    return np.linalg.solve(M, -second[..., None])[..., 0]


def elliptic_residual_np(X: np.ndarray, P: np.ndarray) -> np.ndarray:
    """Residual of the TTM equations at interior vertices, normalised by sum a_kk."""
    (r1, r2, r3), a, second = _coeffs_np(X)
    res = second + (a[1, 1][..., None] * P[..., 0:1] * r1 + a[2, 2][..., None] * P[..., 1:2] * r2
                    + a[3, 3][..., None] * P[..., 2:3] * r3)
    return res / (a[1, 1] + a[2, 2] + a[3, 3])[..., None]


@njit(cache=True)
def _elliptic_sweeps(X, P, fixed, sweeps, omega):
    """Point SOR sweeps of the TTM equations (in place); returns the last max update.

    Scalars only inside the loops (no small temporary arrays: they cost more than the
    arithmetic)."""
    ni, nj, nk = X.shape[0], X.shape[1], X.shape[2]
    dmax = 0.0
    for _ in range(sweeps):
        dmax = 0.0
        for i in range(1, ni - 1):
            for j in range(1, nj - 1):
                for k in range(1, nk - 1):
                    if fixed[i, j, k]:
                        continue
                    x1 = 0.5 * (X[i + 1, j, k, 0] - X[i - 1, j, k, 0])
                    y1 = 0.5 * (X[i + 1, j, k, 1] - X[i - 1, j, k, 1])
                    z1 = 0.5 * (X[i + 1, j, k, 2] - X[i - 1, j, k, 2])
                    x2 = 0.5 * (X[i, j + 1, k, 0] - X[i, j - 1, k, 0])
                    y2 = 0.5 * (X[i, j + 1, k, 1] - X[i, j - 1, k, 1])
                    z2 = 0.5 * (X[i, j + 1, k, 2] - X[i, j - 1, k, 2])
                    x3 = 0.5 * (X[i, j, k + 1, 0] - X[i, j, k - 1, 0])
                    y3 = 0.5 * (X[i, j, k + 1, 1] - X[i, j, k - 1, 1])
                    z3 = 0.5 * (X[i, j, k + 1, 2] - X[i, j, k - 1, 2])
                    # b^1 = r2 x r3, b^2 = r3 x r1, b^3 = r1 x r2 (Eq. 2.18); a_ij = b^i . b^j
                    b1x, b1y, b1z = y2 * z3 - z2 * y3, z2 * x3 - x2 * z3, x2 * y3 - y2 * x3
                    b2x, b2y, b2z = y3 * z1 - z3 * y1, z3 * x1 - x3 * z1, x3 * y1 - y3 * x1
                    b3x, b3y, b3z = y1 * z2 - z1 * y2, z1 * x2 - x1 * z2, x1 * y2 - y1 * x2
                    a11 = b1x * b1x + b1y * b1y + b1z * b1z
                    a22 = b2x * b2x + b2y * b2y + b2z * b2z
                    a33 = b3x * b3x + b3y * b3y + b3z * b3z
                    a12 = b1x * b2x + b1y * b2y + b1z * b2z
                    a13 = b1x * b3x + b1y * b3y + b1z * b3z
                    a23 = b2x * b3x + b2y * b3y + b2z * b3z
                    diag = 2.0 * (a11 + a22 + a33)
                    p1 = a11 * P[i - 1, j - 1, k - 1, 0]
                    p2 = a22 * P[i - 1, j - 1, k - 1, 1]
                    p3 = a33 * P[i - 1, j - 1, k - 1, 2]
                    for c in range(3):
                        if c == 0:
                            d1, d2, d3 = x1, x2, x3
                        elif c == 1:
                            d1, d2, d3 = y1, y2, y3
                        else:
                            d1, d2, d3 = z1, z2, z3
                        r12 = 0.25 * (X[i + 1, j + 1, k, c] - X[i + 1, j - 1, k, c]
                                      - X[i - 1, j + 1, k, c] + X[i - 1, j - 1, k, c])
                        r13 = 0.25 * (X[i + 1, j, k + 1, c] - X[i + 1, j, k - 1, c]
                                      - X[i - 1, j, k + 1, c] + X[i - 1, j, k - 1, c])
                        r23 = 0.25 * (X[i, j + 1, k + 1, c] - X[i, j + 1, k - 1, c]
                                      - X[i, j - 1, k + 1, c] + X[i, j - 1, k - 1, c])
                        nb = (a11 * (X[i + 1, j, k, c] + X[i - 1, j, k, c])
                              + a22 * (X[i, j + 1, k, c] + X[i, j - 1, k, c])
                              + a33 * (X[i, j, k + 1, c] + X[i, j, k - 1, c])
                              + 2.0 * (a12 * r12 + a13 * r13 + a23 * r23)
                              + p1 * d1 + p2 * d2 + p3 * d3)
                        d = omega * (nb / diag - X[i, j, k, c])
                        X[i, j, k, c] += d
                        if abs(d) > dmax:
                            dmax = abs(d)
    return dmax


def _mirror_j0(X: np.ndarray, out: np.ndarray) -> np.ndarray:
    """out[:, 1:] = X and out[:, 0] = X[:, 1] mirrored in y (the symmetry plane's image)."""
    out[:, 1:] = X
    out[:, 0] = X[:, 1]
    out[:, 0, :, 1] = -X[:, 1, :, 1]
    return out


class EllipticSmoother:
    """TTM Poisson smoother with control functions frozen from a reference (algebraic) grid.

    ``smooth(X)`` relaxes the interior vertices of X in place (boundary and plate vertices
    are moved by the caller, e.g. the fin motion) starting from the current X, which is the
    previous time step's grid: a warm start that needs few sweeps.  Vertices on the symmetry
    plane y = 0 slide in the plane (their mirror image closes the stencil), so a body that
    moves next to the plane does not pierce the cells above it.
    """

    def __init__(self, grid: Grid, omega: float = 1.5):
        ni, nj, nk = grid.shape_points
        self._Xm = np.empty((ni, nj + 1, nk, 3))
        self.P = control_functions(_mirror_j0(grid.X, self._Xm))
        fixed = grid.fixed_vertices()
        fixed[1:-1, 0, 1:-1] = False                 # symmetry plane: free to slide
        if grid.plate_k >= 0:
            i0, i1 = grid.plate_i
            j0, j1 = grid.plate_j
            fixed[i0:i1 + 1, j0:j1 + 1, grid.plate_k] = True
        for (i0, i1), (j0, j1), (k0, k1) in grid.boxes:     # a thick body never moves
            fixed[i0:i1 + 1, j0:j1 + 1, k0:k1 + 1] = True
        self.fixed = np.zeros((ni, nj + 1, nk), dtype=np.bool_)
        self.fixed[:, 1:] = fixed
        self.omega = omega

    def smooth(self, X: np.ndarray, tol: float = 1e-10, max_sweeps: int = 2000,
               block: int = 10) -> int:
        """Sweep until the largest vertex update is below tol; returns the sweeps used."""
        Xm = _mirror_j0(X, self._Xm)
        done = 0
        while done < max_sweeps:
            d = _elliptic_sweeps(Xm, self.P, self.fixed, block, self.omega)
            done += block
            Xm[:, 1, :, 1] = 0.0
            _mirror_j0(Xm[:, 1:].copy(), Xm)
            if d < tol:
                break
        X[:] = Xm[:, 1:]
        return done
