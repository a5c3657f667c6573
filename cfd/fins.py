"""A run of a body with undulating side fins: thrust, Kx, η (thesis §2.3.3, Eqs. 2.20–2.21,
§2.4.4, §2.5).  The bodies are the cases of :mod:`cfd.fin_cases` (the flat body of §2.3.3.1,
Model-4 of §2.3.3.2), the fin's motion and moving grid :mod:`cfd.fin_motion` (Eqs. 2.1–2.3),
sweeps over AR × Θ × n :mod:`cfd.fin_sweep`.

The solver gets the new vertices each step (swept volumes: exact GCL) and, per blocked face,
the wall velocity (no slip) and the wall flux.

Forces (over ρU²L²): X_F, X_P, X_T = X_F + X_P on body + fin (positive x = resistance, as
Fig. 2.8), and the y and z forces.  Thrust T = −(X_T − X_T,flat), the flat-fin body's
resistance subtracted as the thesis does (§2.4.3), per-period means; Kx = T J², J = 1/n
(Eqs. 2.20–2.21); efficiency η = P_E / P_D with P_E = T (U = 1) and P_D the power the fin
delivers in y and z, −Σ F·x_τ over the fin faces (§2.4.4).

Model-4 (§2.5): the same fin motion and forces on the grid of :mod:`cfd.model4`; the forces add
the thick body's walls (the solver's ``body_face_forces``), the flat-fin reference is the same
thick body with flat fins (§2.5.3), and an optional gap between the body side and the fin root
(``gap``, open to flow) is the §2.5.3 / Fig. 2.37 question.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from sim.core.errors import InputError

from .fin_cases import FinCase, fin_case
from .fin_motion import FinMotion, face_centres_k, fin_angle
from .grid import Grid
from .metrics import Geometry
from .plots import SurfaceSnapshot, surface_snapshot
from .solver import DivergenceError, Solver, flat_plate_bcs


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


def check_fin_inputs(ar, theta, n, periods, spp, case="flat", grid="coarse", gap=0.0, nonorth=0):
    """Every input of a fin run, checked before anything is computed (CLI and library alike)."""
    if not (isinstance(nonorth, int | np.integer) and 0 <= nonorth <= 4):
        raise InputError(f"--nonorth-correctors must be an integer in 0..4, got {nonorth}")
    spec = fin_case(case)
    if grid not in spec.presets:
        raise InputError(f"unknown {case} grid {grid!r}; choose one of {', '.join(spec.presets)}")
    if not spec.takes_gap and gap != 0.0:
        raise InputError(f"--gap is for a body with a side (the {spec.label} has none)")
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
    """The grid of a registered case (:mod:`cfd.fin_cases`)."""
    return fin_case(case).grid(preset, ar, body_half_width, gap)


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


class _History:
    """The per-step force history of a fin run and the last period's surface snapshots."""

    def __init__(self, s: Solver, g: Grid, motion: FinMotion, spec: FinCase, n: float,
                 theta: float, total: int, steps_per_period: int):
        self.keys = HIST_KEYS + spec.history_keys
        self.spec, self.n, self.theta, self.X0 = spec, n, theta, motion.X0
        self.values: dict[str, list] = {k: [] for k in self.keys}
        self.surface: list[SurfaceSnapshot] = []
        self.total, self.spp = total, steps_per_period
        self.snap_every = max(1, steps_per_period // SNAPSHOTS_PER_PERIOD)
        self.fin_mask = np.zeros(s.blocked.shape, dtype=bool)
        self.fin_mask[g.plate_i[0]:g.plate_i[1], motion.jr:motion.jt, g.plate_k] = True

    def restore(self, st: dict, dt: float) -> None:
        self.values = {k: list(st["h_" + k]) for k in self.keys}
        # the snapshots belong to the last period: a run resumed to more periods drops the
        # ones its earlier chunk took in what is no longer the last period
        last_start = (self.total - self.spp) * dt
        snaps = (SurfaceSnapshot.from_arrays(st, f"surf{k}_")
                 for k in range(SNAPSHOTS_PER_PERIOD) if f"surf{k}_t" in st)
        self.surface = [snap for snap in snaps if snap.t > last_start + 0.5 * dt]

    def arrays(self) -> dict:
        arrays = {"h_" + k: np.asarray(v) for k, v in self.values.items()}
        for k, snap in enumerate(self.surface):
            arrays.update(snap.to_arrays(f"surf{k}_"))
        return arrays

    def record(self, s: Solver) -> None:
        """This step's forces (body + fin, the fin alone, the power it delivers)."""
        ii, jj, kk, fv, fp = s.face_forces()
        w = s.uwall_k[:, ii, jj, kk]
        onfin = self.fin_mask[ii, jj, kk]
        # power delivered to the fluid by the fin: −(force on the fin) · (fin velocity)
        power = -float(((fv + fp)[1:, onfin] * w[1:, onfin]).sum())
        fvt, fpt = fv.sum(1), fp.sum(1)
        if s.has_solid:
            # the thick body's walls (friction and pressure, Model-4)
            _, bv, bp = s.body_face_forces()
            fvt, fpt = fvt + bv.sum(1), fpt + bp.sum(1)
        vals = [s.t, float(fin_angle(0.5, s.t, self.n, self.theta)), fvt[0], fpt[0],
                fvt[0] + fpt[0], fvt[1], fpt[1], fvt[2], fpt[2], power, fp[0, onfin].sum()]
        extra = {"xt_fin": (fv[0, onfin] + fp[0, onfin]).sum()}   # the case picks its columns
        vals += [extra[k] for k in self.spec.history_keys]
        for key, val in zip(self.keys, vals, strict=True):
            self.values[key].append(float(val))
        into_last = s.step_count - (self.total - self.spp)
        if (into_last > 0 and into_last % self.snap_every == 0
                and len(self.surface) < SNAPSHOTS_PER_PERIOD):
            self.surface.append(surface_snapshot(s, self.X0, self.n))

    def last_period_means(self) -> dict[str, float]:
        last = slice(self.total - self.spp, self.total)
        return {k: float(np.mean(self.values[k][last])) for k in self.keys}


class WallVelocity:
    """The no-slip velocity of every blocked face: its centre's velocity over the step (Euler),
    or BDF2's (3c^{n+1} − 4cⁿ + c^{n-1})/2Δt from the second step on."""

    def __init__(self, X_start: np.ndarray, bdf2: bool, cf_old2: np.ndarray | None = None):
        self.bdf2 = bdf2
        self.cf_old = face_centres_k(X_start)
        self.cf_old2 = cf_old2

    def set(self, s: Solver, X: np.ndarray) -> None:
        cf_new = face_centres_k(X)
        if self.bdf2 and self.cf_old2 is not None:
            vel = (1.5 * cf_new - 2.0 * self.cf_old + 0.5 * self.cf_old2) / s.dt
        else:
            vel = (cf_new - self.cf_old) / s.dt
        s.uwall_k[:] = 0.0
        for c in range(3):
            s.uwall_k[c][s.blocked] = vel[..., c][s.blocked]
        self.cf_old2, self.cf_old = self.cf_old, cf_new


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
    spec = fin_case(case)
    ar = spec.default_ar if ar is None else ar
    check_fin_inputs(ar, theta, n, periods, steps_per_period, case, grid, gap,
                     nonorthogonal_correctors)
    from .io import refuse_other_checkpoint, resume_checkpoint, save_checkpoint, write_vts

    meta = _checkpoint_meta(spec, grid, ar, theta, n, steps_per_period, re, body_half_width,
                            smooth_sweeps, nonorthogonal_correctors, scheme, gap)
    ckpt = Path(out_dir) / "fins_checkpoint.npz" if out_dir is not None else None
    if not resume:  # before any work: a new run never overwrites another run's progress
        refuse_other_checkpoint(ckpt, meta)
    g, motion, s = make_fin_solver(grid, ar, theta, n, steps_per_period, re, body_half_width,
                                   smooth_sweeps, case, gap, pressure_method,
                                   nonorthogonal_correctors, scheme)
    grid_at = motion.grid_at if grid_motion is None else grid_motion
    total = (periods + 1) * steps_per_period
    out = Path(out_dir) if out_dir is not None else None
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    hist = _History(s, g, motion, spec, n, theta, total, steps_per_period)
    bdf2 = s.time_scheme == "bdf2"
    st = resume_checkpoint(ckpt, meta) if resume else None
    if st is not None:
        _restore(st, s, motion, hist)
    wall = WallVelocity(motion.X_prev, bdf2,
                         st["cf_old2"].copy() if st is not None and bdf2 and "cf_old2" in st
                         else None)
    # keep the AMG hierarchy between rebuilds on a schedule that checkpoints fall on, so that
    # --resume stays bit-identical (Solver.precond_refresh_every)
    s.precond_refresh_every = math.gcd(steps_per_period, checkpoint_every)
    t0 = time.perf_counter()

    def checkpoint():
        if ckpt is not None:
            arrays = {k: np.asarray(v) for k, v in s.state().items()}
            if bdf2 and wall.cf_old2 is not None:
                arrays.update(cf_old2=wall.cf_old2)
            arrays.update(meta=np.array(json.dumps(meta)), X_prev=motion.X_prev,
                          X_alg_prev=motion.X_alg_prev, uwall_k=s.uwall_k,
                          fallbacks=np.array(motion.fallbacks),
                          min_volume_ratio=np.array(motion.min_volume_ratio), **hist.arrays())
            save_checkpoint(ckpt, arrays)

    while s.step_count < total:
        X = grid_at(s.t + s.dt)
        wall.set(s, X)
        try:
            s.step(X)
        except DivergenceError as exc:
            where = f"; last good checkpoint: {ckpt}" if ckpt is not None and ckpt.exists() else ""
            raise DivergenceError(f"{exc}{where}") from None
        hist.record(s)
        if progress is not None:
            progress(s.step_count, total, s.t, hist.values["xt"][-1])
        if out is not None and vtk_every and s.step_count % vtk_every == 0:
            write_vts(out / f"fins_{s.step_count:06d}", s)
        if ckpt is not None and s.step_count % checkpoint_every == 0:
            checkpoint()
    checkpoint()
    wall_s = time.perf_counter() - t0
    flat = (float("nan"), float("nan"))
    if flat_reference:
        flat = flat_reference_forces(grid, ar, n, periods, steps_per_period, re,
                                     body_half_width, out, _flat_cache, case, gap, scheme)
    return _fin_result(spec, g, s, motion, hist, flat, ar, theta, n, periods,
                       steps_per_period, wall_s, ckpt, gap)


def _checkpoint_meta(spec, grid, ar, theta, n, spp, re, body_half_width, smooth_sweeps,
                     nonorth, scheme, gap) -> dict:
    """The settings a checkpoint must match to be resumed (older runs' keys kept)."""
    meta = {"grid": grid, "ar": ar, "theta": theta, "n": n, "spp": spp, "re": re,
            "b": body_half_width, "sweeps": smooth_sweeps}
    if nonorth:
        meta.update(nonorth=nonorth)                    # absent: the compact form (older runs)
    if scheme:
        meta.update(scheme=dict(sorted(scheme.items())))  # absent: the defaults
    if spec.records_case:
        meta.update(case=spec.name, gap=gap)
    return meta


def _restore(st: dict, s: Solver, motion: FinMotion, hist: _History) -> None:
    s.load_state(st)
    motion.X_prev = st["X_prev"].copy()
    motion.X_alg_prev = st["X_alg_prev"].copy()
    s.set_vertices(motion.X_prev)
    s.uwall_k[:] = st["uwall_k"]
    motion.fallbacks = int(st["fallbacks"])
    motion.min_volume_ratio = float(st["min_volume_ratio"])
    hist.restore(st, s.dt)


def _fin_result(spec, g, s, motion, hist, flat, ar, theta, n, periods, spp, wall_s, ckpt,
                gap) -> FinResult:
    """Means over the last period → thrust, Kx, η and the parts (module docstring)."""
    flat_fx, flat_xf = flat
    mean = hist.last_period_means()
    last = slice(hist.total - spp, hist.total)
    thrust = -(mean["xt"] - flat_fx)
    j = 1.0 / n
    lf = 1.0 / spec.body_length      # L_f / L_b
    fz = np.asarray(hist.values["zf"][last]) + np.asarray(hist.values["zp"][last])
    eff = thrust / mean["power"] if mean["power"] > 0 else float("nan")
    return FinResult(
        case=spec.name, ar=ar, theta_deg=theta, n=n, j=j, kx=thrust * j * j, thrust=thrust,
        mean_fx=mean["xt"], mean_fy=mean["yf"] + mean["yp"], mean_fz=mean["zf"] + mean["zp"],
        flat_fx=flat_fx, peak_fz=float(np.abs(fz).max()), efficiency=eff,
        power_delivered=mean["power"], grid_min_volume_ratio=motion.min_volume_ratio,
        smoother_fallbacks=motion.fallbacks, grid=g.name, cells=g.n_cells, steps=s.step_count,
        periods=periods, steps_per_period=spp, wall_time_s=wall_s, history=hist.values,
        checkpoint=str(ckpt) if ckpt is not None else None, gap=gap,
        mean_fx_fin=mean.get("xt_fin", float("nan")),
        mean_fx_body=mean["xt"] - mean["xt_fin"] if "xt_fin" in mean else float("nan"),
        j_body_length=j * lf, kx_body_length=thrust * j * j * lf ** 4,
        pressure_thrust=-mean["xp_fin"], kx_pressure=-mean["xp_fin"] * j * j,
        fin_root_y=float(motion.X0[motion.i0, motion.jr, motion.kp, 1]),
        surface=hist.surface, mean_friction_x=mean["xf"], mean_pressure_x=mean["xp"],
        flat_friction_x=flat_xf, friction_rise=mean["xf"] - flat_xf)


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
    if fin_case(case).records_case:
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
    cols = list(HIST_KEYS) + [k for k in h if k not in HIST_KEYS]    # the case's own columns
    arr = np.column_stack([np.asarray(h[k]) for k in cols])
    np.savetxt(path, arr, delimiter=",", header=",".join(cols), comments="", fmt="%.9g")
