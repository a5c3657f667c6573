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
        for j in range(n1):
            for k in range(n2):
                I, J, K = i + 1, j + 1, k + 1
                po = np.empty((4, 3))
                pn = np.empty((4, 3))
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

    def swept(self, E_old: np.ndarray) -> tuple:
        """Interior-face swept volumes from E_old (extended) to this geometry's vertices."""
        return swept_interior(E_old, self.E)

    @property
    def interior_V(self) -> np.ndarray:
        return self.V[1:-1, 1:-1, 1:-1]
