"""Pressure (Poisson) equation of the PISO correctors: −Σ_f c_f (p_N − p_P) = b.

The face coefficients c_f = (V/a_P)_f · J g^{dd} (orthogonal part of the metric tensor, the
g^11, g^22, g^33 of Eq. 2.19 times the momentum-diagonal inverse) give a symmetric positive
(semi-)definite 7-point matrix on the structured grid.  It is solved by conjugate gradients
preconditioned with an aggregation algebraic multigrid V-cycle (greedy aggregation on strong
connections as in Vaněk, Mandel & Brezina 1996; piecewise-constant prolongation — the
Jacobi-smoothed SA prolongator filled in badly on the 3-D stretched grids; Galerkin coarse
operators), one forward Gauss–Seidel sweep before and one backward sweep after the coarse
correction, and an explicit inverse on the coarsest level (a few hundred unknowns).  The V-cycle
and CG run on serial numba kernels, the finest level in stencil form (no index arrays).
Small grids (≤ ``DIRECT_MAX_CELLS`` = 5 000 cells: the quasi-2-D flat-plate grids, the test
grids) use a sparse LU.  The work per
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
from numba import njit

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


# the CSR slot (``_pattern``'s neighbour order) of each side's neighbour, in SIDES order
_SIDE_SLOT = (0, 6, 1, 5, 2, 4)


@njit(cache=True, inline="always")
def _side_face(f, i, j, k, ni, nj, nk, ci, cj, ck):
    """Face coefficient of cell (i, j, k) towards side f (SIDES order) and whether a cell lies
    beyond it (False: the face is on the domain side)."""
    if f == 0:
        return ci[i, j, k], i > 0
    if f == 1:
        return ci[i + 1, j, k], i < ni - 1
    if f == 2:
        return cj[i, j, k], j > 0
    if f == 3:
        return cj[i, j + 1, k], j < nj - 1
    if f == 4:
        return ck[i, j, k], k > 0
    return ck[i, j, k + 1], k < nk - 1


@njit(cache=True)
def _assemble(ci, cj, ck, pdir, slot, data, diag_extra, st):
    """Fill CSR data from face coefficients; pdir[side]=1 where p is Dirichlet on that side.

    ``st`` gets the same matrix in stencil form (see ``_st_matvec_dot``): diagonal and the
    couplings to the i-, j-, k- neighbours (0 on the low domain sides).  Serial: ~3 ms on the
    thesis grid, less than a parallel launch can cost on the busy 2-core machine."""
    ni, nj, nk = ck.shape[0], ci.shape[1], ci.shape[2]
    for i in range(ni):
        for j in range(nj):
            for k in range(nk):
                r = (i * nj + j) * nk + k
                d = diag_extra[r]
                for f in range(6):
                    c, inside = _side_face(f, i, j, k, ni, nj, nk, ci, cj, ck)
                    # interior neighbour: off-diagonal −c; domain side: 2c if Dirichlet (ghost)
                    if inside:
                        data[slot[r, _SIDE_SLOT[f]]] = -c
                        d += c
                    elif pdir[f]:
                        d += 2.0 * c
                data[slot[r, 3]] = d
                st[0, r] = d
                st[1, r] = ci[i, j, k] if i > 0 else 0.0
                st[2, r] = cj[i, j, k] if j > 0 else 0.0
                st[3, r] = ck[i, j, k] if k > 0 else 0.0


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


# ---------------------------------------------------------------------------------------------
# Kernels of the V-cycle and of CG.  All serial: a parallel numba launch costs 0.3-4 ms on the
# busy 2-core machine and a V-cycle makes ~20 calls.  The finest level is the structured 7-point
# matrix in stencil form st = (diagonal, coupling to i-1, to j-1, to k-1[, 1/diagonal]) (the
# matrix is symmetric, so the couplings to i+1, ... are those of the neighbour): no index arrays
# to load, measured 0.39 ms per product on the thesis grid against 0.83 ms for scipy's CSR.  The
# coarse levels are CSR with uint32 index arrays (signed int32 indices cost numba a wrap-around
# check per load: 1.5 ms against 1.0 ms with uint32, scipy 0.8-1.7 ms, same run).  Each kernel
# has a plain numpy/scipy reference in tests/cfd/test_pressure.py.


@njit(cache=True)
def _st_matvec_dot(st, ni, nj, nk, x, y):
    """y = A x for the 7-point matrix in stencil form; returns x·y (CG's d·Ad for free)."""
    si = nj * nk
    t = 0.0
    for i in range(ni):
        for j in range(nj):
            r0 = (i * nj + j) * nk
            for k in range(nk):
                r = r0 + k
                v = st[0, r] * x[r]
                if k > 0:
                    v -= st[3, r] * x[r - 1]
                if k < nk - 1:
                    v -= st[3, r + 1] * x[r + 1]
                if j > 0:
                    v -= st[2, r] * x[r - nk]
                if j < nj - 1:
                    v -= st[2, r + nk] * x[r + nk]
                if i > 0:
                    v -= st[1, r] * x[r - si]
                if i < ni - 1:
                    v -= st[1, r + si] * x[r + si]
                y[r] = v
                t += v * x[r]
    return t


@njit(cache=True)
def _st_gs_forward_zero_restrict(st, ni, nj, nk, agg, b, x, rc):
    """One forward (lexicographic) Gauss-Seidel sweep from x = 0, x = (D − L)⁻¹ b, fused with
    the restriction of its residual, rc = Pᵀ (b − A x) (P piecewise constant on ``agg``).

    From zero only the already-updated lower neighbours enter, so x need not be zeroed.  After
    the sweep row m's residual is exactly its upper neighbours' part, Σ_{n>m} c_mn x_n, so each
    new x_n is scattered to its lower neighbours' aggregates at once: no second pass over the
    matrix (the matrix is symmetric: c_mn is stored at n).  The neighbour along k (the one just
    updated) is added last: the sweep is a dependency chain and that shortens it."""
    rc[:] = 0.0
    si = nj * nk
    for i in range(ni):
        for j in range(nj):
            r0 = (i * nj + j) * nk
            for k in range(nk):
                r = r0 + k
                v = b[r]
                if i > 0:
                    v += st[1, r] * x[r - si]
                if j > 0:
                    v += st[2, r] * x[r - nk]
                if k > 0:
                    v += st[3, r] * x[r - 1]
                xr = v * st[4, r]
                x[r] = xr
                if i > 0:
                    rc[agg[r - si]] += st[1, r] * xr
                if j > 0:
                    rc[agg[r - nk]] += st[2, r] * xr
                if k > 0:
                    rc[agg[r - 1]] += st[3, r] * xr


@njit(cache=True)
def _st_gs_backward(st, ni, nj, nk, b, x):
    """One backward Gauss-Seidel sweep in place: x = (D − U)⁻¹ (b + L x); the adjoint of the
    forward sweep, so that pre- and post-smoothing together keep the V-cycle symmetric.  The
    just-updated k+1 neighbour is added last (shorter dependency chain: 1.6 → 1.0 ms on the
    thesis grid)."""
    si = nj * nk
    for i in range(ni - 1, -1, -1):
        for j in range(nj - 1, -1, -1):
            r0 = (i * nj + j) * nk
            for k in range(nk - 1, -1, -1):
                r = r0 + k
                v = b[r]
                if i > 0:
                    v += st[1, r] * x[r - si]
                if i < ni - 1:
                    v += st[1, r + si] * x[r + si]
                if j > 0:
                    v += st[2, r] * x[r - nk]
                if j < nj - 1:
                    v += st[2, r + nk] * x[r + nk]
                if k > 0:
                    v += st[3, r] * x[r - 1]
                if k < nk - 1:
                    v += st[3, r + 1] * x[r + 1]
                x[r] = v * st[4, r]


@njit(cache=True)
def _csr_gs_forward_zero_restrict(lptr, lind, ldata, dinv, agg, b, x, rc):
    """CSR forward Gauss-Seidel sweep from x = 0 fused with rc = Pᵀ (b − A x), as
    ``_st_gs_forward_zero_restrict`` (symmetric A: the lower entries of row i are the upper
    ones of the rows they name).  ``lptr``, ``lind``, ``ldata``: the strict lower triangle of A
    (the only entries the sweep reads: the full rows, tested j < i entry by entry, cost twice
    as much on the coarse levels' 8-11 entries a row)."""
    rc[:] = 0.0
    for i in range(lptr.size - 1):
        v = b[i]
        for p in range(lptr[i], lptr[i + 1]):
            v -= ldata[p] * x[lind[p]]
        xi = v * dinv[i]
        x[i] = xi
        for p in range(lptr[i], lptr[i + 1]):
            rc[agg[lind[p]]] -= ldata[p] * xi


@njit(cache=True)
def _csr_gs_backward(optr, oind, odata, dinv, b, x):
    """CSR backward Gauss-Seidel sweep in place (the row read backwards: the nearest, just
    updated, column comes last).  ``optr``, ``oind``, ``odata``: A without its diagonal (no
    per-entry test for it)."""
    for i in range(optr.size - 2, -1, -1):
        v = b[i]
        for p in range(optr[i + 1] - 1, optr[i] - 1, -1):
            v -= odata[p] * x[oind[p]]
        x[i] = v * dinv[i]


@njit(cache=True)
def _prolong_add(agg, xc, x):
    """x += P xc."""
    for i in range(x.size):
        x[i] += xc[agg[i]]


@njit(cache=True)
def _dense_matvec(Ainv, b, x):
    """x = Ainv b (the coarsest level's explicit inverse: a few hundred unknowns)."""
    n = b.size
    for i in range(n):
        v = 0.0
        for j in range(n):
            v += Ainv[i, j] * b[j]
        x[i] = v


@njit(cache=True)
def _spd_inverse(A):
    """Inverse of a symmetric positive definite matrix by Gauss-Jordan elimination without
    pivoting (safe for SPD: every pivot is a Schur complement's diagonal, positive)."""
    n = A.shape[0]
    M = A.copy()
    X = np.eye(n)
    for k in range(n):
        piv = 1.0 / M[k, k]
        for j in range(n):
            M[k, j] *= piv
            X[k, j] *= piv
        for i in range(n):
            f = M[i, k]
            if i != k and f != 0.0:
                for j in range(n):
                    M[i, j] -= f * M[k, j]
                    X[i, j] -= f * X[k, j]
    return X


@njit(cache=True)
def _cg_update(x, r, d, q, alpha):
    """x += α d, r −= α q; returns r·r."""
    t = 0.0
    for i in range(x.size):
        x[i] += alpha * d[i]
        r[i] -= alpha * q[i]
        t += r[i] * r[i]
    return t


@njit(cache=True)
def _cg_direction(d, z, beta):
    """d = z + β d."""
    for i in range(d.size):
        d[i] = z[i] + beta * d[i]


@njit(cache=True)
def _dot(a, b):
    t = 0.0
    for i in range(a.size):
        t += a[i] * b[i]
    return t


def stencil_from_csr(A: sp.csr_matrix, shape) -> np.ndarray:
    """(5, n) stencil form (diagonal, couplings to i-1, j-1, k-1, 1/diagonal) of a 7-point
    matrix on a structured grid in C order; the couplings are −A[r, r − offset]."""
    ni, nj, nk = shape
    n = ni * nj * nk
    st = np.zeros((5, n))
    st[0] = A.diagonal()
    for row, off in ((1, nj * nk), (2, nk), (3, 1)):
        if off < n:
            st[row, off:] = -A.diagonal(-off)
    st[2].reshape(shape)[:, 0, :] = 0.0      # the flat diagonals run across grid lines
    st[3].reshape(shape)[:, :, 0] = 0.0
    st[4] = 1.0 / st[0]
    return st


class AMGPreconditioner:
    """Aggregation V-cycle: strength-based aggregates, piecewise-constant prolongation,
    Galerkin coarse operators, one forward Gauss-Seidel sweep before and one backward sweep
    after the coarse correction, dense explicit inverse on the coarsest level.

    The cycle is symmetric (the backward sweep is the forward one's adjoint, R = Pᵀ, exact
    coarsest solve), so it is a valid CG preconditioner.  Symmetric Gauss-Seidel was measured
    against the earlier damped Jacobi on the thesis-grid systems: 15 + 19 CG iterations against
    17 + 26 for the two correctors at the same cost per sweep.  ``shape`` (a structured 7-point
    matrix): the finest level runs the stencil kernels.  ``theta``: strength threshold on the
    finest level; coarser levels use ``theta_coarse`` (the aggregates there are already lines,
    θ = 0.2 stalls at a few thousand unknowns: 5363 → 3570).  Nothing is allocated per cycle
    except by ``__call__`` (use ``apply``)."""

    def __init__(self, A: sp.csr_matrix, shape=None, coarse_size: int = 400, theta: float = 0.2,
                 theta_coarse: float = 0.1):
        A = sp.csr_matrix(A)
        A.sum_duplicates()
        A.sort_indices()
        self.shape = tuple(int(s) for s in shape) if shape is not None else None
        self.levels = []      # (A csr, agg, dinv) per level, for the reference cycle and stats
        self._lv = []         # kernel arguments per level
        theta_l = theta
        while A.shape[0] > coarse_size:
            agg, nagg = _aggregate(A.indptr.astype(np.int64), A.indices.astype(np.int64),
                                   A.data, theta_l)
            if nagg > 0.8 * A.shape[0]:        # aggregation stalled: stop coarsening
                break
            n = A.shape[0]
            P = sp.csr_matrix((np.ones(n), (np.arange(n), agg)), shape=(n, nagg))
            dinv = 1.0 / A.diagonal()
            self.levels.append((A, agg, dinv))
            b, x = np.zeros(n), np.zeros(n)
            if not self._lv and self.shape is not None:
                self._lv.append(("st", stencil_from_csr(A, self.shape), agg, b, x))
            else:
                # the sweeps' operands: A without its diagonal (backward) and its strict lower
                # triangle (forward), uint32 indices
                Off = (A - sp.diags(A.diagonal())).tocsr()
                Off.eliminate_zeros()
                Off.sort_indices()
                Lo = sp.tril(A, -1, format="csr")
                Lo.sort_indices()
                self._lv.append(("csr", (Off.indptr.astype(np.uint32), Off.indices.astype(np.uint32),
                                         Off.data.copy(), dinv, Lo.indptr.astype(np.uint32),
                                         Lo.indices.astype(np.uint32), Lo.data.copy()),
                                 agg, b, x))
            A = (P.T @ A @ P).tocsr()
            A.sort_indices()
            theta_l = theta_coarse
        self.coarse_A = A
        # coarsest level: explicit inverse (SPD; a dense product costs nc² ≈ 0.2 M flops), by
        # a serial kernel: numpy's inv and scipy's Cholesky took 80-160 ms for 138 unknowns
        # inside the setup on the busy machine (threaded OpenBLAS waking up; 0.5 ms alone)
        self.coarse_inv = _spd_inverse(A.toarray())
        self._bc = np.zeros(A.shape[0])
        self._xc = np.zeros(A.shape[0])
        self.n = self.levels[0][0].shape[0] if self.levels else A.shape[0]

    def complexity(self) -> float:
        """Operator complexity Σ nnz / nnz(finest)."""
        nnz = [lv[0].nnz for lv in self.levels] + [self.coarse_A.nnz]
        return sum(nnz) / nnz[0]

    def apply(self, r: np.ndarray, z: np.ndarray) -> np.ndarray:
        """z = M r (no allocation: every level's vectors are kept)."""
        L = len(self._lv)
        if L == 0:
            _dense_matvec(self.coarse_inv, r, z)
            return z
        for lev in range(L):
            kind, m, agg, b, x = self._lv[lev]
            if lev == 0:
                b, x = r, z
            rc = self._lv[lev + 1][3] if lev + 1 < L else self._bc
            if kind == "st":
                ni, nj, nk = self.shape
                _st_gs_forward_zero_restrict(m, ni, nj, nk, agg, b, x, rc)
            else:
                _csr_gs_forward_zero_restrict(m[4], m[5], m[6], m[3], agg, b, x, rc)
        _dense_matvec(self.coarse_inv, self._bc, self._xc)
        xc = self._xc
        for lev in range(L - 1, -1, -1):
            kind, m, agg, b, x = self._lv[lev]
            if lev == 0:
                b, x = r, z
            _prolong_add(agg, xc, x)
            if kind == "st":
                ni, nj, nk = self.shape
                _st_gs_backward(m, ni, nj, nk, b, x)
            else:
                _csr_gs_backward(m[0], m[1], m[2], m[3], b, x)
            xc = x
        return z

    def __call__(self, b):
        return self.apply(np.ascontiguousarray(b, dtype=float), np.empty(self.n))

    def reference(self, b: np.ndarray) -> np.ndarray:
        """The same cycle with scipy/numpy operations (tests compare it with ``apply``)."""
        return self._reference(0, np.asarray(b, dtype=float))

    def _reference(self, lev, b):
        if lev == len(self.levels):
            return self.coarse_inv @ b
        A = self.levels[lev][0]
        agg = self.levels[lev][1]
        Dl = sp.tril(A, 0, format="csr")
        Du = sp.triu(A, 0, format="csr")
        x = spla.spsolve_triangular(Dl, b, lower=True)                  # forward GS from 0
        rc = np.bincount(agg, b - A @ x, minlength=int(agg.max()) + 1)
        x = x + self._reference(lev + 1, rc)[agg]
        Lo = sp.tril(A, -1, format="csr")
        return spla.spsolve_triangular(Du, b - Lo @ x, lower=False)     # backward GS


# The LU is kept for grids up to this size: the quasi-2-D plate grids (thesis2d 4450 cells) and
# the tiny test grids stay on it.  Above, the AMG-PCG is faster since its numba V-cycle: a
# coarse fin run (10,164 cells, 80 moving steps) took 24.2 s on the LU and 3.8 s on AMG-PCG,
# mean X_T equal to 1e-4 relative (40,000 before that V-cycle).
DIRECT_MAX_CELLS = 5000


class PressureSolver:
    """Fixed-pattern 7-point pressure matrix + AMG-preconditioned CG.

    ``p_dirichlet``: the domain sides (``SIDES`` order) where p is prescribed (ghost value);
    if none, the singular Neumann problem is made definite by pinning cell 0.
    """

    def __init__(self, shape, p_dirichlet, method: str = "auto", direct_max: int = DIRECT_MAX_CELLS):
        self.shape = tuple(shape)
        self.n = int(np.prod(shape))
        # small grids: a sparse LU per assembly is cheaper than any iteration; larger ones:
        # AMG-preconditioned CG (LU fill-in grows like n^(4/3) in 3-D, and a moving grid
        # refactors every step)
        self.direct = method == "direct" or (method == "auto" and self.n <= direct_max)
        self.lu = None
        indptr, indices, self.slot = _pattern(self.shape)
        self.data = np.zeros(indices.size)
        self.A = sp.csr_matrix((self.data, indices, indptr), shape=(self.n, self.n))
        self.A.data = self.data      # share the buffer (scipy may have copied)
        self.st = np.zeros((4, self.n))   # the same matrix in stencil form (CG's products)
        self.pdir = np.array([bool(p_dirichlet[s]) for s in SIDES], dtype=np.bool_)
        self.diag_extra = np.zeros(self.n)
        if not self.pdir.any():
            self._pin = True
        else:
            self._pin = False
        self.M = None
        self.last_iterations = 0
        self.last_residual = 0.0
        # hierarchy reuse on moving grids (``needs_rebuild``): CG's mean log residual reduction
        # per iteration, per tolerance, measured right after the last rebuild, and whether a
        # later solve fell below it by more than ``refresh_factor``
        self.refresh_factor = 1.25
        self._rate_ref: dict = {}
        self._degraded = False
        self.rebuilds = 0
        self._r = np.empty(self.n)
        self._z = np.empty(self.n)
        self._q = np.empty(self.n)
        self._d = np.empty(self.n)

    def assemble(self, ci, cj, ck):
        self.diag_extra[:] = 0.0
        if self._pin:
            # pin p at cell 0 to 0 by a ghost-Dirichlet-like term of the cell's own size
            self.diag_extra[0] = ci[1, 0, 0] + cj[0, 1 if cj.shape[1] > 1 else 0, 0] + ck[0, 0, 1]
        _assemble(ci, cj, ck, self.pdir, self.slot, self.data, self.diag_extra, self.st)
        if self.direct:
            self.lu = spla.splu(self.A.tocsc(), permc_spec="MMD_AT_PLUS_A",
                                options={"SymmetricMode": True})
        elif self.M is None:
            self.rebuild()

    def rebuild(self):
        self.M = AMGPreconditioner(self.A, shape=self.shape)
        self._rate_ref = {}
        self._degraded = False
        self.rebuilds += 1

    def needs_rebuild(self) -> bool:
        """Whether a caller that may reuse the hierarchy (a moving grid) should rebuild it now:
        there is none, or a solve since the last rebuild needed more than ``refresh_factor``
        times the iterations per decade of residual that the same tolerance needed right after
        it.  Reusing an older hierarchy is always safe for CG (it is a fixed SPD operator);
        it only costs iterations as the matrix drifts away from the one it was built from.
        Measured on the thesis fin grid: 12 steps rebuilt every step and reused gave the same
        iterations (64 ... 46), 1.32 against 0.98 s per step (docs/notes/cfd.md)."""
        return self.M is None or self._degraded

    def solve(self, b: np.ndarray, x: np.ndarray, rtol: float = 1e-8, atol: float = 0.0,
              maxiter: int = 500) -> np.ndarray:
        """Preconditioned CG from the initial guess x (updated in place, flattened view).

        Stops when ‖b − A x‖₂ ≤ max(rtol ‖b‖₂, atol).  No allocation per iteration: the
        products run on the stencil form, the vector updates are fused kernels."""
        if self.direct:
            x[:] = self.lu.solve(b)
            self.last_iterations = 1
            nb = np.linalg.norm(b)
            self.last_residual = float(np.linalg.norm(b - self.A @ x) / nb) if nb > 0 else 0.0
            return x
        M = self.M
        st = self.st
        ni, nj, nk = self.shape
        r, q, d, z = self._r, self._q, self._d, self._z
        b = np.ascontiguousarray(b, dtype=float)
        _st_matvec_dot(st, ni, nj, nk, x, q)
        np.subtract(b, q, out=r)
        bnorm = np.sqrt(_dot(b, b))
        target = max(rtol * bnorm, atol)
        it = 0
        res = res0 = np.sqrt(_dot(r, r))
        if res > target:
            M.apply(r, z)
            d[:] = z
            rz = _dot(r, z)
        while res > target and it < maxiter:
            alpha = rz / _st_matvec_dot(st, ni, nj, nk, d, q)
            res = np.sqrt(_cg_update(x, r, d, q, alpha))
            it += 1
            if res <= target:
                break
            M.apply(r, z)
            rz_new = _dot(r, z)
            _cg_direction(d, z, rz_new / rz)
            rz = rz_new
        self.last_iterations = it
        self.last_residual = res / bnorm if bnorm > 0 else 0.0
        if it > 0 and res > 0.0 and res0 > 0.0:
            rate = np.log(res0 / res) / it          # log residual reduction per iteration
            ref = self._rate_ref.setdefault(rtol, rate)
            if rate * self.refresh_factor < ref:
                self._degraded = True
        return x
