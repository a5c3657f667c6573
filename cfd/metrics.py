"""Finite-volume metrics of a structured curvilinear grid (thesis Eqs. 2.16–2.19, FV form).

The thesis transforms Eqs. 2.4–2.7 to curvilinear coordinates with the Jacobian J (Eq. 2.16),
the contravariant vectors b^i (Eq. 2.18) and the metric tensor g^ij (Eq. 2.19).  On a
finite-volume grid with unit computational spacing these are exactly

* b^i  -> the face area vectors S_i of the cell faces normal to xi_i,
* J    -> the cell volume V,
* J g^ij -> S_i . S_j / V evaluated on the faces (``g`` arrays below),

computed from the vertex coordinates only.  A face's area vector is ½ d1 × d2 (diagonals),
which is the exact vector area of any surface spanning the face's four edges, so the area
vectors of every closed cell sum to zero and uniform flow is divergence free on any grid.
The volume is the divergence-theorem sum V = ⅓ Σ_f x̄_f · S_f, and the volume a face sweeps
between two time levels is that same sum over the hexahedron (old face, new face, four edge
quads).  Summed over a cell the edge quads cancel exactly, so Σ swept = V^{n+1} − V^n to
round-off: the geometric (space) conservation law holds by construction, which keeps uniform
flow uniform on moving grids (the grid velocity x_τ of Eqs. 2.9–2.11 enters only through the
swept volumes).

Layout: cells carry one ghost layer (extended arrays, shape (ni+2, nj+2, nk+2)); the ghost
geometry comes from linearly extrapolated vertices (a mirror image for orthogonal grids).
Face arrays list only faces with an interior cell on at least one side:
``Si`` (ni+1, nj, nk, 3), face I between extended cells I and I+1, etc.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit, prange


def extend_vertices(X: np.ndarray) -> np.ndarray:
    """Add one layer of vertices by linear extrapolation on every side (ghost cells)."""
    ni, nj, nk = X.shape[:3]
    E = np.empty((ni + 2, nj + 2, nk + 2, 3))
    E[1:-1, 1:-1, 1:-1] = X
    E[0, 1:-1, 1:-1] = 2 * X[0] - X[1]
    E[-1, 1:-1, 1:-1] = 2 * X[-1] - X[-2]
    E[:, 0, 1:-1] = 2 * E[:, 1, 1:-1] - E[:, 2, 1:-1]
    E[:, -1, 1:-1] = 2 * E[:, -2, 1:-1] - E[:, -3, 1:-1]
    E[:, :, 0] = 2 * E[:, :, 1] - E[:, :, 2]
    E[:, :, -1] = 2 * E[:, :, -2] - E[:, :, -3]
    return E


def _quad(p0, p1, p2, p3):
    """Vector area ½ (p2 − p0) × (p3 − p1) and centroid of a quad given in loop order."""
    S = 0.5 * np.cross(p2 - p0, p3 - p1)
    c = 0.25 * ((p0 + p2) + (p1 + p3))
    return S, c


def _face_corners(E: np.ndarray, d: int):
    """Corners (loop order, normal along +xi_d) of every d-face of the extended vertex grid."""
    if d == 0:
        return E[:, :-1, :-1], E[:, 1:, :-1], E[:, 1:, 1:], E[:, :-1, 1:]
    if d == 1:
        return E[:-1, :, :-1], E[:-1, :, 1:], E[1:, :, 1:], E[1:, :, :-1]
    return E[:-1, :-1, :], E[1:, :-1, :], E[1:, 1:, :], E[:-1, 1:, :]


def face_vectors(E: np.ndarray):
    """Area vectors and centroids of all i-, j-, k-faces of the extended grid."""
    out = []
    for d in range(3):
        out.append(_quad(*_face_corners(E, d)))
    return out


def volumes_from_faces(faces) -> np.ndarray:
    """V = ⅓ Σ_f x̄_f · S_f over the six outward faces of each cell."""
    (Si, ci), (Sj, cj), (Sk, ck) = faces
    fi = (Si * ci).sum(-1)
    fj = (Sj * cj).sum(-1)
    fk = (Sk * ck).sum(-1)
    return ((fi[1:] - fi[:-1]) + (fj[:, 1:] - fj[:, :-1]) + (fk[:, :, 1:] - fk[:, :, :-1])) / 3.0


def swept_volumes(E_old: np.ndarray, E_new: np.ndarray):
    """Volume swept by every face of the extended grid from E_old to E_new (positive along +S)."""
    out = []
    for d in range(3):
        po = _face_corners(E_old, d)
        pn = _face_corners(E_new, d)
        Sn, cn = _quad(*pn)
        So, co = _quad(*po)
        tot = (Sn * cn).sum(-1) - (So * co).sum(-1)
        for a in range(4):
            b = (a + 1) % 4
            S, c = _quad(po[a], po[b], pn[b], pn[a])
            tot = tot + (S * c).sum(-1)
        out.append(tot / 3.0)
    return out


@njit(cache=True, inline="always")
def _quad_moment(a0, a1, a2, b0, b1, b2, c0, c1, c2, d0, d1, d2):
    """(½ (p2 − p0) × (p3 − p1)) · ¼ (p0 + p1 + p2 + p3) of the quad p0 p1 p2 p3 (``_quad``)."""
    u0, u1, u2 = c0 - a0, c1 - a1, c2 - a2
    v0, v1, v2 = d0 - b0, d1 - b1, d2 - b2
    s0 = 0.5 * (u1 * v2 - u2 * v1)
    s1 = 0.5 * (u2 * v0 - u0 * v2)
    s2 = 0.5 * (u0 * v1 - u1 * v0)
    m0 = 0.25 * ((a0 + c0) + (b0 + d0))
    m1 = 0.25 * ((a1 + c1) + (b1 + d1))
    m2 = 0.25 * ((a2 + c2) + (b2 + d2))
    return s0 * m0 + s1 * m1 + s2 * m2


@njit(cache=True, parallel=True)
def _swept_interior_nb(Eo, En, d, out):
    """``swept_volumes`` of the interior d-faces (out: (ni+1, nj, nk) for d = 0, ...), one face
    per iteration: its new and old quads and the four edge quads, the same formula for every
    quad, so a shared edge quad cancels between neighbouring faces exactly (the GCL)."""
    n0, n1, n2 = out.shape
    P = np.empty((4, 3), dtype=np.int64)
    # corner offsets (loop order, normal along +xi_d), as _face_corners
    if d == 0:
        off = ((0, 0, 0), (0, 1, 0), (0, 1, 1), (0, 0, 1))
    elif d == 1:
        off = ((0, 0, 0), (0, 0, 1), (1, 0, 1), (1, 0, 0))
    else:
        off = ((0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0))
    for a in range(4):
        for c in range(3):
            P[a, c] = off[a][c]
    for ii in prange(n0):
        i = np.int64(ii)
        # corner buffers once per i-plane (each parallel iteration owns its own): allocated
        # per face they cost half of the kernel's time
        po = np.empty((4, 3))
        pn = np.empty((4, 3))
        for j in range(n1):
            for k in range(n2):
                I, J, K = i + 1, j + 1, k + 1
                for a in range(4):
                    for c in range(3):
                        po[a, c] = Eo[I + P[a, 0], J + P[a, 1], K + P[a, 2], c]
                        pn[a, c] = En[I + P[a, 0], J + P[a, 1], K + P[a, 2], c]
                qn = _quad_moment(pn[0, 0], pn[0, 1], pn[0, 2], pn[1, 0], pn[1, 1], pn[1, 2],
                                  pn[2, 0], pn[2, 1], pn[2, 2], pn[3, 0], pn[3, 1], pn[3, 2])
                qo = _quad_moment(po[0, 0], po[0, 1], po[0, 2], po[1, 0], po[1, 1], po[1, 2],
                                  po[2, 0], po[2, 1], po[2, 2], po[3, 0], po[3, 1], po[3, 2])
                tot = qn - qo
                for a in range(4):
                    b = (a + 1) % 4
                    tot += _quad_moment(po[a, 0], po[a, 1], po[a, 2], po[b, 0], po[b, 1],
                                        po[b, 2], pn[b, 0], pn[b, 1], pn[b, 2], pn[a, 0],
                                        pn[a, 1], pn[a, 2])
                out[i, j, k] = tot / 3.0


def swept_interior(E_old: np.ndarray, E_new: np.ndarray) -> tuple:
    """Interior-face swept volumes (numba; :func:`swept_volumes` is its numpy reference)."""
    ni, nj, nk = E_new.shape[0] - 3, E_new.shape[1] - 3, E_new.shape[2] - 3
    out = (np.empty((ni + 1, nj, nk)), np.empty((ni, nj + 1, nk)), np.empty((ni, nj, nk + 1)))
    Eo, En = np.ascontiguousarray(E_old), np.ascontiguousarray(E_new)
    for d in range(3):
        _swept_interior_nb(Eo, En, d, out[d])
    return out


# ---------------------------------------------------------------------------------------------
# The same geometry by numba kernels, written into preallocated arrays (a moving grid updates
# its metrics every step: the numpy ``Geometry.from_vertices`` allocates ~40 arrays of the grid's
# size and took 0.13 s of a 0.9 s thesis-grid step).  Every quantity is formed with the numpy
# reference's operations in the same order (no fused multiply-add, same association), so the
# two agree bit for bit (tests/cfd/test_metrics_operators.py).
_CORNERS = (((0, 0, 0), (0, 1, 0), (0, 1, 1), (0, 0, 1)),      # _face_corners, d = 0, 1, 2
            ((0, 0, 0), (0, 0, 1), (1, 0, 1), (1, 0, 0)),
            ((0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)))


@njit(cache=True, parallel=True)
def _faces_nb(E, d, Se, Me, S, Cf):
    """Area vectors ``Se`` and moments ``Me`` = S·x̄ (the volume sum's terms) of every d-face
    of the extended grid; the interior faces' area vectors and centroids into ``S``, ``Cf``."""
    n0, n1, n2 = Se.shape[0], Se.shape[1], Se.shape[2]
    P = np.empty((4, 3), dtype=np.int64)
    for a in range(4):
        for c in range(3):
            P[a, c] = _CORNERS[d][a][c]
    for ii in prange(n0):
        i = np.int64(ii)
        p = np.empty((4, 3))            # once per i-plane, not per face (see _swept_interior_nb)
        for j in range(n1):
            for k in range(n2):
                for a in range(4):
                    for c in range(3):
                        p[a, c] = E[i + P[a, 0], j + P[a, 1], k + P[a, 2], c]
                # _quad: S = ½ (p2 − p0) × (p3 − p1) (np.cross's order), c = ¼ ((p0+p2)+(p1+p3))
                u0, u1, u2 = p[2, 0] - p[0, 0], p[2, 1] - p[0, 1], p[2, 2] - p[0, 2]
                v0, v1, v2 = p[3, 0] - p[1, 0], p[3, 1] - p[1, 1], p[3, 2] - p[1, 2]
                s0 = 0.5 * (u1 * v2 - u2 * v1)
                s1 = 0.5 * (u2 * v0 - u0 * v2)
                s2 = 0.5 * (u0 * v1 - u1 * v0)
                c0 = 0.25 * ((p[0, 0] + p[2, 0]) + (p[1, 0] + p[3, 0]))
                c1 = 0.25 * ((p[0, 1] + p[2, 1]) + (p[1, 1] + p[3, 1]))
                c2 = 0.25 * ((p[0, 2] + p[2, 2]) + (p[1, 2] + p[3, 2]))
                Se[i, j, k, 0] = s0
                Se[i, j, k, 1] = s1
                Se[i, j, k, 2] = s2
                Me[i, j, k] = s0 * c0 + s1 * c1 + s2 * c2
                if 0 < i < n0 - 1 and 0 < j < n1 - 1 and 0 < k < n2 - 1:
                    S[i - 1, j - 1, k - 1, 0] = s0
                    S[i - 1, j - 1, k - 1, 1] = s1
                    S[i - 1, j - 1, k - 1, 2] = s2
                    Cf[i - 1, j - 1, k - 1, 0] = c0
                    Cf[i - 1, j - 1, k - 1, 1] = c1
                    Cf[i - 1, j - 1, k - 1, 2] = c2


@njit(cache=True, parallel=True)
def _cells_nb(E, Mi, Mj, Mk, V, C):
    """V = ⅓ Σ_f x̄_f·S_f (``volumes_from_faces``) and the centres (mean of the 8 vertices, in
    ``from_vertices``'s order) of every extended cell."""
    n0, n1, n2 = V.shape
    for ii in prange(n0):
        i = np.int64(ii)
        for j in range(n1):
            for k in range(n2):
                V[i, j, k] = (((Mi[i + 1, j, k] - Mi[i, j, k]) + (Mj[i, j + 1, k] - Mj[i, j, k]))
                              + (Mk[i, j, k + 1] - Mk[i, j, k])) / 3.0
                for c in range(3):
                    C[i, j, k, c] = 0.125 * (E[i, j, k, c] + E[i + 1, j, k, c] + E[i, j + 1, k, c]
                                             + E[i, j, k + 1, c] + E[i + 1, j + 1, k, c]
                                             + E[i + 1, j, k + 1, c] + E[i, j + 1, k + 1, c]
                                             + E[i + 1, j + 1, k + 1, c])


@njit(cache=True, inline="always")
def _cell_area(Se, m, I, J, K, c):
    """Cell-averaged area vector of direction m (mean of the cell's two opposite m-faces)."""
    if m == 0:
        return 0.5 * (Se[I + 1, J, K, c] + Se[I, J, K, c])
    if m == 1:
        return 0.5 * (Se[I, J + 1, K, c] + Se[I, J, K, c])
    return 0.5 * (Se[I, J, K + 1, c] + Se[I, J, K, c])


@njit(cache=True, parallel=True)
def _metric_nb(S, Sie, Sje, Ske, V, d, g):
    """J g^{dm} = S_d · A_m / V_f on the interior d-faces (``from_vertices``): A_d = S_d, the
    other directions the mean of the two cells' averaged area vectors, V_f the two cells' mean
    volume."""
    n0, n1, n2 = g.shape[0], g.shape[1], g.shape[2]
    for ii in prange(n0):
        i = np.int64(ii)
        for j in range(n1):
            for k in range(n2):
                # the two extended cells L, R on either side of the face
                if d == 0:
                    LI, LJ, LK, RI, RJ, RK = i, j + 1, k + 1, i + 1, j + 1, k + 1
                elif d == 1:
                    LI, LJ, LK, RI, RJ, RK = i + 1, j, k + 1, i + 1, j + 1, k + 1
                else:
                    LI, LJ, LK, RI, RJ, RK = i + 1, j + 1, k, i + 1, j + 1, k + 1
                Vf = 0.5 * (V[LI, LJ, LK] + V[RI, RJ, RK])
                s0, s1, s2 = S[i, j, k, 0], S[i, j, k, 1], S[i, j, k, 2]
                for m in range(3):
                    if m == d:
                        a0, a1, a2 = s0, s1, s2
                    else:
                        Se = Sie if m == 0 else (Sje if m == 1 else Ske)
                        a0 = 0.5 * (_cell_area(Se, m, LI, LJ, LK, 0) + _cell_area(Se, m, RI, RJ, RK, 0))
                        a1 = 0.5 * (_cell_area(Se, m, LI, LJ, LK, 1) + _cell_area(Se, m, RI, RJ, RK, 1))
                        a2 = 0.5 * (_cell_area(Se, m, LI, LJ, LK, 2) + _cell_area(Se, m, RI, RJ, RK, 2))
                    g[i, j, k, m] = (s0 * a0 + s1 * a1 + s2 * a2) / Vf


@njit(cache=True)
def _extend_nb(X, E):
    """``extend_vertices`` into E (the same extrapolations in the same order)."""
    ni, nj, nk = X.shape[0], X.shape[1], X.shape[2]
    for i in range(ni):
        for j in range(nj):
            for k in range(nk):
                for c in range(3):
                    E[i + 1, j + 1, k + 1, c] = X[i, j, k, c]
    for j in range(nj):
        for k in range(nk):
            for c in range(3):
                E[0, j + 1, k + 1, c] = 2 * X[0, j, k, c] - X[1, j, k, c]
                E[ni + 1, j + 1, k + 1, c] = 2 * X[ni - 1, j, k, c] - X[ni - 2, j, k, c]
    for i in range(ni + 2):
        for k in range(nk):
            for c in range(3):
                E[i, 0, k + 1, c] = 2 * E[i, 1, k + 1, c] - E[i, 2, k + 1, c]
                E[i, nj + 1, k + 1, c] = 2 * E[i, nj, k + 1, c] - E[i, nj - 1, k + 1, c]
    for i in range(ni + 2):
        for j in range(nj + 2):
            for c in range(3):
                E[i, j, 0, c] = 2 * E[i, j, 1, c] - E[i, j, 2, c]
                E[i, j, nk + 1, c] = 2 * E[i, j, nk, c] - E[i, j, nk - 1, c]


@njit(cache=True, inline="always")
def _face_moment(X, d, I, J, K):
    """S·x̄ of the d-face whose first corner is vertex (I, J, K) (``_face_corners``' order)."""
    if d == 0:
        b0, b1, b2, c0, c1, c2, e0, e1, e2 = 0, 1, 0, 0, 1, 1, 0, 0, 1
    elif d == 1:
        b0, b1, b2, c0, c1, c2, e0, e1, e2 = 0, 0, 1, 1, 0, 1, 1, 0, 0
    else:
        b0, b1, b2, c0, c1, c2, e0, e1, e2 = 1, 0, 0, 1, 1, 0, 0, 1, 0
    return _quad_moment(X[I, J, K, 0], X[I, J, K, 1], X[I, J, K, 2],
                        X[I + b0, J + b1, K + b2, 0], X[I + b0, J + b1, K + b2, 1],
                        X[I + b0, J + b1, K + b2, 2],
                        X[I + c0, J + c1, K + c2, 0], X[I + c0, J + c1, K + c2, 1],
                        X[I + c0, J + c1, K + c2, 2],
                        X[I + e0, J + e1, K + e2, 0], X[I + e0, J + e1, K + e2, 1],
                        X[I + e0, J + e1, K + e2, 2])


@njit(cache=True, parallel=True)
def _cell_volumes_nb(X, V):
    n0, n1, n2 = V.shape
    for ii in prange(n0):
        i = np.int64(ii)
        for j in range(n1):
            for k in range(n2):
                V[i, j, k] = (((_face_moment(X, 0, i + 1, j, k) - _face_moment(X, 0, i, j, k))
                               + (_face_moment(X, 1, i, j + 1, k) - _face_moment(X, 1, i, j, k)))
                              + (_face_moment(X, 2, i, j, k + 1) - _face_moment(X, 2, i, j, k))
                              ) / 3.0


def cell_volumes(X: np.ndarray) -> np.ndarray:
    """Volumes of the cells of the vertex array X, (ni, nj, nk) for X (ni+1, nj+1, nk+1, 3):
    ``volumes_from_faces(face_vectors(X))`` by a numba kernel, bit-identical (each face's
    moment formed as there; the moving fin checks its grid's volumes every step)."""
    X = np.ascontiguousarray(X, dtype=float)
    V = np.empty((X.shape[0] - 1, X.shape[1] - 1, X.shape[2] - 1))
    _cell_volumes_nb(X, V)
    return V


@dataclass
class Geometry:
    """Cell volumes/centres (extended), interior-face area vectors and metric coefficients."""

    E: np.ndarray          # extended vertices (ni+3, nj+3, nk+3, 3)
    V: np.ndarray          # (ni+2, nj+2, nk+2) cell volumes, ghosts included
    C: np.ndarray          # (ni+2, nj+2, nk+2, 3) cell centres
    S: tuple               # (Si, Sj, Sk) interior faces, e.g. Si (ni+1, nj, nk, 3)
    Cf: tuple              # face centroids, same shapes
    g: tuple               # J g^{dm} on faces: g[d][..., m] = S_d . S_m / V_face
    shape: tuple           # (ni, nj, nk) interior cells

    @classmethod
    def from_vertices(cls, X: np.ndarray, extended: bool = False) -> Geometry:
        E = np.ascontiguousarray(X if extended else extend_vertices(X))
        faces = face_vectors(E)
        V = volumes_from_faces(faces)
        C = 0.125 * (E[:-1, :-1, :-1] + E[1:, :-1, :-1] + E[:-1, 1:, :-1] + E[:-1, :-1, 1:]
                     + E[1:, 1:, :-1] + E[1:, :-1, 1:] + E[:-1, 1:, 1:] + E[1:, 1:, 1:])
        (Sie, cie), (Sje, cje), (Ske, cke) = faces
        ni, nj, nk = V.shape[0] - 2, V.shape[1] - 2, V.shape[2] - 2
        # interior-face restrictions
        Si, ci = Sie[1:-1, 1:-1, 1:-1], cie[1:-1, 1:-1, 1:-1]
        Sj, cj = Sje[1:-1, 1:-1, 1:-1], cje[1:-1, 1:-1, 1:-1]
        Sk, ck = Ske[1:-1, 1:-1, 1:-1], cke[1:-1, 1:-1, 1:-1]
        # cell-averaged area vectors of each direction (mean of the two opposite faces)
        Ai = 0.5 * (Sie[1:] + Sie[:-1])      # (ni+2, nj+2, nk+2, 3)
        Aj = 0.5 * (Sje[:, 1:] + Sje[:, :-1])
        Ak = 0.5 * (Ske[:, :, 1:] + Ske[:, :, :-1])
        gs = []
        for d, Sd in enumerate((Si, Sj, Sk)):
            # the two cells on either side of each interior face
            if d == 0:
                L = (slice(0, ni + 1), slice(1, nj + 1), slice(1, nk + 1))
                R = (slice(1, ni + 2), slice(1, nj + 1), slice(1, nk + 1))
            elif d == 1:
                L = (slice(1, ni + 1), slice(0, nj + 1), slice(1, nk + 1))
                R = (slice(1, ni + 1), slice(1, nj + 2), slice(1, nk + 1))
            else:
                L = (slice(1, ni + 1), slice(1, nj + 1), slice(0, nk + 1))
                R = (slice(1, ni + 1), slice(1, nj + 1), slice(1, nk + 2))
            Vf = 0.5 * (V[L] + V[R])
            g = np.empty(Sd.shape[:3] + (3,))
            for m, A in enumerate((Ai, Aj, Ak)):
                Am = Sd if m == d else 0.5 * (A[L] + A[R])
                g[..., m] = (Sd * Am).sum(-1) / Vf
            gs.append(np.ascontiguousarray(g))
        return cls(E=E, V=np.ascontiguousarray(V), C=np.ascontiguousarray(C),
                   S=tuple(np.ascontiguousarray(s) for s in (Si, Sj, Sk)),
                   Cf=tuple(np.ascontiguousarray(c) for c in (ci, cj, ck)),
                   g=tuple(gs), shape=(ni, nj, nk))

    @classmethod
    def empty(cls, shape) -> Geometry:
        """Arrays for an (ni, nj, nk) grid, to be filled by :meth:`update`."""
        ni, nj, nk = shape
        fs = ((ni + 1, nj, nk), (ni, nj + 1, nk), (ni, nj, nk + 1))
        return cls(E=np.empty((ni + 3, nj + 3, nk + 3, 3)), V=np.empty((ni + 2, nj + 2, nk + 2)),
                   C=np.empty((ni + 2, nj + 2, nk + 2, 3)),
                   S=tuple(np.empty(f + (3,)) for f in fs), Cf=tuple(np.empty(f + (3,)) for f in fs),
                   g=tuple(np.empty(f + (3,)) for f in fs), shape=(ni, nj, nk))

    def update(self, X: np.ndarray) -> Geometry:
        """Recompute every array in place for the vertices X (numba; :meth:`from_vertices` is
        its numpy reference, bit-identical).  ``E`` is a fresh array each call (two are kept and
        swapped), so an ``E`` taken before the call stays the old vertices: the swept volumes
        need both."""
        ni, nj, nk = self.shape
        if X.shape[:3] != (ni + 1, nj + 1, nk + 1):
            raise ValueError(f"vertices {X.shape[:3]} do not fit a {self.shape} grid")
        w = self.__dict__.get("_work")
        if w is None:
            ext = ((ni + 3, nj + 2, nk + 2), (ni + 2, nj + 3, nk + 2), (ni + 2, nj + 2, nk + 3))
            w = self.__dict__["_work"] = {
                "Se": tuple(np.empty(e + (3,)) for e in ext), "Me": tuple(np.empty(e) for e in ext),
                "E": np.empty_like(self.E)}
        E, w["E"] = w["E"], self.E
        _extend_nb(np.ascontiguousarray(X, dtype=float), E)
        self.E = E
        for d in range(3):
            _faces_nb(E, d, w["Se"][d], w["Me"][d], self.S[d], self.Cf[d])
        _cells_nb(E, *w["Me"], self.V, self.C)
        for d in range(3):
            _metric_nb(self.S[d], *w["Se"], self.V, d, self.g[d])
        return self

    def swept(self, E_old: np.ndarray) -> tuple:
        """Interior-face swept volumes from E_old (extended) to this geometry's vertices."""
        return swept_interior(E_old, self.E)

    @property
    def interior_V(self) -> np.ndarray:
        return self.V[1:-1, 1:-1, 1:-1]
