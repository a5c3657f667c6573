"""Undulating side fins on the flat body (thesis §2.3.3.1, Eqs. 2.1–2.3, 2.20–2.21, §2.4.4)
and on the thick Model-4 body (§2.3.3.2, §2.5: ``case="model4"``, grid of :mod:`cfd.model4`).

The flat body is the zero-thickness plate x in [0, 1], |y| <= b/2 (half domain: y >= 0 with the
symmetry plane y = 0, so one fin).  The fin is the outer strip y in [b/2, b/2 + AR] of the
blocked plate faces (AR = fin width / L).  Its vertices rotate about the fin root line
(y = b/2, z = 0) by the angle of Eqs. 2.1–2.3 in non-dimensional form

    θ(x, t)  = θm(x) sin(2π n t − 2π x)                          (2.1)
    θm(x)    = arcsin[(1 − 0.905 (x − 0.5)²) sin Θ] · I(t)       (2.2)
    I(t)     = ½ − ½ cos(π t / T_ini) for t < T_ini, then 1     (2.3)

with n = N L / U and T_ini = one period 1/n (the fin forms from the flat plate during the
first period, Fig. 2.4).  The envelope and ramp are those of ``sim.kinematics`` (same taper
0.905, same half-cosine ramp).

Grid motion per step: the fin vertices are placed exactly; every other vertex gets the fin's
displacement blended away from the fin with smooth cosine weights in x, y and z (algebraic,
so cells keep their near-wall shape: the first cells above the fin translate with it); the TTM
elliptic smoother of ``cfd.grid`` then relaxes the interior with a few sweeps started from this
step's blended grid (warm-starting from the previous smoothed grid, ``warm_from_previous``,
lets unconverged sweeps accumulate and fold cells on the thesis grid: measured), and a smoothed
grid worse than half the blended one's minimum volume ratio is refused.  The solver gets the new vertices (swept volumes: exact GCL) and, per blocked face,
the wall velocity (no slip) and the wall flux.

Forces (over ρU²L²): X_F, X_P, X_T = X_F + X_P on body + fin (positive x = resistance, as
Fig. 2.8), and the y and z forces.  Thrust T = −(X_T − X_T,flat), the flat-fin body's
resistance subtracted as the thesis does (§2.4.3), per-period means; Kx = T J², J = 1/n
(Eqs. 2.20–2.21); efficiency η = P_E / P_D with P_E = T (U = 1) and P_D the power the fin
delivers in y and z, −Σ F·x_τ over the fin faces (§2.4.4).

Case (b), Model-4 (§2.5): the same fin motion and forces on the grid of :mod:`cfd.model4`; the
forces add the thick body's walls (the solver's ``body_face_forces``), the flat-fin reference is
the same thick body with flat fins (§2.5.3), and an optional gap between the body side and the
fin root (``gap``, open to flow) is the §2.5.3 / Fig. 2.37 question.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from sim.errors import InputError
from sim.kinematics import DEFAULT_TAPER, start_ramp

from .grid import EllipticSmoother, Grid, fit_vinokur, segments, tensor_grid
from .metrics import Geometry, face_vectors, volumes_from_faces
from .model4 import BODY_LENGTH, MODEL4_AR, MODEL4_PRESETS, model4_grid
from .plots import SurfaceSnapshot, surface_snapshot
from .solver import DivergenceError, Solver, flat_plate_bcs

CASES = ("flat", "model4")
DEFAULT_AR = {"flat": 0.1, "model4": MODEL4_AR}

# Fin grids.  x: upstream / body / wake points; y: body / fin / outside points; z: half points.
#                nxu nxp nxw  nyb nyf nyo  nzh  dz_min  dx_edge
FIN_PRESETS = {
    "tiny": (6, 11, 7, 3, 4, 5, 8, 0.01, 0.04),      # tests: 22 x 10 x 14 cells
    "coarse": (8, 17, 11, 4, 6, 7, 12, 0.006, 0.03),
    "medium": (11, 25, 17, 5, 8, 10, 17, 0.004, 0.015),
    "thesis": (16, 41, 35, 7, 10, 25, 26, 0.0015, 0.005),   # Table 2.2: 90 x 40 x 51 points
}


def fin_grid(preset: str = "coarse", ar: float = 0.1, body_half_width: float = 0.2,
             domain: tuple = ((-1.0, 4.0), (0.0, 3.0), (-3.0, 3.0))) -> Grid:
    """Algebraic grid of the flat body with its fin: plate vertices j = 0 .. j_tip, the fin's
    vertices j_root .. j_tip (meta ``fin_j``), a grid line exactly on the fin root."""
    if preset not in FIN_PRESETS:
        raise InputError(f"unknown fin grid {preset!r}; choose one of {', '.join(FIN_PRESETS)}")
    if not (0.0 < ar <= 0.5):
        raise InputError(f"--ar must be in (0, 0.5], got {ar}")
    nxu, nxp, nxw, nyb, nyf, nyo, nzh, dz, dx = FIN_PRESETS[preset]
    (x0, x1), (y0, y1), (z0, z1) = domain
    yr, yt = body_half_width, body_half_width + ar
    x = segments([x0, 0.0, 1.0, x1], [nxu, nxp, nxw], [None, dx, dx, None])
    dy_fin = min(ar / (nyf - 1), dx)          # the fin edges clustered like the plate edges
    y = segments([y0, yr, yt, y1], [nyb, nyf, nyo], [None, dy_fin, dy_fin * 0.5, None])
    zu = fit_vinokur(nzh, z1, dz, None)
    z = np.concatenate([-zu[::-1], zu[1:]])
    jr, jt = nyb - 1, nyb - 1 + nyf - 1
    return Grid(X=tensor_grid(x, y, z), plate_i=(nxu - 1, nxu - 1 + nxp - 1), plate_j=(0, jt),
                plate_k=nzh - 1, name=f"fin-{preset}",
                meta={"fin_j": (jr, jt), "ar": ar, "body_half_width": body_half_width})


def fin_angle(x: np.ndarray, t: float, n: float, theta_deg: float,
              t_ini: float | None = None) -> np.ndarray:
    """θ(x, t) in radians, Eqs. 2.1–2.3 (T_ini defaults to one period 1/n)."""
    t_ini = 1.0 / n if t_ini is None else t_ini
    env = 1.0 - DEFAULT_TAPER * (np.asarray(x) - 0.5) ** 2
    theta_m = np.arcsin(env * np.sin(np.radians(theta_deg))) * float(start_ramp(t, t_ini))
    return theta_m * np.sin(2.0 * np.pi * n * t - 2.0 * np.pi * np.asarray(x))


def _cos_weight(d: np.ndarray, length: float) -> np.ndarray:
    """1 at d = 0, 0 for d >= length, smooth (½ + ½ cos) in between."""
    s = np.clip(d / length, 0.0, 1.0)
    return 0.5 + 0.5 * np.cos(np.pi * s)


class FinMotion:
    """Moves the grid of :func:`fin_grid` with the fin (see the module docstring)."""

    def __init__(self, grid: Grid, n: float, theta_deg: float, smooth_sweeps: int = 0,
                 blend=(0.6, 1.2, 1.5)):
        self.grid = grid
        self.n, self.theta_deg = n, theta_deg
        self.X0 = grid.X.copy()
        i0, i1 = grid.plate_i
        jr, jt = grid.meta["fin_j"]
        kp = grid.plate_k
        self.i0, self.i1, self.jr, self.jt, self.kp = i0, i1, jr, jt, kp
        fin = self.X0[i0:i1 + 1, jr:jt + 1, kp]
        self.fx = fin[..., 0]                       # x of the fin vertices
        self.fr = fin[..., 1] - fin[0:1, 0:1, 1]    # distance from the root line
        self.yroot = float(fin[0, 0, 1])
        X = self.X0
        ni, nj, nk = X.shape[:3]
        # source fin vertex of every grid vertex (clamped index) and its blending weight:
        # in x and y the distance outside the fin, in z the distance from the plate plane
        ia = np.clip(np.arange(ni), i0, i1) - i0
        ja = np.clip(np.arange(nj), jr, jt) - jr
        xv, yv, zv = X[:, 0, 0, 0], X[0, :, 0, 1], X[0, 0, :, 2]
        lx, ly, lz = blend
        # domain boundaries must not move: the blending lengths stay inside the domain
        lx = min(lx, 0.9 * (0.0 - xv[0]), 0.9 * (xv[-1] - 1.0))
        ly = min(ly, 0.9 * (yv[-1] - yv[jt]))
        lz = min(lz, 0.9 * zv[-1], 0.9 * -zv[0])
        wx = _cos_weight(np.maximum(xv[i0] - xv, 0.0) + np.maximum(xv - xv[i1], 0.0), lx)
        wy = _cos_weight(np.maximum(yv - yv[jt], 0.0), ly)
        wz = _cos_weight(np.abs(zv - zv[kp]), lz)
        self.W = (wx[:, None, None] * wy[None, :, None] * wz[None, None, :])[..., None]
        self.ia, self.ja = ia, ja
        self.smoother = EllipticSmoother(grid)
        self.smooth_sweeps = smooth_sweeps
        self.warm_from_previous = False
        self.fixed = grid.fixed_vertices()
        self.X_alg_prev = self.X0.copy()
        self.X_prev = self.X0.copy()
        self._D = np.zeros_like(self.X0)
        self.V0 = _cell_volumes(self.X0)
        self.fallbacks = 0              # steps where the smoothed grid was refused
        self.min_volume_ratio = 1.0     # worst min V/V0 of the grids handed to the solver

    def fin_vertices(self, t: float) -> np.ndarray:
        """Fin vertex positions (i0..i1, jr..jt, 3) at time t: rotation about the root line."""
        th = fin_angle(self.fx, t, self.n, self.theta_deg)
        out = np.empty(self.fx.shape + (3,))
        out[..., 0] = self.fx
        out[..., 1] = self.yroot + self.fr * np.cos(th)
        out[..., 2] = self.X0[self.i0, self.jr, self.kp, 2] + self.fr * np.sin(th)
        return out

    def algebraic(self, t: float) -> np.ndarray:
        """Reference grid + fin displacement blended away from the fin."""
        d = self.fin_vertices(t) - self.X0[self.i0:self.i1 + 1, self.jr:self.jt + 1, self.kp]
        D = d[self.ia][:, self.ja]                       # (ni, nj, 3): column displacement
        np.multiply(self.W, D[:, :, None, :], out=self._D)
        return self.X0 + self._D

    def grid_at(self, t: float) -> np.ndarray:
        """The smoothed grid at time t (advances the warm-start state: call once per step)."""
        Xa = self.algebraic(t)
        if self.warm_from_previous:
            # previous smoothed grid + this step's algebraic increment (never a grid that the
            # fin has moved through), fixed vertices (boundary, plate, fin) exact
            X = self.X_prev + (Xa - self.X_alg_prev)
            X[self.fixed] = Xa[self.fixed]
        else:
            # default: start from this step's blended grid.  Warm-starting from the previous
            # smoothed grid lets the unconverged sweeps accumulate step after step: measured on
            # the thesis grid, min V/V0 0.72 after 10 steps, 0.35 after 20 and folded cells
            # after 31 (Θ = 45°); 0.31 at Θ = 30°.  From the blended grid the smoothed grid is a
            # function of t alone (no drift, no step-to-step jitter in the swept volumes).
            X = Xa.copy()
        if self.smooth_sweeps > 0:
            self.smoother.smooth(X, tol=1e-9, max_sweeps=self.smooth_sweeps,
                                 block=min(10, self.smooth_sweeps))
            # guard: with control functions frozen from the reference grid the smoother can
            # squeeze and fold cells next to a strongly tilted fin (measured on the thesis grid
            # at Θ = 45°: min V/V0 0.35 after 20 steps, folded after 31, while the blended grid
            # alone keeps 0.70).  A smoothed grid worse than half the blended one's quality is
            # refused: the blended grid is used and the warm start restarts from it.
            qa = float((_cell_volumes(Xa) / self.V0).min())
            qs = float((_cell_volumes(X) / self.V0).min())
            if qs < 0.5 * qa:
                X = Xa.copy()
                qs = qa
                self.fallbacks += 1
        else:
            qs = float((_cell_volumes(X) / self.V0).min())
        self.min_volume_ratio = min(self.min_volume_ratio, qs)
        self.X_alg_prev, self.X_prev = Xa, X.copy()
        return X


def _cell_volumes(X: np.ndarray) -> np.ndarray:
    """Volumes of the cells of vertex array X (the exact ⅓ Σ x̄·S of cfd.metrics)."""
    return volumes_from_faces(face_vectors(X))


def face_centres_k(X: np.ndarray) -> np.ndarray:
    """Centres of the k-faces (ni-1, nj-1, nk, 3): mean of the four corners."""
    return 0.25 * (X[:-1, :-1] + X[1:, :-1] + X[:-1, 1:] + X[1:, 1:])


@dataclass
class FinResult:
    case: str
    ar: float
    theta_deg: float
    n: float
    j: float
    kx: float
    thrust: float
    mean_fx: float
    mean_fy: float
    mean_fz: float
    flat_fx: float
    peak_fz: float
    efficiency: float
    power_delivered: float
    grid_min_volume_ratio: float       # worst min V/V0 of the moving grid
    smoother_fallbacks: int            # steps that used the blended grid (smoother refused)
    grid: str
    cells: int
    steps: int
    periods: int
    steps_per_period: int
    wall_time_s: float
    history: dict = field(default_factory=dict)
    checkpoint: str | None = None
    gap: float = 0.0                   # model4: body side to fin root (fin lengths)
    mean_fx_fin: float = float("nan")  # mean X_T of the fin's faces alone (Fig. 2.27)
    mean_fx_body: float = float("nan")  # mean X_T of the rest (plate body / thick body)
    # J and Kx on the body length L_b (model4: L_f/L_b = 0.641; flat: L_b = L_f, the same)
    j_body_length: float = float("nan")
    kx_body_length: float = float("nan")
    # the x pressure force on the fin's faces alone, mean over the last period, as thrust:
    # Eq. 2.22's Θ²·AR³ law is derived for this part (the Cp integral), without the friction
    pressure_thrust: float = float("nan")
    kx_pressure: float = float("nan")
    fin_root_y: float = float("nan")
    # Fig. 2.8's parts of the mean total X_T (+ = resistance): friction X_F and pressure X_P
    mean_friction_x: float = float("nan")
    mean_pressure_x: float = float("nan")
    # the moving fin's friction rise: mean X_F − the flat-fin reference's mean X_F (same grid,
    # Δt, start; + = more resistance); the quantity compared with OpenFOAM (issue 17)
    flat_friction_x: float = float("nan")
    friction_rise: float = float("nan")
    # Fig. 2.17: p_upper − p_lower and thrust per area at 1/4, 2/4, 3/4, 4/4 of the last period
    surface: list = field(default_factory=list)

    def to_dict(self) -> dict:
        d = asdict(self)
        d.pop("surface")  # arrays: drawn by cfd.plots, not printed
        return d


HIST_KEYS = ("t", "theta_mid", "xf", "xp", "xt", "yf", "yp", "zf", "zp", "power", "xp_fin")
SNAPSHOTS_PER_PERIOD = 4  # Fig. 2.17's four instants
MODEL4_HIST_KEYS = ("xt_fin",)     # the fin's faces alone (Fig. 2.27); xt is body + fin


def _check(ar, theta, n, periods, spp, case="flat", grid="coarse", gap=0.0, nonorth=0):
    """Every input of a fin run, checked before anything is computed (CLI and library alike)."""
    if not (isinstance(nonorth, int | np.integer) and 0 <= nonorth <= 4):
        raise InputError(f"--nonorth-correctors must be an integer in 0..4, got {nonorth}")
    if case not in CASES:
        raise InputError(f"unknown case {case!r}; choose one of {', '.join(CASES)}")
    presets = FIN_PRESETS if case == "flat" else MODEL4_PRESETS
    if grid not in presets:
        raise InputError(f"unknown {case} grid {grid!r}; choose one of {', '.join(presets)}")
    if case == "flat" and gap != 0.0:
        raise InputError("--gap is for --case model4 (the flat body has no body side)")
    if not (0.0 <= gap <= 0.1):
        raise InputError(f"--gap must be in [0, 0.1] fin lengths, got {gap}")
    if not (0.0 < ar <= 0.5):
        raise InputError(f"--ar must be in (0, 0.5], got {ar}")
    if not (0.0 <= theta < 90.0):
        raise InputError(f"--theta must be in [0, 90) degrees, got {theta}")
    if not (n > 0 and np.isfinite(n)):
        raise InputError(f"--n must be a positive frequency (n = NL/U), got {n}")
    if periods < 1 or spp < 4:
        raise InputError("--periods must be >= 1 and --steps-per-period >= 4")


def case_grid(case, preset, ar, body_half_width=0.2, gap=0.0) -> Grid:
    """The grid of a case: the flat body's (:func:`fin_grid`) or Model-4's (``cfd.model4``)."""
    if case == "model4":
        return model4_grid(preset, ar, gap)
    return fin_grid(preset, ar, body_half_width)


# numerics a fin run may choose (Solver fields); their defaults are the Solver's
SCHEME_OPTIONS = ("time_scheme", "n_outer", "convecting_flux", "continuity_fix")


def make_fin_solver(preset, ar, theta, n, spp, re=1.0e4, body_half_width=0.2,
                    smooth_sweeps=0, case="flat", gap=0.0, pressure_method="auto",
                    nonorthogonal_correctors=0, scheme: dict | None = None):
    g = case_grid(case, preset, ar, body_half_width, gap)
    motion = FinMotion(g, n, theta, smooth_sweeps=smooth_sweeps)
    scheme = dict(scheme or {})
    unknown = set(scheme) - set(SCHEME_OPTIONS)
    if unknown:
        raise InputError(f"unknown scheme option(s) {', '.join(sorted(unknown))}")
    s = Solver(Geometry.from_vertices(g.X), g.blocked_k(), flat_plate_bcs("farfield"), re=re,
               dt=1.0 / (n * spp), t_ramp=0.0, solid=g.solid_cells(),
               pressure_method=pressure_method, nonorthogonal_correctors=nonorthogonal_correctors,
               **scheme)
    s.moving_walls = True
    s.set_uniform(1.0)        # impulsive start in uniform flow (the same for the flat run)
    return g, motion, s


def run_fins(case: str = "flat", ar: float | None = None, theta: float = 30.0, n: float = 4.0,
             grid: str = "coarse", periods: int = 3, steps_per_period: int = 40,
             re: float = 1.0e4, out_dir=None, resume: bool = False, vtk_every: int = 0,
             checkpoint_every: int = 40, progress=None, flat_reference: bool = True,
             body_half_width: float = 0.2, smooth_sweeps: int = 0, gap: float = 0.0,
             pressure_method: str = "auto", nonorthogonal_correctors: int = 0,
             scheme: dict | None = None, grid_motion=None,
             _flat_cache: dict | None = None) -> FinResult:
    """A body with undulating fins (``case`` "flat": §2.3.3.1's flat body; "model4": the thick
    Model-4 body of §2.3.3.2, optionally with a body–fin ``gap``) for ``periods`` periods after
    the ramp period (the fin forms in period 1, Eq. 2.3), means over the last period; thrust
    against the same body with flat fins (run on the same grid and steps; cached in --out as
    flat_<key>.npz).  ``ar`` defaults to the case's (0.1 flat, 0.09 Model-4)."""
    ar = DEFAULT_AR.get(case, 0.1) if ar is None else ar
    _check(ar, theta, n, periods, steps_per_period, case, grid, gap, nonorthogonal_correctors)
    from .io import resume_checkpoint, save_checkpoint, write_vts

    g, motion, s = make_fin_solver(grid, ar, theta, n, steps_per_period, re, body_half_width,
                                   smooth_sweeps, case, gap, pressure_method,
                                   nonorthogonal_correctors, scheme)
    grid_at = motion.grid_at if grid_motion is None else grid_motion
    total = (periods + 1) * steps_per_period
    out = Path(out_dir) if out_dir is not None else None
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    ckpt = out / "fins_checkpoint.npz" if out is not None else None
    meta = {"grid": grid, "ar": ar, "theta": theta, "n": n, "spp": steps_per_period, "re": re,
            "b": body_half_width, "sweeps": smooth_sweeps}
    keys = HIST_KEYS
    if nonorthogonal_correctors:
        meta.update(nonorth=nonorthogonal_correctors)     # absent: the compact form (older runs)
    if scheme:
        meta.update(scheme=dict(sorted(scheme.items())))  # absent: the defaults
    if case != "flat":
        meta.update(case=case, gap=gap)
        keys = HIST_KEYS + MODEL4_HIST_KEYS
    hist = {k: [] for k in keys}
    surface: list[SurfaceSnapshot] = []
    snap_every = max(1, steps_per_period // SNAPSHOTS_PER_PERIOD)
    if resume:
        st = resume_checkpoint(ckpt, meta)
        s.load_state(st)
        motion.X_prev = st["X_prev"].copy()
        motion.X_alg_prev = st["X_alg_prev"].copy()
        s.set_vertices(motion.X_prev)
        s.uwall_k[:] = st["uwall_k"]
        motion.fallbacks = int(st["fallbacks"])
        motion.min_volume_ratio = float(st["min_volume_ratio"])
        hist = {k: list(st["h_" + k]) for k in keys}
        # the snapshots belong to the last period: a run resumed to more periods drops the
        # ones its earlier chunk took in what is no longer the last period
        last_start = (total - steps_per_period) * s.dt
        surface = [snap for snap in (SurfaceSnapshot.from_arrays(st, f"surf{k}_")
                                     for k in range(SNAPSHOTS_PER_PERIOD) if f"surf{k}_t" in st)
                   if snap.t > last_start + 0.5 * s.dt]
    # keep the AMG hierarchy between rebuilds on a schedule that checkpoints fall on, so that
    # --resume stays bit-identical (Solver.precond_refresh_every)
    s.precond_refresh_every = math.gcd(steps_per_period, checkpoint_every)
    t0 = time.perf_counter()
    fin_mask = np.zeros(s.blocked.shape, dtype=bool)
    fin_mask[g.plate_i[0]:g.plate_i[1], motion.jr:motion.jt, g.plate_k] = True

    def checkpoint():
        if ckpt is not None:
            arrays = {k: np.asarray(v) for k, v in s.state().items()}
            if bdf2 and cf_old2 is not None:
                arrays.update(cf_old2=cf_old2)
            arrays.update(meta=np.array(json.dumps(meta)), X_prev=motion.X_prev,
                          X_alg_prev=motion.X_alg_prev, uwall_k=s.uwall_k,
                          fallbacks=np.array(motion.fallbacks),
                          min_volume_ratio=np.array(motion.min_volume_ratio),
                          **{"h_" + k: np.asarray(v) for k, v in hist.items()})
            for k, snap in enumerate(surface):
                arrays.update(snap.to_arrays(f"surf{k}_"))
            save_checkpoint(ckpt, arrays)

    cf_old = face_centres_k(motion.X_prev)
    bdf2 = s.time_scheme == "bdf2"
    cf_old2 = st["cf_old2"].copy() if resume and bdf2 and "cf_old2" in st else None
    while s.step_count < total:
        t_new = s.t + s.dt
        X = grid_at(t_new)
        cf_new = face_centres_k(X)
        # no-slip wall velocity of each blocked face = its centre's velocity: over the step
        # (Euler), or BDF2's (3c^{n+1} − 4cⁿ + c^{n-1})/2Δt from the second step on
        if bdf2 and cf_old2 is not None:
            vel = (1.5 * cf_new - 2.0 * cf_old + 0.5 * cf_old2) / s.dt
        else:
            vel = (cf_new - cf_old) / s.dt
        s.uwall_k[:] = 0.0
        for c in range(3):
            s.uwall_k[c][s.blocked] = vel[..., c][s.blocked]
        cf_old2, cf_old = cf_old, cf_new
        try:
            s.step(X)
        except DivergenceError as exc:
            where = f"; last good checkpoint: {ckpt}" if ckpt is not None and ckpt.exists() else ""
            raise DivergenceError(f"{exc}{where}") from None
        ii, jj, kk, fv, fp = s.face_forces()
        w = s.uwall_k[:, ii, jj, kk]
        onfin = fin_mask[ii, jj, kk]
        # power delivered to the fluid by the fin: −(force on the fin) · (fin velocity)
        power = -float(((fv + fp)[1:, onfin] * w[1:, onfin]).sum())
        fvt, fpt = fv.sum(1), fp.sum(1)
        if s.has_solid:
            # the thick body's walls (friction and pressure, Model-4)
            _, bv, bp = s.body_face_forces()
            fvt, fpt = fvt + bv.sum(1), fpt + bp.sum(1)
        vals = [s.t, float(fin_angle(0.5, s.t, n, theta)), fvt[0], fpt[0], fvt[0] + fpt[0],
                fvt[1], fpt[1], fvt[2], fpt[2], power, fp[0, onfin].sum()]
        if case != "flat":
            vals.append((fv[0, onfin] + fp[0, onfin]).sum())          # xt_fin
        for key, val in zip(keys, vals, strict=True):
            hist[key].append(float(val))
        into_last = s.step_count - (total - steps_per_period)
        if (into_last > 0 and into_last % snap_every == 0
                and len(surface) < SNAPSHOTS_PER_PERIOD):
            surface.append(surface_snapshot(s, motion.X0, n))
        if progress is not None:
            progress(s.step_count, total, s.t, hist["xt"][-1])
        if out is not None and vtk_every and s.step_count % vtk_every == 0:
            write_vts(out / f"fins_{s.step_count:06d}", s)
        if ckpt is not None and s.step_count % checkpoint_every == 0:
            checkpoint()
    checkpoint()
    wall = time.perf_counter() - t0
    last = slice(total - steps_per_period, total)
    mean = {k: float(np.mean(hist[k][last])) for k in keys}
    flat_fx = flat_xf = float("nan")
    if flat_reference:
        flat_fx, flat_xf = flat_reference_forces(grid, ar, n, periods, steps_per_period, re,
                                                 body_half_width, out, _flat_cache, case, gap,
                                                 scheme)
    thrust = -(mean["xt"] - flat_fx)
    j = 1.0 / n
    lf = 1.0 / BODY_LENGTH if case == "model4" else 1.0      # L_f / L_b
    fz = np.asarray(hist["zf"][last]) + np.asarray(hist["zp"][last])
    eff = thrust / mean["power"] if mean["power"] > 0 else float("nan")
    return FinResult(
        case=case, ar=ar, theta_deg=theta, n=n, j=j, kx=thrust * j * j, thrust=thrust,
        mean_fx=mean["xt"], mean_fy=mean["yf"] + mean["yp"], mean_fz=mean["zf"] + mean["zp"],
        flat_fx=flat_fx, peak_fz=float(np.abs(fz).max()), efficiency=eff,
        power_delivered=mean["power"], grid_min_volume_ratio=motion.min_volume_ratio,
        smoother_fallbacks=motion.fallbacks, grid=g.name, cells=g.n_cells, steps=s.step_count,
        periods=periods, steps_per_period=steps_per_period, wall_time_s=wall, history=hist,
        checkpoint=str(ckpt) if ckpt is not None else None, gap=gap,
        mean_fx_fin=mean.get("xt_fin", float("nan")),
        mean_fx_body=mean["xt"] - mean["xt_fin"] if "xt_fin" in mean else float("nan"),
        j_body_length=j * lf, kx_body_length=thrust * j * j * lf ** 4,
        pressure_thrust=-mean["xp_fin"], kx_pressure=-mean["xp_fin"] * j * j,
        fin_root_y=float(motion.X0[motion.i0, motion.jr, motion.kp, 1]), surface=surface,
        mean_friction_x=mean["xf"], mean_pressure_x=mean["xp"], flat_friction_x=flat_xf,
        friction_rise=mean["xf"] - flat_xf)


def flat_resistance(grid, ar, n, periods, spp, re=1.0e4, body_half_width=0.2, out=None,
                    cache: dict | None = None, case: str = "flat", gap: float = 0.0) -> float:
    """Mean X_T of the same body with flat fins (:func:`flat_reference_forces`)."""
    return flat_reference_forces(grid, ar, n, periods, spp, re, body_half_width, out, cache,
                                 case, gap)[0]


def flat_reference_forces(grid, ar, n, periods, spp, re=1.0e4, body_half_width=0.2, out=None,
                          cache: dict | None = None, case: str = "flat",
                          gap: float = 0.0, scheme: dict | None = None) -> tuple[float, float]:
    """(mean X_T, mean X_F) of the same body with flat fins over the same last period (same
    grid, Δt, start), reused from ``out/flat_<key>.npz`` or ``cache`` when computed before.
    A cache file of an older version holds X_T alone: it is recomputed."""
    key = f"{grid}_ar{ar:g}_b{body_half_width:g}_n{n:g}_p{periods}_s{spp}_re{re:g}"
    if case != "flat":
        key = f"{case}_gap{gap:g}_{key}"
    # the options that change a fixed-grid run (the convecting flux acts on moving grids only)
    for k, v in sorted((scheme or {}).items()):
        if k in ("time_scheme", "n_outer"):
            key += f"_{k}{v}"
    if cache is not None and key in cache:
        return cache[key]
    path = Path(out) / f"flat_{key}.npz" if out is not None else None
    stored = np.load(path) if path is not None and path.exists() else None
    if stored is not None and "mean_xf" in stored:
        val = (float(stored["mean_xt"]), float(stored["mean_xf"]))
    else:
        g, motion, s = make_fin_solver(grid, ar, 0.0, n, spp, re, body_half_width, 0, case, gap,
                                       scheme=scheme)
        total = (periods + 1) * spp
        xt, xf = [], []
        while s.step_count < total:
            s.step()
            f = s.forces()
            xt.append(float(f.friction[0] + f.pressure[0]))
            xf.append(float(f.friction[0]))
        val = (float(np.mean(xt[total - spp:])), float(np.mean(xf[total - spp:])))
        if path is not None:
            np.savez(path, mean_xt=val[0], mean_xf=val[1])
    if cache is not None:
        cache[key] = val
    return val


def write_histories_csv(res: FinResult, path: Path) -> None:
    h = res.history
    cols = list(HIST_KEYS) + [k for k in MODEL4_HIST_KEYS if k in h]
    arr = np.column_stack([np.asarray(h[k]) for k in cols])
    np.savetxt(path, arr, delimiter=",", header=",".join(cols), comments="", fmt="%.9g")


def _sweep_point(args):
    ar, theta, n, kw = args
    r = run_fins(ar=ar, theta=theta, n=n, **kw)
    body = ("flat body" if r.case == "flat"
            else f"Model-4 body (gap {r.gap:g})" if r.gap > 0 else "Model-4 body")
    return {"J": r.j, "Kx": r.kx, "theta_deg": theta, "aspect_ratio": ar, "n": n,
            "mean_fx": r.mean_fx, "thrust": r.thrust, "efficiency": r.efficiency,
            "kx_pressure": r.kx_pressure, "pressure_thrust": r.pressure_thrust,
            "friction_rise": r.friction_rise, "wall_time_s": r.wall_time_s,
            "source": f"squidctl cfd sweep, {body}, grid {r.grid} ({r.cells} cells), "
                      f"{r.periods}+1 periods x {r.steps_per_period} steps"}


def run_sweep(ars, thetas, ns, jobs: int = 1, progress=None, dask_address: str | None = None,
              **kw) -> list[dict]:
    """Every (AR, Θ, n) point; independent points in ``jobs`` processes, or one task each on
    the Dask cluster at ``dask_address``.  Rows for the CSV that ``squidctl chart fit`` reads
    (J, Kx, theta_deg, aspect_ratio, source).  ``ars`` None: the case's default aspect ratio."""
    if ars is None:
        ars = [DEFAULT_AR.get(kw.get("case", "flat"), 0.1)]
    for ar in ars:
        for th in thetas:
            for n in ns:
                _check(ar, th, n, kw.get("periods", 3), kw.get("steps_per_period", 40),
                       kw.get("case", "flat"), kw.get("grid", "coarse"), kw.get("gap", 0.0),
                       kw.get("nonorthogonal_correctors", 0))
    kw.pop("out_dir", None)
    pts = [(ar, th, n, kw) for ar in ars for th in thetas for n in ns]
    rows = []
    if dask_address is not None:
        from sim.distributed import map_on_dask

        # each task computes its own flat-fin reference (workers share no cache)
        return map_on_dask(dask_address, _sweep_point, [(p,) for p in pts], progress)
    if jobs <= 1:
        cache: dict = {}
        for p in pts:
            rows.append(_sweep_point((p[0], p[1], p[2], dict(kw, _flat_cache=cache))))
            if progress is not None:
                progress(len(rows), len(pts))
    else:
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(max_workers=jobs) as ex:
            for row in ex.map(_sweep_point, pts):
                rows.append(row)
                if progress is not None:
                    progress(len(rows), len(pts))
    return rows


CHART_COLUMNS = ("J", "Kx", "theta_deg", "aspect_ratio", "source")   # what chart fit reads
DETAIL_COLUMNS = ("J", "Kx", "theta_deg", "aspect_ratio", "n", "mean_fx", "thrust", "efficiency",
                  "kx_pressure", "pressure_thrust", "friction_rise", "wall_time_s", "source")


def write_sweep_csv(rows: list[dict], path: Path) -> Path:
    """``path``: exactly the columns ``squidctl chart fit`` accepts (it refuses unknown ones);
    ``<stem>_details.csv`` beside it: n, mean X_T, thrust, η and wall time too."""
    import csv

    path = Path(path)
    details = path.with_name(path.stem + "_details.csv")
    for p, cols in ((path, CHART_COLUMNS), (details, DETAIL_COLUMNS)):
        with open(p, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=cols)
            w.writeheader()
            for r in rows:
                w.writerow({k: r[k] for k in cols})
    return details
