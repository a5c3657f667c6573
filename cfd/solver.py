"""Unsteady incompressible laminar Navier–Stokes on a (moving) curvilinear grid (thesis §2.3.4).

Equations 2.4–2.7 in the finite-volume form of Eq. 2.8: Cartesian velocity components on a
collocated cell-centred grid, metrics of :mod:`cfd.metrics`, the grid velocity through the
swept volumes (Eqs. 2.9–2.11: u − x_τ).  Per time step (Euler implicit, PISO — Issa 1986, as
the thesis):

1. momentum predictor  a_P u_P + Σ a_nb u_nb = b − V ∇p^n.  Convection: implicit upwind plus
   a deferred correction to linear upwind (second order); diffusion: the orthogonal part
   J g^dd implicit, the cross terms of Eq. 2.17 explicit; solved by red–black Gauss–Seidel
   (diagonally dominant: the V/Δt term).
2. two PISO correctors: HbyA = H/a_P, face flux of HbyA (linear), the pressure equation
   −Σ (V/a_P)_f J g^dd (p_N − p_P) = −Σ HbyA_f·S (the Rhie–Chow-type compact Laplacian
   that keeps collocated pressure free of checkerboarding), conservative face fluxes
   φ = φ_HbyA − (V/a_P)_f J g^dd Δp, cell velocity u = HbyA − (V/a_P) ∇p.  Optionally
   (``nonorthogonal_correctors``) the pressure's cross terms of Eq. 2.17 (g^12 ...) enter the
   face flux explicitly, iterated within each corrector (``nonorthogonal_flux``).

Boundary conditions (§2.3.5) per side of the box: each velocity component Dirichlet or
zero-gradient, pressure Dirichlet (0) or zero-gradient; values scale with the ramped inflow
speed U(t) (Fig. 2.7: U from 0 to 1 with the cosine ramp of Eq. 2.3).  The zero-thickness
plate is the set of blocked k-faces: no flux, no-slip (wall velocity), zero normal pressure
gradient on each side.  Forces (Eq. 2.20's X_F and X_P) are summed over the blocked faces from
both sides, over ρU²L² (all variables non-dimensional: ρ = U = L = 1, ν = 1/Re).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sim.core.errors import SquidError

from . import operators as op
from .kernels import (
    _assemble_momentum,
    compute_hbya,
    correct_flux,
    correct_velocity,
    deferred_correction,
    fill_ghosts,
    fix_boundary_flux,
    gradient_walls,
    momentum_residual,
    nonorthogonal_flux,
    pressure_coefficients,
    rb_gauss_seidel,
    zero_blocked,
)
from .metrics import Geometry
from .pressure import SIDES, PressureSolver

TIME_SCHEMES = ("euler", "bdf2")


class DivergenceError(SquidError):
    """The solution blew up (NaN or unbounded); the last good checkpoint is kept."""


@dataclass
class SideBC:
    """One side of the box: per velocity component Dirichlet (value x U(t)) or zero-gradient."""

    vel_dirichlet: tuple = (True, True, True)
    vel_value: tuple = (0.0, 0.0, 0.0)   # multiplied by U(t) if ``ramped``
    p_dirichlet: bool = False            # p = 0 if True, else zero normal gradient
    ramped: bool = True


def wall(u=(0.0, 0.0, 0.0)):
    return SideBC((True, True, True), u, False, False)


def symmetry(axis: int):
    d = [False, False, False]
    d[axis] = True
    return SideBC(tuple(d), (0.0, 0.0, 0.0), False, False)


def flat_plate_bcs(lateral: str = "farfield") -> dict:
    """§2.3.5 with the pressure reference moved to the outlet (see docs/cfd.md).

    inlet u = U, v = w = 0, ∂p/∂n = 0; outlet zero-gradient velocity with p = 0; z = ±3:
    u = U, v = 0, w free, ∂p/∂n = 0; y = 0 symmetry; y = 3: u = U, w = 0, v free, ∂p/∂n = 0
    ("farfield") or a symmetry plane ("symmetry", for the spanwise-uniform Blasius case).
    A p = 0 far field lets the start-up ramp's acceleration pressure push the inflow out
    through z = ±3 (measured: half of it), so the far field has ∂p/∂n = 0.
    """
    far_z = SideBC((True, True, False), (1.0, 0.0, 0.0), False)
    far_y = SideBC((True, False, True), (1.0, 0.0, 0.0), False)
    return {
        "xmin": SideBC((True, True, True), (1.0, 0.0, 0.0), False),
        "xmax": SideBC((False, False, False), (0.0, 0.0, 0.0), True),
        "ymin": symmetry(1),
        "ymax": far_y if lateral == "farfield" else symmetry(1),
        "zmin": far_z,
        "zmax": far_z,
    }


def ramp(t: float, t_ramp: float) -> float:
    """U(t): ½ − ½ cos(π t / T) for t < T, then 1 (the start of Fig. 2.7, shape of Eq. 2.3)."""
    if t_ramp <= 0.0 or t >= t_ramp:
        return 1.0
    return 0.5 - 0.5 * np.cos(np.pi * t / t_ramp)



# ----------------------------------------------------------------------------- solver
@dataclass
class StepInfo:
    step: int
    time: float
    U: float
    momentum_residual: float
    continuity: float
    pressure_iterations: int
    friction_x: float = float("nan")
    pressure_x: float = float("nan")


@dataclass
class Forces:
    """Forces on the blocked faces (both sides) over ρU²L²: friction X_F, pressure X_P, and
    per surface strip (one value per plate i-column, summed over j)."""

    friction: np.ndarray           # (3,) total viscous force
    pressure: np.ndarray           # (3,) total pressure force
    strip_x: np.ndarray            # x of the strip centres
    strip_friction_x: np.ndarray   # X_F per strip
    strip_pressure_x: np.ndarray   # X_P per strip


@dataclass
class Solver:
    """Incompressible NS solver state and its PISO time step (see the module docstring)."""

    geom: Geometry
    blocked: np.ndarray
    bcs: dict
    re: float = 1.0e4
    dt: float = 0.01
    t_ramp: float = 1.0
    n_correctors: int = 2
    momentum_sweeps: int = 4
    p_rtol: float = 1e-3          # non-final correctors (pimpleFoam's anchor: relTol 0.01)
    p_final_rtol: float = 1e-6
    uwall: np.ndarray = field(default_factory=lambda: np.zeros(3))
    # AMG preconditioner: "grid" = built once per grid from the coefficients with rA = Δt (the
    # state-independent part, so restarts stay bit-identical and no per-step setup is paid);
    # "step" = rebuilt from the actual matrix every step
    precond: str = "grid"
    # moving grid: rebuild the hierarchy on every step whose count is a multiple of this (1 =
    # every step) and, between, only when CG slows down (PressureSolver.needs_rebuild).  The
    # schedule depends on the step count alone, so a run resumed from a checkpoint taken on a
    # multiple of it is bit-identical to an unbroken one (run_fins sets it to
    # gcd(steps per period, checkpoint interval)).  Thesis fin grid, one period: 1 rebuild and
    # the iterations of rebuilding every step, 0.98 against 1.32 s per step (notes/cfd.md).
    precond_refresh_every: int = 1
    pressure_method: str = "auto"
    parallel_min_cells: int = 30000
    # cells inside a thick body (a blocked index box, Model-4): (ni, nj, nk) bool, or None
    solid: np.ndarray | None = None
    # non-orthogonal correctors (OpenFOAM's nNonOrthogonalCorrectors, but 0 means none): 0 =
    # the compact orthogonal pressure Laplacian alone; K >= 1 = the explicit non-orthogonal
    # part of the face pressure flux (``nonorthogonal_flux``) is added and each PISO corrector
    # solves the pressure K + 1 times, that part from the previous solve's pressure.  Lagging
    # it by a whole corrector instead (one solve) is unstable: a lid-driven cavity on a grid
    # 53° non-orthogonal grew a smooth pressure mode 3x a step, where K = 1, 2, 3 run and agree.
    # The fin grids reach 44° at Θ 45°.  At 74° (beyond the ~70° where explicit corrections are
    # known to fail) every variant diverged, the compact one too.  See docs/cfd.md.
    nonorthogonal_correctors: int = 0
    # PIMPLE outer passes per step (OpenFOAM's nOuterCorrectors): 1 = PISO (the thesis's)
    n_outer: int = 1
    continuity_fix: bool = True
    # "euler": implicit Euler (the thesis's); "bdf2": second-order backward differences with
    # the GCL-consistent grid flux (3/2 swept^{n+1} − 1/2 sweptⁿ)/Δt (issue 17)
    time_scheme: str = "euler"
    convecting_flux: str = "relative"

    def __post_init__(self):
        ni, nj, nk = self.geom.shape
        ext = (ni + 2, nj + 2, nk + 2)
        self.nu = 1.0 / self.re
        self.t = 0.0
        self.step_count = 0
        self.u = np.zeros((3,) + ext)
        self.uold = np.zeros((3, ni, nj, nk))
        self.p = np.zeros(ext)
        self.phi = op.face_work(self.geom.shape)          # absolute volume fluxes U·S
        # φ_HbyA of the current corrector, for the non-orthogonal correctors' repeated solves
        self.phi_hbya = op.face_work(self.geom.shape) if self.nonorthogonal_correctors else None
        self.frel = op.face_work(self.geom.shape)         # relative to the grid motion
        self.sweep = op.face_work(self.geom.shape)        # swept volumes (zero: fixed grid)
        self.sweep_old = op.face_work(self.geom.shape)    # the previous step's
        self.gflux = op.face_work(self.geom.shape)        # grid flux x_τ·S of this step
        self.gflux_old = op.face_work(self.geom.shape)
        if self.time_scheme not in TIME_SCHEMES:
            raise ValueError(f"time_scheme must be one of {TIME_SCHEMES}, got {self.time_scheme!r}")
        if self.convecting_flux not in ("relative", "absolute"):
            raise ValueError(f"convecting_flux must be relative or absolute, got "
                             f"{self.convecting_flux!r}")
        self.uprev = np.zeros((3, ni, nj, nk))            # BDF2: u^{n-1}, V^{n-1}/Δt
        self.Vprev_dt = np.zeros((ni, nj, nk))
        self.Vtime = np.zeros((ni, nj, nk))
        self.Vtime_sum = np.zeros((ni, nj, nk))
        self._have_prev = False
        self.dwork = op.face_work(self.geom.shape)
        self.cp = op.face_work(self.geom.shape)
        self.Vold_dt = np.zeros((ni, nj, nk))
        self.aP = np.empty((3, ni, nj, nk))
        self.anb = np.empty((6, ni, nj, nk))
        self.b = np.empty((3, ni, nj, nk))
        self.src = np.zeros((3, ni, nj, nk))
        self.dc = np.zeros((3, ni, nj, nk))
        self.res = np.empty((3, ni, nj, nk))
        self.gradp = np.zeros((3, ni, nj, nk))
        self.gradu = np.zeros((3, 3, ni, nj, nk))
        self.cross = np.empty((ni, nj, nk))
        self.hbya = np.zeros((3,) + ext)
        self.rA = np.ones(ext)
        self.div = np.empty((ni, nj, nk))
        self.rhs3 = np.empty((ni, nj, nk))
        self.pvec = np.zeros(ni * nj * nk)
        self.kind = np.zeros((6, 3), dtype=np.bool_)
        self.base_val = np.zeros((6, 3))
        self.ramped = np.zeros(6, dtype=np.bool_)
        self.val = np.zeros((6, 3))
        pd = {}
        for s, name in enumerate(SIDES):
            bc = self.bcs[name]
            self.kind[s] = bc.vel_dirichlet
            self.base_val[s] = bc.vel_value
            self.ramped[s] = bc.ramped
            pd[name] = bc.p_dirichlet
        self.pkind = np.array([[pd[n]] for n in SIDES], dtype=np.bool_)
        self.pval = np.zeros((6, 1))
        self.ndir = np.array([self.kind[s, s // 2] for s in range(6)], dtype=np.bool_)
        self.pdir = self.pkind[:, 0].copy()
        self.psolver = PressureSolver(self.geom.shape, pd, method=self.pressure_method)
        self.history: list[StepInfo] = []
        # per blocked k-face wall velocity (no slip) and wall flux; a fixed plate has the
        # constant ``uwall`` and no flux; a moving fin case (cfd.fins) sets uwall_k each step
        self.uwall_k = np.empty((3, ni, nj, nk + 1))
        self.uwall_k[:] = np.asarray(self.uwall, dtype=float)[:, None, None, None]
        self.wall_flux = np.zeros((ni, nj, nk + 1))
        self.moving_walls = False
        self._own_geom = False          # self.geom is the caller's until the grid first moves
        self._walls(ni, nj, nk)

    # -- thick body: walls of the solid cells
    WALL_EPS = 1e-9     # pressure coupling of a wall face relative to a fluid face's

    def _walls(self, ni, nj, nk):
        """Face masks of a thick body (``solid`` cells): walls (fluid on one side, solid on the
        other: no slip, no flux, ∂p/∂n = 0, forces integrated) and closed faces (a solid cell
        on at least one side: zero flux).  Without a body every mask is empty and the step is
        the plate-only one."""
        sol = (np.zeros((ni, nj, nk), dtype=np.bool_) if self.solid is None
               else np.ascontiguousarray(self.solid, dtype=np.bool_))
        if sol.shape != (ni, nj, nk):
            raise ValueError(f"solid mask has shape {sol.shape}, the grid has {(ni, nj, nk)} cells")
        self.solid = sol
        self.has_solid = bool(sol.any())
        self.wall_i = np.zeros((ni + 1, nj, nk), dtype=np.bool_)
        self.wall_j = np.zeros((ni, nj + 1, nk), dtype=np.bool_)
        self.wall_kb = np.zeros((ni, nj, nk + 1), dtype=np.bool_)
        self.wall_i[1:-1] = sol[1:] ^ sol[:-1]
        self.wall_j[:, 1:-1] = sol[:, 1:] ^ sol[:, :-1]
        self.wall_kb[:, :, 1:-1] = sol[:, :, 1:] ^ sol[:, :, :-1]
        self.closed_i = np.zeros_like(self.wall_i)
        self.closed_j = np.zeros_like(self.wall_j)
        self.closed_k = np.zeros_like(self.wall_kb)
        self.closed_i[1:] |= sol
        self.closed_i[:-1] |= sol
        self.closed_j[:, 1:] |= sol
        self.closed_j[:, :-1] |= sol
        self.closed_k[:, :, 1:] |= sol
        self.closed_k[:, :, :-1] |= sol
        if (self.blocked & self.closed_k).any():
            raise ValueError("blocked plate faces inside or on a solid body")
        # the k-faces with no slip: the plate/fin's and the body's top and bottom
        self.wall_k = self.blocked | self.wall_kb
        self._solid_idx = np.nonzero(sol)
        # wall faces of the body for the forces: fluid cell, area vector sign, metric index
        self._body_faces = []
        for d, w in enumerate((self.wall_i, self.wall_j, self.wall_kb)):
            fi, fj, fk = np.nonzero(w)
            lo = [fi, fj, fk]
            lo[d] = lo[d] - 1                   # cell on the low side of face index f is f - 1
            lo_solid = sol[lo[0], lo[1], lo[2]]
            # the fluid cell: the high-side cell (index f) when the low side is solid
            ci = [a.copy() for a in lo]
            ci[d] = np.where(lo_solid, lo[d] + 1, lo[d])
            # force on the body = p_fluid S_out, S_out the area vector pointing into the body:
            # +S when the body is on the high side, −S when it is on the low side
            sign = np.where(lo_solid, -1.0, 1.0)
            self._body_faces.append((d, (fi, fj, fk), tuple(ci), sign))
        self._wall_metrics()

    def _wall_metrics(self):
        """On the body's walls the no-slip term's J g^dd is taken with the fluid cell's own
        volume, S·S/V_P (the distance to the wall is half the fluid cell), not the face mean
        of the fluid and the solid cell's volumes: the solid cell is not fluid, and on a
        stretched grid the mean would misplace the wall distance (the plate keeps the mean:
        it has fluid cells of equal size on both sides)."""
        if not self.has_solid:
            return
        G = self.geom
        for d, (fi, fj, fk), (ci, cj, ck), _ in self._body_faces:
            S = G.S[d][fi, fj, fk]
            G.g[d][fi, fj, fk, d] = (S * S).sum(-1) / G.V[ci + 1, cj + 1, ck + 1]

    # -- boundary values at time t
    def _set_bc_values(self, t):
        U = ramp(t, self.t_ramp)
        for s in range(6):
            self.val[s] = self.base_val[s] * (U if self.ramped[s] else 1.0)
        return U

    def _ghosts(self):
        fill_ghosts(self.u, self.kind, self.val)

    def _pghosts(self):
        fill_ghosts(self.p[None], self.pkind, self.pval)

    def set_uniform(self, U: float):
        """Initial field u = (U, 0, 0) (at rest if U = 0), consistent fluxes."""
        self.u[:] = 0.0
        self.u[0] = U
        if self.has_solid:
            si, sj, sk = self._solid_idx
            self.u[:, si + 1, sj + 1, sk + 1] = 0.0     # a thick body's cells are at rest
        self._set_bc_values(self.t)
        self._ghosts()
        op.face_flux_nb(self.u, *self.geom.S, *self.phi)
        self._fix_flux(self.u)

    def set_velocity(self, u_cells: np.ndarray):
        """Initial field: cell velocities (3, ni, nj, nk), consistent fluxes."""
        self.u[(slice(None),) + (slice(1, -1),) * 3] = u_cells
        self._set_bc_values(self.t)
        self._ghosts()
        op.face_flux_nb(self.u, *self.geom.S, *self.phi)
        self._fix_flux(self.u)

    def _fix_flux(self, u):
        fix_boundary_flux(*self.phi, u, *self.geom.S, self.kind, self.blocked, self.wall_flux,
                          self.closed_i, self.closed_j, self.closed_k)

    def _pcoef(self, G):
        pressure_coefficients(self.rA, *G.g, self.blocked, self.wall_i, self.wall_j,
                              self.wall_kb, self.WALL_EPS, *self.cp)

    # -- one time step
    def step(self, X_new: np.ndarray | None = None) -> StepInfo:
        """Advance one Δt, optionally onto new vertex positions ``X_new`` (a moving grid: the
        faces' swept volumes enter the convective fluxes, Eqs. 2.9–2.11's u − x_τ).  Small grids run the kernels on one thread: a parallel launch costs
        0.3–4 ms on a busy 2-core machine, more than the whole kernel on a few thousand cells."""
        import numba

        saved = numba.get_num_threads()
        numba.set_num_threads(saved if self.geom.V.size >= self.parallel_min_cells else 1)
        try:
            return self._step(X_new)
        finally:
            numba.set_num_threads(saved)

    def _step(self, X_new) -> StepInfo:
        """One Δt in the order of the module docstring: the old time levels, the grid motion,
        the time term's volumes, then per PIMPLE outer pass (one: PISO) the momentum equation
        and its predictor and the PISO correctors."""
        # BDF2 from the second step on (the first has no u^{n-1}: Euler)
        bdf2 = self.time_scheme == "bdf2" and self._have_prev
        self._keep_old_levels()
        self._move_grid(X_new, bdf2)
        dt_eff = self._time_term_volumes(bdf2)
        t_new = self.t + self.dt
        U = self._set_bc_values(t_new)
        self._ghosts()
        pits = 0
        for outer in range(self.n_outer):
            # PIMPLE: the outer passes re-assemble the momentum equation with the latest
            # conservative fluxes and velocity (the first pass is plain PISO)
            final_outer = outer == self.n_outer - 1
            self._momentum_equation(outer, bdf2, dt_eff, X_new is not None)
            r = self._momentum_predictor(monitor=outer == 0)
            if outer == 0:
                res0 = r
            for corr in range(self.n_correctors):
                final = final_outer and corr == self.n_correctors - 1
                pits += self._piso_corrector(outer == 0 and corr == 0, final, X_new is not None)
        return self._finish_step(t_new, U, res0, pits)

    def _keep_old_levels(self):
        """uⁿ, Vⁿ/Δt and the last step's swept volumes and grid fluxes (and for BDF2 the level
        before: u^{n-1}, V^{n-1}/Δt)."""
        inner = (slice(1, -1),) * 3
        if self.time_scheme == "bdf2":
            np.copyto(self.uprev, self.uold)            # u^{n-1}, V^{n-1}/Δt
            np.copyto(self.Vprev_dt, self.Vold_dt)
        self.uold[:] = self.u[(slice(None),) + inner]
        self.Vold_dt[:] = self.geom.V[inner] / self.dt
        for d in range(3):
            np.copyto(self.sweep_old[d], self.sweep[d])
            np.copyto(self.gflux_old[d], self.gflux[d])

    def _move_grid(self, X_new, bdf2: bool):
        """The new metrics, the faces' swept volumes and the grid flux x_τ·S (zero on a fixed
        grid: ``X_new`` None), and the moving wall's flux."""
        dt = self.dt
        if X_new is None:
            for d in range(3):
                self.sweep[d][:] = 0.0
                self.gflux[d][:] = 0.0
            return
        # new metrics, in place (numba, bit-identical to Geometry.from_vertices) in the
        # solver's own arrays: the geometry it was given may still be the caller's
        old_E = self.geom.E
        if not self._own_geom:
            self.geom = Geometry.empty(self.geom.shape)
            self._own_geom = True
        self.geom.update(X_new)
        self._wall_metrics()
        for d, s in enumerate(self.geom.swept(old_E)):
            self.sweep[d][:] = s
            # the grid flux x_τ·S the time scheme's GCL needs: swept/Δt (Euler) or
            # (3/2 swept^{n+1} − 1/2 sweptⁿ)/Δt (BDF2: Σ_f = (3V^{n+1} − 4Vⁿ + V^{n-1})/2Δt)
            if bdf2:
                np.multiply(self.sweep[d], 1.5 / dt, out=self.gflux[d])
                self.gflux[d][...] -= (0.5 / dt) * self.sweep_old[d]
            else:
                np.multiply(self.sweep[d], 1.0 / dt, out=self.gflux[d])
        if self.moving_walls:
            # the wall face moves with the grid: its flux is its grid flux
            np.copyto(self.wall_flux, self.gflux[2])
            self.wall_flux[~self.blocked] = 0.0

    def _time_term_volumes(self, bdf2: bool) -> float:
        """The time term: Euler (V^{n+1}u^{n+1} − Vⁿuⁿ)/Δt, or BDF2
        (3V^{n+1}u^{n+1} − 4Vⁿuⁿ + V^{n-1}u^{n-1})/2Δt: the diagonal V/dt_eff, the old levels
        in b (Vⁿ/Δt·uⁿ through the kernel, the rest in src).  Returns dt_eff."""
        dt = self.dt
        dt_eff = 2.0 * dt / 3.0 if bdf2 else dt
        if bdf2:
            np.multiply(self.Vold_dt, 2.0, out=self.Vtime)
            np.multiply(self.Vprev_dt, -0.5, out=self.Vtime_sum)
            self.Vtime_sum += self.Vtime                # Σ of the old levels' volumes / Δt
        else:
            np.copyto(self.Vtime, self.Vold_dt)
            np.copyto(self.Vtime_sum, self.Vold_dt)
        return dt_eff

    def _momentum_equation(self, outer: int, bdf2: bool, dt_eff: float, moving: bool):
        """a_P, a_nb and b of the momentum equation with the convecting flux of this pass."""
        G = self.geom
        inner = (slice(1, -1),) * 3
        # the convecting flux relative to the moving grid, φ − x_τ·S = φ − swept/Δt.  The
        # first pass has only last step's φⁿ: lagging the relative flux φⁿ − sweptⁿ/Δt
        # (``convecting_flux`` "relative") keeps it zero through a moving wall and across
        # the cells that move with the wall; lagging the absolute flux ("absolute", before
        # issue 17) makes fluid cross them at the wall's acceleration × Δt/2 (measured:
        # −26 % wall-shear amplitude on the heaving Stokes plate, cfd.stokes)
        gf = (self.gflux_old if outer == 0 and self.convecting_flux == "relative"
              else self.gflux)
        for d in range(3):
            np.subtract(self.phi[d], gf[d], out=self.frel[d])   # φ − x_τ·S
        # explicit parts: cross diffusion (Eq. 2.17's g^12 ... terms) and deferred correction
        for c in range(3):
            gradient_walls(self.u[c], *G.S, G.V, self.wall_i, self.wall_j, self.wall_k,
                           self.solid, 1, self.uwall_k[c], self.gradu[c])
            op.diffusive_flux_nb(self.u[c], *G.g, *self.dwork, True)
            zero_blocked(self.dwork[2], self.wall_k)
            if self.has_solid:
                zero_blocked(self.dwork[0], self.wall_i)
                zero_blocked(self.dwork[1], self.wall_j)
            op.divergence_nb(*self.dwork, G.V, self.cross)
            np.multiply(self.cross, G.V[inner], out=self.src[c])
            self.src[c] *= self.nu
        deferred_correction(*self.frel, self.u, self.gradu, G.C, *G.Cf, self.blocked, self.dc)
        self.src += self.dc
        if bdf2:
            self.src -= (0.5 * self.Vprev_dt)[None] * self.uprev
        _assemble_momentum(*self.frel, *G.g, G.V, self.Vtime, dt_eff, self.nu, self.u,
                           self.uold,
                           self.kind, self.val, self.wall_i, self.wall_j, self.wall_k,
                           self.solid, self.uwall_k, self.src, self.aP, self.anb, self.b)
        if moving and outer == 0 and self.continuity_fix:
            self._drop_flux_imbalance(G, dt_eff)

    def _momentum_predictor(self, monitor: bool) -> float:
        """Gauss–Seidel sweeps with the old pressure gradient; with ``monitor`` (the first
        pass) returns the relative residual before them, else NaN."""
        G = self.geom
        self._pghosts()
        self._grad_p(G)
        res0 = float("nan")
        if monitor:
            momentum_residual(self.u, self.aP, self.anb, self.b, self.gradp, G.V, self.res)
            res0 = float(np.abs(self.res).max() / max(np.abs(self.b).max(), 1e-300))
        for _ in range(self.momentum_sweeps):
            rb_gauss_seidel(self.u, self.aP, self.anb, self.b, self.gradp, G.V, 0)
            rb_gauss_seidel(self.u, self.aP, self.anb, self.b, self.gradp, G.V, 1)
        self._ghosts()
        return res0

    def _piso_corrector(self, first: bool, final: bool, moving: bool) -> int:
        """One PISO corrector: HbyA, its face flux, the pressure equation (K + 1 solves with K
        non-orthogonal correctors), the conservative flux and the velocity.  ``first``: the
        step's first corrector (the preconditioner's refresh point); ``final``: the last
        corrector of the last outer pass (the final tolerance).  Returns CG iterations."""
        G = self.geom
        inner = (slice(1, -1),) * 3
        pits = 0
        compute_hbya(self.u, self.aP, self.anb, self.b, G.V, self.hbya, self.rA)
        fill_ghosts(self.hbya, self.kind, self.val)
        for north in range(self.nonorthogonal_correctors + 1):
            if north == 0:
                op.face_flux_nb(self.hbya, *G.S, *self.phi)
                self._fix_flux(self.hbya)
            if self.nonorthogonal_correctors:
                # φ_HbyA is kept for the corrector's later solves (HbyA does not change)
                for d in range(3):
                    if north == 0:
                        np.copyto(self.phi_hbya[d], self.phi[d])
                    else:
                        np.copyto(self.phi[d], self.phi_hbya[d])
                if north:
                    self._grad_p(G)
                nonorthogonal_flux(*self.phi, self.gradp, G.C, *G.S, *G.g, self.rA,
                                   self.blocked, self.closed_i, self.closed_j,
                                   self.closed_k)
            if north == 0:
                self._pcoef(G)
                self._ndir_zero_coefficients()
                if not self.psolver.direct and first:
                    self._preconditioner(moving)
                self.psolver.assemble(*self.cp)
            op.divergence_nb(*self.phi, G.V, self.div)
            np.multiply(self.div, G.V[inner], out=self.rhs3)
            self.rhs3 *= -1.0
            rhs = self.rhs3.reshape(-1)
            self.pvec[:] = self.p[inner].ravel()
            last_solve = final and north == self.nonorthogonal_correctors
            self.psolver.solve(rhs, self.pvec,
                               rtol=self.p_final_rtol if last_solve else self.p_rtol)
            pits += self.psolver.last_iterations
            self.p[inner] = self.pvec.reshape(G.shape)
            self._pghosts()
        correct_flux(*self.phi, self.p, *self.cp, self.pdir, self.ndir)
        if self.has_solid:
            # the walls' weak pressure link (WALL_EPS) must not leave flux in the body
            self._fix_flux(self.hbya)
        self._grad_p(G)
        correct_velocity(self.u, self.hbya, self.rA, self.gradp)
        self._ghosts()
        return pits

    def _finish_step(self, t_new: float, U: float, res0: float, pits: int) -> StepInfo:
        """Continuity, the time and counters, the divergence check, forces, the history."""
        G = self.geom
        inner = (slice(1, -1),) * 3
        op.divergence_nb(*self.phi, G.V, self.div)
        np.multiply(self.div, G.V[inner], out=self.rhs3)
        cont = float(np.abs(self.rhs3, out=self.rhs3).sum())
        self.t = t_new
        self.step_count += 1
        self._have_prev = True
        if not np.isfinite(res0) or not np.isfinite(self.u).all() or np.abs(self.u).max() > 1e3:
            raise DivergenceError(
                f"solution diverged at step {self.step_count} (t = {self.t:.4g}): "
                "non-finite or unbounded velocity; reduce the time step")
        f = self.forces() if (self.blocked.any() or self.has_solid) else None
        info = StepInfo(self.step_count, self.t, U, res0, cont, pits,
                        float(f.friction[0]) if f else float("nan"),
                        float(f.pressure[0]) if f else float("nan"))
        self.history.append(info)
        return info

    def _drop_flux_imbalance(self, G, dt_eff):
        """The first pass convects with a lagged flux whose divergence is not this step's
        −ΔV/Δt (the GCL balance the time term needs): lagged relative fluxes carry last step's
        volume change, lagged absolute ones pass through the moving wall (the assembly drops
        the wall faces).  A uniform velocity is then no longer kept.  The implicit
        −(Σ_f F_f + ΔV/Δt) u_P over the faces the assembly convects through restores that (the
        non-conservative form; zero once the fluxes are consistent)."""
        inner = (slice(1, -1),) * 3
        fk = self.frel[2]
        saved = fk[self.wall_k].copy()
        fk[self.wall_k] = 0.0
        op.divergence_nb(*self.frel, G.V, self.div)
        fk[self.wall_k] = saved
        imb = self.div * G.V[inner] + (G.V[inner] / dt_eff - self.Vtime_sum)
        if self.has_solid:
            imb[self.solid] = 0.0
        self.aP -= imb[None]

    def set_vertices(self, X: np.ndarray) -> None:
        """Put the solver on the vertices X without a time step (a resumed moving-grid run)."""
        self.geom = Geometry.from_vertices(X)
        self._own_geom = True
        self._wall_metrics()

    def _grad_p(self, G):
        gradient_walls(self.p, *G.S, G.V, self.wall_i, self.wall_j, self.wall_k, self.solid, 0,
                       self.wall_flux, self.gradp)

    def _preconditioner(self, grid_moved: bool):
        refresh = grid_moved and (self.step_count % max(1, self.precond_refresh_every) == 0
                                  or self.psolver.needs_rebuild())
        if self.precond == "step" or self.psolver.M is None or refresh:
            if self.precond == "grid":
                # coefficients with rA = Δt everywhere: depends on the grid only
                self.rA[:] = self.dt
                self._pcoef(self.geom)
                self._ndir_zero_coefficients()
                self.psolver.assemble(*self.cp)
                self.psolver.rebuild()
                compute_hbya(self.u, self.aP, self.anb, self.b, self.geom.V, self.hbya, self.rA)
                self._pcoef(self.geom)
                self._ndir_zero_coefficients()
            else:
                self.psolver.M = None

    def _ndir_zero_coefficients(self):
        """Sides with prescribed normal velocity have a fixed flux: no pressure correction."""
        ci, cj, ck = self.cp
        if self.ndir[0]:
            ci[0] = 0.0
        if self.ndir[1]:
            ci[-1] = 0.0
        if self.ndir[2]:
            cj[:, 0] = 0.0
        if self.ndir[3]:
            cj[:, -1] = 0.0
        if self.ndir[4]:
            ck[:, :, 0] = 0.0
        if self.ndir[5]:
            ck[:, :, -1] = 0.0

    # -- forces over the plate (Eq. 2.20's X_F, X_P), over ρU²L²
    def face_forces(self):
        """Per blocked face: (ii, jj, kk, viscous (3, m), pressure (3, m)) over ρU²L²."""
        G = self.geom
        ii, jj, kk = np.nonzero(self.blocked)
        S = G.S[2][ii, jj, kk]
        g = G.g[2][ii, jj, kk, 2]
        up = self.u[:, ii + 1, jj + 1, kk + 1]       # cell above the face
        lo = self.u[:, ii + 1, jj + 1, kk]           # cell below
        w = self.uwall_k[:, ii, jj, kk]
        # viscous force on the plate = ν · 2 J g^33 (u_cell − u_wall), per side (the same
        # half-cell wall gradient the momentum equation uses, so forces and fluxes agree)
        fv = self.nu * 2.0 * g * ((up - w) + (lo - w))
        pu = self.p[ii + 1, jj + 1, kk + 1]
        pl = self.p[ii + 1, jj + 1, kk]
        fp = (pl - pu) * S.T
        return ii, jj, kk, fv, fp

    def body_face_forces(self):
        """Per wall face of the thick body: (i column of the fluid cell, viscous (3, m),
        pressure (3, m)) over ρU²L²; the same half-cell wall gradient ν · 2 J g^dd (u − 0) as the
        momentum equation's no-slip term (the body is fixed) and p of the fluid cell on the
        wall's area vector pointing into the body."""
        G = self.geom
        cols, fvs, fps = [], [], []
        for d, (fi, fj, fk), (ci, cj, ck), sign in self._body_faces:
            S = G.S[d][fi, fj, fk]
            g = G.g[d][fi, fj, fk, d]
            uf = self.u[:, ci + 1, cj + 1, ck + 1]
            fvs.append(self.nu * 2.0 * g * uf)
            fps.append(sign * self.p[ci + 1, cj + 1, ck + 1] * S.T)
            cols.append(ci)
        if not cols:
            return np.zeros(0, dtype=np.int64), np.zeros((3, 0)), np.zeros((3, 0))
        return np.concatenate(cols), np.concatenate(fvs, 1), np.concatenate(fps, 1)

    def forces(self) -> Forces:
        """Totals and strips over every wall: the plate's (or fin's) blocked faces from both
        sides, and a thick body's walls (strips by the i column of the fluid cell)."""
        G = self.geom
        ii, jj, kk, fv, fp = self.face_forces()
        if self.has_solid:
            bi, bv, bp = self.body_face_forces()
            ii = np.concatenate([ii, bi])
            fv = np.concatenate([fv, bv], 1)
            fp = np.concatenate([fp, bp], 1)
        cols = np.unique(ii)
        sx = np.array([G.Cf[2][c, 0, 0, 0] for c in cols])
        sfx = np.array([fv[0, ii == c].sum() for c in cols])
        spx = np.array([fp[0, ii == c].sum() for c in cols])
        return Forces(fv.sum(1), fp.sum(1), sx, sfx, spx)

    # -- checkpoints (bit-identical resume)
    def state(self) -> dict:
        return {"u": self.u, "p": self.p, "phi_i": self.phi[0], "phi_j": self.phi[1],
                "phi_k": self.phi[2], "t": np.array(self.t), "step": np.array(self.step_count),
                "sweep_i": self.sweep[0], "sweep_j": self.sweep[1], "sweep_k": self.sweep[2],
                "gflux_i": self.gflux[0], "gflux_j": self.gflux[1], "gflux_k": self.gflux[2],
                "uold": self.uold, "Vold_dt": self.Vold_dt}

    def load_state(self, st: dict):
        self.u[:] = st["u"]
        self.p[:] = st["p"]
        for d, key in enumerate(("phi_i", "phi_j", "phi_k")):
            self.phi[d][:] = st[key]
        for d, key in enumerate(("sweep_i", "sweep_j", "sweep_k")):
            # the last step's swept volumes (the next step's lagged relative flux); a checkpoint
            # of an older version has none: a static grid's zero
            self.sweep[d][:] = st[key] if key in st else 0.0
        for d, key in enumerate(("gflux_i", "gflux_j", "gflux_k")):
            self.gflux[d][:] = st[key] if key in st else self.sweep[d] / self.dt
        self._have_prev = "uold" in st and int(st["step"]) > 0
        if "uold" in st:
            self.uold[:] = st["uold"]
            self.Vold_dt[:] = st["Vold_dt"]
        self.t = float(st["t"])
        self.step_count = int(st["step"])
        self._set_bc_values(self.t)
        self.psolver.M = None
