"""Discrete finite-volume operators on the curvilinear grid (thesis Eqs. 2.8–2.17, FV form).

Each operator has a plain-numpy reference (``*_np``) and a numba kernel (``*_nb``) writing into a
preallocated output, tested equal on random inputs.  Cell fields carry one ghost layer
(shape (ni+2, nj+2, nk+2)); vector fields are (3, ni+2, nj+2, nk+2).  Face conventions are those
of :mod:`cfd.metrics`.

* face flux   U_f = ½(u_L + u_R) · S_f                       (continuity, Eq. 2.7)
* divergence  (1/V) Σ_f ±U_f
* gradient    Gauss, linear interpolation: (1/V) Σ_f ±φ_f S_f  (pressure term of Eq. 2.17)
* convection  (1/V) Σ_f ±F_f φ_f, φ_f central (second order)    (A, B, C terms, Eqs. 2.9–2.11)
* laplacian   (1/V) Σ_f ±(J g^{d1} φ_ξ + J g^{d2} φ_η + J g^{d3} φ_ζ)_f — the full metric
              tensor (Eq. 2.19) including the cross terms of Eq. 2.17; the f^i terms of
              Eqs. 2.13–2.15 are implied by the divergence (conservative) form.
On a smoothly mapped grid all are second order.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange


# ----------------------------------------------------------------------------- numpy references
def _lr(d, ni, nj, nk):
    if d == 0:
        return ((slice(0, ni + 1), slice(1, nj + 1), slice(1, nk + 1)),
                (slice(1, ni + 2), slice(1, nj + 1), slice(1, nk + 1)))
    if d == 1:
        return ((slice(1, ni + 1), slice(0, nj + 1), slice(1, nk + 1)),
                (slice(1, ni + 1), slice(1, nj + 2), slice(1, nk + 1)))
    return ((slice(1, ni + 1), slice(1, nj + 1), slice(0, nk + 1)),
            (slice(1, ni + 1), slice(1, nj + 1), slice(1, nk + 2)))


def _shape(phi):
    return phi.shape[-3] - 2, phi.shape[-2] - 2, phi.shape[-1] - 2


def face_flux_np(u, S):
    ni, nj, nk = _shape(u)
    out = []
    for d in range(3):
        L, R = _lr(d, ni, nj, nk)
        uf = 0.5 * (u[(slice(None),) + L] + u[(slice(None),) + R])
        out.append(np.einsum("c...,...c->...", uf, S[d]))
    return tuple(out)


def face_sum_np(Fi, Fj, Fk):
    """Σ over the outward faces of each interior cell."""
    return (Fi[1:] - Fi[:-1]) + (Fj[:, 1:] - Fj[:, :-1]) + (Fk[:, :, 1:] - Fk[:, :, :-1])


def divergence_np(F, V):
    return face_sum_np(*F) / V[1:-1, 1:-1, 1:-1]


def gradient_np(phi, S, V):
    ni, nj, nk = _shape(phi)
    out = np.zeros((3, ni, nj, nk))
    for d in range(3):
        L, R = _lr(d, ni, nj, nk)
        pf = 0.5 * (phi[L] + phi[R])
        for c in range(3):
            f = pf * S[d][..., c]
            out[c] += face_sum_np(*(f if m == d else np.zeros(_fshape(m, ni, nj, nk))
                                    for m in range(3)))
    return out / V[1:-1, 1:-1, 1:-1]


def _fshape(m, ni, nj, nk):
    return ((ni + 1, nj, nk), (ni, nj + 1, nk), (ni, nj, nk + 1))[m]


def convection_np(F, phi, V):
    ni, nj, nk = _shape(phi)
    fl = []
    for d in range(3):
        L, R = _lr(d, ni, nj, nk)
        fl.append(F[d] * 0.5 * (phi[L] + phi[R]))
    return face_sum_np(*fl) / V[1:-1, 1:-1, 1:-1]


def _tangential_np(phi, d, m, ni, nj, nk):
    """½ Σ over the two cells of a d-face of the central difference along xi_m (per index)."""
    L, R = _lr(d, ni, nj, nk)

    def shift(sl, s):
        sl = list(sl)
        a = sl[m]
        sl[m] = slice(a.start + s, a.stop + s)
        return tuple(sl)

    return 0.25 * (phi[shift(L, 1)] - phi[shift(L, -1)] + phi[shift(R, 1)] - phi[shift(R, -1)])


def diffusive_flux_np(phi, g, cross_only=False):
    ni, nj, nk = _shape(phi)
    fl = []
    for d in range(3):
        L, R = _lr(d, ni, nj, nk)
        f = np.zeros(_fshape(d, ni, nj, nk)) if cross_only else g[d][..., d] * (phi[R] - phi[L])
        for m in range(3):
            if m != d:
                f = f + g[d][..., m] * _tangential_np(phi, d, m, ni, nj, nk)
        fl.append(f)
    return tuple(fl)


def laplacian_np(phi, g, V, cross_only=False):
    return face_sum_np(*diffusive_flux_np(phi, g, cross_only)) / V[1:-1, 1:-1, 1:-1]


# ----------------------------------------------------------------------------- numba kernels
@njit(cache=True, parallel=True)
def face_flux_nb(u, Si, Sj, Sk, Fi, Fj, Fk):
    ni, nj, nk = u.shape[1] - 2, u.shape[2] - 2, u.shape[3] - 2
    for i in prange(ni + 1):
        for j in range(nj + 1):
            for k in range(nk + 1):
                if j < nj and k < nk:
                    s = 0.0
                    for c in range(3):
                        s += 0.5 * (u[c, i, j + 1, k + 1] + u[c, i + 1, j + 1, k + 1]) * Si[i, j, k, c]
                    Fi[i, j, k] = s
                if i < ni and k < nk:
                    s = 0.0
                    for c in range(3):
                        s += 0.5 * (u[c, i + 1, j, k + 1] + u[c, i + 1, j + 1, k + 1]) * Sj[i, j, k, c]
                    Fj[i, j, k] = s
                if i < ni and j < nj:
                    s = 0.0
                    for c in range(3):
                        s += 0.5 * (u[c, i + 1, j + 1, k] + u[c, i + 1, j + 1, k + 1]) * Sk[i, j, k, c]
                    Fk[i, j, k] = s


@njit(cache=True, parallel=True)
def divergence_nb(Fi, Fj, Fk, V, out):
    ni, nj, nk = out.shape
    for i in prange(ni):
        for j in range(nj):
            for k in range(nk):
                out[i, j, k] = ((Fi[i + 1, j, k] - Fi[i, j, k]) + (Fj[i, j + 1, k] - Fj[i, j, k])
                                + (Fk[i, j, k + 1] - Fk[i, j, k])) / V[i + 1, j + 1, k + 1]


@njit(cache=True, inline="always")
def linear_face_values(phi, I, J, K):
    """The six face values ½ (φ_P + φ_N) of extended cell (I, J, K): w, e, s, n, b, t."""
    p = phi[I, J, K]
    return (0.5 * (p + phi[I - 1, J, K]), 0.5 * (p + phi[I + 1, J, K]),
            0.5 * (p + phi[I, J - 1, K]), 0.5 * (p + phi[I, J + 1, K]),
            0.5 * (p + phi[I, J, K - 1]), 0.5 * (p + phi[I, J, K + 1]))


@njit(cache=True, inline="always")
def gauss_gradient_cell(fw, fe, fs, fn, fb, ft, Si, Sj, Sk, V, i, j, k, out):
    """out[:, i, j, k] = (1/V) Σ_f ±φ_f S_f of interior cell (i, j, k) from its six face values
    (w, e, s, n, b, t): the one Gauss-gradient stencil of ``gradient_nb`` and of the solver's
    wall-aware ``cfd.kernels.gradient_walls``."""
    vol = V[i + 1, j + 1, k + 1]
    for c in range(3):
        out[c, i, j, k] = ((fe * Si[i + 1, j, k, c] - fw * Si[i, j, k, c])
                           + (fn * Sj[i, j + 1, k, c] - fs * Sj[i, j, k, c])
                           + (ft * Sk[i, j, k + 1, c] - fb * Sk[i, j, k, c])) / vol


@njit(cache=True, parallel=True)
def gradient_nb(phi, Si, Sj, Sk, V, out):
    ni, nj, nk = phi.shape[0] - 2, phi.shape[1] - 2, phi.shape[2] - 2
    for ii in prange(ni):
        i = np.int64(ii)
        for j in range(nj):
            for k in range(nk):
                fw, fe, fs, fn, fb, ft = linear_face_values(phi, i + 1, j + 1, k + 1)
                gauss_gradient_cell(fw, fe, fs, fn, fb, ft, Si, Sj, Sk, V, i, j, k, out)


@njit(cache=True, parallel=True)
def convection_nb(Fi, Fj, Fk, phi, V, out):
    ni, nj, nk = out.shape
    for i in prange(ni):
        for j in range(nj):
            for k in range(nk):
                I, J, K = i + 1, j + 1, k + 1
                p = phi[I, J, K]
                out[i, j, k] = ((Fi[i + 1, j, k] * 0.5 * (p + phi[I + 1, J, K])
                                 - Fi[i, j, k] * 0.5 * (p + phi[I - 1, J, K]))
                                + (Fj[i, j + 1, k] * 0.5 * (p + phi[I, J + 1, K])
                                   - Fj[i, j, k] * 0.5 * (p + phi[I, J - 1, K]))
                                + (Fk[i, j, k + 1] * 0.5 * (p + phi[I, J, K + 1])
                                   - Fk[i, j, k] * 0.5 * (p + phi[I, J, K - 1]))) / V[I, J, K]


@njit(cache=True, inline="always")
def _dflux(phi, g, d, I, J, K, i, j, k, cross_only):
    """Diffusive flux through the d-face whose low-side extended cell is (I, J, K)."""
    if d == 0:
        I2, J2, K2 = I + 1, J, K
    elif d == 1:
        I2, J2, K2 = I, J + 1, K
    else:
        I2, J2, K2 = I, J, K + 1
    f = 0.0 if cross_only else g[i, j, k, d] * (phi[I2, J2, K2] - phi[I, J, K])
    if d != 0:
        f += g[i, j, k, 0] * 0.25 * (phi[I + 1, J, K] - phi[I - 1, J, K]
                                     + phi[I2 + 1, J2, K2] - phi[I2 - 1, J2, K2])
    if d != 1:
        f += g[i, j, k, 1] * 0.25 * (phi[I, J + 1, K] - phi[I, J - 1, K]
                                     + phi[I2, J2 + 1, K2] - phi[I2, J2 - 1, K2])
    if d != 2:
        f += g[i, j, k, 2] * 0.25 * (phi[I, J, K + 1] - phi[I, J, K - 1]
                                     + phi[I2, J2, K2 + 1] - phi[I2, J2, K2 - 1])
    return f


@njit(cache=True, parallel=True)
def diffusive_flux_nb(phi, gi, gj, gk, Di, Dj, Dk, cross_only):
    """Each direction's faces in their own k-innermost loop (contiguous stores, no per-face
    test of which arrays exist): 17.7 → 2.4 ms on the thesis grid, one thread, bit-identical."""
    ni, nj, nk = phi.shape[0] - 2, phi.shape[1] - 2, phi.shape[2] - 2
    for ii in prange(ni + 1):
        i = np.int64(ii)                 # parfor indices may be unsigned: keep int arithmetic
        for j in range(nj):
            for k in range(nk):
                Di[i, j, k] = _dflux(phi, gi, 0, i, j + 1, k + 1, i, j, k, cross_only)
        if i < ni:
            for j in range(nj + 1):
                for k in range(nk):
                    Dj[i, j, k] = _dflux(phi, gj, 1, i + 1, j, k + 1, i, j, k, cross_only)
            for j in range(nj):
                for k in range(nk + 1):
                    Dk[i, j, k] = _dflux(phi, gk, 2, i + 1, j + 1, k, i, j, k, cross_only)


def laplacian_nb(phi, g, V, out, work, cross_only=False):
    """Laplacian into ``out``; ``work`` = three preallocated face arrays."""
    diffusive_flux_nb(phi, g[0], g[1], g[2], work[0], work[1], work[2], cross_only)
    divergence_nb(work[0], work[1], work[2], V, out)
    return out


def face_work(shape):
    """Preallocated (i, j, k) face arrays for an (ni, nj, nk) interior."""
    ni, nj, nk = shape
    return (np.zeros((ni + 1, nj, nk)), np.zeros((ni, nj + 1, nk)), np.zeros((ni, nj, nk + 1)))
