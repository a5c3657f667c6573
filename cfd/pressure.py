"""Pressure (Poisson) equation of the PISO correctors: −Σ_f c_f (p_N − p_P) = b.

The face coefficients c_f = (V/a_P)_f · J g^{dd} (orthogonal part of the metric tensor, the
g^11, g^22, g^33 of Eq. 2.19 times the momentum-diagonal inverse) give a symmetric positive
(semi-)definite 7-point matrix on the structured grid.  It is solved by conjugate gradients
preconditioned with an aggregation algebraic multigrid V-cycle (greedy aggregation on strong
connections as in Vaněk, Mandel & Brezina 1996; piecewise-constant prolongation by default, the
Jacobi-smoothed SA prolongator as an option — it fills in badly on the 3-D stretched grids;
Galerkin coarse operators), damped-Jacobi smoothing and a sparse direct solve on the coarsest
level.  Small grids (≤ 40 000 cells, e.g. the quasi-2-D flat-plate grids) use a sparse LU.  The work per
iteration is linear in the number of cells and the iteration count grows only slowly with the
grid, which is what "scales with grid size" means here.

The sparsity pattern is fixed (built once); ``assemble`` writes new values into it with a
numba kernel, so the time loop does not rebuild the matrix.  The multigrid hierarchy is built
from the first matrix and reused as a preconditioner while the coefficients drift (they change
smoothly from step to step); ``rebuild()`` refreshes it.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numba import njit, prange

# side order: x-, x+, y-, y+, z-, z+
SIDES = ("xmin", "xmax", "ymin", "ymax", "zmin", "zmax")


def _pattern(shape):
    """CSR pattern of the 7-point stencil and, per cell, the data slot of each neighbour."""
    ni, nj, nk = shape
    n = ni * nj * nk
    idx = np.arange(n).reshape(shape)
    offs = [(-1, 0, 0), (0, -1, 0), (0, 0, -1), (0, 0, 0), (0, 0, 1), (0, 1, 0), (1, 0, 0)]
    i, j, k = (a.ravel() for a in np.meshgrid(np.arange(ni), np.arange(nj), np.arange(nk),
                                              indexing="ij"))
    rows, cols, which = [], [], []
    for w, (a, b, c) in enumerate(offs):
        ii, jj, kk = i + a, j + b, k + c
        ok = (ii >= 0) & (ii < ni) & (jj >= 0) & (jj < nj) & (kk >= 0) & (kk < nk)
        rows.append(idx.ravel()[ok])
        cols.append(((ii * nj + jj) * nk + kk)[ok])
        which.append(np.full(int(ok.sum()), w))
    rows, cols, which = np.concatenate(rows), np.concatenate(cols), np.concatenate(which)
    order = np.lexsort((cols, rows))
    rows, cols, which = rows[order], cols[order], which[order]
    indptr = np.zeros(n + 1, dtype=np.int64)
    np.add.at(indptr, rows + 1, 1)
    indptr = np.cumsum(indptr)
    slot = -np.ones((n, 7), dtype=np.int64)
    slot[rows, which] = np.arange(rows.size)
    return indptr, cols.astype(np.int64), slot


@njit(cache=True, parallel=True)
def _assemble(ci, cj, ck, pdir, slot, data, diag_extra):
    """Fill CSR data from face coefficients; pdir[side]=1 where p is Dirichlet on that side."""
    ni, nj, nk = ck.shape[0], ci.shape[1], ci.shape[2]
    for i in prange(ni):
        for j in range(nj):
            for k in range(nk):
                r = (i * nj + j) * nk + k
                cw, ce = ci[i, j, k], ci[i + 1, j, k]
                cs, cn = cj[i, j, k], cj[i, j + 1, k]
                cb, ct = ck[i, j, k], ck[i, j, k + 1]
                d = diag_extra[r]
                # interior neighbours: off-diagonal −c; domain sides: 2c if Dirichlet (ghost)
                if i > 0:
                    data[slot[r, 0]] = -cw
                    d += cw
                elif pdir[0]:
                    d += 2.0 * cw
                if i < ni - 1:
                    data[slot[r, 6]] = -ce
                    d += ce
                elif pdir[1]:
                    d += 2.0 * ce
                if j > 0:
                    data[slot[r, 1]] = -cs
                    d += cs
                elif pdir[2]:
                    d += 2.0 * cs
                if j < nj - 1:
                    data[slot[r, 5]] = -cn
                    d += cn
                elif pdir[3]:
                    d += 2.0 * cn
                if k > 0:
                    data[slot[r, 2]] = -cb
                    d += cb
                elif pdir[4]:
                    d += 2.0 * cb
                if k < nk - 1:
                    data[slot[r, 4]] = -ct
                    d += ct
                elif pdir[5]:
                    d += 2.0 * ct
                data[slot[r, 3]] = d


@njit(cache=True)
def _aggregate(indptr, indices, data, theta):
    """Greedy standard aggregation on strong connections −a_ij >= θ sqrt(a_ii a_jj).

    Strength follows the matrix, so next to the wall (tiny Δz, strong z-coupling) the
    aggregates become lines along z — the semi-coarsening an anisotropic stretched grid needs."""
    n = indptr.size - 1
    diag = np.zeros(n)
    for i in range(n):
        for p in range(indptr[i], indptr[i + 1]):
            if indices[p] == i:
                diag[i] = data[p]
    agg = -np.ones(n, dtype=np.int64)
    nagg = 0
    for i in range(n):                      # pass 1: whole strong neighbourhoods
        if agg[i] >= 0:
            continue
        free = True
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            if j != i and -data[p] >= theta * np.sqrt(abs(diag[i] * diag[j])) and agg[j] >= 0:
                free = False
                break
        if free:
            agg[i] = nagg
            for p in range(indptr[i], indptr[i + 1]):
                j = indices[p]
                if j != i and -data[p] >= theta * np.sqrt(abs(diag[i] * diag[j])):
                    agg[j] = nagg
            nagg += 1
    out = agg.copy()
    for i in range(n):                      # pass 2: join the strongest aggregated neighbour
        if agg[i] < 0:
            best = 0.0
            for p in range(indptr[i], indptr[i + 1]):
                j = indices[p]
                if j != i and agg[j] >= 0 and -data[p] > best:
                    best = -data[p]
                    out[i] = agg[j]
    for i in range(n):                      # pass 3: isolated points
        if out[i] < 0:
            out[i] = nagg
            nagg += 1
    return out, nagg


def _tentative(A: sp.csr_matrix, theta: float):
    agg, nagg = _aggregate(A.indptr.astype(np.int64), A.indices.astype(np.int64), A.data, theta)
    n = A.shape[0]
    return sp.csr_matrix((np.ones(n), (np.arange(n), agg)), shape=(n, nagg))


class AMGPreconditioner:
    """Aggregation V-cycle (strength-based aggregates, damped Jacobi, direct coarsest).

    The cycle is symmetric (same smoother before and after, R = Pᵀ), so it is a valid CG
    preconditioner.  Its operations are scipy CSR products: fused serial numba CSR kernels were
    measured 1.2–1.9x slower here, and parallel ones far slower on a busy 2-core machine
    (a launch costs 0.3–4 ms and a V-cycle makes ~10 per level)."""

    OMEGA = 2.0 / 3.0

    def __init__(self, A: sp.csr_matrix, shape=None, coarse_size: int = 400, sweeps: int = 1,
                 theta: float = 0.2, smooth_prolongator: bool = False):
        self.levels = []
        self.sweeps = sweeps
        self.smooth_prolongator = smooth_prolongator
        while A.shape[0] > coarse_size:
            Dinv = 1.0 / A.diagonal()
            T = _tentative(A, theta)
            if T.shape[1] > 0.8 * A.shape[0]:        # aggregation stalled: stop coarsening
                break
            if self.smooth_prolongator:
                # damped-Jacobi smoothing of the tentative prolongator; ω = 4/3 / ρ(D⁻¹A)
                # with ρ bounded by 2 for these diagonally dominant M-matrices
                P = (T - (2.0 / 3.0) * sp.diags(Dinv) @ (A @ T)).tocsr()
            else:
                P = T.tocsr()
            R = P.T.tocsr()
            self.levels.append((A, P, R, Dinv))
            A = (R @ A @ P).tocsr()
        self.coarse = spla.splu(A.tocsc())
        self.n = self.levels[0][0].shape[0] if self.levels else A.shape[0]

    def _smooth(self, A, Dinv, x, b):
        for _ in range(self.sweeps):
            x += self.OMEGA * Dinv * (b - A @ x)
        return x

    def _vcycle(self, lev, b):
        if lev == len(self.levels):
            return self.coarse.solve(b)
        A, P, R, Dinv = self.levels[lev]
        x = self.OMEGA * Dinv * b
        x = self._smooth(A, Dinv, x, b)
        x += P @ self._vcycle(lev + 1, R @ (b - A @ x))
        return self._smooth(A, Dinv, x, b)

    def __call__(self, b):
        return self._vcycle(0, b)


class PressureSolver:
    """Fixed-pattern 7-point pressure matrix + AMG-preconditioned CG.

    ``p_dirichlet``: the domain sides (``SIDES`` order) where p is prescribed (ghost value);
    if none, the singular Neumann problem is made definite by pinning cell 0.
    """

    def __init__(self, shape, p_dirichlet, method: str = "auto", direct_max: int = 40000):
        self.shape = tuple(shape)
        self.n = int(np.prod(shape))
        # small (and quasi-2-D) grids: a sparse LU per assembly is cheaper than any iteration;
        # large 3-D grids: AMG-preconditioned CG (LU fill-in grows like n^(4/3) there)
        self.direct = method == "direct" or (method == "auto" and self.n <= direct_max)
        self.lu = None
        indptr, indices, self.slot = _pattern(self.shape)
        self.data = np.zeros(indices.size)
        self.A = sp.csr_matrix((self.data, indices, indptr), shape=(self.n, self.n))
        self.A.data = self.data      # share the buffer (scipy may have copied)
        self.pdir = np.array([bool(p_dirichlet[s]) for s in SIDES], dtype=np.bool_)
        self.diag_extra = np.zeros(self.n)
        if not self.pdir.any():
            self._pin = True
        else:
            self._pin = False
        self.M = None
        self.last_iterations = 0
        self.last_residual = 0.0
        self._r = np.empty(self.n)
        self._z = np.empty(self.n)
        self._q = np.empty(self.n)
        self._d = np.empty(self.n)

    def assemble(self, ci, cj, ck):
        self.diag_extra[:] = 0.0
        if self._pin:
            # pin p at cell 0 to 0 by a ghost-Dirichlet-like term of the cell's own size
            self.diag_extra[0] = ci[1, 0, 0] + cj[0, 1 if cj.shape[1] > 1 else 0, 0] + ck[0, 0, 1]
        _assemble(ci, cj, ck, self.pdir, self.slot, self.data, self.diag_extra)
        if self.direct:
            self.lu = spla.splu(self.A.tocsc(), permc_spec="MMD_AT_PLUS_A",
                                options={"SymmetricMode": True})
        elif self.M is None:
            self.rebuild()

    def rebuild(self):
        self.M = AMGPreconditioner(self.A)

    def solve(self, b: np.ndarray, x: np.ndarray, rtol: float = 1e-8, atol: float = 0.0,
              maxiter: int = 500) -> np.ndarray:
        """Preconditioned CG from the initial guess x (updated in place, flattened view)."""
        if self.direct:
            x[:] = self.lu.solve(b)
            self.last_iterations = 1
            nb = np.linalg.norm(b)
            self.last_residual = float(np.linalg.norm(b - self.A @ x) / nb) if nb > 0 else 0.0
            return x
        A, M = self.A, self.M
        r, q, d = self._r, self._q, self._d
        r[:] = b - A @ x
        bnorm = np.linalg.norm(b)
        target = max(rtol * bnorm, atol)
        z = M(r)
        d[:] = z
        rz = r @ z
        it = 0
        res = np.linalg.norm(r)
        while res > target and it < maxiter:
            q[:] = A @ d
            alpha = rz / (d @ q)
            x += alpha * d
            r -= alpha * q
            res = np.linalg.norm(r)
            it += 1
            if res <= target:
                break
            z = M(r)
            rz_new = r @ z
            d *= rz_new / rz
            d += z
            rz = rz_new
        self.last_iterations = it
        self.last_residual = res / bnorm if bnorm > 0 else 0.0
        return x
