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
        sw = swept_volumes(E_old, self.E)
        return tuple(np.ascontiguousarray(s[1:-1, 1:-1, 1:-1]) for s in sw)

    @property
    def interior_V(self) -> np.ndarray:
        return self.V[1:-1, 1:-1, 1:-1]
