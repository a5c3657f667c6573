"""Pressure solver: analytic Poisson solution on a stretched grid, order and scaling."""

import numpy as np

from cfd.grid import fit_vinokur, tensor_grid
from cfd.metrics import Geometry
from cfd.pressure import PressureSolver

ALL_D = dict(xmin=1, xmax=1, ymin=1, ymax=1, zmin=1, zmax=1)


def exact(x, y, z):
    return np.cos(x) * np.exp(y) * np.sin(z)     # ∇²p = −p


def _solve(n):
    s = fit_vinokur(n + 1, 1.0, 0.3 / n, None)   # wall-clustered like the flow grids
    G = Geometry.from_vertices(tensor_grid(s, np.linspace(0, 1, n + 1), s))
    ps = PressureSolver(G.shape, ALL_D, method="amg")
    ci, cj, ck = (np.ascontiguousarray(G.g[d][..., d]) for d in range(3))
    ps.assemble(ci, cj, ck)
    C = G.C[1:-1, 1:-1, 1:-1]
    V = G.interior_V
    # −Σ c (p_N − p_P) = −V ∇²p = V p, plus the boundary values (ghost p_G = 2 p_b − p_P)
    b = V * exact(C[..., 0], C[..., 1], C[..., 2])
    for d, c in enumerate((ci, cj, ck)):
        cf = G.Cf[d]
        pb = exact(cf[..., 0], cf[..., 1], cf[..., 2])
        lo = [slice(None)] * 3
        hi = [slice(None)] * 3
        lo[d], hi[d] = 0, -1
        blo = [slice(None)] * 3
        bhi = [slice(None)] * 3
        blo[d], bhi[d] = 0, -1
        b[tuple(blo)] += 2 * c[tuple(lo)] * pb[tuple(lo)]
        b[tuple(bhi)] += 2 * c[tuple(hi)] * pb[tuple(hi)]
    x = np.zeros(ps.n)
    ps.solve(b.ravel(), x, rtol=1e-10)
    err = np.abs(x.reshape(G.shape) - exact(C[..., 0], C[..., 1], C[..., 2])).max()
    return err, ps.last_iterations, ps.last_residual


def test_pressure_solver_matches_analytic_solution_and_scales():
    e1, it1, r1 = _solve(16)
    e2, it2, r2 = _solve(32)
    assert r1 < 1e-10 and r2 < 1e-10
    # second order, approached from below on this wall-stretched grid (1.70 at 8->16, 1.78 at
    # 16->32: the half-cell Dirichlet closure is first order locally, second order globally)
    assert np.log2(e1 / e2) > 1.7, (e1, e2)
    # multigrid preconditioning: 8x the cells costs less than 2x the iterations
    assert it2 < 2 * it1, (it1, it2)


def test_pure_neumann_problem_is_pinned_and_solvable():
    n = 8
    G = Geometry.from_vertices(tensor_grid(*(np.linspace(0, 1, n + 1),) * 3))
    ps = PressureSolver(G.shape, dict.fromkeys(ALL_D, 0), method="amg")
    ps.assemble(*(np.ascontiguousarray(G.g[d][..., d]) for d in range(3)))
    rng = np.random.default_rng(0)
    b = rng.standard_normal(ps.n)
    b -= b.mean()                                    # compatible right-hand side
    x = np.zeros(ps.n)
    ps.solve(b, x, rtol=1e-10)
    assert ps.last_residual < 1e-10
