"""Numba kernels of the PISO step of :mod:`cfd.solver` (thesis §2.3.4, Eqs. 2.8–2.17 in FV form).

One kernel per piece of the step, each writing into preallocated arrays: ghost cells, the Gauss
gradient with wall faces, the momentum assembly (implicit upwind convection, orthogonal
diffusion J g^dd, Euler/BDF2 time term, boundary conditions folded in), red–black Gauss–Seidel,
HbyA and rA = V/ā_P, the pressure-equation face coefficients c_f = rA_f J g^dd, the flux fixes on
walls and boundaries, the flux and velocity corrections, the explicit non-orthogonal part of the
face pressure flux (Eq. 2.17's cross terms) and the linear-upwind deferred correction.  The
:class:`cfd.solver.Solver` calls them in the order of its module docstring.

Each kernel has a plain-numpy reference (no numba) written from the same equation:
``NAME_np`` beside it here, except the momentum assembly's, the wall-aware gradient's and the
deferred correction's, which live in the tests that hold the kernels to them;
``KERNEL_REFERENCES`` in tests/test_architecture.py names every pair and the test comparing
them.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from .operators import gauss_gradient_cell, linear_face_values


@njit(cache=True)
def fill_ghosts(u, kind, val):
    """Ghost cells of a vector field: Dirichlet ghost = 2 value − interior, else = interior.

    kind/val: (6 sides, ncomp).  Sides are filled in x, y, z order over the full extended
    range, so edge and corner ghosts get values too (used by tangential derivatives)."""
    nc = u.shape[0]
    ni, nj, nk = u.shape[1] - 2, u.shape[2] - 2, u.shape[3] - 2
    for c in range(nc):
        for j in range(nj + 2):
            for k in range(nk + 2):
                u[c, 0, j, k] = 2 * val[0, c] - u[c, 1, j, k] if kind[0, c] else u[c, 1, j, k]
                u[c, ni + 1, j, k] = (2 * val[1, c] - u[c, ni, j, k] if kind[1, c]
                                      else u[c, ni, j, k])
        for i in range(ni + 2):
            for k in range(nk + 2):
                u[c, i, 0, k] = 2 * val[2, c] - u[c, i, 1, k] if kind[2, c] else u[c, i, 1, k]
                u[c, i, nj + 1, k] = (2 * val[3, c] - u[c, i, nj, k] if kind[3, c]
                                      else u[c, i, nj, k])
        for i in range(ni + 2):
            for j in range(nj + 2):
                u[c, i, j, 0] = 2 * val[4, c] - u[c, i, j, 1] if kind[4, c] else u[c, i, j, 1]
                u[c, i, j, nk + 1] = (2 * val[5, c] - u[c, i, j, nk] if kind[5, c]
                                      else u[c, i, j, nk])


def fill_ghosts_np(u, kind, val):
    """Plain-numpy reference of :func:`fill_ghosts` (returns a new array): on each side s,
    ghost = 2 val[s] − interior where ``kind[s]`` (Dirichlet: the face mean is the value), else
    ghost = interior (zero gradient); the x sides first over the whole extended (j, k) planes,
    then y, then z, so edge and corner ghosts take the values the earlier sides wrote."""
    u = np.array(u, dtype=float)
    for axis in range(3):
        n = u.shape[axis + 1]
        for side, (ghost, inner) in enumerate(((0, 1), (n - 1, n - 2))):
            g = [slice(None)] * 4
            c = [slice(None)] * 4
            g[axis + 1], c[axis + 1] = slice(ghost, ghost + 1), slice(inner, inner + 1)
            s = 2 * axis + side
            interior = u[tuple(c)]
            dirichlet = kind[s][:, None, None, None]
            u[tuple(g)] = np.where(dirichlet, 2 * val[s][:, None, None, None] - interior, interior)
    return u


@njit(cache=True, parallel=True)
def gradient_walls(phi, Si, Sj, Sk, V, wi, wj, wk, solid, wall_mode, wall_value, out):
    """Gauss gradient with wall faces in every direction (a thick body's box as well as the
    plate): on a wall face (wi, wj, wk) the face value is the cell's own value (wall_mode 0:
    zero normal gradient, pressure) or the no-slip value (wall_mode 1: ``wall_value[i, j, k]``
    on k-faces, the moving plate/fin; 0 on i- and j-faces, the fixed body).  Solid cells get a
    zero gradient: they are not part of the flow (their momentum rows are identities)."""
    ni, nj, nk = phi.shape[0] - 2, phi.shape[1] - 2, phi.shape[2] - 2
    for ii in prange(ni):
        i = np.int64(ii)   # parfor index may be unsigned
        for j in range(nj):
            for k in range(nk):
                if solid[i, j, k]:
                    for c in range(3):
                        out[c, i, j, k] = 0.0
                    continue
                p = phi[i + 1, j + 1, k + 1]
                fw, fe, fs, fn, fb, ft = linear_face_values(phi, i + 1, j + 1, k + 1)
                if wi[i, j, k]:
                    fw = p if wall_mode == 0 else 0.0
                if wi[i + 1, j, k]:
                    fe = p if wall_mode == 0 else 0.0
                if wj[i, j, k]:
                    fs = p if wall_mode == 0 else 0.0
                if wj[i, j + 1, k]:
                    fn = p if wall_mode == 0 else 0.0
                if wk[i, j, k]:
                    fb = p if wall_mode == 0 else wall_value[i, j, k]
                if wk[i, j, k + 1]:
                    ft = p if wall_mode == 0 else wall_value[i, j, k + 1]
                gauss_gradient_cell(fw, fe, fs, fn, fb, ft, Si, Sj, Sk, V, i, j, k, out)


@njit(cache=True, inline="always")
def _face(f, i, j, k, ni, nj, nk, Fi, Fj, Fk, gi, gj, gk, wi, wj, blocked):
    """Outward flux, orthogonal metric J g^dd, domain side (-1: none) and wall flag (the
    i- and j-walls of a thick body, the blocked k-faces of the plate/fin and the body)."""
    if f == 0:
        return -Fi[i, j, k], gi[i, j, k, 0], 0 if i == 0 else -1, wi[i, j, k]
    if f == 1:
        return Fi[i + 1, j, k], gi[i + 1, j, k, 0], 1 if i == ni - 1 else -1, wi[i + 1, j, k]
    if f == 2:
        return -Fj[i, j, k], gj[i, j, k, 1], 2 if j == 0 else -1, wj[i, j, k]
    if f == 3:
        return Fj[i, j + 1, k], gj[i, j + 1, k, 1], 3 if j == nj - 1 else -1, wj[i, j + 1, k]
    if f == 4:
        return -Fk[i, j, k], gk[i, j, k, 2], 4 if k == 0 else -1, blocked[i, j, k]
    return Fk[i, j, k + 1], gk[i, j, k + 1, 2], 5 if k == nk - 1 else -1, blocked[i, j, k + 1]


def assemble_momentum(Fi, Fj, Fk, gi, gj, gk, V, Vold_dt, dt, nu, u, uold, kind, val, blocked,
                      uwall, src, aP, anb, b, wi=None, wj=None, solid=None):
    """:func:`_assemble_momentum`; ``uwall`` a 3-vector (one wall velocity for every blocked
    face: the fixed plate) or per face (3, ni, nj, nk+1) (a moving fin).  ``wi``, ``wj``,
    ``solid``: the i-/j-walls and solid cells of a thick body (none by default)."""
    uwall = np.asarray(uwall, dtype=float)
    ni, nj, nk = aP.shape[1:]
    if uwall.ndim == 1:
        uwall = np.broadcast_to(uwall[:, None, None, None], (3, ni, nj, nk + 1)).copy()
    wi = np.zeros((ni + 1, nj, nk), dtype=np.bool_) if wi is None else wi
    wj = np.zeros((ni, nj + 1, nk), dtype=np.bool_) if wj is None else wj
    solid = np.zeros((ni, nj, nk), dtype=np.bool_) if solid is None else solid
    _assemble_momentum(Fi, Fj, Fk, gi, gj, gk, V, Vold_dt, dt, nu, u, uold, kind, val, wi, wj,
                       blocked, solid, uwall, src, aP, anb, b)


@njit(cache=True, parallel=True)
def _assemble_momentum(Fi, Fj, Fk, gi, gj, gk, V, Vold_dt, dt, nu, u, uold, kind, val, wi, wj,
                       blocked, solid, uwall, src, aP, anb, b):
    """Implicit-upwind convection + orthogonal diffusion + Euler time term; BCs folded in.

    uwall (3, ni, nj, nk+1): wall velocity of each blocked k-face (no-slip value); the i- and
    j-walls ``wi``, ``wj`` of a thick body are fixed (no-slip value 0).  Solid cells (inside a
    thick body) get the identity row (V/Δt) u = 0: they stay at rest and out of the flow.

    aP (3, cells) per component (boundary conditions differ by component), anb (6, cells),
    b (3, cells) = V^n/Δt u^n + src (explicit: cross diffusion, deferred correction)."""
    ni, nj, nk = aP.shape[1], aP.shape[2], aP.shape[3]
    for ii in prange(ni):
        i = np.int64(ii)   # parfor index may be unsigned
        for j in range(nj):
            for k in range(nk):
                I, J, K = i + 1, j + 1, k + 1
                vdt = V[I, J, K] / dt
                if solid[i, j, k]:
                    for c in range(3):
                        aP[c, i, j, k] = vdt
                        b[c, i, j, k] = 0.0
                    for f in range(6):
                        anb[f, i, j, k] = 0.0
                    continue
                a = vdt
                ac0 = 0.0
                ac1 = 0.0
                ac2 = 0.0
                vo = Vold_dt[i, j, k]
                b0 = vo * uold[0, i, j, k] + src[0, i, j, k]
                b1 = vo * uold[1, i, j, k] + src[1, i, j, k]
                b2 = vo * uold[2, i, j, k] + src[2, i, j, k]
                for f in range(6):
                    F, g, side, blk = _face(f, i, j, k, ni, nj, nk, Fi, Fj, Fk, gi, gj, gk,
                                            wi, wj, blocked)
                    D = nu * g
                    if blk:
                        # no slip: the face's own wall velocity (a moving fin: per k-face; the
                        # i-/j-walls of the thick body are fixed: value 0, nothing to add)
                        anb[f, i, j, k] = 0.0
                        a += 2.0 * D
                        if f >= 4:
                            kf = k if f == 4 else k + 1
                            b0 += 2.0 * D * uwall[0, i, j, kf]
                            b1 += 2.0 * D * uwall[1, i, j, kf]
                            b2 += 2.0 * D * uwall[2, i, j, kf]
                    elif side >= 0:
                        anb[f, i, j, k] = 0.0
                        for c in range(3):
                            bc = 0.0
                            acc = 0.0
                            if kind[side, c]:
                                # face value = boundary value: convection F u_b, diffusion 2D(u_b − u_P)
                                bc = (2.0 * D - F) * val[side, c]
                                acc = 2.0 * D
                            elif F > 0.0:
                                # zero gradient: convection F u_P (outflow implicit, inflow lagged)
                                acc = F
                            else:
                                bc = -(F * u[c, I, J, K])
                            # the row's b and a_P accumulate in registers, in the order of the
                            # faces (b − x is b + (−x) exactly): 10x faster than updating the
                            # arrays in place, which numba must reload and store (aliasing)
                            if c == 0:
                                b0 += bc
                                ac0 += acc
                            elif c == 1:
                                b1 += bc
                                ac1 += acc
                            else:
                                b2 += bc
                                ac2 += acc
                    else:
                        anb[f, i, j, k] = min(F, 0.0) - D
                        a += max(F, 0.0) + D
                b[0, i, j, k] = b0
                b[1, i, j, k] = b1
                b[2, i, j, k] = b2
                aP[0, i, j, k] = a + ac0
                aP[1, i, j, k] = a + ac1
                aP[2, i, j, k] = a + ac2


@njit(cache=True)
def _nb_sum(u, c, anb, i, j, k):
    I, J, K = i + 1, j + 1, k + 1
    return (anb[0, i, j, k] * u[c, I - 1, J, K] + anb[1, i, j, k] * u[c, I + 1, J, K]
            + anb[2, i, j, k] * u[c, I, J - 1, K] + anb[3, i, j, k] * u[c, I, J + 1, K]
            + anb[4, i, j, k] * u[c, I, J, K - 1] + anb[5, i, j, k] * u[c, I, J, K + 1])


def _nb_sum_np(u, anb):
    """Σ_f a_nb,f u_nb,f of every interior cell and component, the six neighbours in the
    order west, east, south, north, bottom, top (that of :func:`_nb_sum`): (3, ni, nj, nk)."""
    inner = slice(1, -1)
    neighbours = (u[:, :-2, inner, inner], u[:, 2:, inner, inner],
                  u[:, inner, :-2, inner], u[:, inner, 2:, inner],
                  u[:, inner, inner, :-2], u[:, inner, inner, 2:])
    total = anb[0] * neighbours[0]
    for f in range(1, 6):
        total = total + anb[f] * neighbours[f]
    return total


@njit(cache=True, parallel=True)
def rb_gauss_seidel(u, aP, anb, b, gradp, V, colour):
    """One colour of a red–black Gauss–Seidel sweep of a_P u + Σ a_nb u_nb = b − V ∇p."""
    ni, nj, nk = aP.shape[1], aP.shape[2], aP.shape[3]
    for ii in prange(ni):
        i = np.int64(ii)   # parfor index may be unsigned
        for j in range(nj):
            k0 = (i + j + colour) % 2
            for k in range(k0, nk, 2):
                for c in range(3):
                    r = b[c, i, j, k] - V[i + 1, j + 1, k + 1] * gradp[c, i, j, k] - _nb_sum(u, c, anb, i, j, k)
                    u[c, i + 1, j + 1, k + 1] = r / aP[c, i, j, k]


def rb_gauss_seidel_np(u, aP, anb, b, gradp, V, colour):
    """Plain-numpy reference of :func:`rb_gauss_seidel` (returns a new ``u``): the cells of
    one colour, (i + j + k + colour) even, take u_P = (b − V ∇p − Σ a_nb u_nb)/a_P from the
    current field.  A cell's six neighbours all have the other colour, so one colour is one
    Jacobi update of those cells (an array mask), and the two colours in turn are a
    Gauss–Seidel sweep of a_P u + Σ a_nb u_nb = b − V ∇p."""
    u = np.array(u, dtype=float)
    ni, nj, nk = aP.shape[1:]
    i, j, k = np.ogrid[:ni, :nj, :nk]
    mask = np.broadcast_to((i + j + k + colour) % 2 == 0, (3, ni, nj, nk))
    new = (b - V[None, 1:-1, 1:-1, 1:-1] * gradp - _nb_sum_np(u, anb)) / aP
    u[:, 1:-1, 1:-1, 1:-1][mask] = new[mask]
    return u


@njit(cache=True, parallel=True)
def momentum_residual(u, aP, anb, b, gradp, V, out):
    """b − V∇p − A u per cell and component (signed; the residual monitor takes |·|)."""
    ni, nj, nk = aP.shape[1], aP.shape[2], aP.shape[3]
    for ii in prange(ni):
        i = np.int64(ii)   # parfor index may be unsigned
        for j in range(nj):
            for k in range(nk):
                for c in range(3):
                    out[c, i, j, k] = (b[c, i, j, k] - V[i + 1, j + 1, k + 1] * gradp[c, i, j, k]
                                       - _nb_sum(u, c, anb, i, j, k)
                                       - aP[c, i, j, k] * u[c, i + 1, j + 1, k + 1])


def momentum_residual_np(u, aP, anb, b, gradp, V):
    """Plain-numpy reference of :func:`momentum_residual`: b − V ∇p − Σ a_nb u_nb − a_P u."""
    return (b - V[None, 1:-1, 1:-1, 1:-1] * gradp - _nb_sum_np(u, anb)
            - aP * u[:, 1:-1, 1:-1, 1:-1])


@njit(cache=True, parallel=True)
def compute_hbya(u, aP, anb, b, V, hbya, rA):
    """HbyA = (b − Σ a_nb u_nb − (a_P,c − ā_P) u_c)/ā_P with ā_P the component mean (as
    OpenFOAM's A()); rA = V/ā_P.  Then u = HbyA − rA ∇p solves the momentum equation."""
    ni, nj, nk = aP.shape[1], aP.shape[2], aP.shape[3]
    for ii in prange(ni):
        i = np.int64(ii)   # parfor index may be unsigned
        for j in range(nj):
            for k in range(nk):
                am = (aP[0, i, j, k] + aP[1, i, j, k] + aP[2, i, j, k]) / 3.0
                rA[i + 1, j + 1, k + 1] = V[i + 1, j + 1, k + 1] / am
                for c in range(3):
                    h = (b[c, i, j, k] - _nb_sum(u, c, anb, i, j, k)
                         - (aP[c, i, j, k] - am) * u[c, i + 1, j + 1, k + 1])
                    hbya[c, i + 1, j + 1, k + 1] = h / am


def compute_hbya_np(u, aP, anb, b, V):
    """Plain-numpy reference of :func:`compute_hbya`, interior cells only: ā_P = mean of the
    three components' a_P, HbyA_c = (b_c − Σ a_nb u_nb,c − (a_P,c − ā_P) u_c)/ā_P and
    rA = V/ā_P; returns (HbyA (3, ni, nj, nk), rA (ni, nj, nk))."""
    am = (aP[0] + aP[1] + aP[2]) / 3.0
    h = b - _nb_sum_np(u, anb) - (aP - am) * u[:, 1:-1, 1:-1, 1:-1]
    return h / am, V[1:-1, 1:-1, 1:-1] / am


@njit(cache=True, parallel=True)
def pressure_coefficients(rA, gi, gj, gk, blocked, wi, wj, wk, eps, ci, cj, ck):
    """c_f = rA_f J g^dd on every face (domain-side faces use the interior cell's rA); zero on
    the plate's blocked k-faces (fluid on both sides).  A thick body's walls ``wi``, ``wj``,
    ``wk`` (fluid on one side, a solid cell on the other) get ``eps`` times the coefficient:
    the solid cells form an island of the pressure matrix, and that weak link keeps the matrix
    definite (a pure-Neumann island would make it singular) while the pressure flux through a
    wall, eps c Δp, stays ~1e-9 of a face's (the wall fluxes are reset to zero after every
    corrector; see docs/cfd.md)."""
    ni, nj, nk = rA.shape[0] - 2, rA.shape[1] - 2, rA.shape[2] - 2
    for ii in prange(ni + 1):
        i = np.int64(ii)   # parfor index may be unsigned
        for j in range(nj + 1):
            for k in range(nk + 1):
                if j < nj and k < nk:
                    ra = (rA[max(i, 1), j + 1, k + 1] + rA[min(i + 1, ni), j + 1, k + 1]) * 0.5
                    ci[i, j, k] = ra * gi[i, j, k, 0] * (eps if wi[i, j, k] else 1.0)
                if i < ni and k < nk:
                    ra = (rA[i + 1, max(j, 1), k + 1] + rA[i + 1, min(j + 1, nj), k + 1]) * 0.5
                    cj[i, j, k] = ra * gj[i, j, k, 1] * (eps if wj[i, j, k] else 1.0)
                if i < ni and j < nj:
                    ra = (rA[i + 1, j + 1, max(k, 1)] + rA[i + 1, j + 1, min(k + 1, nk)]) * 0.5
                    ck[i, j, k] = (0.0 if blocked[i, j, k]
                                   else ra * gk[i, j, k, 2] * (eps if wk[i, j, k] else 1.0))


def pressure_coefficients_np(rA, g, blocked, walls, eps):
    """Plain-numpy reference of :func:`pressure_coefficients`: c_f = rA_f J g^dd_f on the faces
    of each direction d, rA_f the mean of the two cells' rA with the interior cell's own value
    on a domain side (an edge pad), times ``eps`` on a thick body's walls ``walls[d]``, zero on
    the blocked k-faces.  ``g`` = (gi, gj, gk); returns (ci, cj, ck)."""
    inner = rA[1:-1, 1:-1, 1:-1]
    out = []
    for d in range(3):
        padded = np.concatenate([inner.take([0], axis=d), inner, inner.take([-1], axis=d)],
                                axis=d)
        n = padded.shape[d]
        lo = padded.take(np.arange(n - 1), axis=d)
        hi = padded.take(np.arange(1, n), axis=d)
        c = (lo + hi) * 0.5 * g[d][..., d] * np.where(walls[d], eps, 1.0)
        out.append(np.where(blocked, 0.0, c) if d == 2 else c)
    return tuple(out)


@njit(cache=True, parallel=True)
def fix_boundary_flux(Fi, Fj, Fk, u, Si, Sj, Sk, kind, blocked, wall_flux, ci_, cj_, ck_):
    """Boundary faces whose normal velocity is prescribed carry the flux of the boundary value
    (u on the face = the ghost/interior mean, exact for the Dirichlet ghost); blocked faces
    carry the wall's own flux ``wall_flux`` = swept volume / Δt (zero for a fixed plate), so
    that the flux relative to the moving wall, φ − x_τ·S, is zero: a moving fin pushes fluid
    but none passes through it.  Zero-gradient normal velocity keeps the interpolated flux.
    ``ci_``, ``cj_``, ``ck_``: the faces closed by a thick body (a solid cell on at least one
    side: its walls and its inside), which carry no flux (the body is fixed)."""
    ni, nj, nk = u.shape[1] - 2, u.shape[2] - 2, u.shape[3] - 2
    for ii in prange(ni + 1):
        i = np.int64(ii)   # parfor index may be unsigned
        for j in range(nj + 1):
            for k in range(nk + 1):
                if j < nj and k < nk and ci_[i, j, k]:
                    Fi[i, j, k] = 0.0
                if i < ni and k < nk and cj_[i, j, k]:
                    Fj[i, j, k] = 0.0
                if i < ni and j < nj:
                    if blocked[i, j, k]:
                        Fk[i, j, k] = wall_flux[i, j, k]
                    elif ck_[i, j, k]:
                        Fk[i, j, k] = 0.0
    # (for Dirichlet normal components the linear interpolation with the ghost already gives
    # the boundary value; nothing else to do — kept as a hook for moving walls)


def fix_boundary_flux_np(F, blocked, wall_flux, closed):
    """Plain-numpy reference of :func:`fix_boundary_flux` (returns new face arrays): a blocked
    k-face carries the wall's own flux ``wall_flux`` (swept volume/Δt, so that φ − x_τ·S = 0
    through it), a face closed by a thick body (``closed`` = (ci_, cj_, ck_)) carries zero,
    every other face keeps its flux."""
    Fi, Fj, Fk = (np.array(f, dtype=float) for f in F)
    Fi[closed[0]] = 0.0
    Fj[closed[1]] = 0.0
    Fk = np.where(blocked, wall_flux, np.where(closed[2], 0.0, Fk))
    return Fi, Fj, Fk


@njit(cache=True, parallel=True)
def correct_flux(Fi, Fj, Fk, p, ci, cj, ck, pdir, ndir):
    """φ = φ_HbyA − c_f (p_N − p_P); on domain sides only where p is prescribed (ndir: normal
    velocity prescribed → the flux is fixed and the pressure gradient there is zero)."""
    ni, nj, nk = p.shape[0] - 2, p.shape[1] - 2, p.shape[2] - 2
    for ii in prange(ni + 1):
        i = np.int64(ii)   # parfor index may be unsigned
        for j in range(nj + 1):
            for k in range(nk + 1):
                if j < nj and k < nk:
                    ok = (0 < i < ni) or (i == 0 and pdir[0]) or (i == ni and pdir[1])
                    if ok:
                        Fi[i, j, k] -= ci[i, j, k] * (p[i + 1, j + 1, k + 1] - p[i, j + 1, k + 1])
                if i < ni and k < nk:
                    ok = (0 < j < nj) or (j == 0 and pdir[2]) or (j == nj and pdir[3])
                    if ok:
                        Fj[i, j, k] -= cj[i, j, k] * (p[i + 1, j + 1, k + 1] - p[i + 1, j, k + 1])
                if i < ni and j < nj:
                    ok = (0 < k < nk) or (k == 0 and pdir[4]) or (k == nk and pdir[5])
                    if ok:
                        Fk[i, j, k] -= ck[i, j, k] * (p[i + 1, j + 1, k + 1] - p[i + 1, j + 1, k])


def correct_flux_np(F, p, c, pdir):
    """Plain-numpy reference of :func:`correct_flux` (returns new face arrays):
    φ_f = φ_HbyA,f − c_f (p_N − p_P) on the interior faces of each direction, and on a
    domain side only where ``pdir`` prescribes p there (elsewhere on a side the normal velocity
    is prescribed, the flux is fixed and ∂p/∂n = 0).  p has ghost cells; F = (Fi, Fj, Fk)."""
    out = []
    for d in range(3):
        centre = [slice(1, -1)] * 3
        lo, hi = list(centre), list(centre)
        lo[d], hi[d] = slice(None, -1), slice(1, None)
        dp = p[tuple(hi)] - p[tuple(lo)]              # p_N − p_P on every face of direction d
        ok = np.ones(dp.shape[d], dtype=bool)
        ok[0], ok[-1] = pdir[2 * d], pdir[2 * d + 1]
        shape = [1, 1, 1]
        shape[d] = -1
        out.append(np.where(ok.reshape(shape), F[d] - c[d] * dp, F[d]))
    return tuple(out)


@njit(cache=True, parallel=True)
def nonorthogonal_flux(Fi, Fj, Fk, gradp, C, Si, Sj, Sk, gi, gj, gk, rA, blocked,
                       ci_, cj_, ck_):
    """The explicit non-orthogonal part of the face pressure flux (Eq. 2.17's g^12, g^13, g^23
    terms for the pressure; OpenFOAM's "corrected" surface-normal gradient):

        φ_f −= (V/a_P)_f ∇p_f · (S_f − J g^dd_f (C_N − C_P)),  ∇p_f = mean of the two cells'.

    The compact part J g^dd (p_N − p_P) stays implicit in the pressure equation, so for a
    linear p the two parts together are exactly (V/a_P)_f ∇p·S on any grid; on an orthogonal
    grid S ∥ C_N − C_P with J g^dd = |S|/|C_N − C_P| and the term vanishes.  Without it the
    flux through a face sheared by the moving fin (cells tilted by up to Θ) misses the
    pressure gradient along the fin.  Interior faces only; the fin's blocked faces and a thick
    body's closed faces keep their wall flux; the cell gradients next to a wall use ∂p/∂n = 0
    on it (``gradient_walls``), so no stencil reaches across the fin."""
    ni, nj, nk = gradp.shape[1], gradp.shape[2], gradp.shape[3]
    for ii in prange(ni + 1):
        i = np.int64(ii)   # parfor index may be unsigned
        for j in range(nj + 1):
            for k in range(nk + 1):
                if j < nj and k < nk and 0 < i < ni and not ci_[i, j, k]:
                    s = 0.0
                    for c in range(3):
                        kv = Si[i, j, k, c] - gi[i, j, k, 0] * (C[i + 1, j + 1, k + 1, c]
                                                                - C[i, j + 1, k + 1, c])
                        s += 0.5 * (gradp[c, i - 1, j, k] + gradp[c, i, j, k]) * kv
                    Fi[i, j, k] -= 0.5 * (rA[i, j + 1, k + 1] + rA[i + 1, j + 1, k + 1]) * s
                if i < ni and k < nk and 0 < j < nj and not cj_[i, j, k]:
                    s = 0.0
                    for c in range(3):
                        kv = Sj[i, j, k, c] - gj[i, j, k, 1] * (C[i + 1, j + 1, k + 1, c]
                                                                - C[i + 1, j, k + 1, c])
                        s += 0.5 * (gradp[c, i, j - 1, k] + gradp[c, i, j, k]) * kv
                    Fj[i, j, k] -= 0.5 * (rA[i + 1, j, k + 1] + rA[i + 1, j + 1, k + 1]) * s
                if (i < ni and j < nj and 0 < k < nk and not blocked[i, j, k]
                        and not ck_[i, j, k]):
                    s = 0.0
                    for c in range(3):
                        kv = Sk[i, j, k, c] - gk[i, j, k, 2] * (C[i + 1, j + 1, k + 1, c]
                                                                - C[i + 1, j + 1, k, c])
                        s += 0.5 * (gradp[c, i, j, k - 1] + gradp[c, i, j, k]) * kv
                    Fk[i, j, k] -= 0.5 * (rA[i + 1, j + 1, k] + rA[i + 1, j + 1, k + 1]) * s


def nonorthogonal_flux_np(F, gradp, C, S, g, rA, blocked, closed):
    """Plain-numpy reference of :func:`nonorthogonal_flux` (returns new face arrays)."""
    out = [f.copy() for f in F]
    ni, nj, nk = gradp.shape[1:]
    for d in range(3):
        n = (ni, nj, nk)[d]
        inner = [slice(None)] * 3
        inner[d] = slice(1, n)                       # interior faces of direction d
        inner = tuple(inner)
        lo = [slice(1, ni + 1), slice(1, nj + 1), slice(1, nk + 1)]
        hi = list(lo)
        lo[d] = slice(1, n)                          # extended index of the low cell
        hi[d] = slice(2, n + 1)
        glo = [slice(None)] * 4
        ghi = [slice(None)] * 4
        glo[d + 1] = slice(0, n - 1)
        ghi[d + 1] = slice(1, n)
        dC = C[tuple(hi)] - C[tuple(lo)]
        kv = S[d][inner] - g[d][inner][..., d, None] * dC
        gp = 0.5 * (gradp[tuple(glo)] + gradp[tuple(ghi)])
        s = np.einsum("c...,...c->...", gp, kv)
        ra = 0.5 * (rA[tuple(lo)] + rA[tuple(hi)])
        skip = closed[d][inner] | (blocked[inner] if d == 2 else False)
        out[d][inner] -= np.where(skip, 0.0, ra * s)
    return tuple(out)


@njit(cache=True, parallel=True)
def correct_velocity(u, hbya, rA, gradp):
    """u = HbyA − rA ∇p in the interior cells (the PISO velocity correction)."""
    ni, nj, nk = u.shape[1] - 2, u.shape[2] - 2, u.shape[3] - 2
    for ii in prange(ni):
        i = np.int64(ii)   # parfor index may be unsigned
        for j in range(nj):
            for k in range(nk):
                for c in range(3):
                    u[c, i + 1, j + 1, k + 1] = (hbya[c, i + 1, j + 1, k + 1]
                                                 - rA[i + 1, j + 1, k + 1] * gradp[c, i, j, k])


def correct_velocity_np(hbya, rA, gradp):
    """Plain-numpy reference of :func:`correct_velocity`, interior cells: u = HbyA − rA ∇p."""
    return hbya[:, 1:-1, 1:-1, 1:-1] - rA[None, 1:-1, 1:-1, 1:-1] * gradp


@njit(cache=True, inline="always")
def _upwind_corr(F, i, j, k, ia, ja, ka, Cf, fi, fj, fk, C, gradu, c):
    """F ∇φ_U·(x_f − x_U) of component c through face (fi, fj, fk) of ``Cf``; the upwind cell U
    is (i, j, k) for outflow (F ≥ 0), the neighbour (ia, ja, ka) for inflow."""
    if F >= 0.0:
        iu, ju, ku = i, j, k
    else:
        iu, ju, ku = ia, ja, ka
    dx0 = Cf[fi, fj, fk, 0] - C[iu + 1, ju + 1, ku + 1, 0]
    dx1 = Cf[fi, fj, fk, 1] - C[iu + 1, ju + 1, ku + 1, 1]
    dx2 = Cf[fi, fj, fk, 2] - C[iu + 1, ju + 1, ku + 1, 2]
    return F * (gradu[c, 0, iu, ju, ku] * dx0 + gradu[c, 1, iu, ju, ku] * dx1
                + gradu[c, 2, iu, ju, ku] * dx2)


@njit(cache=True, parallel=True)
def deferred_correction(Fi, Fj, Fk, u, gradu, C, Cfi, Cfj, Cfk, blocked, out):
    """−Σ_f F_f (φ_LUD − φ_UD): linear-upwind face value φ_U + ∇φ_U·(x_f − x_U), interior faces
    only (boundaries and the plate keep first-order values).  One component at a time, the
    cell's sum in a register, the faces unrolled: ~2x faster than the loop over faces that
    updated ``out`` in place, bit-identical (the same faces in the same order)."""
    ni, nj, nk = u.shape[1] - 2, u.shape[2] - 2, u.shape[3] - 2
    for ii in prange(ni):
        i = np.int64(ii)   # parfor index may be unsigned
        for c in range(3):
            for j in range(nj):
                for k in range(nk):
                    o = 0.0
                    if i > 0:
                        o -= _upwind_corr(-Fi[i, j, k], i, j, k, i - 1, j, k,
                                          Cfi, i, j, k, C, gradu, c)
                    if i < ni - 1:
                        o -= _upwind_corr(Fi[i + 1, j, k], i, j, k, i + 1, j, k,
                                          Cfi, i + 1, j, k, C, gradu, c)
                    if j > 0:
                        o -= _upwind_corr(-Fj[i, j, k], i, j, k, i, j - 1, k,
                                          Cfj, i, j, k, C, gradu, c)
                    if j < nj - 1:
                        o -= _upwind_corr(Fj[i, j + 1, k], i, j, k, i, j + 1, k,
                                          Cfj, i, j + 1, k, C, gradu, c)
                    if k > 0 and not blocked[i, j, k]:
                        o -= _upwind_corr(-Fk[i, j, k], i, j, k, i, j, k - 1,
                                          Cfk, i, j, k, C, gradu, c)
                    if k < nk - 1 and not blocked[i, j, k + 1]:
                        o -= _upwind_corr(Fk[i, j, k + 1], i, j, k, i, j, k + 1,
                                          Cfk, i, j, k + 1, C, gradu, c)
                    out[c, i, j, k] = o


@njit(cache=True)
def zero_blocked(Dk, blocked):
    """D = 0 on the blocked faces (no cross-diffusion flux through a wall)."""
    ni, nj, nk1 = Dk.shape
    for i in range(ni):
        for j in range(nj):
            for k in range(nk1):
                if blocked[i, j, k]:
                    Dk[i, j, k] = 0.0


def zero_blocked_np(Dk, blocked):
    """Plain-numpy reference of :func:`zero_blocked`: D = 0 on the blocked faces."""
    return np.where(blocked, 0.0, Dk)
