"""Metrics (GCL) and discrete operators: numba == numpy, manufactured solutions, order."""

import numpy as np

from cfd import operators as op
from cfd.grid import box_grid
from cfd.metrics import Geometry, swept_volumes
from cfd.validate import mapped_vertices, mms_errors


def random_geometry(rng, n=(5, 4, 6)):
    g = box_grid(n)
    X = g.X + 0.02 * rng.standard_normal(g.X.shape)
    return Geometry.from_vertices(X)


def test_cartesian_metrics_are_exact():
    G = Geometry.from_vertices(box_grid((3, 4, 5), (1.0, 2.0, 3.0)).X)
    assert np.allclose(G.V, 0.1)
    assert np.allclose(G.g[0][..., 0], 0.5 * 0.6 / (1 / 3))        # J g^11 = dy dz / dx
    assert np.allclose(G.g[0][..., 1:], 0.0)


def test_closed_cells_and_gcl_on_random_moving_grid():
    rng = np.random.default_rng(1)
    X0 = box_grid((6, 5, 7)).X + 0.03 * rng.standard_normal((7, 6, 8, 3))
    X1 = X0 + 0.03 * rng.standard_normal(X0.shape)
    G0, G1 = Geometry.from_vertices(X0), Geometry.from_vertices(X1)
    # area vectors of each closed cell sum to zero (uniform flow is divergence free)
    for c in range(3):
        div = op.face_sum_np(*(s[..., c] for s in G1.S))
        assert np.abs(div).max() < 1e-15
    # geometric conservation law: swept volumes add up to the change of volume
    sw = swept_volumes(G0.E, G1.E)
    total = (sw[0][1:] - sw[0][:-1]) + (sw[1][:, 1:] - sw[1][:, :-1]) + (sw[2][:, :, 1:] - sw[2][:, :, :-1])
    assert np.abs(total - (G1.V - G0.V)).max() < 1e-15
    # the numba kernel of the solver's moving grids equals this numpy reference
    from cfd.metrics import swept_interior

    for a, b in zip(sw, swept_interior(G0.E, G1.E), strict=True):
        np.testing.assert_allclose(b, a[1:-1, 1:-1, 1:-1], rtol=0, atol=1e-17)
    assert all(np.array_equal(a, b) for a, b in zip(G1.swept(G0.E), swept_interior(G0.E, G1.E),
                                                     strict=True))


def test_numba_kernels_equal_numpy_on_random_inputs():
    rng = np.random.default_rng(2)
    G = random_geometry(rng)
    ni, nj, nk = G.shape
    u = rng.standard_normal((3, ni + 2, nj + 2, nk + 2))
    phi = rng.standard_normal((ni + 2, nj + 2, nk + 2))
    F = op.face_work(G.shape)
    op.face_flux_nb(u, *G.S, *F)
    Fr = op.face_flux_np(u, G.S)
    for a, b in zip(F, Fr, strict=False):
        assert np.allclose(a, b, rtol=1e-13, atol=1e-14)
    out = np.empty(G.shape)
    op.divergence_nb(*F, G.V, out)
    assert np.allclose(out, op.divergence_np(Fr, G.V), rtol=1e-12, atol=1e-12)
    grad = np.empty((3,) + G.shape)
    op.gradient_nb(phi, *G.S, G.V, grad)
    assert np.allclose(grad, op.gradient_np(phi, G.S, G.V), rtol=1e-12, atol=1e-12)
    op.convection_nb(*F, phi, G.V, out)
    assert np.allclose(out, op.convection_np(Fr, phi, G.V), rtol=1e-12, atol=1e-12)
    work = op.face_work(G.shape)
    for cross in (False, True):
        op.laplacian_nb(phi, G.g, G.V, out, work, cross)
        assert np.allclose(out, op.laplacian_np(phi, G.g, G.V, cross), rtol=1e-12, atol=1e-12)


def test_manufactured_solution_second_order_on_distorted_grid():
    e1, e2 = mms_errors(16), mms_errors(32)
    for name in e1:
        order = np.log2(e1[name] / e2[name])
        assert order > 1.8, f"{name}: observed order {order:.2f} ({e1[name]:.2e} -> {e2[name]:.2e})"


def test_uniform_flow_stays_uniform_on_grid_deformed_in_time():
    """Euler-implicit FV update of a uniform field with grid fluxes: round-off change only."""
    n, dt = 10, 0.01
    Xold = mapped_vertices(n, ghost=False, t=0.0)
    G_old = Geometry.from_vertices(Xold)
    u0 = np.array([1.0, -0.4, 0.7])
    phi_c = 2.5
    for step in range(1, 4):
        Xnew = mapped_vertices(n, ghost=False, t=0.5 * step)
        G = Geometry.from_vertices(Xnew)
        sw = G.swept(G_old.E)
        u = np.broadcast_to(u0[:, None, None, None], (3,) + G.V.shape).copy()
        U = op.face_flux_np(u, G.S)
        Frel = tuple(Uf - s / dt for Uf, s in zip(U, sw, strict=False))
        phi = np.full(G.V.shape, phi_c)
        Vn, Vo = G.interior_V, G_old.interior_V
        # (V^{n+1} φ^{n+1} − V^n φ^n)/dt + Σ F φ_f = 0  solved for φ^{n+1}
        conv = op.convection_np(Frel, phi, G.V) * Vn
        phi_new = (Vo * phi_c - dt * conv) / Vn
        assert np.abs(phi_new - phi_c).max() < 1e-12
        # continuity of uniform flow: Σ U_f = 0, i.e. the swept volumes balance the volume change
        assert np.abs(op.face_sum_np(*U)).max() < 1e-13
        G_old = G


def test_geometry_update_in_place_equals_from_vertices_bit_for_bit():
    """The moving grid's in-place numba metrics (Geometry.update) against the numpy reference
    on randomly perturbed vertices, twice in a row (the second call reuses the work arrays),
    and the E taken before an update still holds the old vertices (the swept volumes' E_old)."""
    rng = np.random.default_rng(5)
    base = box_grid((6, 5, 7), (1.0, 2.0, 1.5)).X
    G = Geometry.empty((6, 5, 7))
    E_before = None
    for _ in range(2):
        X = base + 0.03 * rng.standard_normal(base.shape)
        E_old = G.E
        G.update(X)
        R = Geometry.from_vertices(X)
        assert np.array_equal(G.E, R.E) and np.array_equal(G.V, R.V)
        assert np.array_equal(G.C, R.C)
        for name in ("S", "Cf", "g"):
            for a, b in zip(getattr(G, name), getattr(R, name), strict=True):
                assert a.shape == b.shape and np.array_equal(a, b), name
        if E_before is not None:
            assert np.array_equal(E_old, E_before)
        E_before = R.E.copy()
    assert G.shape == R.shape


def test_cell_volumes_kernel_equals_the_numpy_volumes_bit_for_bit():
    from cfd.metrics import cell_volumes, face_vectors, volumes_from_faces

    rng = np.random.default_rng(6)
    X = box_grid((6, 5, 7), (1.0, 2.0, 1.5)).X
    X = X + 0.03 * rng.standard_normal(X.shape)
    ref = volumes_from_faces(face_vectors(X))
    got = cell_volumes(X)
    assert got.shape == ref.shape == (6, 5, 7) and np.array_equal(got, ref)
