"""State estimation from what the robot measures: the controller's view of Model-4.

A real board measures at most attitude and rates (BNO055), pressure (MS5837) and, where fitted,
body velocity (a DVL) and a position fix (a USBL or the tank's tracker); it never hands over the
model's state.  :class:`StateEstimator` rebuilds the 12-state (Eqs. 4.1-4.12, ``sim.core.states``)
from those measurements with an unscented Kalman filter (filterpy's
``UnscentedKalmanFilter``, Merwe's scaled sigma points):

* **process model**: the 6-DOF model itself (``sim.model.sixdof``, Eqs. 4.1-4.26, RK4) driven by the
  commanded fins -- the parameter set in use, an identified one where the user has it -- so
  surge speed and position are *model-aided* between (or without) velocity and position
  measurements; the model's error is the process noise (:class:`ProcessNoise`);
* **measurements**: attitude φ, θ, ψ and rates p, q, r; depth from pressure,
  z = −(p − p_surface)/(ρ g) with the surface pressure averaged while the vehicle is disarmed
  at the surface (:class:`SurfacePressure`) and ρ the parameter set's water density; body
  velocity u, v, w (DVL); earth position x, y (a fix, applied late by its latency with the
  covariance widened by what the vehicle moved meanwhile).

Every component of an :class:`Estimate` carries its σ (the filter's covariance) and a quality:
MEASURED (a fresh sensor measures it directly), ESTIMATED (the filter has it, model-aided,
with its σ) or UNKNOWN (nothing supports it: never shown or used as a value).  Which sources
are fresh is part of the estimate, so a mode can ask for what it needs (``sim.control.modes``).

An in-process model or a lockstep emulator sends the true state: :meth:`Estimate.truth`.
"""

from __future__ import annotations

import enum
import math
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from sim.core.commands import FinCommand
from sim.core.states import (
    IP,
    IPHI,
    IPSI,
    IQ,
    IR,
    ITHETA,
    IU,
    IV,
    IW,
    IX,
    IY,
    IZ,
    N_STATE,
    STATE_NAMES,
)
from sim.model import sixdof
from sim.model.params import VehicleParams, load_preset

GRAVITY_M_S2 = 9.80665

# A source whose last measurement is older than this is stale: the components it supports
# are no longer MEASURED, and a mode that needs it drops out (sim.control.modes).  Three periods of the
# slowest default rate (IMU 100 Hz, pressure 20 Hz, DVL 5 Hz, a fix 1 Hz) plus the link's jitter.
SOURCE_STALE_S = {"attitude": 0.3, "depth": 0.4, "dvl": 1.0, "position": 3.5}
SOURCES = tuple(SOURCE_STALE_S)


class Quality(enum.IntEnum):
    UNKNOWN = 0
    ESTIMATED = 1
    MEASURED = 2


@dataclass(frozen=True)
class Estimate:
    """The vehicle's state as the controller knows it at ``time_s`` (board time).

    ``mean``/``sigma``: 12 values, :data:`sim.core.states.STATE_NAMES` order, SI; ``quality``: one
    :class:`Quality` per component; ``ages_s``: seconds since each source's last measurement
    (None: never, or not fitted)."""

    time_s: float
    mean: np.ndarray
    sigma: np.ndarray
    quality: tuple[Quality, ...]
    ages_s: dict[str, float | None] = field(default_factory=dict)

    @classmethod
    def truth(cls, state, time_s: float) -> Estimate:
        """The model's own state (the in-process simulator, a lockstep emulator)."""
        return cls(float(time_s), np.array(state, dtype=float), np.zeros(N_STATE),
                   (Quality.MEASURED,) * N_STATE, {s: 0.0 for s in SOURCES})

    @classmethod
    def unknown(cls, time_s: float = 0.0) -> Estimate:
        """Nothing measured: a board without sensors, or before its first measurement."""
        return cls(float(time_s), np.zeros(N_STATE), np.full(N_STATE, math.inf),
                   (Quality.UNKNOWN,) * N_STATE, {s: None for s in SOURCES})

    def valid(self, name_or_index) -> bool:
        index = name_or_index if isinstance(name_or_index, int) else STATE_NAMES.index(name_or_index)
        return self.quality[index] != Quality.UNKNOWN

    def fresh(self, source: str) -> bool:
        age = self.ages_s.get(source)
        return age is not None and age <= SOURCE_STALE_S[source]

    def sigma_of(self, name: str) -> float:
        return float(self.sigma[STATE_NAMES.index(name)])

    @property
    def all_known(self) -> bool:
        return all(q != Quality.UNKNOWN for q in self.quality)

    def depth_rate_m_s(self) -> float | None:
        """d(depth)/dt, + down: the earth-frame vertical velocity (Eq. 4.3's third row)."""
        if not (self.valid(IW) and self.valid(IPHI)):
            return None
        _, _, _, phi, theta, _, u, v, w = self.mean[:9]
        return -float(-u * math.sin(theta) + v * math.sin(phi) * math.cos(theta)
                      + w * math.cos(phi) * math.cos(theta))

    def state_or_nan(self) -> np.ndarray:
        """The mean with NaN where a component is unknown (what a log writes as empty)."""
        out = np.array(self.mean, dtype=float)
        for i, q in enumerate(self.quality):
            if q == Quality.UNKNOWN:
                out[i] = math.nan
        return out


@dataclass(frozen=True)
class MeasurementNoise:
    """σ of each measurement as the filter assumes it (the sensors' datasheet values;
    ``protocols/board/sensors/simulated.toml`` gives the same numbers to the simulated board)."""

    attitude_rad: float = math.radians(0.3)   # BNO055 fused roll/pitch (with its 1/16° steps)
    heading_rad: float = math.radians(0.5)    # BNO055 fused heading, short term
    rate_rad_s: float = math.radians(0.2)     # BNO055 gyro, 0.014 °/s/√Hz over ~47 Hz + steps
    pressure_mbar: float = 0.3                # MS5837-30BA at OSR 8192: 0.2 mbar rms + 0.1 steps
    dvl_m_s: float = 0.005
    position_m: float = 0.05


@dataclass(frozen=True)
class ProcessNoise:
    """White acceleration noise (spectral density, per second) the model's error is taken as:
    a drag, lift or added mass 30 % off moves the acceleration by about this much at cruise."""

    velocity_m2_s3: float = 4e-4
    rate_rad2_s3: float = 2e-3
    position_m2_s: float = 2e-4  # the track: a heading bias of 2° drifts it ~1 cm/s at cruise
    angle_rad2_s: float = 1e-6


class SurfacePressure:
    """The pressure at the surface: the mean of the readings taken while the vehicle was
    disarmed (the board boots at the surface), the last ``window`` of them; None before."""

    def __init__(self, window: int = 40):
        self.window = window
        self._samples: list[float] = []
        self.value_mbar: float | None = None

    def add(self, pressure_mbar: float, disarmed: bool) -> None:
        if disarmed:
            self._samples.append(float(pressure_mbar))
            del self._samples[:-self.window]
            self.value_mbar = float(np.mean(self._samples))

    def depth_m(self, pressure_mbar: float, density_kg_m3: float) -> float | None:
        if self.value_mbar is None:
            return None
        return (pressure_mbar - self.value_mbar) * 100.0 / (density_kg_m3 * GRAVITY_M_S2)


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _robust_sqrt(a: np.ndarray) -> np.ndarray:
    """The sigma points' matrix square root (upper Cholesky factor, as filterpy expects);
    where round-off has left the covariance a hair from positive definite (states known to
    1e-8 beside others known to 1, a turn's fast heading updates), the nearest positive
    definite matrix's factor instead of an exception in the operator's loop."""
    from scipy.linalg import cholesky

    try:
        return cholesky(a)
    except np.linalg.LinAlgError:
        sym = 0.5 * (a + a.T)
        values, vectors = np.linalg.eigh(sym)
        floor = 1e-12 * max(float(values.max()), 1e-12)
        fixed = (vectors * np.clip(values, floor, None)) @ vectors.T
        return cholesky(0.5 * (fixed + fixed.T) + floor * np.eye(len(a)))


class StateEstimator:
    """The model-aided UKF (see the module docstring).  Thread-safe: a board client's reader
    thread feeds measurements, the operator's loop reads :meth:`estimate`.

    Times are the board's clock in seconds (its frames' ``time_boot_ms``)."""

    def __init__(self, params: VehicleParams | None = None, chart="ch4",
                 noise: MeasurementNoise | None = None, process: ProcessNoise | None = None,
                 max_step_s: float = 0.02):
        from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

        self.params = load_preset() if params is None else params
        self.p = sixdof.pack_params(self.params, chart)
        self.p[sixdof.P_CURRENT_ON:] = 0.0  # the controller cannot know the water's velocity
        self.density = float(self.params.density_kg_m3)
        self.noise = noise or MeasurementNoise()
        self.process = process or ProcessNoise()
        self.max_step_s = float(max_step_s)
        self.surface = SurfacePressure()
        self._lock = threading.Lock()
        self._prep = np.empty(sixdof.N_PREPARED)
        self._out = np.empty(N_STATE)
        self._scratch = np.empty((5, N_STATE))
        # plain subtraction for the points themselves: filterpy builds them as
        # subtract(x, -U), and a wrapping subtract would fold a multi-turn heading back to
        # ±π while the mean stays unwrapped (the covariance then explodes after half a turn)
        self._points = MerweScaledSigmaPoints(N_STATE, alpha=0.3, beta=2.0, kappa=0.0,
                                              sqrt_method=_robust_sqrt)
        self._ukf_cls = UnscentedKalmanFilter
        self.steps = 0
        self.step_time_s = 0.0
        self.reset()

    # --- set-up ---------------------------------------------------------------------------
    def reset(self, time_s: float = 0.0) -> None:
        """At rest at the origin, attitude not yet measured (a board's boot)."""
        with self._lock:
            ukf = self._ukf_cls(N_STATE, 3, self.max_step_s, self._hx_attitude, self._fx,
                                self._points, residual_x=self._residual_x)
            ukf.x = np.zeros(N_STATE)
            ukf.P = np.diag([1e-6, 1e-6, 1e-2, 0.1, 0.1, 1.0, 1e-4, 1e-4, 1e-4, 1e-3, 1e-3, 1e-3])
            self.ukf = ukf
            self.t: float | None = None
            self.command = sixdof.pack_command(FinCommand(), self.params)
            self._last: dict[str, float | None] = {s: None for s in SOURCES}
            self._initialised = False

    def set_command(self, command: FinCommand | None, time_s: float | None = None) -> None:
        """What the fins do from ``time_s`` on (None: flat; a disarmed board's fins)."""
        with self._lock:
            if time_s is not None:
                self._predict_to(time_s)
            self.command = sixdof.pack_command(command or FinCommand(), self.params)

    # --- the filter's functions -------------------------------------------------------------
    @staticmethod
    def _residual_x(a, b):
        d = np.subtract(a, b)
        d[IPSI] = _wrap(d[IPSI])
        d[IPHI] = _wrap(d[IPHI])
        return d

    def _fx(self, x, dt):
        sixdof.rk4_step_prepared(np.asarray(x, dtype=float), self._prep, self.p, dt, self._out,
                                 self._scratch)
        return self._out.copy()

    @staticmethod
    def _hx_attitude(x):
        return np.array([x[IPHI], x[ITHETA], x[IPSI], x[IP], x[IQ], x[IR]])

    @staticmethod
    def _hx_depth(x):
        return np.array([x[IZ]])

    @staticmethod
    def _hx_velocity(x):
        return np.array([x[IU], x[IV], x[IW]])

    @staticmethod
    def _hx_position(x):
        return np.array([x[IX], x[IY]])

    @staticmethod
    def _residual_attitude(a, b):
        d = np.subtract(a, b)
        d[0] = _wrap(d[0])
        d[2] = _wrap(d[2])
        return d

    def _q(self, dt: float) -> np.ndarray:
        pn = self.process
        q = np.empty(N_STATE)
        q[0:3] = pn.position_m2_s
        q[3:6] = pn.angle_rad2_s
        q[6:9] = pn.velocity_m2_s3
        q[9:12] = pn.rate_rad2_s3
        return np.diag(q * dt)

    def _predict_to(self, time_s: float) -> None:
        if self.t is None:
            self.t = float(time_s)
            return
        remaining = float(time_s) - self.t
        if remaining <= 0.0:
            return
        started = time.perf_counter()
        sixdof.prepare_command(self.command, self.p, self._prep)
        while remaining > 1e-9:
            h = min(self.max_step_s, remaining)
            self.ukf.Q = self._q(h)
            self.ukf.predict(dt=h)
            remaining -= h
            self.steps += 1
        self.step_time_s += time.perf_counter() - started
        self.t = float(time_s)

    def _update(self, z, hx, r_diag, residual=None) -> None:
        ukf = self.ukf
        saved = ukf._dim_z, ukf.residual_z
        ukf._dim_z = len(z)
        if residual is not None:
            ukf.residual_z = residual
        try:
            # the sigma points of the last predict are those of the prior: a second update at
            # the same time (two sensors in one step) must start from the updated state
            ukf.sigmas_f = ukf.points_fn.sigma_points(ukf.x, ukf.P)
            ukf.update(np.asarray(z, dtype=float), R=np.diag(r_diag), hx=hx)
        finally:
            ukf._dim_z, ukf.residual_z = saved
        ukf.P = 0.5 * (ukf.P + ukf.P.T)

    # --- measurements -----------------------------------------------------------------------
    def attitude(self, time_s: float, phi: float, theta: float, psi: float, p: float, q: float,
                 r: float) -> None:
        """BNO055: fused Euler angles (the simulator's frame, ``protocols.wire.frames.ned_to_sim``)
        and gyro rates."""
        n = self.noise
        with self._lock:
            if not self._initialised:
                # the first attitude: taken as it is (the filter starts level otherwise)
                x = self.ukf.x.copy()
                x[IPHI], x[ITHETA], x[IPSI], x[IP], x[IQ], x[IR] = phi, theta, psi, p, q, r
                self.ukf.x = x
                P = self.ukf.P.copy()
                for i, s in ((IPHI, n.attitude_rad), (ITHETA, n.attitude_rad), (IPSI, n.heading_rad),
                             (IP, n.rate_rad_s), (IQ, n.rate_rad_s), (IR, n.rate_rad_s)):
                    P[i, :] = P[:, i] = 0.0
                    P[i, i] = s * s
                self.ukf.P = P
                self._initialised = True
                self.t = float(time_s) if self.t is None else max(self.t, float(time_s))
            else:
                self._predict_to(time_s)
                psi_near = self.ukf.x[IPSI] + _wrap(psi - self.ukf.x[IPSI])  # multi-turn
                self._update([phi, theta, psi_near, p, q, r], self._hx_attitude,
                             [n.attitude_rad ** 2, n.attitude_rad ** 2, n.heading_rad ** 2,
                              n.rate_rad_s ** 2, n.rate_rad_s ** 2, n.rate_rad_s ** 2],
                             self._residual_attitude)
            self._last["attitude"] = float(time_s)

    def pressure(self, time_s: float, pressure_mbar: float, disarmed: bool) -> None:
        """MS5837: absolute pressure.  While disarmed it also calibrates the surface."""
        with self._lock:
            self.surface.add(pressure_mbar, disarmed)
            depth = self.surface.depth_m(pressure_mbar, self.density)
            if depth is None:
                return
            self._predict_to(time_s)
            sigma_z = self.noise.pressure_mbar * 100.0 / (self.density * GRAVITY_M_S2)
            self._update([-depth], self._hx_depth, [sigma_z ** 2])
            self._last["depth"] = float(time_s)

    def velocity(self, time_s: float, u: float, v: float, w: float) -> None:
        """DVL: body velocity over ground."""
        s = self.noise.dvl_m_s ** 2
        with self._lock:
            self._predict_to(time_s)
            self._update([u, v, w], self._hx_velocity, [s, s, s])
            self._last["dvl"] = float(time_s)

    def position(self, time_s: float, x: float, y: float, measured_at_s: float | None = None
                 ) -> None:
        """A position fix (earth frame), measured at ``measured_at_s`` (its latency): applied
        now, its σ widened by how far the vehicle may have moved since."""
        with self._lock:
            self._predict_to(time_s)
            lag = 0.0 if measured_at_s is None else max(0.0, float(time_s) - measured_at_s)
            speed = math.hypot(self.ukf.x[IU], self.ukf.x[IV])
            # shift the fix by what the estimate says the vehicle moved during the latency
            psi = self.ukf.x[IPSI]
            x += lag * (self.ukf.x[IU] * math.cos(psi) - self.ukf.x[IV] * math.sin(psi))
            y += lag * (self.ukf.x[IU] * math.sin(psi) + self.ukf.x[IV] * math.cos(psi))
            s = self.noise.position_m ** 2 + (0.2 * lag * speed) ** 2
            self._update([x, y], self._hx_position, [s, s])
            self._last["position"] = float(time_s)

    # --- output -----------------------------------------------------------------------------
    def estimate(self, now_s: float | None = None) -> Estimate:
        """The estimate at board time ``now_s`` (default: the last measurement's time),
        predicted forward from the last measurement where ``now_s`` is later."""
        with self._lock:
            if now_s is not None and self.t is not None and now_s > self.t:
                self._predict_to(now_s)
            now = self.t if self.t is not None else 0.0
            ages = {s: (None if t is None else max(0.0, now - t)) for s, t in self._last.items()}
            mean = self.ukf.x.copy()
            sigma = np.sqrt(np.clip(np.diag(self.ukf.P), 0.0, None))
        fresh = {s: ages[s] is not None and ages[s] <= SOURCE_STALE_S[s] for s in SOURCES}
        q = [Quality.UNKNOWN] * N_STATE
        if fresh["attitude"]:
            for i in (IPHI, ITHETA, IPSI, IP, IQ, IR):
                q[i] = Quality.MEASURED
            # the model, driven by the commanded fins, gives the velocities and the track
            for i in (IX, IY, IU, IV, IW):
                q[i] = Quality.ESTIMATED
        if fresh["depth"]:
            q[IZ] = Quality.MEASURED
        if fresh["dvl"]:
            for i in (IU, IV, IW):
                q[i] = Quality.MEASURED
        if fresh["position"]:
            q[IX] = q[IY] = Quality.ESTIMATED
        return Estimate(now, mean, sigma, tuple(q), ages)

    def cost_us_per_step(self) -> float | None:
        """Mean wall time of one filter prediction step (µs), measured as it runs."""
        return None if not self.steps else 1e6 * self.step_time_s / self.steps
