"""Thick bodies as blocked index boxes (issue 7): solid cells at rest, walls with no flux and
no slip, forces on the box faces, a well-posed pressure problem, and two flow checks (a thin
thick plate's friction against the zero-thickness plate's; a z-symmetric box's lift)."""

import numpy as np
import pytest

from cfd.grid import box_grid, flat_plate_grid
from cfd.kernels import gradient_walls
from cfd.metrics import Geometry
from cfd.solver import Solver, flat_plate_bcs


def _gradient_walls_np(phi, S, V, wi, wj, wk, solid, mode, wall_k):
    """Plain-numpy reference of :func:`cfd.kernels.gradient_walls`."""
    ni, nj, nk = solid.shape
    P = phi[1:-1, 1:-1, 1:-1]
    faces = []
    for d, w in enumerate((wi, wj, wk)):
        lo = [slice(1, -1)] * 3
        hi = [slice(1, -1)] * 3
        lo[d] = slice(0, -1)
        hi[d] = slice(1, None)
        fl = phi[tuple(lo)]
        fh = phi[tuple(hi)]
        f = 0.5 * (fl + fh)
        # the low cell's value seen from its high face and vice versa: on walls the value
        # differs per side (the own cell's value for pressure); build both sides
        faces.append((f, w))
    out = np.zeros((3, ni, nj, nk))
    for d, (f, w) in enumerate(faces):
        n = (ni, nj, nk)[d]
        for side in (0, 1):                 # 0: the cell's low face, 1: its high face
            sl = [slice(None)] * 3
            sl[d] = slice(side, side + n)
            fv = f[tuple(sl)].copy()
            ws = w[tuple(sl)]
            if mode == 0:
                fv[ws] = P[ws]
            else:
                fv[ws] = wall_k[tuple(sl)][ws] if d == 2 else 0.0
            Sd = S[d][tuple(sl)]
            sign = 1.0 if side == 1 else -1.0
            out += sign * np.moveaxis(fv[..., None] * Sd, -1, 0)
    out /= V[1:-1, 1:-1, 1:-1]
    out[:, solid] = 0.0
    return out


@pytest.mark.parametrize("mode", [0, 1])
def test_gradient_walls_equals_numpy_reference(mode):
    rng = np.random.default_rng(11)
    n = (6, 5, 7)
    g = box_grid(n)
    G = Geometry.from_vertices(g.X + 0.02 * rng.standard_normal(g.X.shape))
    phi = rng.standard_normal(tuple(m + 2 for m in n))
    wi = rng.random((n[0] + 1, n[1], n[2])) < 0.3
    wj = rng.random((n[0], n[1] + 1, n[2])) < 0.3
    wk = rng.random((n[0], n[1], n[2] + 1)) < 0.3
    solid = rng.random(n) < 0.2
    wall_k = rng.standard_normal(wk.shape)
    out = np.empty((3,) + n)
    gradient_walls(phi, *G.S, G.V, wi, wj, wk, solid, mode, wall_k, out)
    ref = _gradient_walls_np(phi, G.S, G.V, wi, wj, wk, solid, mode, wall_k)
    assert np.allclose(out, ref, rtol=1e-12, atol=1e-12)


def _plate_runs(steps=200):
    """Zero-thickness plate and the same plate two cells thick (z in [−dz, dz]) on the
    quasi-2-D ``coarse`` Blasius grid, started from rest with the inflow ramp."""
    g = flat_plate_grid("coarse", full_span=True)
    i0, i1 = g.plate_i
    kp = g.plate_k
    solid = np.zeros(g.shape_cells, dtype=bool)
    solid[i0:i1, :, kp - 1:kp + 1] = True
    out = []
    for blocked, sol in ((g.blocked_k(), None), (np.zeros_like(g.blocked_k()), solid)):
        s = Solver(Geometry.from_vertices(g.X), blocked, flat_plate_bcs("symmetry"), re=1e4,
                   dt=0.01, solid=sol)
        s.set_uniform(0.0)
        for _ in range(steps):
            info = s.step()
        out.append((s, info))
    return g, out


@pytest.fixture(scope="module")
def plates():
    return _plate_runs()


def test_thick_plate_cells_at_rest_flux_free_and_mass_conserved(plates):
    _, [(_, _), (s, info)] = plates
    inner = s.u[:, 1:-1, 1:-1, 1:-1]
    assert np.abs(inner[:, s.solid]).max() == 0.0          # identity rows: exactly at rest
    for F, closed in zip(s.phi, (s.closed_i, s.closed_j, s.closed_k), strict=True):
        assert np.abs(F[closed]).max() == 0.0               # no flux into or inside the body
    assert info.continuity < 1e-8                           # the WALL_EPS link: measured 7e-11
    assert np.isfinite(s.p).all()


def test_thick_plate_friction_matches_the_zero_thickness_plate_mid_plate(plates):
    g, [(s0, _), (s1, _)] = plates
    f0, f1 = s0.forces(), s1.forces()
    # the thin box's blunt nose and tail change the friction near the edges (and add pressure
    # drag); over the middle half the local friction must be the zero-thickness plate's
    # (measured 0.3 %; 2 % allows the one-cell offset of the wall, 0.4 % of the local
    # boundary-layer thickness)
    mid0 = (f0.strip_x > 0.25) & (f0.strip_x < 0.75)
    mid1 = (f1.strip_x > 0.25) & (f1.strip_x < 0.75)
    assert np.array_equal(f0.strip_x[mid0], f1.strip_x[mid1])
    ratio = f1.strip_friction_x[mid1].sum() / f0.strip_friction_x[mid0].sum()
    assert abs(ratio - 1.0) < 0.02, ratio
    # the body's front face has stagnation pressure: a pressure drag > 0; the plate has none
    assert f1.pressure[0] > 0.0
    assert abs(f0.pressure[0]) < 1e-12
    # and the totals: within 15 % (measured −8 %: the blunt nose's stagnation region)
    assert abs(f1.friction[0] / f0.friction[0] - 1.0) < 0.15


def _box_case(method="direct"):
    """A box symmetric about z = 0 beside the symmetry plane of the small 3-D grid."""
    g = flat_plate_grid("small3d", full_span=False)
    i0, i1 = g.plate_i
    kp = g.plate_k
    jb = g.plate_j[1]
    solid = np.zeros(g.shape_cells, dtype=bool)
    solid[i0:i1, 0:jb, kp - 2:kp + 2] = True
    s = Solver(Geometry.from_vertices(g.X), np.zeros_like(g.blocked_k()),
               flat_plate_bcs("farfield"), re=1e3, dt=0.02, t_ramp=0.0, solid=solid,
               pressure_method=method)
    s.set_uniform(1.0)
    return g, s


def test_box_forces_are_collected_over_its_faces():
    g, s = _box_case()
    (bi0, bi1), (bj0, bj1) = g.plate_i, (0, g.plate_j[1])
    nx, ny, nz = bi1 - bi0, bj1 - bj0, 4
    # one wall per fluid-facing face: two x-ends, the far y-side (y = 0 is the symmetry
    # plane), top and bottom
    assert s.wall_i.sum() == 2 * ny * nz
    assert s.wall_j.sum() == nx * nz
    assert s.wall_kb.sum() == 2 * nx * ny
    # uniform pressure around the body: the x and z pressure forces of its faces cancel
    # (closed in x and z; the fluid on its far side pushes it towards the symmetry plane)
    s.p[:] = 0.7
    s.u[:] = 0.0
    _, fv, fp = s.body_face_forces()
    assert fv.shape[1] == s.wall_i.sum() + s.wall_j.sum() + s.wall_kb.sum()
    assert abs(fp[0].sum()) < 1e-14 and abs(fp[2].sum()) < 1e-14
    area_y = sum(s.geom.S[1][s.wall_j][:, 1])
    assert fp[1].sum() == pytest.approx(-0.7 * area_y, rel=1e-12)
    assert np.abs(fv).max() == 0.0                          # no flow, no friction


def test_pressure_problem_with_a_body_is_definite():
    # the solid cells form an island of the pressure matrix, linked to the fluid only by
    # WALL_EPS: the matrix must stay positive definite (no pure-Neumann island)
    import scipy.sparse as sp

    g = box_grid((6, 5, 7))
    solid = np.zeros((6, 5, 7), dtype=bool)
    solid[2:4, 1:3, 2:5] = True
    s = Solver(Geometry.from_vertices(g.X), np.zeros((6, 5, 8), dtype=bool),
               flat_plate_bcs("farfield"), re=100.0, dt=0.05, t_ramp=0.0, solid=solid)
    s.set_uniform(1.0)
    s.step()
    ci, cj, ck = s.cp
    n = 6 * 5 * 7
    idx = np.arange(n).reshape(6, 5, 7)
    A = sp.lil_matrix((n, n))
    for d, c in enumerate((ci, cj, ck)):
        lo = [slice(None)] * 3
        hi = [slice(None)] * 3
        lo[d], hi[d] = slice(0, -1), slice(1, None)
        cf = c[tuple([slice(1, -1) if a == d else slice(None) for a in range(3)])]
        for a, b, w in zip(idx[tuple(lo)].ravel(), idx[tuple(hi)].ravel(), cf.ravel(),
                           strict=True):
            A[a, a] += w
            A[b, b] += w
            A[a, b] -= w
            A[b, a] -= w
    A[idx[-1].ravel(), idx[-1].ravel()] += 2.0 * ci[-1].ravel()   # outlet: p = 0 (ghost)
    ev = np.linalg.eigvalsh(A.toarray())
    assert ev.min() > 0.0
    # the body's walls are linked with WALL_EPS of a fluid face's coefficient
    w = ci[s.wall_i]
    fluid = ~s.closed_i[1:-1]
    assert w.max() < 1e-8 * ci[1:-1][fluid].min()
    assert np.isfinite(s.p).all()


def test_symmetric_box_has_zero_mean_lift_and_both_pressure_paths_agree():
    _, a = _box_case("amg")
    _, b = _box_case("direct")
    fz = []
    for _ in range(25):
        a.step()
        b.step()
        f = b.forces()
        fz.append(f.friction[2] + f.pressure[2])
    f = b.forces()
    fx = f.friction[0] + f.pressure[0]
    # the body is symmetric about z = 0 on a z-symmetric grid: no lift but round-off
    # (the red–black sweeps are not mirror-symmetric: measured 4e-8 of the drag)
    assert fx > 0.0
    assert abs(np.mean(fz)) < 1e-4 * fx
    # the AMG-PCG path (large grids, Model-4's thesis grid) gives the LU path's answer with
    # the body's weakly linked solid island in the matrix
    assert np.abs(a.u - b.u).max() < 1e-4
    fa = a.forces()
    assert abs((fa.friction[0] + fa.pressure[0]) / fx - 1.0) < 1e-4


def test_momentum_rows_of_walls_and_solid_cells():
    """Against the assembly without a body: a solid cell's row is (V/Δt) u = 0; a fluid
    cell's i/j wall face (zero flux) drops its neighbour and adds ν J g^dd once more to a_P
    (no slip at 2 ν J g^dd instead of the interior ν J g^dd), with nothing in b (fixed wall)."""
    from cfd.kernels import assemble_momentum

    rng = np.random.default_rng(7)
    n = (6, 5, 7)
    ni, nj, nk = n
    g = box_grid(n)
    G = Geometry.from_vertices(g.X + 0.02 * rng.standard_normal(g.X.shape))
    u = rng.standard_normal((3, ni + 2, nj + 2, nk + 2))
    solid = np.zeros(n, dtype=bool)
    solid[2:4, 1:3, 2:5] = True
    wi = np.zeros((ni + 1, nj, nk), dtype=bool)
    wj = np.zeros((ni, nj + 1, nk), dtype=bool)
    wi[1:-1] = solid[1:] ^ solid[:-1]
    wj[:, 1:-1] = solid[:, 1:] ^ solid[:, :-1]
    F = [rng.standard_normal(s.shape[:3]) for s in G.S]
    F[0][wi] = 0.0
    F[1][wj] = 0.0
    nu, dt = 0.03, 0.1
    blocked = np.zeros((ni, nj, nk + 1), dtype=bool)
    args = (*F, *G.g, G.V, np.ones(n), dt, nu, u, rng.standard_normal((3,) + n),
            np.zeros((6, 3), dtype=bool), np.zeros((6, 3)), blocked, np.zeros(3),
            rng.standard_normal((3,) + n))
    out0 = [np.empty((3,) + n), np.empty((6,) + n), np.empty((3,) + n)]
    out1 = [np.empty((3,) + n), np.empty((6,) + n), np.empty((3,) + n)]
    assemble_momentum(*args, *out0)
    assemble_momentum(*args, *out1, wi=wi, wj=wj, solid=solid)
    (aP0, anb0, b0), (aP1, anb1, b1) = out0, out1
    V = G.interior_V
    assert np.array_equal(aP1[:, solid], np.broadcast_to(V[solid] / dt, (3, solid.sum())))
    assert not anb1[:, solid].any() and not b1[:, solid].any()
    fluid = ~solid
    extra = np.zeros(n)
    drop = np.zeros((6,) + n, dtype=bool)
    extra += nu * G.g[0][:-1, ..., 0] * wi[:-1]       # the cell's low i-face is a wall
    extra += nu * G.g[0][1:, ..., 0] * wi[1:]
    extra += nu * G.g[1][:, :-1, :, 1] * wj[:, :-1]
    extra += nu * G.g[1][:, 1:, :, 1] * wj[:, 1:]
    drop[0], drop[1], drop[2], drop[3] = wi[:-1], wi[1:], wj[:, :-1], wj[:, 1:]
    for c in range(3):
        assert np.allclose(aP1[c][fluid], (aP0[c] + extra)[fluid], rtol=1e-13, atol=0)
    assert np.array_equal(b1[:, fluid], b0[:, fluid])
    assert not anb1[drop].any()
    keep = ~drop & fluid[None]
    assert np.array_equal(anb1[keep], anb0[keep])
