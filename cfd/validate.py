"""The CFD solver against known answers: `squidctl cfd validate [--level quick|full]`.

The test suite asserts the same physics on the smallest grids that still show it; this runs the
checks a user would cite, each with its measured value, the reference and where it comes from,
and the tolerance it is held to:

* discrete operators (Eq. 2.8's finite-volume forms of the gradient, divergence, convection and
  the Laplacian with its cross terms, Eq. 2.17) against a manufactured solution on a smoothly
  distorted 3-D grid: observed order between 16³ and 32³ cells;
* the geometric conservation law: uniform flow kept by the full solver on a grid deforming in
  time (Eqs. 2.9–2.11's grid velocity), and on the fin grid moved by the fin (Eqs. 2.1–2.3);
* the lid-driven cavity at Re 100 against Ghia, Ghia & Shin (1982), Table I;
* the flat plate of §2.3.3.1 from rest to steady friction against Blasius with the
  trailing-edge term of Jobe & Burggraf (1974) (Fig. 2.7: "agreed well");
* Stokes' second problem on a heaving, deforming grid (:mod:`cfd.stokes`): the wall shear of
  a plate oscillating in its plane while it heaves through a stream, against the exact
  answer, with the lagged absolute flux of before issue 17 beside it;
* (full) the cavity on a grid sheared 53° from orthogonal with the non-orthogonal correction,
  and the plate's friction on the thesis grid's x–z plane and on the finest preset.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass

import numpy as np

from . import operators as op
from .grid import box_grid, tensor_grid
from .metrics import Geometry
from .solver import Solver, flat_plate_bcs, symmetry, wall

# Ghia, Ghia & Shin (1982), J. Comput. Phys. 48, Table I: u on the vertical centreline, Re = 100
GHIA_RE100 = np.array([
    [0.9766, 0.84123], [0.9688, 0.78871], [0.9609, 0.73722], [0.9531, 0.68717],
    [0.8516, 0.23151], [0.7344, 0.00332], [0.6172, -0.13641], [0.5000, -0.20581],
    [0.4531, -0.21090], [0.2813, -0.15662], [0.1719, -0.10150], [0.1016, -0.06434],
    [0.0703, -0.04775], [0.0625, -0.04192], [0.0547, -0.03717]])


# ----------------------------------------------------------------------------- test problems
def mapped_vertices(n: int, ghost: bool = True, t: float = 0.0) -> np.ndarray:
    """A smoothly distorted unit cube (n cells a side); with ghost=True one extra vertex
    layer from the same mapping, so the ghost cells lie on the smooth map too."""
    h = 1.0 / n
    m = np.arange(-1, n + 2) if ghost else np.arange(n + 1)
    s = m * h
    X = tensor_grid(s, s, s)
    xi, eta, zeta = X[..., 0].copy(), X[..., 1].copy(), X[..., 2].copy()
    a = 0.06 * (1.0 + t)
    X[..., 0] = xi + a * np.sin(2 * np.pi * eta) * np.sin(2 * np.pi * zeta) + 0.05 * np.sin(np.pi * xi)
    X[..., 1] = eta + a * np.sin(2 * np.pi * zeta) * np.sin(2 * np.pi * xi)
    X[..., 2] = zeta + a * np.sin(2 * np.pi * xi) * np.sin(2 * np.pi * eta) + 0.04 * zeta ** 2
    return X


def mms_errors(n: int) -> dict:
    """Max errors of the numba operators against the analytic values of φ = sin x cos y e^z
    and u = (sin x cos z, x sin y, y cos z) on ``mapped_vertices(n)``."""
    G = Geometry.from_vertices(mapped_vertices(n), extended=True)
    x, y, z = G.C[..., 0], G.C[..., 1], G.C[..., 2]
    phi = np.sin(x) * np.cos(y) * np.exp(z)
    inner = (slice(1, -1),) * 3
    xi, yi, zi = x[inner], y[inner], z[inner]
    ex_phi = phi[inner]
    errs = {}
    out = np.empty(G.shape)
    op.laplacian_nb(phi, G.g, G.V, out, op.face_work(G.shape))     # Δφ = (−1 −1 +1) φ
    errs["laplacian"] = float(np.abs(out + ex_phi).max())
    grad = np.empty((3,) + G.shape)
    op.gradient_nb(phi, *G.S, G.V, grad)
    ex = np.stack([np.cos(xi) * np.cos(yi) * np.exp(zi), -np.sin(xi) * np.sin(yi) * np.exp(zi),
                   ex_phi])
    errs["gradient"] = float(np.abs(grad - ex).max())
    u = np.stack([np.sin(x) * np.cos(z), np.sin(y) * x, np.cos(z) * y])
    F = op.face_work(G.shape)
    op.face_flux_nb(u, *G.S, *F)
    op.divergence_nb(*F, G.V, out)
    divu = np.cos(xi) * np.cos(zi) + np.cos(yi) * xi - np.sin(zi) * yi
    errs["divergence"] = float(np.abs(out - divu).max())
    op.convection_nb(*F, phi, G.V, out)                              # div(u φ)
    conv = (u[(slice(None),) + inner] * ex).sum(0) + ex_phi * divu
    errs["convection"] = float(np.abs(out - conv).max())
    return errs


def wavy_vertices(X: np.ndarray, t: float) -> np.ndarray:
    """Interior vertices displaced smoothly in time; the boundary stays put."""
    Y = X.copy()
    lo, hi = X.min(axis=(0, 1, 2)), X.max(axis=(0, 1, 2))
    s = (X - lo) / (hi - lo)
    bump = np.sin(np.pi * s[..., 0]) * np.sin(np.pi * s[..., 2])
    Y[..., 0] += 0.05 * np.sin(3.0 * t) * bump
    Y[..., 2] += 0.04 * np.sin(2.0 * t) * bump * np.cos(np.pi * s[..., 0])
    return Y


def lid_driven_cavity(n: int = 32, re: float = 100.0, dt: float = 0.02, skew: float = 0.0,
                      nonorthogonal_correctors: int = 0, steps: int = 0) -> Solver:
    """Unit cavity in the x–z plane (one cell spanwise), lid u = 1 at z = 1, started at rest and
    advanced ``steps`` time steps (900 of Δt 0.02 on 32²: t = 18, steady to < 1e-5).  ``skew``
    shears the interior grid lines (boundary fixed): 0.04 → 28°, 0.08 → 53° from orthogonal."""
    g = box_grid((n, 1, n), (1.0, 0.1, 1.0))
    X = g.X.copy()
    if skew:
        s, z = g.X[..., 0], g.X[..., 2]
        X[..., 0] += skew * np.sin(2 * np.pi * z) * np.sin(np.pi * s)
        X[..., 2] += skew * np.sin(2 * np.pi * s) * np.sin(np.pi * z)
    bcs = dict(xmin=wall(), xmax=wall(), ymin=symmetry(1), ymax=symmetry(1), zmin=wall(),
               zmax=wall((1.0, 0.0, 0.0)))
    sv = Solver(Geometry.from_vertices(X), np.zeros((n, 1, n + 1), dtype=bool), bcs, re=re,
                dt=dt, t_ramp=0.0, nonorthogonal_correctors=nonorthogonal_correctors)
    sv.set_uniform(0.0)
    for _ in range(steps):
        sv.step()
    return sv


def cavity_error_vs_ghia(sv: Solver) -> float:
    """Max |u − Ghia| on the vertical line x = 0.5 at Ghia's points inside the cell centres
    (scattered cubic interpolation, so sheared grids are sampled the same way)."""
    from scipy.interpolate import griddata

    C = sv.geom.C[1:-1, 1, 1:-1]
    u = griddata((C[..., 0].ravel(), C[..., 2].ravel()), sv.u[0, 1:-1, 1, 1:-1].ravel(),
                 (np.full(len(GHIA_RE100), 0.5), GHIA_RE100[:, 0]), method="cubic")
    err = np.abs(u - GHIA_RE100[:, 1])
    return float(err[np.isfinite(err)].max())


# ----------------------------------------------------------------------------- checks
@dataclass
class Check:
    name: str
    quantity: str
    measured: float
    reference: str
    tolerance: str
    passed: bool
    seconds: float
    source: str

    def to_dict(self) -> dict:
        return asdict(self)


def _timed(fn):
    def run():
        t0 = time.perf_counter()
        check = fn()
        check.seconds = time.perf_counter() - t0
        return check
    run.__name__ = fn.__name__
    run.__doc__ = fn.__doc__
    return run


@_timed
def operator_order() -> Check:
    """Manufactured solution, distorted 3-D grid, 16³ → 32³ cells: every operator second order."""
    e1, e2 = mms_errors(16), mms_errors(32)
    orders = {k: float(np.log2(e1[k] / e2[k])) for k in e1}
    worst = min(orders, key=orders.get)
    return Check("operator order", f"lowest observed order ({worst})", orders[worst],
                 "2 (second-order FV)", ">= 1.8", orders[worst] >= 1.8, 0.0,
                 "manufactured solution on a smoothly distorted cube")


def run_free_stream_moving_grid(steps: int = 10):
    """Uniform flow U = 1 on a box whose interior deforms in time (``wavy_vertices``), through
    the full solver: (solver, last StepInfo)."""
    g = box_grid((10, 3, 8), (2.0, 0.5, 1.5))
    s = Solver(Geometry.from_vertices(g.X), np.zeros((10, 3, 9), dtype=bool),
               flat_plate_bcs("symmetry"), re=100.0, dt=0.05, t_ramp=0.0)
    s.set_uniform(1.0)
    for k in range(1, steps + 1):
        info = s.step(wavy_vertices(g.X, k * s.dt))
    return s, info


def run_free_stream_fin_grid(steps: int = 12, theta: float = 45.0):
    """Uniform flow through the tiny fin grid moved by the fin (Eqs. 2.1–2.3), the fin made
    permeable (no blocked faces): only the GCL and the grid fluxes act.  (solver, last
    StepInfo, largest vertex displacement)."""
    from .fin_grid import fin_grid
    from .fin_motion import FinMotion

    g = fin_grid("tiny", ar=0.1)
    m = FinMotion(g, n=4.0, theta_deg=theta)
    s = Solver(Geometry.from_vertices(g.X), np.zeros_like(g.blocked_k()), flat_plate_bcs(),
               re=1e4, dt=1.0 / 80, t_ramp=0.0)
    s.set_uniform(1.0)
    for _ in range(steps):
        info = s.step(m.grid_at(s.t + s.dt))
    return s, info, float(np.abs(s.geom.E[1:-1, 1:-1, 1:-1] - g.X).max())


def _uniform_deviation(s: Solver) -> float:
    inner = s.u[:, 1:-1, 1:-1, 1:-1]
    return float(max(np.abs(inner[0] - 1.0).max(), np.abs(inner[1:]).max()))


@_timed
def free_stream_moving_grid() -> Check:
    """The full solver keeps uniform flow on a grid deforming in time (the GCL)."""
    dev = _uniform_deviation(run_free_stream_moving_grid()[0])
    return Check("free stream, moving grid", "max |u − U∞| after 10 steps", dev, "0",
                 "< 1e-10", dev < 1e-10, 0.0, "geometric conservation law (Eqs. 2.9–2.11)")


@_timed
def free_stream_fin_grid() -> Check:
    """Uniform flow through the fin grid moved by a Θ 45° fin (the fin made permeable)."""
    dev = _uniform_deviation(run_free_stream_fin_grid()[0])
    return Check("free stream, fin grid", "max |u − U∞|, Θ 45° fin, 12 steps", dev, "0",
                 "< 1e-10", dev < 1e-10, 0.0, "grid moved by Eqs. 2.1–2.3")


@_timed
def stokes_moving_wall() -> Check:
    """Stokes' second problem at the fin's Re, frequency and tip heave, on a heaving grid."""
    from .stokes import oscillating_plate

    r = oscillating_plate()
    old = oscillating_plate(convecting_flux="absolute", continuity_fix=False)
    ok = r.rms_error_over_amplitude < 0.06 and abs(r.mean_over_amplitude) < 0.01
    return Check("Stokes plate, heaving grid", "rms(X_F − exact)/amplitude, last period",
                 r.rms_error_over_amplitude, "0 (Stokes 1851: exact wall shear)",
                 "< 0.06, |mean|/amplitude < 0.01", ok, 0.0,
                 f"amplitude {r.amplitude_error_pct:+.1f} %, phase {r.phase_error_deg:+.1f}°, "
                 f"mean {r.mean_over_amplitude:+.4f}; Euler, {r.steps_per_period} steps a period; "
                 f"absolute-flux lag (before issue 17): {old.rms_error_over_amplitude:.3f}")


def _cavity_check(n: int, dt: float, steps: int, bound: float) -> Check:
    err = cavity_error_vs_ghia(lid_driven_cavity(n, dt=dt, steps=steps))
    return Check(f"cavity {n}x{n}, Re 100", "max |u − Ghia| on x = 0.5 (lid = 1)", err,
                 "Ghia, Ghia & Shin 1982, Table I (129² cells)", f"< {bound:g}", err < bound,
                 0.0, "lid-driven cavity, steady by t = 18")


@_timed
def cavity() -> Check:
    """Re-100 cavity on 32² cells against Ghia et al. (about 1 % of the lid speed)."""
    return _cavity_check(32, 0.02, 900, 0.01)


@_timed
def cavity_skewed() -> Check:
    """The cavity on a grid sheared up to 53°, with and without the non-orthogonal correction."""
    errs = [cavity_error_vs_ghia(lid_driven_cavity(32, skew=0.08, nonorthogonal_correctors=k,
                                                   steps=900)) for k in (0, 1)]
    return Check("cavity, 53° skewed grid", "max |u − Ghia|, one non-orthogonal corrector",
                 errs[1], f"without the correction: {errs[0]:.4f}", "< 0.004 and < without",
                 errs[1] < 0.004 and errs[1] < errs[0], 0.0, "docs/cfd.md, non-orthogonal part")


def _blasius_check(grid: str, bound_pct: float) -> Check:
    from .blasius import run_blasius

    r = run_blasius(grid, re=1.0e4)
    err = r.error_vs_blasius_te_pct
    return Check(f"flat plate, grid {grid}", "C_F, both sides (Re 10⁴)", r.friction_coefficient,
                 f"{r.blasius_te:.5f} (Blasius + trailing-edge term)",
                 f"within ±{bound_pct:g} %", abs(err) <= bound_pct and r.converged, 0.0,
                 f"{err:+.2f} %; {r.cells} cells, {r.steps} steps (Fig. 2.7)")


@_timed
def blasius_coarse() -> Check:
    """The coarse plate grid (a few thousand cells) to within 8 % of Blasius."""
    return _blasius_check("coarse", 8.0)


@_timed
def blasius_thesis2d() -> Check:
    """The thesis grid's x–z plane (Table 2.2's points on the plate) to within 2 %."""
    return _blasius_check("thesis2d", 2.0)


@_timed
def blasius_fine() -> Check:
    """The finest preset to within 1.5 %."""
    return _blasius_check("fine", 1.5)


LEVELS = {
    "quick": (operator_order, free_stream_moving_grid, free_stream_fin_grid,
              stokes_moving_wall, cavity, blasius_coarse),
    "full": (operator_order, free_stream_moving_grid, free_stream_fin_grid,
             stokes_moving_wall, cavity, cavity_skewed, blasius_coarse, blasius_thesis2d, blasius_fine),
}


def run_validation(level: str = "quick", progress=None) -> list[Check]:
    """Every check of ``level`` in order; ``progress(k, total, name)`` before each."""
    from sim.core.errors import InputError

    if level not in LEVELS:
        raise InputError(f"unknown level {level!r}; choose one of {', '.join(LEVELS)}")
    checks = LEVELS[level]
    out = []
    for k, fn in enumerate(checks):
        if progress is not None:
            progress(k, len(checks), fn.__name__)
        out.append(fn())
    return out
