"""Stokes' second problem on a moving, deforming grid: a moving-wall case with an exact answer.

An infinite zero-thickness plate (both sides wetted) oscillates in its own plane with the
velocity u_w(t) = U_f + U_0 cos ωt and heaves normal to itself, z_p(t) = A sin ωt, while the
whole fluid also moves at U_f in x (a Galilean frame velocity: the fin's situation, a wall
moving through a stream).  In the plate's heaving frame ζ = z − z_p(t) the heave is a uniform
motion of the whole fluid (w = ż_p everywhere, the pressure gradient −z̈_p ρ accelerates it) and
the x-momentum equation is Stokes' (1851) ∂u/∂t = ν ∂²u/∂ζ², so exactly

    u(ζ, t) = U_f + U_0 e^{−|ζ|/δ} cos(ωt − |ζ|/δ),   δ = √(2ν/ω),
    τ_w(t)  = ν ∂u/∂|ζ| (0, t) = ν U_0 (sin ωt − cos ωt)/δ    per side (x-force on the plate),

so the x friction on the plate of area A_p (both sides) is 2 A_p τ_w: its mean is zero and its
amplitude √2·2 A_p ν U_0/δ.  Neither U_f nor the heave changes it.

The grid heaves with the plate and deforms: z(t) = z0 + z_p(t)(1 + β sin(π z0/H)), the domain's
z sides moving with the plate (the fluid there enters and leaves at ż_p) and the cells between
stretched and squeezed periodically by up to ``stretch`` (the fin grid's near-wall cells
likewise move with the wall).  Boundaries: x sides zero-gradient (the flow is uniform in x),
y sides symmetry, z = ±H: u = (U_f, 0, free), p = 0 (each half of the domain needs its own
pressure level: the plate spans the whole box; the fluid columns heave with it).

At the fin's parameters (Re 10⁴, n = ω/2π = 4, fin-tip heave A = 0.05, stream U_f = 1) this
is the layer the moving fin carries (δ = 0.0028, notes/cfd_fins.md); the check of issue 17.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass

import numpy as np

from sim.core.errors import InputError

from .grid import fit_vinokur, tensor_grid
from .metrics import Geometry
from .solver import SideBC, Solver, symmetry


@dataclass
class StokesResult:
    re: float
    n: float
    delta: float                      # Stokes-layer thickness √(2ν/ω)
    dz_wall: float
    cells: int
    steps_per_period: int
    periods: int
    heave: float
    frame_velocity: float
    amplitude_exact: float            # of the plate's x friction, both sides
    amplitude_error_pct: float        # first harmonic of the last period against the exact
    phase_error_deg: float
    mean_over_amplitude: float        # mean x friction over the last period / exact amplitude
    rms_error_over_amplitude: float   # rms(X_F − exact) over the last period / amplitude
    wall_time_s: float
    continuity_fix: bool
    convecting_flux: str
    time_scheme: str
    times: list                       # the last period's step times and x friction
    friction: list

    def to_dict(self) -> dict:
        d = asdict(self)
        d.pop("times")
        d.pop("friction")
        return d


def stokes_velocity(zeta, t, re, n, u_osc=1.0, frame=0.0):
    """Exact u_x of Stokes' second problem at distance ζ from the plate."""
    w = 2.0 * np.pi * n
    d = np.sqrt(2.0 / (re * w))
    a = np.abs(zeta) / d
    return frame + u_osc * np.exp(-a) * np.cos(w * t - a)


def stokes_friction(t, re, n, area, u_osc=1.0):
    """Exact x friction on both sides of the plate (area ``area``), over ρ."""
    w = 2.0 * np.pi * n
    d = np.sqrt(2.0 / (re * w))
    return 2.0 * area * (u_osc / re) * (np.sin(w * t) - np.cos(w * t)) / d


WALL_GRIDS = ("coarse", "medium", "thesis")      # fin presets whose wall-normal spacing can be borrowed


def fin_wall_faces(preset: str, height: float = 0.15) -> np.ndarray:
    """The k-face heights of the fin grid ``preset`` above the fin's middle, from the plate up
    to the first face at or beyond ``height``: the wall-normal spacing the moving fin's layer
    sees on that grid (coarse 0.006 at the wall, ×1.84 a cell; medium 0.004, ×1.51; thesis
    0.0015, ×1.33)."""
    from .fin_grid import fin_grid

    if preset not in WALL_GRIDS:
        raise InputError(f"unknown wall grid {preset!r}; choose one of {', '.join(WALL_GRIDS)}")
    g = fin_grid(preset, 0.1)
    i0, i1 = g.plate_i
    jr, jt = g.meta["fin_j"]
    z = g.X[(i0 + i1) // 2, (jr + jt) // 2, g.plate_k:, 2] - g.X[0, 0, g.plate_k, 2]
    top = int(np.searchsorted(z, height))
    return np.abs(z[:top + 1])


@dataclass
class StokesPlate:
    """The case of the module docstring, set up once: the grid, its motion, the plate's wall
    velocity, the boundaries and the exact start — what our run and the OpenFOAM export share."""
    re: float
    n: float
    u_osc: float
    frame_velocity: float
    heave: float
    z_up: np.ndarray              # face heights above the plate, 0 first
    nx: int = 1
    stretch: float = 0.3

    def __post_init__(self):
        self.omega = 2.0 * np.pi * self.n
        self.delta = float(np.sqrt(2.0 / (self.re * self.omega)))
        self.H = float(self.z_up[-1])
        self.nz_half = len(self.z_up) - 1
        z0 = np.concatenate([-self.z_up[::-1], self.z_up[1:]])
        self.L = 1.0                  # one cell in x and y: the flow is uniform in both
        self.X0 = tensor_grid(np.linspace(0.0, self.L, self.nx + 1), np.array([0.0, self.L]), z0)
        # heave with a deformation: 1 + β sin(π z0/H), β chosen for the requested largest stretch
        beta = 0.0
        if self.heave > 0.0 and self.stretch > 0.0:
            beta = self.stretch / (self.heave * np.pi / self.H)
        self.shape = 1.0 + beta * np.sin(np.pi * self.X0[..., 2] / self.H)
        self.kp = self.nz_half
        self.blocked = np.zeros((self.nx, 1, 2 * self.nz_half + 1), dtype=bool)
        self.blocked[:, :, self.kp] = True
        self.area = self.L * self.L
        self.dz_wall = float(self.z_up[1])

    def z_plate(self, t):
        return self.heave * np.sin(self.omega * t)

    def vertices(self, t) -> np.ndarray:
        X = self.X0.copy()
        X[..., 2] += self.z_plate(t) * self.shape
        return X

    def plate_velocity(self, t_new: float, dt: float, bdf2_step: bool = False):
        """(u, w) of the plate over the step to ``t_new``: u exact, w the faces' own motion
        (Euler's (z^{n+1} − zⁿ)/Δt or BDF2's), so the wall moves with its swept volume."""
        zp = self.z_plate
        if bdf2_step:
            w = (1.5 * zp(t_new) - 2.0 * zp(t_new - dt) + 0.5 * zp(t_new - 2.0 * dt)) / dt
        else:
            w = (zp(t_new) - zp(t_new - dt)) / dt
        return self.frame_velocity + self.u_osc * np.cos(self.omega * t_new), w

    def initial_velocity(self, zc: np.ndarray) -> np.ndarray:
        """The exact (u, v, w) at t = 0 at cell-centre heights ``zc`` (w = ż_p(0) = A ω)."""
        u0 = np.zeros((3,) + np.shape(zc))
        u0[0] = stokes_velocity(zc, 0.0, self.re, self.n, self.u_osc, self.frame_velocity)
        u0[2] = self.heave * self.omega
        return u0

    @property
    def amplitude(self) -> float:
        """The exact amplitude of the plate's x friction, both sides."""
        return 2.0 * self.area * (self.u_osc / self.re) * np.sqrt(2.0) / self.delta

    def score(self, t, f) -> dict:
        """The last whole period's x friction ``f`` at times ``t`` against the exact answer."""
        t, f = np.asarray(t, float), np.asarray(f, float)
        fe = stokes_friction(t, self.re, self.n, self.area, self.u_osc)
        amp = self.amplitude
        e = np.exp(-1j * self.omega * t)          # first harmonic over the period
        c_num, c_ex = 2.0 * np.mean(f * e), 2.0 * np.mean(fe * e)
        return {"amplitude_exact": float(amp),
                "amplitude_error_pct": float(100.0 * (abs(c_num) / abs(c_ex) - 1.0)),
                "phase_error_deg": float(np.degrees(np.angle(c_num / c_ex))),
                "mean_over_amplitude": float(np.mean(f) / amp),
                "rms_error_over_amplitude": float(np.sqrt(np.mean((f - fe) ** 2)) / amp)}


def stokes_plate(re: float = 1.0e4, n: float = 4.0, u_osc: float = 1.0,
                 frame_velocity: float = 1.0, heave: float = 0.05, stretch: float = 0.3,
                 cells_per_delta: float = 4.0, nz_half: int = 24, height_deltas: float = 12.0,
                 nx: int = 1, wall_grid: str | None = None, height: float = 0.15) -> StokesPlate:
    """The case's set-up: a Vinokur column with the first cell δ/``cells_per_delta`` over
    ``height_deltas`` δ, or (``wall_grid``) the fin grid's own wall-normal faces up to
    ``height`` (:func:`fin_wall_faces`)."""
    if wall_grid is not None:
        z_up = fin_wall_faces(wall_grid, height)
    else:
        delta = float(np.sqrt(2.0 / (re * 2.0 * np.pi * n)))
        z_up = fit_vinokur(nz_half + 1, height_deltas * delta, delta / cells_per_delta, None)
    return StokesPlate(re, n, u_osc, frame_velocity, heave, np.asarray(z_up, float), nx, stretch)


def oscillating_plate(re: float = 1.0e4, n: float = 4.0, u_osc: float = 1.0,
                      frame_velocity: float = 1.0, heave: float = 0.05, stretch: float = 0.3,
                      cells_per_delta: float = 4.0, nz_half: int = 24, height_deltas: float = 12.0,
                      steps_per_period: int = 40, periods: int = 3,
                      continuity_fix: bool = True, time_scheme: str = "euler",
                      n_outer: int = 1, nx: int = 1, convecting_flux: str = "relative",
                      wall_grid: str | None = None, height: float = 0.15) -> StokesResult:
    """Run the case of the module docstring from the exact solution at t = 0 for ``periods``
    periods; the last one's x friction against the exact answer.  ``cells_per_delta``: δ over
    the first cell's height at the plate; ``wall_grid``: a fin preset's wall-normal spacing
    instead (:func:`stokes_plate`)."""
    case = stokes_plate(re, n, u_osc, frame_velocity, heave, stretch, cells_per_delta,
                        nz_half, height_deltas, nx, wall_grid, height)
    blocked = case.blocked
    dt = 1.0 / (n * steps_per_period)
    bcs = {
        "xmin": SideBC((False, False, False), (0.0, 0.0, 0.0), False, False),
        "xmax": SideBC((False, False, False), (0.0, 0.0, 0.0), False, False),
        "ymin": symmetry(1),
        "ymax": symmetry(1),
        "zmin": SideBC((True, True, False), (frame_velocity, 0.0, 0.0), True, False),
        "zmax": SideBC((True, True, False), (frame_velocity, 0.0, 0.0), True, False),
    }
    s = Solver(Geometry.from_vertices(case.X0), blocked, bcs, re=re, dt=dt, t_ramp=0.0,
               continuity_fix=continuity_fix, time_scheme=time_scheme, n_outer=n_outer,
               convecting_flux=convecting_flux)
    s.moving_walls = True
    s.set_velocity(case.initial_velocity(s.geom.C[1:-1, 1:-1, 1:-1][..., 2]))
    total = periods * steps_per_period
    t0 = time.perf_counter()
    hist_t, hist_f = [], []
    for _ in range(total):
        t_new = s.t + dt
        u_w, w_w = case.plate_velocity(t_new, dt, time_scheme == "bdf2" and s.step_count > 0)
        s.uwall_k[:] = 0.0
        s.uwall_k[0][blocked] = u_w
        s.uwall_k[2][blocked] = w_w
        s.step(case.vertices(t_new))
        hist_t.append(s.t)
        hist_f.append(float(s.forces().friction[0]))
    wall = time.perf_counter() - t0
    t = np.array(hist_t[-steps_per_period:])
    f = np.array(hist_f[-steps_per_period:])
    return StokesResult(
        re=re, n=n, delta=case.delta, dz_wall=case.dz_wall,
        cells=s.geom.V[1:-1, 1:-1, 1:-1].size,
        steps_per_period=steps_per_period, periods=periods, heave=heave,
        frame_velocity=frame_velocity, **case.score(t, f),
        wall_time_s=wall, continuity_fix=continuity_fix, convecting_flux=convecting_flux,
        time_scheme=time_scheme, times=t.tolist(), friction=f.tolist())


def temporal_order(time_scheme: str = "bdf2", steps=(20, 40, 80), **kw) -> dict:
    """Observed temporal order on the heaving grid: the x friction over the last period at
    the coarsest run's instants, differences of successive runs (the spatial error, the same in
    every run, cancels): p = log2(|F_1 − F_2| / |F_2 − F_3|) in the rms over those instants.
    Also each run's rms error against the exact answer, over the amplitude."""
    runs = [oscillating_plate(steps_per_period=m, time_scheme=time_scheme, **kw) for m in steps]
    base = steps[0]
    picks = [np.asarray(r.friction)[(m // base) - 1::m // base] for r, m in zip(runs, steps,
                                                                                strict=True)]
    d12 = float(np.sqrt(np.mean((picks[0] - picks[1]) ** 2)))
    d23 = float(np.sqrt(np.mean((picks[1] - picks[2]) ** 2)))
    ratio = steps[1] / steps[0]
    return {"time_scheme": time_scheme, "steps_per_period": list(steps),
            "order": float(np.log(d12 / d23) / np.log(ratio)),
            "rms_error_over_amplitude": [r.rms_error_over_amplitude for r in runs],
            "cells": runs[0].cells}
