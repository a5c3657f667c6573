"""System identification: the Chapter 4 model's coefficients from flight logs.

Given logs of the commands sent and the pose the vehicle took (``sim.ident.flightlog``), estimate the
chosen coefficients of the 6-DOF model (``sim.model.sixdof``, Eqs. 4.1-4.26) in two stages:

1. **Equation error** (a start): the model's accelerations, Eqs. 4.7-4.12, are affine in every
   drag and lift coefficient and in the chart scales of Kx and Ky (Eqs. 4.13-4.25), so with
   the states and accelerations of the smoothed log (Savitzky–Golay, ``sim.ident.flightlog``) they
   are one bounded linear least-squares problem (``scipy.optimize.lsq_linear``); each column
   is the model's own response to a unit change of that coefficient, so no equation is written
   twice.  Rows within a smoothing window of a command change are left out (a smoothed
   derivative there blends two regimes).
2. **Output error** (the estimate): the logged commands are replayed through the model and the
   error between the replayed and the logged poses (X, Y, Z, φ, θ, ψ, each over its noise σ) is
   minimised with ``scipy.optimize.least_squares``.  The logs are cut into segments
   (``segment_s``); each segment's initial state is estimated too (12 nuisance parameters per
   segment), so an error does not grow over a whole log and no smoothed state biases the
   fit.  The initial states are projected out (variable projection, Golub–Pereyra with
   Kaufman's Jacobian): for each trial of the coefficients every segment's initial state is
   fitted by Gauss–Newton on its own 12 × 12 normal equations, and ``least_squares`` sees
   only the k coefficients — an (rows × k) Jacobian instead of (rows × (k + 12·S)), whose
   exact trust-region steps cost seconds each.  Every replay batch is one parallel call of
   ``sim.runs.sweep.replay_kernel``: a coefficient Jacobian is the nominal replay and one per
   coefficient; an initial-state Jacobian is twelve replays that each move one component in
   all segments at once (the segments are independent).  The replays step RK4 at ≤ 0.02 s.

**Heading offset** (``heading_offset``, on by default): a compass reads the heading with a
bias against the direction the tracker's positions move along, and a heading δ off reads as a
sway speed v ≈ −u·sin δ, which Cy absorbs.  One constant δ per log is estimated with the
coefficients (logged ψ = true ψ + δ): in the output error the ψ residual is
(ψ_replayed + δ − ψ_logged)/σ_ψ, whose derivative in δ is exact (1/σ_ψ on that log's ψ rows)
and is projected on the initial states like the coefficients' columns — without it each
segment's ψ₀ would take the compass's heading and rotate the replayed track off the positions.
Before that, δ alone is fitted with the coefficients at the equation error's (two
Gauss–Newton steps on the projected residual) and the equation error is solved again on
the states smoothed from ψ − δ (its body velocities are ṗ rotated by the heading).

The noise σ of each pose channel is re-estimated from the output-error residuals and the fit
repeated once with those weights.  Intervals are 95% (±1.96 σ) from the Gauss–Newton covariance
s²(JᵀJ)⁻¹ of the projected Jacobian at the optimum (the covariance marginal over the
initial states); the correlation matrix of the
estimates flags pairs the data cannot separate (|ρ| > 0.95).  The replay error of a log is the
RMS position (and attitude) error of the log replayed in pieces of 60 s, each model from
the initial states that fit it best (:func:`replay_error`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numba import njit

from sim.core.errors import InputError
from sim.ident.flightlog import FlightLog, smooth_log
from sim.model import sixdof
from sim.model.params import SPEC_BY_NAME, VehicleParams
from sim.runs.sweep import replay_kernel

# Estimable coefficients: name -> (index in the packed parameter vector, what is added to the
# value there).  The added masses and inertias enter as M + Mx etc. (Eqs. 4.7-4.12).
_DIRECT = {
    "drag_x_kg_m": sixdof.P_CX, "drag_y_kg_m": sixdof.P_CY, "drag_z_kg_m": sixdof.P_CZ,
    "roll_damping_kg_m2": sixdof.P_CROLL, "pitch_damping_kg_m2": sixdof.P_CPITCH,
    "yaw_damping_kg_m2": sixdof.P_CYAW, "lift_yuv_kg_m": sixdof.P_CYUV,
    "lift_zuw_kg_m": sixdof.P_CZUW, "tail_lift_kg_m_deg": sixdof.P_TAIL_LIFT,
    "kx_scale": sixdof.P_KX_SCALE, "ky_scale": sixdof.P_KY_SCALE,
}
_ADDED = {
    "added_mass_x_kg": (sixdof.P_MASS_X, "mass_kg"),
    "added_mass_y_kg": (sixdof.P_MASS_Y, "mass_kg"),
    "added_mass_z_kg": (sixdof.P_MASS_Z, "mass_kg"),
    "added_inertia_xx_kg_m2": (sixdof.P_INERTIA_X, "inertia_xx_kg_m2"),
    "added_inertia_yy_kg_m2": (sixdof.P_INERTIA_Y, "inertia_yy_kg_m2"),
    "added_inertia_zz_kg_m2": (sixdof.P_INERTIA_Z, "inertia_zz_kg_m2"),
}
CHART_KEYS = ("kx_scale", "ky_scale")  # these live in the fin chart, not the parameter set
ESTIMABLE = tuple(_DIRECT) + tuple(_ADDED)
# the list: the drag constants of Eq. 4.26, the two lifts without thesis values and
# the chart scales.  The tail-lift slope (0.161, Eq. 4.19) is estimable by name; it is weakly
# excited (the caudal fin acts only through u²) and correlates with Cz and C_zuw.
ALL_HYDRO = ("drag_x_kg_m", "drag_y_kg_m", "drag_z_kg_m", "roll_damping_kg_m2",
             "pitch_damping_kg_m2", "yaw_damping_kg_m2", "lift_yuv_kg_m", "lift_zuw_kg_m",
             "kx_scale", "ky_scale")
DRAG_KEYS = ALL_HYDRO[:6]
UNITS = {"kx_scale": "1", "ky_scale": "1"}
# A value's typical size where the base value is 0 (C_yuv of the model4 preset): the
# scale the optimiser works in and the step of the finite differences.
_FALLBACK_SCALE = {"lift_yuv_kg_m": 10.0, "lift_zuw_kg_m": 10.0}
POSE_LABELS = ("X", "Y", "Z", "phi", "theta", "psi")
# What each coefficient acts through: a log in which that stays zero cannot show it.
ACTS_THROUGH = {
    "drag_x_kg_m": "the surge speed u", "drag_y_kg_m": "the sway speed v",
    "drag_z_kg_m": "the heave speed w", "roll_damping_kg_m2": "the roll rate p",
    "pitch_damping_kg_m2": "the pitch rate q", "yaw_damping_kg_m2": "the yaw rate r",
    "lift_yuv_kg_m": "sway while moving (u·v)", "lift_zuw_kg_m": "heave while moving (u·w)",
    "tail_lift_kg_m_deg": "a caudal angle while moving", "kx_scale": "a moving fin (N ≠ 0)",
    "ky_scale": "a difference between the fins (equal fins' lateral forces cancel)",
    "added_mass_x_kg": "a surge acceleration", "added_mass_y_kg": "a sway acceleration",
    "added_mass_z_kg": "a heave acceleration", "added_inertia_xx_kg_m2": "a roll acceleration",
    "added_inertia_yy_kg_m2": "a pitch acceleration",
    "added_inertia_zz_kg_m2": "a yaw acceleration",
}
# A pose channel's σ is at least this (m, rad): a channel the log holds constant (Z, φ, θ of
# planar motion, or a noise-free simulated log) would otherwise weigh 1/0
NOISE_FLOOR = 1e-6
# a coefficient whose effect on the log's accelerations is below this fraction of the
# strongest one's is not excited (an effect that is exactly zero in floating point is ~1e-16)
UNEXCITED = 1e-9
INSEPARABLE = 0.95  # |correlation| above which two estimates are flagged
# The heading offset's scale in the optimiser (rad): a compass's bias is a degree or two
OFFSET_SCALE = math.radians(1.0)
# an offset whose 95% half-width is wider than this (deg) is flagged as barely determined
OFFSET_LOOSE_DEG = 2.0
# a log whose offset column keeps less than this fraction of its norm once projected on the
# initial states cannot show an offset (no horizontal motion: each segment's ψ₀ takes it
# all); measured 8e-5 turning in place, 0.08-0.66 for logs that surge
OFFSET_UNOBSERVED = 1e-3


def parse_keys(text: str | None) -> list[str]:
    """``all-hydro`` (default) or a comma-separated list of :data:`ESTIMABLE` names."""
    if text is None or text.strip() in ("", "all-hydro"):
        return list(ALL_HYDRO)
    keys = [k.strip() for k in text.split(",") if k.strip()]
    for key in keys:
        if key not in ESTIMABLE:
            raise InputError(f"--estimate: {key!r} is not an estimable coefficient (one of: "
                             f"all-hydro, {', '.join(ESTIMABLE)})")
    if len(set(keys)) != len(keys):
        raise InputError("--estimate: a coefficient is named twice")
    return keys


def base_value(key: str, params: VehicleParams, chart) -> float:
    return float(getattr(chart, key)) if key in CHART_KEYS else float(getattr(params, key))


def unit_of(key: str) -> str:
    return UNITS.get(key) or SPEC_BY_NAME[key].unit


def apply_values(p: np.ndarray, keys: list[str], values: np.ndarray,
                 params: VehicleParams) -> np.ndarray:
    """A copy of the packed vector ``p`` with the coefficients ``keys`` set to ``values``."""
    out = p.copy()
    for key, value in zip(keys, values, strict=True):
        if key in _DIRECT:
            out[_DIRECT[key]] = value
        else:
            index, rigid = _ADDED[key]
            out[index] = getattr(params, rigid) + value
    return out


@njit(cache=True)
def _derivatives_kernel(states, commands, p, out):
    for k in range(states.shape[0]):
        sixdof.derivative_into(states[k], commands[k], p, out[k])
    return out


def _derivatives_along(states, commands, p):
    """The model's dstate/dt at every row (compiled loop over ``sixdof.derivative_into``)."""
    return _derivatives_kernel(np.ascontiguousarray(states), np.ascontiguousarray(commands), p,
                               np.empty_like(states))


# --- the data, cut into segments ----------------------------------------------------------
@dataclass
class _Data:
    logs: list[FlightLog]
    pose: np.ndarray  # (N, 6) measured, all logs stacked
    commands: np.ndarray  # (N, 8)
    smoothed: np.ndarray  # (N, 12)
    accelerations: np.ndarray  # (N, 6)
    usable: np.ndarray  # (N,) rows for the equation error
    starts: np.ndarray  # (S,) segment rows [start, stop)
    stops: np.ndarray
    dt: float
    substeps: int
    stride: int  # compare every stride-th row (≈ 10 Hz) in the output error
    noise: np.ndarray  # (6,) σ of the pose channels
    log_of_row: np.ndarray  # (N,) which log each row belongs to


def _substeps(sample_s: float, max_dt: float = 0.02) -> tuple[float, int]:
    substeps = max(1, int(math.ceil(sample_s / max_dt - 1e-9)))
    return sample_s / substeps, substeps


def _prepare(logs: list[FlightLog], segment_s: float, smooth_s: float,
             heading_offsets: np.ndarray | None = None) -> _Data:
    """The logs stacked and cut into segments.  With ``heading_offsets`` (rad, one per log:
    logged ψ = true ψ + offset) the *smoothed* states and accelerations come from the heading
    corrected by the offset — the rotation that turns ṗ into body velocities (the inverse of
    Eqs. 4.1-4.6) then uses the heading the positions moved along; ``pose`` stays the log's."""
    from dataclasses import replace

    sample = logs[0].sample_s
    for log in logs[1:]:
        if abs(log.sample_s - sample) > 1e-6 * sample:
            raise InputError(f"{log.name}: sampled every {log.sample_s:g} s, {logs[0].name} "
                             f"every {sample:g} s; give logs of one rate")
    dt, substeps = _substeps(sample)
    stride = max(1, int(round(0.1 / sample)))
    pose, commands, smoothed, acc, usable, starts, stops, noise = [], [], [], [], [], [], [], []
    offset = 0
    per_segment = max(10, int(round(segment_s / sample)))
    for index, log in enumerate(logs):
        if heading_offsets is not None and heading_offsets[index] != 0.0:
            corrected = log.pose.copy()
            corrected[:, 5] -= heading_offsets[index]
            smooth = smooth_log(replace(log, pose=corrected), smooth_s)
        else:
            smooth = smooth_log(log, smooth_s)
        n = len(log.time_s)
        pose.append(log.pose)
        commands.append(log.commands)
        smoothed.append(smooth.states)
        acc.append(smooth.accelerations)
        noise.append(smooth.noise)
        change = np.zeros(n, dtype=bool)
        change[1:] = np.any(log.commands[1:] != log.commands[:-1], axis=1)
        near = np.convolve(change.astype(float), np.ones(smooth.window + 2), mode="same") > 0
        ok = ~near
        ok[:smooth.window] = False
        ok[-smooth.window:] = False
        usable.append(ok)
        bounds = list(range(0, n, per_segment))
        if n - bounds[-1] < per_segment // 2 and len(bounds) > 1:
            bounds.pop()  # a short tail joins the segment before it
        for a, b in zip(bounds, bounds[1:] + [n], strict=True):
            starts.append(offset + a)
            stops.append(offset + b)
        offset += n
    return _Data(logs, np.vstack(pose), np.vstack(commands), np.vstack(smoothed), np.vstack(acc),
                 np.concatenate(usable), np.array(starts), np.array(stops), dt, substeps, stride,
                 np.maximum(np.median(np.vstack(noise), axis=0), NOISE_FLOOR),
                 np.repeat(np.arange(len(logs)), [len(log.time_s) for log in logs]))


def excitation(data: _Data, keys: list[str], base: np.ndarray, scales: np.ndarray,
               p0: np.ndarray, params: VehicleParams) -> np.ndarray:
    """How much each coefficient moves the model's accelerations along the log (the RMS
    change, per equation relative to that equation's largest, for a change of one scale):
    0 for a coefficient the log does not excite (drag_z while w stays 0)."""
    states = data.smoothed
    next_rows = np.minimum(np.arange(len(states)) + 1, len(states) - 1)
    commands = data.commands[next_rows]
    at_base = _derivatives_along(states, commands, apply_values(p0, keys, base, params))[:, 6:]
    effects = []
    for i in range(len(keys)):
        trial = base.copy()
        trial[i] += scales[i]
        moved = _derivatives_along(states, commands, apply_values(p0, keys, trial, params))
        effects.append(np.sqrt(np.mean((moved[:, 6:] - at_base) ** 2, axis=0)))
    effects = np.array(effects)  # (k, 6)
    if not np.all(np.isfinite(effects)):
        raise InputError("the model diverges along these logs at the base coefficients "
                         "(check the log's units and the --params set)")
    strongest = effects.max(axis=0)
    relative = effects / np.where(strongest > 0, strongest, 1.0)
    return relative.max(axis=1)


def not_excited(data: _Data, keys: list[str], base: np.ndarray, scales: np.ndarray,
                p0: np.ndarray, params: VehicleParams) -> dict[str, str]:
    """The coefficients these logs cannot estimate, each with why."""
    effect = excitation(data, keys, base, scales, p0, params)
    return {key: (f"not excited by these logs (it acts only through "
                  f"{ACTS_THROUGH.get(key, key)}, and they have none): kept at its base value")
            for key, e in zip(keys, effect, strict=True) if not e > UNEXCITED}


# --- stage 1: equation error --------------------------------------------------------------
def equation_error(data: _Data, keys: list[str], start: np.ndarray, scales: np.ndarray,
                   p0: np.ndarray, params: VehicleParams, lower: np.ndarray) -> np.ndarray:
    """Bounded linear least squares on the smoothed accelerations (see the module docstring)."""
    from scipy.optimize import lsq_linear

    rows = data.usable
    if rows.sum() < 10 * len(keys):
        return start.copy()
    states = data.smoothed[rows]
    # the command held over the interval that starts at a row is the next row's
    next_rows = np.minimum(np.nonzero(rows)[0] + 1, len(rows) - 1)
    commands = data.commands[next_rows]
    base = _derivatives_along(states, commands, apply_values(p0, keys, start, params))[:, 6:]
    columns = []
    for i in range(len(keys)):
        trial = start.copy()
        trial[i] += scales[i]
        moved = _derivatives_along(states, commands, apply_values(p0, keys, trial, params))
        columns.append((moved[:, 6:] - base) / scales[i])
    design = np.stack(columns, axis=-1)  # (n, 6, k)
    target = data.accelerations[rows] - base
    active = np.any(np.abs(design) > 0, axis=(0, 2))  # the equations a coefficient enters
    design, target = design[:, active], target[:, active]
    weight = 1.0 / np.maximum(target.std(axis=0), 1e-12)
    for _ in range(2):  # reweight each equation by its residual spread
        a = (design * weight[None, :, None]).reshape(-1, len(keys)) * scales
        b = (target * weight).ravel()
        solution = lsq_linear(a, b, bounds=((lower - start) / scales, np.inf))
        step = solution.x * scales
        residual = target - design @ step
        weight = 1.0 / np.maximum(residual.std(axis=0), 1e-12)
    return start + step


# --- stage 2: output error ----------------------------------------------------------------
class _Replayer:
    """Output-error residuals on the batched replay kernel, with the segments' initial states
    projected out (variable projection): for given coefficients each segment's 12 initial-state
    components are fitted by Gauss–Newton, segment by segment (the blocks are independent), so
    the optimiser sees only the k coefficients and an (rows × k) Jacobian.

    With ``heading_offsets`` the optimiser's vector is the k coefficients over their scales
    and then one heading offset δ per log over :data:`OFFSET_SCALE`; the ψ residual is
    (ψ_replayed + δ − ψ_logged)/σ_ψ, so ∂r/∂δ is 1/σ_ψ on that log's ψ rows (exact, no
    replay), projected on the initial states like the coefficients' columns."""

    def __init__(self, data: _Data, keys: list[str], scales: np.ndarray, p0: np.ndarray,
                 params: VehicleParams, heading_offsets=False):
        """``heading_offsets``: True (every log's), or the indices of the logs whose offset
        is estimated."""
        self.data, self.keys, self.scales, self.p0, self.params = data, keys, scales, p0, params
        self.n_keys = len(keys)
        if heading_offsets is True:
            heading_offsets = range(len(data.logs))
        elif heading_offsets is False:
            heading_offsets = []
        self.offset_logs = np.array(list(heading_offsets), dtype=np.int64)
        self.n_offsets = len(self.offset_logs)
        self.offsets = np.zeros(len(data.logs))  # rad, every log's; held unless estimated
        self.n_segments = len(data.starts)
        n = len(data.pose)
        compare = np.zeros(n, dtype=bool)
        for a, b in zip(data.starts, data.stops, strict=True):
            compare[a:b:data.stride] = True
        self.compare = compare
        self.offset_rows = data.log_of_row[compare]  # the log of each compared sample
        self.x0_scale = np.full(sixdof.N_STATE, 0.01)  # m, rad, m/s, rad/s
        segment_of_row = np.empty(n, dtype=np.int64)
        for s, (a, b) in enumerate(zip(data.starts, data.stops, strict=True)):
            segment_of_row[a:b] = s
        # residual rows (6 per compared sample) of each segment: contiguous slices
        rows_segment = np.repeat(segment_of_row[compare], 6)
        edges = np.searchsorted(rows_segment, np.arange(self.n_segments + 1))
        self.row_slices = [slice(edges[s], edges[s + 1]) for s in range(self.n_segments)]
        self.weights = 1.0 / data.noise
        self.x0 = data.smoothed[data.starts].copy()
        self.evaluations = 0
        self.x0_jacobian = None

    def coefficients_p(self, values: np.ndarray) -> np.ndarray:
        return apply_values(self.p0, self.keys, values, self.params)

    def _replay(self, param_rows, x0_runs, run_set):
        d = self.data
        run_segment = np.tile(np.arange(self.n_segments), len(x0_runs) // self.n_segments)
        out = np.empty((param_rows.shape[0], len(d.pose), sixdof.N_STATE))
        replay_kernel(np.ascontiguousarray(x0_runs), d.starts, d.stops, d.commands,
                      np.ascontiguousarray(param_rows), run_set, run_segment, d.dt, d.substeps,
                      out)
        self.evaluations += len(x0_runs)
        return out

    def residual_of(self, poses):
        error = poses[self.compare, :6] - self.data.pose[self.compare]
        # the compass reads the model's heading plus its log's offset
        error[:, 5] += self.offsets[self.offset_rows]
        return (error * self.weights).ravel()

    def offset_jacobian(self) -> np.ndarray:
        """∂residual/∂(δ/OFFSET_SCALE), (rows × estimated offsets): σ_ψ⁻¹·OFFSET_SCALE on
        that log's ψ rows, 0 elsewhere (the offset moves no replay)."""
        jac = np.zeros((6 * len(self.offset_rows), self.n_offsets))
        psi_rows = 6 * np.arange(len(self.offset_rows)) + 5
        for column, log in enumerate(self.offset_logs):
            mine = self.offset_rows == log
            jac[psi_rows[mine], column] = self.weights[5] * OFFSET_SCALE
        return jac

    def first_offsets(self, p, iterations: int = 2) -> tuple[np.ndarray, np.ndarray]:
        """The offsets alone, the coefficients held (``p``): Gauss–Newton on the projected
        residual, whose Jacobian in δ is exact, so a step costs one initial-state fit.
        Returns every log's offset and which logs show one (:data:`OFFSET_UNOBSERVED`;
        the others are held at 0 — a step along a column the initial states absorb is
        noise over nothing)."""
        observed = None
        for _ in range(iterations):
            self.x0, r, jac_x0, _ = self.fit_x0(p, self.x0)
            jac = self.offset_jacobian()
            reduced = self.reduce(jac, jac_x0)
            if observed is None:
                observed = (np.linalg.norm(reduced, axis=0)
                            > OFFSET_UNOBSERVED * np.linalg.norm(jac, axis=0))
            step = np.zeros(self.n_offsets)
            if observed.any():
                step[observed] = -np.linalg.lstsq(reduced[:, observed], r, rcond=1e-10)[0]
            self.offsets[self.offset_logs] += step * OFFSET_SCALE
        self.x0_jacobian = None
        shown = np.zeros(len(self.offsets), dtype=bool)
        shown[self.offset_logs[observed]] = True
        return self.offsets.copy(), shown
    def _segment_costs(self, r):
        return np.array([r[sl] @ r[sl] for sl in self.row_slices])

    def _x0_jacobian(self, p, x0):
        """Residual at ``x0`` and its derivative by each segment's own initial state, as an
        (rows × 12) array (row i belongs to one segment; that segment's 12 columns)."""
        s = self.n_segments
        x0_runs = [x0]
        for c in range(sixdof.N_STATE):
            moved = x0.copy()
            moved[:, c] += 1e-6 * self.x0_scale[c]
            x0_runs.append(moved)
        out = self._replay(np.tile(p, (1 + sixdof.N_STATE, 1)), np.vstack(x0_runs),
                           np.repeat(np.arange(1 + sixdof.N_STATE), s))
        r = self.residual_of(out[0])
        jac = np.empty((r.size, sixdof.N_STATE))
        for c in range(sixdof.N_STATE):
            jac[:, c] = (self.residual_of(out[1 + c]) - r) / (1e-6 * self.x0_scale[c])
        return r, jac

    def fit_x0(self, p, x0, max_iterations: int = 8, tolerance: float = 1e-7):
        """Gauss–Newton on every segment's initial state at once (block-diagonal normal
        equations, 12 × 12 per segment), a step halved where a segment's cost rose.  Returns
        (x0, residual, ∂residual/∂x0, converged)."""
        r, jac = self._x0_jacobian(p, x0)
        cost = self._segment_costs(r)
        converged = False
        for _ in range(max_iterations):
            step = np.zeros_like(x0)
            for s, sl in enumerate(self.row_slices):
                a = jac[sl].T @ jac[sl]
                a[np.diag_indices_from(a)] *= 1 + 1e-10
                step[s] = -np.linalg.lstsq(a, jac[sl].T @ r[sl], rcond=1e-13)[0]
            factor = np.ones(self.n_segments)
            for _ in range(6):
                trial = x0 + step * factor[:, None]
                out = self._replay(p[None, :], trial, np.zeros(self.n_segments, dtype=np.int64))
                r_trial = self.residual_of(out[0])
                cost_trial = self._segment_costs(r_trial)
                worse = cost_trial > cost * (1 + 1e-12)
                if not worse.any():
                    break
                factor[worse] *= 0.5  # only the segments whose cost rose
            else:
                trial = np.where(worse[:, None], x0, trial)
            gain = float(cost.sum() - np.minimum(cost_trial, cost).sum())
            x0 = np.where((cost_trial <= cost)[:, None], trial, x0)
            previous = cost.sum()
            r, jac = self._x0_jacobian(p, x0)
            cost = self._segment_costs(r)
            if gain <= tolerance * max(previous, 1e-300):
                converged = True
                break
        return x0, r, jac, converged

    def reduce(self, jac_theta, jac_x0):
        """The Jacobian of the projected residual (Kaufman's variable projection): each
        segment's rows minus their projection on that segment's initial-state columns."""
        out = jac_theta.copy()
        for sl in self.row_slices:
            jx = jac_x0[sl]
            coefficients = np.linalg.lstsq(jx, jac_theta[sl], rcond=1e-13)[0]
            out[sl] -= jx @ coefficients
        return out

    # --- what least_squares sees (z: coefficients over their scales) ----------------------
    def residuals(self, z):
        k = self.n_keys
        if self.n_offsets:
            self.offsets[self.offset_logs] = z[k:] * OFFSET_SCALE
        p = self.coefficients_p(z[:k] * self.scales)
        self.x0, r, self.x0_jacobian, _ = self.fit_x0(p, self.x0)
        self._at = z.copy()
        return r

    def jacobian(self, z):
        if self.x0_jacobian is None or not np.array_equal(z, getattr(self, "_at", None)):
            self.residuals(z)
        k = self.n_keys
        values = z[:k] * self.scales
        steps = 1e-6 * np.maximum(np.abs(z[:k]), 1.0)
        rows = [self.coefficients_p(values)]
        for i in range(k):
            trial = values.copy()
            trial[i] += steps[i] * self.scales[i]
            rows.append(self.coefficients_p(trial))
        s = self.n_segments
        out = self._replay(np.array(rows), np.tile(self.x0, (k + 1, 1)),
                           np.repeat(np.arange(k + 1), s))
        base = self.residual_of(out[0])
        jac_theta = np.empty((base.size, k))
        for i in range(k):
            jac_theta[:, i] = (self.residual_of(out[1 + i]) - base) / steps[i]
        if self.n_offsets:
            jac_theta = np.hstack([jac_theta, self.offset_jacobian()])
        return self.reduce(jac_theta, self.x0_jacobian)


def _covariance(jac, residual: np.ndarray, n_params: int) -> np.ndarray:
    """s²(JᵀJ)⁻¹ (pseudo-inverse) at the optimum."""
    dof = max(1, residual.size - n_params)
    s2 = float(residual @ residual) / dof
    normal = (jac.T @ jac)
    normal = normal.toarray() if hasattr(normal, "toarray") else np.asarray(normal)
    eigenvalues, vectors = np.linalg.eigh(normal)
    keep = eigenvalues > eigenvalues.max() * 1e-14
    cov = (vectors[:, keep] / eigenvalues[keep]) @ vectors[:, keep].T * s2
    # a direction the data do not see at all: whatever loads on it is undetermined
    blind = np.any(np.abs(vectors[:, ~keep]) > 1e-6, axis=1)
    cov[blind, blind] = np.inf
    return cov


@dataclass
class ReplayError:
    log: str
    base_position_rms_m: float
    fitted_position_rms_m: float
    base_attitude_rms_deg: float
    fitted_attitude_rms_deg: float
    converged: bool = True  # both initial-state fits ended on a tolerance, not the limit
    time_s: np.ndarray | None = field(default=None, repr=False)
    logged: np.ndarray | None = field(default=None, repr=False)  # (n, 6) pose
    base_track: np.ndarray | None = field(default=None, repr=False)  # (n, 6) replayed pose
    fitted_track: np.ndarray | None = field(default=None, repr=False)

    @property
    def ratio(self) -> float:
        return (self.fitted_position_rms_m / self.base_position_rms_m
                if self.base_position_rms_m > 0 else math.nan)


@dataclass
class IdentifyResult:
    keys: list[str]
    units: list[str]
    base: np.ndarray
    equation_error: np.ndarray
    estimate: np.ndarray
    std: np.ndarray
    correlation: np.ndarray
    fit_errors: list[ReplayError]
    holdout_errors: list[ReplayError]
    noise: np.ndarray  # (6,) σ of X, Y, Z [m], φ, θ, ψ [rad] from the output-error residuals
    samples: int
    segments: int
    evaluations: int
    iterations: int
    wall_time_s: float
    message: str
    logs: list[str]
    params: VehicleParams  # the fitted set (sources: "identified from ...")
    chart: object  # the fitted chart (kx/ky scale when estimated)
    warnings: list[str] = field(default_factory=list)
    not_estimated: dict[str, str] = field(default_factory=dict)  # key -> why (kept at base)
    # per fit log, when estimated (rad): logged ψ = model ψ + offset; the first estimate
    # (coefficients at the equation error's), σ, and the correlation with each coefficient
    heading_offsets: np.ndarray | None = None
    heading_offset_start: np.ndarray | None = None
    heading_offset_std: np.ndarray | None = None
    heading_offset_correlation: np.ndarray | None = None  # (logs, k)

    @property
    def heading_offset_ci95(self) -> tuple[np.ndarray, np.ndarray]:
        return (self.heading_offsets - 1.96 * self.heading_offset_std,
                self.heading_offsets + 1.96 * self.heading_offset_std)

    @property
    def ci95(self) -> tuple[np.ndarray, np.ndarray]:
        return self.estimate - 1.96 * self.std, self.estimate + 1.96 * self.std

    def to_dict(self) -> dict:
        low, high = self.ci95
        coefficients = {}
        for i, key in enumerate(self.keys):
            coefficients[key] = {
                "estimate": float(self.estimate[i]), "unit": self.units[i],
                "ci95": [float(low[i]), float(high[i])], "std": float(self.std[i]),
                "base": float(self.base[i]), "equation_error": float(self.equation_error[i]),
            }

        def errors(items):
            return [{"log": e.log, "base_position_rms_m": e.base_position_rms_m,
                     "fitted_position_rms_m": e.fitted_position_rms_m,
                     "base_attitude_rms_deg": e.base_attitude_rms_deg,
                     "fitted_attitude_rms_deg": e.fitted_attitude_rms_deg,
                     "fitted_over_base": e.ratio, "converged": e.converged} for e in items]

        offsets = None
        if self.heading_offsets is not None:
            low_d, high_d = (np.degrees(v) for v in self.heading_offset_ci95)
            offsets = [{"log": name, "estimate": float(np.degrees(self.heading_offsets[i])),
                        "unit": "deg", "ci95": [float(low_d[i]), float(high_d[i])],
                        "std": float(np.degrees(self.heading_offset_std[i])),
                        "first_estimate": float(np.degrees(self.heading_offset_start[i])),
                        "correlation": {key: float(self.heading_offset_correlation[i, j])
                                        for j, key in enumerate(self.keys)}}
                       for i, name in enumerate(self.logs)]
        return {
            "logs": self.logs, "coefficients": coefficients, "heading_offset": offsets,
            "not_estimated": dict(self.not_estimated),
            "correlation": {"keys": self.keys, "matrix": self.correlation.tolist()},
            "warnings": self.warnings, "fit_replay": errors(self.fit_errors),
            "holdout_replay": errors(self.holdout_errors),
            "noise_sigma": {"position_m": self.noise[:3].tolist(),
                            "attitude_deg": np.degrees(self.noise[3:]).tolist()},
            "samples": self.samples, "segments": self.segments,
            "replays": self.evaluations, "iterations": self.iterations,
            "wall_time_s": self.wall_time_s, "message": self.message,
        }


def replay_error(logs: list[FlightLog], p_base: np.ndarray, p_fitted: np.ndarray,
                 params: VehicleParams, replay_s: float = 60.0,
                 smooth_s: float = 1.5,
                 heading_offsets: np.ndarray | None = None) -> list[ReplayError]:
    """RMS pose errors of each log replayed with the base and with the fitted coefficients.

    The log is cut into pieces of ``replay_s``; each model replays each piece through its
    logged commands from the initial state that fits that piece best (its own fit, the
    coefficients held): the simulation error of the model, as the output error measures it.
    Not from a smoothed state: yaw damping is quadratic, so a small yaw-rate error of the
    first state is hardly pulled back and drifts the heading (5 mrad/s, what smoothing 0.5°
    noise leaves, is 17° after a minute) whatever the model.  The fitted model's fit starts
    from the smoothed states, the base model's from the fitted model's initial states (the
    closest start there is; a start changes how fast the fit converges, not where).

    With ``heading_offsets`` (rad, per log) the fitted model's heading is compared, and drawn,
    as its compass would read it (ψ + offset); the base model has none."""
    errors = []
    for index, log in enumerate(logs):
        data = _prepare([log], replay_s, smooth_s)
        x0 = data.smoothed[data.starts]
        figures = {}
        tracks = {}
        converged = True
        offset = 0.0 if heading_offsets is None else float(heading_offsets[index])
        for name, p, delta in (("fitted", p_fitted, offset), ("base", p_base, 0.0)):
            replayer = _Replayer(data, [], np.zeros(0), p, params)
            replayer.offsets[:] = delta
            x0, _, _, ok = replayer.fit_x0(p, x0, max_iterations=30)
            converged = converged and ok
            out = replayer._replay(p[None, :], x0, np.zeros(len(x0), dtype=np.int64))[0]
            out[:, 5] += delta
            error = out[:, :6] - log.pose
            tracks[name] = out[:, :6]
            figures[name] = (float(np.sqrt(np.mean(np.sum(error[:, :3] ** 2, axis=1)))),
                             float(np.degrees(np.sqrt(np.mean(np.sum(error[:, 3:] ** 2,
                                                                     axis=1))))))
        errors.append(ReplayError(log.name, figures["base"][0], figures["fitted"][0],
                                  figures["base"][1], figures["fitted"][1], converged,
                                  log.time_s, log.pose, tracks["base"], tracks["fitted"]))
    return errors


def identify(logs: list[FlightLog], params: VehicleParams, chart, keys: list[str],
             holdout: list[FlightLog] | None = None, segment_s: float = 30.0,
             smooth_s: float = 1.5, replay_s: float = 60.0, progress: Callable[[str, float], None] | None = None,
             max_iterations: int = 60, heading_offset: bool = True) -> IdentifyResult:
    """Estimate ``keys`` from ``logs`` (see the module docstring); ``progress(stage, fraction)``
    is called as the work proceeds.  ``heading_offset``: estimate one constant heading offset
    per log with them (logged ψ = true ψ + δ; the module docstring says where it enters)."""
    from scipy.optimize import least_squares

    if not logs:
        raise InputError("give at least one log")
    if not keys:
        raise InputError("nothing to estimate")
    started = time.perf_counter()
    say = progress or (lambda stage, fraction: None)
    data = _prepare(logs, segment_s, smooth_s)  # (no progress yet: a refusal prints alone)
    p0 = sixdof.pack_params(params, chart)
    asked = list(keys)

    def base_and_scales(names):
        b = np.array([base_value(k, params, chart) for k in names])
        return b, np.array([abs(v) if v != 0 else _FALLBACK_SCALE.get(k, 1.0)
                            for k, v in zip(names, b, strict=True)])

    base, scales = base_and_scales(asked)
    skipped = not_excited(data, asked, base, scales, p0, params)
    keys = [k for k in asked if k not in skipped]
    if not keys:
        raise InputError("these logs excite none of " + ", ".join(asked) + ": "
                         + "; ".join(f"{k} acts through {ACTS_THROUGH.get(k, k)}"
                                     for k in asked) + " (a log that turns, climbs or changes "
                         "speed does; `squidctl sim excite` plans one)")
    base, scales = base_and_scales(keys)
    say("the logs smoothed", 0.02)
    lower = np.array([0.0 for _ in keys])
    strict = np.array([k in CHART_KEYS or SPEC_BY_NAME[k].positive for k in keys])

    say("equation error", 0.05)
    stage1 = equation_error(data, keys, base, scales, p0, params, lower)

    def clipped(values):  # a start the output error can work from: within a factor 3 of base
        return np.clip(values, np.where(strict, scales / 3, 0.0), 3 * scales + base)

    start = clipped(stage1)
    first_offsets = None
    if heading_offset:
        # the offsets alone with the coefficients at the equation error's (cheap: ∂r/∂δ is
        # exact), then the equation error again on the heading they correct: the body
        # velocities it regresses on are ṗ rotated by the heading, so a biased compass
        # puts u·sin δ into v and biases the sway equation's coefficients
        say("heading offsets, first estimate", 0.07)
        first = _Replayer(data, keys, scales, p0, params, heading_offsets=True)
        first_offsets, shown = first.first_offsets(apply_values(p0, keys, start, params))
        data = _prepare(logs, segment_s, smooth_s, first_offsets)
        stage1 = equation_error(data, keys, base, scales, p0, params, lower)
        start = clipped(stage1)

    offset_logs = np.nonzero(shown)[0] if heading_offset else []
    replayer = _Replayer(data, keys, scales, p0, params, heading_offsets=offset_logs)
    z = start / scales
    lower_z = np.where(strict, 1e-3, 0.0)
    if heading_offset:
        replayer.offsets = first_offsets.copy()
        z = np.concatenate([z, first_offsets[offset_logs] / OFFSET_SCALE])
        lower_z = np.concatenate([lower_z, np.full(len(offset_logs), -np.inf)])
    iterations = 0
    message = ""
    for round_ in range(2):  # second round: weights from the first round's residuals
        say(f"output error, round {round_ + 1} of 2", 0.1 + 0.4 * round_)

        def jac(zz, _r=round_):
            nonlocal iterations
            iterations += 1
            say(f"output error, round {_r + 1} of 2 (iteration {iterations})",
                min(0.1 + 0.4 * _r + 0.04 * iterations, 0.5 + 0.4 * _r))
            return replayer.jacobian(zz)

        solution = least_squares(replayer.residuals, z, jac=jac, bounds=(lower_z, np.inf),
                                 x_scale="jac", max_nfev=max_iterations, method="trf")
        z = solution.x
        message = solution.message
        residual = replayer.residuals(z).reshape(-1, 6) / replayer.weights
        replayer.weights = 1.0 / np.maximum(residual.std(axis=0), 1e-9)
    say("intervals and replays", 0.92)
    residual = replayer.residuals(z)
    jac_final = replayer.jacobian(z)
    n_fitted = len(keys) + replayer.n_offsets + sixdof.N_STATE * replayer.n_segments
    all_scales = np.concatenate([scales, np.full(replayer.n_offsets, OFFSET_SCALE)])
    cov_all = _covariance(jac_final, residual, n_fitted) * np.outer(all_scales, all_scales)
    std_all = np.sqrt(np.maximum(np.diag(cov_all), 0.0))
    with np.errstate(invalid="ignore", divide="ignore"):
        correlation_all = cov_all / np.outer(std_all, std_all)
    k = len(keys)
    std, correlation = std_all[:k], correlation_all[:k, :k]
    values = z[:k] * scales
    warnings = [f"{key}: {why}" for key, why in skipped.items()]
    offsets = offset_std = offset_correlation = None
    if heading_offset:
        # every log's: the unobserved ones at 0 with an unbounded interval
        offsets = replayer.offsets.copy()
        offset_std = np.full(len(logs), np.inf)
        offset_std[offset_logs] = std_all[k:]
        offset_correlation = np.full((len(logs), k), np.nan)
        offset_correlation[offset_logs] = correlation_all[k:, :k]
        warnings += _offset_warnings(logs, shown, offset_std, offset_correlation, keys)
    warnings += _coefficient_warnings(keys, values, std, correlation,
                                      (1.0 / replayer.weights) / np.maximum(data.noise, 1e-12))
    names = ", ".join(Path(log.name).name for log in logs)
    fitted_params, fitted_chart = fitted_sets(params, chart, keys, values, std, names)
    p_fit = apply_values(p0, keys, values, params)
    fit_errors = replay_error(logs, p0, p_fit, params, replay_s, smooth_s, offsets)
    # a hold-out log's compass is its own: its offset is not the fit logs' (it is not fitted)
    holdout_errors = replay_error(holdout or [], p0, p_fit, params, replay_s, smooth_s)
    say("done", 1.0)
    return IdentifyResult(
        keys, [unit_of(k) for k in keys], base, stage1, values, std, correlation, fit_errors,
        holdout_errors, 1.0 / replayer.weights, int(replayer.compare.sum()), len(data.starts),
        replayer.evaluations + (first.evaluations if heading_offset else 0), iterations,
        time.perf_counter() - started, message,
        [log.name for log in logs], fitted_params, fitted_chart, warnings, skipped, offsets,
        first_offsets, offset_std, offset_correlation)


def _offset_warnings(logs, shown, offset_std, offset_correlation, keys) -> list[str]:
    """What the fit says of each log's heading offset: not excited (kept at 0), barely
    determined, or inseparable from a coefficient."""
    warnings = []
    for i, log in enumerate(logs):
        name = Path(log.name).name
        if not shown[i]:
            warnings.append(f"the heading offset of {name} is not excited by it (it shows "
                            "only where the vehicle moves horizontally through the water, "
                            "against the positions, and it does not): kept at 0")
            continue
        half = math.degrees(1.96 * offset_std[i])
        if not half <= OFFSET_LOOSE_DEG:
            warnings.append(f"the heading offset of {name} is barely determined (±{half:.3g}° "
                            "at 95%): it shows only where the vehicle moves through the "
                            "water horizontally (surge or sway), against the positions")
        for j, key in enumerate(keys):
            if abs(offset_correlation[i, j]) > INSEPARABLE:
                warnings.append(f"the heading offset of {name} and {key} are correlated "
                                f"{offset_correlation[i, j]:+.3f}: this log cannot separate "
                                "them (add turns, so it moves along more headings)")
    return warnings


def _coefficient_warnings(keys, values, std, correlation, miss_ratio) -> list[str]:
    """What the fit says of the coefficients: pairs the logs cannot separate, a replay that
    misses a pose channel by more than twice the smoother's noise (``miss_ratio``: the fit's
    residual σ over it, per channel), and coefficients barely determined."""
    warnings = []
    for i in range(len(keys)):
        for j in range(i + 1, len(keys)):
            if abs(correlation[i, j]) > INSEPARABLE:
                warnings.append(f"{keys[i]} and {keys[j]} are correlated {correlation[i, j]:+.3f}:"
                                " these logs cannot separate them (add excitation, "
                                "`squidctl sim excite`, or fix one)")
    if np.any(miss_ratio > 2.0):
        worst = int(np.argmax(miss_ratio))
        warnings.append(f"the replay misses the {POSE_LABELS[worst]} log by "
                        f"{miss_ratio[worst]:.1f}× its noise (the smoother's estimate): the model "
                        "lacks something these logs show — estimate more coefficients, or check "
                        "the log")
    for i, key in enumerate(keys):
        if std[i] > 0.5 * max(abs(values[i]), 1e-12):
            warnings.append(f"{key} is barely determined by these logs (±{1.96 * std[i]:.3g} at "
                            f"95%)")
    return warnings


def fitted_sets(params: VehicleParams, chart, keys: list[str], values: np.ndarray,
                std: np.ndarray, log_names: str):
    """The parameter set and chart with the estimates, each source naming the logs."""
    from dataclasses import replace

    updated = params
    for key, value, sigma in zip(keys, values, std, strict=True):
        if key in CHART_KEYS:
            continue
        updated = updated.replace(
            source=f"identified from {log_names} (output error; ±{1.96 * sigma:.3g} at 95%)",
            **{key: float(value)})
    chart_changes = {k: float(v) for k, v in zip(keys, values, strict=True) if k in CHART_KEYS}
    fitted_chart = chart
    if chart_changes:
        fitted_chart = replace(chart, name=f"{chart.name}-identified",
                               source=f"{chart.source}; {', '.join(chart_changes)} identified "
                                      f"from {log_names}", **chart_changes)
    return updated, fitted_chart


def predicted_precision(log: FlightLog, params: VehicleParams, chart, keys: list[str],
                        sigma_position_m: float = 0.005, sigma_angle_deg: float = 0.5,
                        segment_s: float = 30.0) -> np.ndarray:
    """The 95% half-widths the output error would give for ``keys`` from a noise-free
    ``log`` of the base model with this noise (the Cramér–Rao bound of the design): how
    well a plan excites each coefficient, before anyone runs it."""
    data = _prepare([log], segment_s, 1.5)
    data.noise = np.array([sigma_position_m] * 3 + [math.radians(sigma_angle_deg)] * 3)
    if log.velocities is not None:  # the plan's own states: exact initial states
        data.smoothed = np.column_stack([log.pose, log.velocities])
    p0 = sixdof.pack_params(params, chart)
    base = np.array([base_value(k, params, chart) for k in keys])
    scales = np.array([abs(b) if b != 0 else _FALLBACK_SCALE.get(k, 1.0)
                       for k, b in zip(keys, base, strict=True)])
    replayer = _Replayer(data, keys, scales, p0, params)
    jac = replayer.jacobian(base / scales)
    n_fitted = len(keys) + sixdof.N_STATE * replayer.n_segments
    cov = _covariance(jac, np.full(jac.shape[0], math.sqrt((jac.shape[0] - n_fitted)
                                                          / jac.shape[0])), n_fitted)
    return 1.96 * np.sqrt(np.maximum(np.diag(cov), 0.0)) * scales
