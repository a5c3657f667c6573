"""Navier–Stokes solver: free stream on a moving grid, lid-driven cavity (Ghia et al. 1982),
coarse flat plate vs Blasius, divergence detection, bit-identical restart."""

import numpy as np
import pytest

from cfd.grid import box_grid, flat_plate_grid
from cfd.metrics import Geometry
from cfd.solver import DivergenceError, Solver, flat_plate_bcs
from cfd.validate import GHIA_RE100, lid_driven_cavity, run_free_stream_moving_grid


def test_lid_driven_cavity_matches_ghia_centreline():
    n = 32
    s = lid_driven_cavity(n, steps=900)               # t = 18: steady to < 1e-5
    assert s.history[-1].continuity < 1e-8
    G = s.geom
    z = G.C[n // 2, 1, 1:-1, 2]
    u = 0.5 * (s.u[0, n // 2, 1, 1:-1] + s.u[0, n // 2 + 1, 1, 1:-1])   # x = 0.5
    err = np.abs(np.interp(GHIA_RE100[:, 0], z, u) - GHIA_RE100[:, 1])
    # second-order scheme on 32^2 cells: Ghia's 129^2 values to about 1 % of the lid speed
    assert err.max() < 0.01, err


def test_free_stream_is_preserved_on_a_grid_moving_in_time():
    s, info = run_free_stream_moving_grid(steps=10)
    inner = s.u[:, 1:-1, 1:-1, 1:-1]
    assert np.abs(inner[0] - 1.0).max() < 1e-12
    assert np.abs(inner[1:]).max() < 1e-12
    assert np.abs(s.p).max() < 1e-12
    assert info.continuity < 1e-12


def plate(preset="coarse", dt=0.01, **kw):
    g = flat_plate_grid(preset)
    s = Solver(Geometry.from_vertices(g.X), g.blocked_k(), flat_plate_bcs("symmetry"), re=1e4,
               dt=dt, t_ramp=1.0, **kw)
    s.set_uniform(0.0)
    return g, s


def test_coarse_flat_plate_friction_near_blasius():
    g, s = plate()
    span = g.X[0, -1, 0, 1] - g.X[0, 0, 0, 1]
    for _ in range(400):                              # ramp to U = 1 over t = 1, then to t = 4
        info = s.step()
    cf = info.friction_x / span                       # both sides, per unit span, over ρU²L²
    blasius = 1.328 / np.sqrt(1e4)
    blasius_te = blasius + 2.661 * 1e4 ** (-7 / 8)
    assert info.U == 1.0
    assert abs(cf / blasius_te - 1.0) < 0.08, cf      # coarse grid: a loose bound (measured −4 %)
    f = s.forces()
    assert np.abs(f.pressure[0]) < 1e-12              # a flat plate has no pressure drag
    # local skin friction mid-plate against Blasius 0.664/sqrt(Re x)
    width = np.diff(g.X[g.plate_i[0]:g.plate_i[1] + 1, 0, 0, 0])
    cf_local = f.strip_friction_x / span / width
    m = np.argmin(np.abs(f.strip_x - 0.5))
    assert cf_local[m] == pytest.approx(0.664 / np.sqrt(1e4 * f.strip_x[m]), rel=0.2)


def test_divergence_raises_clear_error():
    g, s = plate()
    s.step()
    s.u[0, 5, 1, 5] = np.nan
    with pytest.raises(DivergenceError, match="diverged at step 2"):
        s.step()


@pytest.mark.parametrize("preset, method", [("coarse", "direct"), ("small3d", "amg")])
def test_restart_is_bit_identical(preset, method):
    _, a = plate(preset, pressure_method=method)
    for _ in range(30):
        a.step()
    snap = {k: np.array(v, copy=True) for k, v in a.state().items()}
    for _ in range(20):
        a.step()
    _, b = plate(preset, pressure_method=method)
    b.load_state(snap)
    for _ in range(20):
        b.step()
    assert b.step_count == a.step_count
    assert np.array_equal(a.u, b.u) and np.array_equal(a.p, b.p)


def test_amg_and_direct_pressure_paths_agree():
    """The large-grid path (AMG-PCG to its tolerances) gives the small-grid (LU) answer."""
    _, a = plate("small3d", pressure_method="amg")
    _, b = plate("small3d", pressure_method="direct")
    for _ in range(30):
        ia, ib = a.step(), b.step()
    assert np.abs(a.u - b.u).max() < 1e-4
    assert abs(ia.friction_x / ib.friction_x - 1.0) < 1e-4


def test_momentum_assembly_equals_numpy_operators_on_random_grid():
    """The numba momentum matrix (interior cells) is V/Δt + implicit upwind convection −
    orthogonal diffusion, as built from the numpy reference operators."""
    from cfd import operators as op
    from cfd.kernels import assemble_momentum

    rng = np.random.default_rng(5)
    n = (6, 5, 7)
    g = box_grid(n)
    G = Geometry.from_vertices(g.X + 0.02 * rng.standard_normal(g.X.shape))
    ni, nj, nk = n
    u = rng.standard_normal((3, ni + 2, nj + 2, nk + 2))
    F = tuple(rng.standard_normal(s.shape[:3]) for s in G.S)
    nu, dt = 0.03, 0.1
    blocked = np.zeros((ni, nj, nk + 1), dtype=bool)
    aP, anb = np.empty((3,) + n), np.empty((6,) + n)
    b = np.empty((3,) + n)
    assemble_momentum(*F, *G.g, G.V, np.zeros(n), dt, nu, u, np.zeros((3,) + n),
                      np.zeros((6, 3), dtype=bool), np.zeros((6, 3)), blocked, np.zeros(3),
                      np.zeros((3,) + n), aP, anb, b)
    c = 0
    I = (slice(1, -1),) * 3
    Au = aP[c] * u[c][I] + (anb[0] * u[c][:-2, 1:-1, 1:-1] + anb[1] * u[c][2:, 1:-1, 1:-1]
                            + anb[2] * u[c][1:-1, :-2, 1:-1] + anb[3] * u[c][1:-1, 2:, 1:-1]
                            + anb[4] * u[c][1:-1, 1:-1, :-2] + anb[5] * u[c][1:-1, 1:-1, 2:])
    # numpy: upwind face values, orthogonal part of the Laplacian (full minus cross terms)
    ups = []
    for d in range(3):
        L, R = op._lr(d, ni, nj, nk)
        ups.append(F[d] * np.where(F[d] > 0, u[c][L], u[c][R]))
    conv = op.face_sum_np(*ups)
    lap = (op.laplacian_np(u[c], G.g, G.V) - op.laplacian_np(u[c], G.g, G.V, cross_only=True)) * G.interior_V
    ref = G.interior_V / dt * u[c][I] + conv - nu * lap
    inner = (slice(1, -1),) * 3                  # boundary cells fold BCs in: compare the interior
    assert np.allclose(Au[inner], ref[inner], rtol=1e-12, atol=1e-12)


def _deferred_correction_np(F, u, gradu, C, Cf, blocked):
    """numpy reference: −Σ_f F_f ∇u_U·(x_f − x_U) over interior, unblocked faces."""
    ni, nj, nk = gradu.shape[2:]
    out = np.zeros((3, ni, nj, nk))
    Ci = C[1:-1, 1:-1, 1:-1]
    for d in range(3):
        Fd, xf = F[d], Cf[d]
        sl_lo = [slice(None)] * 3
        sl_hi = [slice(None)] * 3
        sl_lo[d], sl_hi[d] = slice(0, -1), slice(1, None)
        lo, hi = tuple(sl_lo), tuple(sl_hi)           # cells below/above each interior face
        f = Fd[tuple(slice(1, -1) if m == d else slice(None) for m in range(3))]
        x = xf[tuple(slice(1, -1) if m == d else slice(None) for m in range(3))]
        ok = np.ones(f.shape, dtype=bool)
        if d == 2:
            ok = ~blocked[:, :, 1:-1]
        for c in range(3):
            gl, gh = gradu[c][(slice(None),) + lo], gradu[c][(slice(None),) + hi]
            xl, xh = Ci[lo], Ci[hi]
            corr_l = np.einsum("c...,...c->...", gl, x - xl)
            corr_h = np.einsum("c...,...c->...", gh, x - xh)
            flux = np.where(f >= 0, f * corr_l, f * corr_h) * ok
            out[c][lo] -= flux                    # outward for the low cell
            out[c][hi] += flux                    # inward for the high cell
    return out


def test_deferred_correction_equals_numpy_reference():
    from cfd.kernels import deferred_correction

    rng = np.random.default_rng(7)
    n = (5, 4, 6)
    g = box_grid(n)
    G = Geometry.from_vertices(g.X + 0.02 * rng.standard_normal(g.X.shape))
    ni, nj, nk = n
    u = rng.standard_normal((3, ni + 2, nj + 2, nk + 2))
    gradu = rng.standard_normal((3, 3) + n)
    F = tuple(rng.standard_normal(s.shape[:3]) for s in G.S)
    blocked = np.zeros((ni, nj, nk + 1), dtype=bool)
    blocked[1:4, :, 3] = True
    out = np.empty((3,) + n)
    deferred_correction(*F, u, gradu, G.C, *G.Cf, blocked, out)
    ref = _deferred_correction_np(F, u, gradu, G.C, G.Cf, blocked)
    assert np.allclose(out, ref, rtol=1e-12, atol=1e-12)
