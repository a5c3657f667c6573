"""Flight logs for system identification: reading them and estimating velocities by smoothing.

One reader takes every log squidctl writes and a plain CSV for tank or free-run data, all with
the column names and units of a ``sim run --out`` file (``sim.runs.scenario.CSV_COLUMNS``):

* ``squidctl sim run --out`` / ``sim maneuver --out`` files (also ``--target`` runs on the
  board or its emulator: the commands that were sent and the telemetered states);
* teleop records (``squidctl teleop --record``, ``sim.operator.realtime.Recorder``);
* a plain CSV, one header line, comma separated::

      time_s, X_m, Y_m, Z_m, phi_deg, theta_deg, psi_deg,            required
      right_freq_hz, right_amplitude_deg, right_center_deg,          required (fin commands)
      left_freq_hz, left_amplitude_deg, left_center_deg,
      caudal_deg, bg_m,                                              optional (0°, the set's BG)
      u_m_s, v_m_s, w_m_s, p_deg_s, q_deg_s, r_deg_s                 optional (all six or none)

  Positions in the earth frame (z up, m), Euler angles in degrees (ZYX as Eqs. 4.1-4.6), body
  velocities in m/s and deg/s.  Other columns (armed, key, fin forces, segment) are ignored.

Rows must be equally spaced in time.  A row's commands are the ones held over the interval
that *ends* at that row (what the simulator and the teleop recorder log: the state after a
step beside the command of that step).

Velocities are not taken from finite differences of noisy positions: :func:`smooth_log` fits
local cubics (Savitzky–Golay, ``scipy.signal.savgol_filter``) to the positions and angles and
differentiates the fit, then turns the rates into body velocities with Eqs. 4.1-4.6 (ν = Rᵀ ṗ,
ω = T⁻¹ η̇) and smooths those once more for the body accelerations.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sim.core.commands import COMMAND_COLUMNS as _ALL_COMMAND_COLUMNS
from sim.core.commands import FIN_COMMAND_COLUMNS
from sim.core.errors import InputError, SquidWarning
from sim.core.resultfile import read_text, require_complete
from sim.model import sixdof

POSE_COLUMNS = ("X_m", "Y_m", "Z_m", "phi_deg", "theta_deg", "psi_deg")
VELOCITY_COLUMNS = ("u_m_s", "v_m_s", "w_m_s", "p_deg_s", "q_deg_s", "r_deg_s")
# a flight log must carry the side fins' commands; the caudal angle and BG may be missing
COMMAND_COLUMNS = FIN_COMMAND_COLUMNS
OPTIONAL_COMMAND_COLUMNS = _ALL_COMMAND_COLUMNS[len(FIN_COMMAND_COLUMNS):]


@dataclass
class FlightLog:
    """One log in SI units (angles in rad, unwrapped); commands in the kernels' layout."""

    name: str
    time_s: np.ndarray  # (n,)
    pose: np.ndarray  # (n, 6) X, Y, Z [m], φ, θ, ψ [rad]
    commands: np.ndarray  # (n, 8) sim.model.sixdof command layout; row k held over (t[k-1], t[k]]
    velocities: np.ndarray | None = None  # (n, 6) u, v, w [m/s], p, q, r [rad/s] if logged

    @property
    def sample_s(self) -> float:
        return float(self.time_s[1] - self.time_s[0])

    @property
    def duration_s(self) -> float:
        return float(self.time_s[-1] - self.time_s[0])


def read_flight_log(path: str | Path, default_bg_m: float) -> FlightLog:
    """Read a log (see the module docstring); errors are one line naming the file."""
    import io

    path = Path(path)
    text = read_text(path, "log file")
    header = [name.strip() for name in text.split("\n", 1)[0].strip().split(",")]
    if "segment" in header or "session_time_s" in header:
        # a run or a teleop log that squidctl wrote: refused if the run did not finish
        text = require_complete(path, text, "log")
    missing = [c for c in ("time_s", *POSE_COLUMNS, *COMMAND_COLUMNS) if c not in header]
    if missing:
        raise InputError(f"{path}: not a flight log (no column {missing[0]!r}; see "
                         "docs/identify.md for the columns)")
    has_velocity = all(c in header for c in VELOCITY_COLUMNS)
    # a teleop log steps at the session's fixed rate (session_time_s); its time_s is the
    # vehicle's clock, which on a board's own clock jitters by the link's delivery
    clock = "session_time_s" if "session_time_s" in header else "time_s"
    wanted = [clock, *POSE_COLUMNS, *COMMAND_COLUMNS,
              *[c for c in OPTIONAL_COMMAND_COLUMNS if c in header],
              *(VELOCITY_COLUMNS if has_velocity else ())]
    index = {name: header.index(name) for name in wanted}
    def cell(text: str) -> float:  # an empty cell: a value the vehicle did not know
        return float(text) if text.strip() else np.nan

    try:
        data = np.loadtxt(io.StringIO(text), delimiter=",", skiprows=1, ndmin=2,
                          usecols=[index[c] for c in wanted],
                          converters={index[c]: cell for c in wanted})
    except ValueError as exc:
        raise InputError(f"{path}: malformed log ({exc})") from None
    columns = {name: data[:, k] for k, name in enumerate(wanted)}
    n = data.shape[0]
    if n < 20:
        raise InputError(f"{path}: {n} rows is too short a log to identify anything from")
    time_s = columns[clock]
    required = [c for c in wanted if c != "bg_m"]
    unknown = [c for c in required if c in POSE_COLUMNS + VELOCITY_COLUMNS
               and np.all(np.isnan(columns[c]))]
    if unknown:
        raise InputError(
            f"{path}: {unknown[0]} is unknown in every row (empty: the vehicle did not measure "
            "it, as a board without that sensor); identification needs the pose measured -- fly "
            "the plan against `board emulate` or with the sensors that measure it")
    bad = [c for c in required if not np.all(np.isfinite(columns[c]))]
    if bad:
        raise InputError(f"{path}: column {bad[0]!r} has a missing or non-finite value")
    sigma = [c for c in POSE_COLUMNS if f"sigma_{c}" in header]
    if sigma:
        sig = np.loadtxt(io.StringIO(text), delimiter=",", skiprows=1, ndmin=2,
                         usecols=[header.index(f"sigma_{c}") for c in sigma],
                         converters={header.index(f"sigma_{c}"): cell for c in sigma})
        if np.nanmax(sig) > 0:
            import warnings


            worst = sigma[int(np.nanargmax(np.nanmax(sig, axis=0)))]
            warnings.warn(SquidWarning(
                f"{path}: the pose is an estimate, not a measurement (sigma up to "
                f"{np.nanmax(sig):.3g} in {worst}): what the estimator took from the model "
                "comes back out of the fit"), stacklevel=2)
    steps = np.diff(time_s)
    h = float(np.median(steps))
    if not h > 0 or np.any(np.abs(steps - h) > 1e-6 + 1e-4 * h):
        raise InputError(f"{path}: rows are not equally spaced in time (resample the log to "
                         "a fixed rate first)")
    pose = np.column_stack([columns[c] for c in POSE_COLUMNS])
    pose[:, 3:] = np.unwrap(np.radians(pose[:, 3:]), axis=0)
    commands = np.zeros((n, sixdof.N_COMMAND))
    commands[:, sixdof.C_NR] = columns["right_freq_hz"]
    commands[:, sixdof.C_AMP_R] = np.radians(columns["right_amplitude_deg"])
    commands[:, sixdof.C_CEN_R] = np.radians(columns["right_center_deg"])
    commands[:, sixdof.C_NL] = columns["left_freq_hz"]
    commands[:, sixdof.C_AMP_L] = np.radians(columns["left_amplitude_deg"])
    commands[:, sixdof.C_CEN_L] = np.radians(columns["left_center_deg"])
    if "caudal_deg" in columns:
        commands[:, sixdof.C_CAUDAL] = np.radians(columns["caudal_deg"])
    bg = columns.get("bg_m", np.full(n, np.nan))
    commands[:, sixdof.C_BG] = np.where(np.isnan(bg), default_bg_m, bg)  # NaN: the set's BG
    velocities = None
    if has_velocity:
        velocities = np.column_stack([columns[c] for c in VELOCITY_COLUMNS])
        velocities[:, 3:] = np.radians(velocities[:, 3:])
    return FlightLog(str(path), time_s - time_s[0], pose, commands, velocities)


@dataclass
class SmoothedLog:
    """A log's smoothed states (12, sim.model.sixdof order) and body accelerations (6)."""

    states: np.ndarray  # (n, 12)
    accelerations: np.ndarray  # (n, 6) du/dt ... dr/dt
    window: int  # Savitzky–Golay window in samples
    noise: np.ndarray  # (6,) estimated σ of the pose channels (m, rad)


def smoothing_window(sample_s: float, window_s: float, n: int) -> int:
    window = max(5, int(round(window_s / sample_s)) | 1)  # odd, ≥ 5 samples
    if window > n:
        raise InputError(f"the log ({n} rows) is shorter than the smoothing window "
                         f"({window} rows)")
    return window


def body_rates(pose: np.ndarray, pose_rates: np.ndarray) -> np.ndarray:
    """Body velocities (u, v, w, p, q, r) from earth-frame rates: ν = Rᵀ ṗ (Eqs. 4.1-4.3) and
    ω = T⁻¹ η̇ (Eqs. 4.4-4.6), row by row."""
    phi, theta, psi = pose[:, 3], pose[:, 4], pose[:, 5]
    cph, sph, cth, sth, cps, sps = (np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta),
                                    np.cos(psi), np.sin(psi))
    rotation = np.empty((len(phi), 3, 3))
    rotation[:, 0] = np.column_stack([cth * cps, sph * sth * cps - cph * sps,
                                      cph * sth * cps + sph * sps])
    rotation[:, 1] = np.column_stack([cth * sps, sph * sth * sps + cph * cps,
                                      cph * sth * sps - sph * cps])
    rotation[:, 2] = np.column_stack([-sth, sph * cth, cph * cth])
    nu = np.einsum("nji,nj->ni", rotation, pose_rates[:, :3])
    dphi, dtheta, dpsi = pose_rates[:, 3], pose_rates[:, 4], pose_rates[:, 5]
    # inverse of Eqs. 4.4-4.6: p = φ̇ − ψ̇ sin θ, q = θ̇ cos φ + ψ̇ cos θ sin φ,
    # r = −θ̇ sin φ + ψ̇ cos θ cos φ
    omega = np.column_stack([dphi - dpsi * sth, dtheta * cph + dpsi * cth * sph,
                             -dtheta * sph + dpsi * cth * cph])
    return np.column_stack([nu, omega])


def smooth_log(log: FlightLog, window_s: float = 1.5, polyorder: int = 3) -> SmoothedLog:
    """Smoothed pose, body velocities (logged ones if the log has them) and accelerations."""
    from scipy.signal import savgol_filter

    h = log.sample_s
    window = smoothing_window(h, window_s, len(log.time_s))
    pose = savgol_filter(log.pose, window, polyorder, axis=0)
    if log.velocities is not None:
        velocities = savgol_filter(log.velocities, window, polyorder, axis=0)
    else:
        rates = savgol_filter(log.pose, window, polyorder, deriv=1, delta=h, axis=0)
        velocities = body_rates(pose, rates)
    accelerations = savgol_filter(velocities, window, polyorder, deriv=1, delta=h, axis=0)
    # the fit's residual spread, corrected for the degrees of freedom the local fit uses
    residual = log.pose - pose
    noise = residual.std(axis=0) * math.sqrt(window / max(1, window - polyorder - 1))
    return SmoothedLog(np.column_stack([pose, velocities]), accelerations, window, noise)
