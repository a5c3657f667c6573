"""A board's sensors simulated at the sensor level: what the robot would measure of the
model's true state, and nothing else (``board emulate --sensors sim[:FILE]``, ``board serve
--sensors sim[:FILE]``).

Each sensor samples the true state on its own clock (the board's) and turns it into the frame
the real sensor's reading becomes on the wire (docs/protocol.md, "Sensor telemetry"):

* **MS5837-30BA** -> SCALED_PRESSURE: p = p_surface + ρ g depth / 100 (mbar), white noise of
  the datasheet's RMS resolution at OSR 8192, rounded to its 0.1 mbar output step, the water
  temperature;
* **BNO055** -> ATTITUDE at 100 Hz: fused roll, pitch, heading (NED/FRD, ``protocols.wire.frames``)
  with noise, 1/16° steps, a heading bias and a slow random-walk drift of the heading; gyro
  rates with noise;
* **DVL** (where enabled) -> ODOMETRY with ``child_frame_id`` MAV_FRAME_BODY_FRD: body velocity
  over ground, noise, random dropouts (no bottom lock: no frame);
* **position fix** (where enabled: a USBL or the tank's tracker) -> VISION_POSITION_ESTIMATE:
  x, y (NED) at 1 Hz with noise, stamped with the time it was measured and sent ``latency_s``
  later;
* the **failsafe inputs** ArduSub watches (``sim.operator.failsafe``): the battery (an INA219 on the
  servo supply) -> BATTERY_STATUS: voltage from the charge left and the load (the fins'
  current), current, mAh used, % left; the **leak detector** -> NAMED_VALUE_INT "LEAK" (1 wet,
  0 dry); the **enclosure** (the BNO055's die temperature, a barometer inside the hull) ->
  SCALED_PRESSURE2 (ArduSub's internal barometer), each at 2 / 2 / 1 Hz.

Defaults are in ``simulated.toml`` beside this file (each value with its source); a user's file
changes only what it names.  Faults for tests, at given board times: a sensor ``dropout``
(sends nothing), ``stuck`` (repeats its last reading), ``bias`` (adds a constant), and the
``link`` dropping (the board neither sends nor hears anything); a leak (``sensor = "leak"``,
``kind = "detected"``), a battery sag (``sensor = "battery"``, ``kind = "bias"``, volts), an
enclosure rising (``sensor = "enclosure"``, ``kind = "bias"``: ``bias`` mbar, ``bias_c`` °C),
the servo driver failing (``sensor = "servo"``, ``kind = "dropout"``: every servo write raises
OSError for the window, :class:`FaultyServos`, so the board takes the path a real driver's
failure takes: SQUID_FAULT_SERVO_DRIVER, disarmed; a dropout from board time 0 is a driver that
never took its first update, and ``board serve`` refuses to start on it) and the hull knocked
over (an IMU ``bias`` turns the heading by ``bias`` and the roll by ``bias_roll`` degrees, the
roll over ``ramp_s`` seconds with the gyro's roll rate to match, as the crash check sees it: a
step in the angle with no rate is no motion a body makes).  The board's own status gets the
battery voltage and the leak as last measured (:meth:`SimulatedSensors.failsafe_inputs`).
The true state goes only to a truth log (:class:`TruthLog`) for scoring, never to the controller.
"""

from __future__ import annotations

import math
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from protocols.wire import codec
from protocols.wire import messages as m
from protocols.wire.frames import sim_to_ned
from sim.core.commands import FinCommand, FinWave
from sim.core.errors import InputError
from sim.core.resultfile import StreamedFile, read_text, read_toml, require_complete
from sim.core.states import IX, IY, IZ, STATE_COLUMNS, VELOCITY
from sim.model.sixdof import Simulator
from sim.operator.failsafe import HEALTH_STALE_S

DEFAULTS_FILE = Path(__file__).with_name("simulated.toml")
HEALTH_SENSORS = ("battery", "leak", "enclosure")
SENSORS = ("depth", "imu", "dvl", "position") + HEALTH_SENSORS
FAULT_TARGETS = SENSORS + ("link", "servo")
FAULT_KINDS = ("dropout", "stuck", "bias", "detected")
GRAVITY_M_S2 = 9.80665
MSG_SCALED_PRESSURE = 29
MSG_VISION_POSITION_ESTIMATE = 102
MSG_ODOMETRY = 331
MSG_BATTERY_STATUS = 147
MSG_SCALED_PRESSURE2 = 137
MSG_NAMED_VALUE_INT = 252
LEAK_NAME = b"LEAK"
MAV_FRAME_LOCAL_FRD = 20
MAV_FRAME_BODY_FRD = 12
# the flags SQUID_BOARD_INFO carries for the sensors present (protocols/board/sensors/__init__.py: 4
# depth, 8 IMU); 16 DVL and 32 a position fix are this board's additions (docs/protocol.md)
SENSOR_FLAGS = {"depth": 4, "imu": 8, "dvl": 16, "position": 32}


@dataclass(frozen=True)
class Fault:
    sensor: str
    kind: str
    start_s: float
    duration_s: float
    bias: float = 0.0
    bias_c: float = 0.0   # enclosure: temperature offset (°C)
    bias_roll: float = 0.0  # imu: roll offset (deg)
    ramp_s: float = 0.0     # imu: the roll offset grows over this long (0: a step)

    def active(self, t: float) -> bool:
        return self.start_s <= t < self.start_s + self.duration_s


def _merge(base: dict, override: dict, where: str, path: str = "") -> dict:
    out = dict(base)
    for key, value in override.items():
        if key == "fault":
            continue
        if key not in base:
            raise InputError(f"{where}: unknown setting {path}{key} (known: "
                             f"{', '.join(k for k in base if k != 'fault')})")
        if isinstance(base[key], dict):
            if not isinstance(value, dict):
                raise InputError(f"{where}: {path}{key} must be a table")
            out[key] = _merge(base[key], value, where, f"{path}{key}.")
        else:
            if isinstance(base[key], bool) != isinstance(value, bool) or not isinstance(
                    value, int | float):
                raise InputError(f"{where}: {path}{key} must be "
                                 f"{'true or false' if isinstance(base[key], bool) else 'a number'}")
            if not isinstance(value, bool) and not math.isfinite(value):
                raise InputError(f"{where}: {path}{key} must be finite")
            out[key] = value
    return out


def _faults(raw, where: str) -> list[Fault]:
    if raw is None:
        return []
    if not isinstance(raw, list):
        raise InputError(f"{where}: [[fault]] must be an array of tables")
    faults = []
    for i, entry in enumerate(raw, start=1):
        if not isinstance(entry, dict):
            raise InputError(f"{where}: fault {i} must be a table")
        unknown = set(entry) - {"sensor", "kind", "start_s", "duration_s", "bias", "bias_c",
                                "bias_roll", "ramp_s"}
        if unknown:
            raise InputError(f"{where}: fault {i}: unknown key {sorted(unknown)[0]!r}")
        sensor, kind = entry.get("sensor"), entry.get("kind", "dropout")
        if sensor not in FAULT_TARGETS:
            raise InputError(f"{where}: fault {i}: sensor must be one of {', '.join(FAULT_TARGETS)}")
        allowed = ("dropout",) if sensor in ("link", "servo") else ("dropout", "detected") \
            if sensor == "leak" else ("dropout", "stuck", "bias")
        if kind not in allowed:
            raise InputError(f"{where}: fault {i}: kind must be one of {', '.join(allowed)}")
        try:
            start, duration = float(entry["start_s"]), float(entry["duration_s"])
            bias = float(entry.get("bias", 0.0))
            bias_c = float(entry.get("bias_c", 0.0))
            bias_roll = float(entry.get("bias_roll", 0.0))
            ramp = float(entry.get("ramp_s", 0.0))
        except (KeyError, TypeError, ValueError):
            raise InputError(f"{where}: fault {i} needs start_s and duration_s (seconds)") from None
        if not (math.isfinite(start) and start >= 0 and math.isfinite(duration) and duration > 0
                and math.isfinite(bias) and math.isfinite(bias_c) and math.isfinite(bias_roll)
                and math.isfinite(ramp) and ramp >= 0):
            raise InputError(f"{where}: fault {i}: start_s >= 0, duration_s > 0, ramp_s >= 0, "
                             "finite bias")
        faults.append(Fault(sensor, kind, start, duration, bias, bias_c, bias_roll, ramp))
    return faults


@dataclass(frozen=True)
class SensorConfig:
    """The sensors' settings (``simulated.toml``, then a user's file over it)."""

    settings: dict
    faults: tuple[Fault, ...] = ()
    source: str = str(DEFAULTS_FILE)

    @classmethod
    def load(cls, path: str | Path | None = None, **overrides) -> SensorConfig:
        """The defaults, then ``path``'s values, then ``overrides`` (``dvl={"enabled": True}``,
        ``fault=[...]``: what tests and benchmarks set without a file)."""
        with open(DEFAULTS_FILE, "rb") as f:
            base = tomllib.load(f)
        faults: list[Fault] = []
        where = "sensor settings"
        if path is not None:

            data = read_toml(path, "sensor settings file")
            base = _merge(base, data, str(path))
            faults += _faults(data.get("fault"), str(path))
            where = str(path)
        if overrides:
            base = _merge(base, overrides, "sensor settings")
            faults += _faults(overrides.get("fault"), "sensor settings")
        for name in SENSORS:
            rate = base[name]["rate_hz"]
            if not 0.1 <= rate <= 1000.0:
                raise InputError(f"{where}: {name}.rate_hz must be 0.1..1000 Hz, got {rate:g}")
        return cls(base, tuple(faults), where)

    def enabled(self, sensor: str) -> bool:
        return bool(self.settings[sensor]["enabled"])

    @property
    def flags(self) -> int:
        return sum(flag for name, flag in SENSOR_FLAGS.items() if self.enabled(name))


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _quantise(value: float, step: float) -> float:
    return round(value / step) * step if step > 0 else value


class SimulatedSensors:
    """The sensors of :class:`SensorConfig` over a true state: :meth:`sample` at every model
    step returns the frames due then (:class:`protocols.wire.messages.RawMessage` or message dataclasses), each stamped with the board time it was measured."""

    def __init__(self, config: SensorConfig | None = None):
        self.config = config or SensorConfig.load()
        s = self.config.settings
        self.rng = np.random.default_rng(int(s.get("seed", 1)))
        self._next = {name: 0.0 for name in SENSORS}
        self._last: dict[str, object] = {}
        self._pending: list[tuple[float, object]] = []  # (send at, frame): latency
        self._heading_walk = 0.0
        self._walk_t = 0.0
        self._consumed_mah = 0.0
        self._battery_t: float | None = None
        self.command = None  # the wave the board applies now (the battery's load)
        self.sent = {name: 0 for name in SENSORS}
        # the failsafe inputs as last measured, for the board's status: name -> (t, value)
        self._inputs: dict[str, tuple[float, object]] = {}

    @property
    def flags(self) -> int:
        return self.config.flags

    def reset(self) -> None:
        self._next = {name: 0.0 for name in SENSORS}
        self._last.clear()
        self._pending.clear()
        self._inputs.clear()
        self._battery_t = None  # a reboot does not recharge the battery: _consumed_mah stays

    def link_down(self, t: float) -> bool:
        return any(f.sensor == "link" and f.active(t) for f in self.config.faults)

    def servo_down(self, t: float) -> bool:
        """Whether a servo dropout is active at board time ``t`` (the driver takes no write)."""
        return any(f.sensor == "servo" and f.active(t) for f in self.config.faults)

    @property
    def has_servo_faults(self) -> bool:
        return any(f.sensor == "servo" for f in self.config.faults)

    def failsafe_inputs(self, t: float) -> dict:
        """For the board's own status at board time ``t`` (``BoardCore.failsafe_inputs``):
        the battery voltage and the leak as last measured -- None once the last reading is
        older than ``sim.operator.failsafe.HEALTH_STALE_S`` (a dropout), the limit the client holds
        the same reports to; a key only for a sensor that is enabled."""

        out = {}
        for name, key in (("battery", "voltage_v"), ("leak", "leak")):
            if self.config.enabled(name):
                entry = self._inputs.get(name)
                out[key] = entry[1] if entry is not None and 0.0 <= t - entry[0] <= HEALTH_STALE_S \
                    else None
        return out

    def _fault(self, sensor: str, t: float) -> Fault | None:
        for f in self.config.faults:
            if f.sensor == sensor and f.active(t):
                return f
        return None

    def sample(self, t: float, state, command=None) -> list:
        """The frames measured at board time ``t`` (s) of the true 12-state ``state``, plus
        any delayed frame whose time to be sent has come.  ``command``: the FinCommand the
        board applies now (what the battery supplies; None: flat fins)."""
        self.command = command
        if self.config.enabled("battery"):
            self._discharge(t)
        out = []
        for name in SENSORS:
            if not self.config.enabled(name) or t + 1e-9 < self._next[name]:
                continue
            period = 1.0 / self.config.settings[name]["rate_hz"]
            # keep the rhythm, never burst after a pause
            self._next[name] = max(self._next[name] + period, t + 0.5 * period)
            fault = self._fault(name, t)
            if name == "leak":  # a leak is what the detector says, not a bias on a reading
                fault = None if fault is not None and fault.kind == "detected" else fault
            if fault is not None and fault.kind == "dropout":
                continue
            if fault is not None and fault.kind == "stuck" and name in self._last:
                frame = self._restamp(self._last[name], t)
            else:
                frame = getattr(self, "_" + name)(t, state, fault if fault and
                                                  fault.kind == "bias" else None)
                if frame is None:
                    continue
                self._last[name] = frame
            if name == "battery":
                self._inputs[name] = (t, frame.fields["voltages"][0] / 1000.0)
            elif name == "leak":
                self._inputs[name] = (t, bool(frame.fields["value"]))
            if name == "position":
                self._pending.append((t + self.config.settings["position"]["latency_s"], frame))
            else:
                out.append(frame)
                self.sent[name] += 1
        while self._pending and self._pending[0][0] <= t + 1e-9:
            out.append(self._pending.pop(0)[1])
            self.sent["position"] += 1
        return out

    @staticmethod
    def _restamp(frame, t: float):
        """A stuck sensor: the same reading again, stamped now (that is what a stuck chip's
        driver delivers)."""
        from dataclasses import replace

        ms = int(round(t * 1000.0)) & 0xFFFFFFFF
        if isinstance(frame, m.Attitude):
            return replace(frame, time_boot_ms=ms)
        fields = dict(frame.fields)
        for key in ("time_boot_ms",):
            if key in fields:
                fields[key] = ms
        for key in ("time_usec", "usec"):
            if key in fields:
                fields[key] = int(round(t * 1e6))
        return codec.raw(frame.msg_id, fields)

    # --- the sensors ------------------------------------------------------------------------
    def _depth(self, t: float, state, fault: Fault | None):
        bias = fault.bias if fault is not None else 0.0
        c = self.config.settings["depth"]
        depth = -float(state[IZ])
        pressure = (c["surface_mbar"] + c["density_kg_m3"] * GRAVITY_M_S2 * depth / 100.0
                    + self.rng.normal(0.0, c["noise_mbar"]) + bias)
        pressure = _quantise(pressure, c["resolution_mbar"])
        temperature = c["water_temperature_c"] + self.rng.normal(0.0, c["temperature_noise_c"])
        return codec.raw(MSG_SCALED_PRESSURE, {
            "time_boot_ms": int(round(t * 1000.0)) & 0xFFFFFFFF, "press_abs": pressure,
            "press_diff": pressure - c["surface_mbar"],
            "temperature": int(round(temperature * 100)), "temperature_press_diff": 0})

    def _imu(self, t: float, state, fault: Fault | None):
        bias = fault.bias if fault is not None else 0.0
        bias_roll = roll_rate = 0.0
        if fault is not None and fault.bias_roll:
            grown = 1.0 if fault.ramp_s <= 0 else min(1.0, (t - fault.start_s) / fault.ramp_s)
            bias_roll = math.radians(fault.bias_roll) * grown
            if grown < 1.0:
                roll_rate = math.radians(fault.bias_roll) / fault.ramp_s

        c = self.config.settings["imu"]
        dt_min = max(t - self._walk_t, 0.0) / 60.0
        self._walk_t = t
        self._heading_walk += self.rng.normal(0.0, c["heading_drift_deg_per_sqrt_min"]
                                              * math.sqrt(dt_min))
        (roll, pitch, yaw, rs, ps, ys), _ = sim_to_ned(state)
        noise = math.radians(c["attitude_noise_deg"])
        step = math.radians(c["resolution_deg"])
        gyro, gstep = math.radians(c["gyro_noise_deg_s"]), math.radians(c["gyro_resolution_deg_s"])
        heading_error = math.radians(c["heading_bias_deg"] + self._heading_walk + bias)
        roll = _quantise(roll + bias_roll + self.rng.normal(0.0, noise), step)
        pitch = _quantise(pitch + self.rng.normal(0.0, noise), step)
        yaw = _wrap(_quantise(yaw + heading_error + self.rng.normal(0.0, noise), step))
        rs += roll_rate  # level enough for the body's roll rate to be the angle's
        rs, ps, ys = (_quantise(v + self.rng.normal(0.0, gyro), gstep) for v in (rs, ps, ys))
        return m.Attitude(int(round(t * 1000.0)) & 0xFFFFFFFF, roll, pitch, yaw, rs, ps, ys)

    def _dvl(self, t: float, state, fault: Fault | None):
        bias = fault.bias if fault is not None else 0.0
        c = self.config.settings["dvl"]
        if self.rng.random() < c["dropout_probability"]:
            return None
        u, v, w = (float(x) + self.rng.normal(0.0, c["noise_m_s"]) + bias for x in state[VELOCITY])
        var = c["noise_m_s"] ** 2
        cov = [math.nan] * 21
        cov[0], cov[6], cov[11] = var, var, var  # upper triangle, row-major: (0,0) (1,1) (2,2)
        # FRD body: x forward, y right, z down (the simulator's y and z flip)
        return codec.raw(MSG_ODOMETRY, {
            "time_usec": int(round(t * 1e6)), "x": math.nan, "y": math.nan, "z": math.nan,
            "q": [math.nan, 0.0, 0.0, 0.0], "vx": u, "vy": -v, "vz": -w,
            "rollspeed": math.nan, "pitchspeed": math.nan, "yawspeed": math.nan,
            "pose_covariance": [math.nan] + [0.0] * 20, "velocity_covariance": cov,
            "frame_id": MAV_FRAME_LOCAL_FRD, "child_frame_id": MAV_FRAME_BODY_FRD,
            "reset_counter": 0, "estimator_type": 0, "quality": 100})

    def _position(self, t: float, state, fault: Fault | None):
        bias = fault.bias if fault is not None else 0.0
        c = self.config.settings["position"]
        x = float(state[IX]) + self.rng.normal(0.0, c["noise_m"]) + bias
        y = float(state[IY]) + self.rng.normal(0.0, c["noise_m"]) + bias
        var = c["noise_m"] ** 2
        cov = [0.0] * 21
        cov[0], cov[6] = var, var
        cov[11] = math.inf  # no depth from the tracker: the pressure sensor has it
        return codec.raw(MSG_VISION_POSITION_ESTIMATE, {
            "usec": int(round(t * 1e6)), "x": x, "y": -y, "z": math.nan,
            "roll": math.nan, "pitch": math.nan, "yaw": math.nan, "covariance": cov,
            "reset_counter": 0})


    # --- the failsafe inputs ---------------------------------------------------------------
    def current_a(self) -> float:
        """The servo supply's current: the idle draw plus each fin's share, growing with its
        frequency and amplitude (the servos' work; an assumed linear law, simulated.toml)."""
        c = self.config.settings["battery"]
        cmd = self.command
        load = 0.0
        if cmd is not None:
            for wave in (cmd.right, cmd.left):
                load += abs(wave.freq_hz) * wave.amplitude_deg / 45.0
        return c["idle_current_a"] + c["current_a_per_hz"] * load

    def _discharge(self, t: float) -> None:
        if self._battery_t is not None and t > self._battery_t:
            self._consumed_mah += self.current_a() * (t - self._battery_t) / 3.6
        self._battery_t = t

    def _battery(self, t: float, state, fault: Fault | None):
        c = self.config.settings["battery"]
        current = self.current_a()
        soc = max(0.0, 1.0 - self._consumed_mah / c["capacity_mah"])
        volts = (c["empty_v"] + (c["full_v"] - c["empty_v"]) * soc
                 - c["internal_resistance_ohm"] * current
                 + self.rng.normal(0.0, c["noise_v"]) + (fault.bias if fault else 0.0))
        volts = max(volts, 0.0)
        mv = min(int(round(volts * 1000)), 65534)
        return codec.raw(MSG_BATTERY_STATUS, {
            "current_consumed": int(round(self._consumed_mah)), "energy_consumed": -1,
            "temperature": 0x7FFF, "voltages": [mv] + [0xFFFF] * 9,
            "current_battery": int(round(current * 100)), "id": 0, "battery_function": 1,
            "type": 3, "battery_remaining": int(round(100 * soc)), "time_remaining": 0,
            "charge_state": 1, "voltages_ext": [0] * 4, "mode": 0, "fault_bitmask": 0})

    def _leak(self, t: float, state, fault: Fault | None):
        wet = any(f.sensor == "leak" and f.kind == "detected" and f.active(t)
                  for f in self.config.faults)
        return codec.raw(MSG_NAMED_VALUE_INT, {
            "time_boot_ms": int(round(t * 1000.0)) & 0xFFFFFFFF, "value": int(wet),
            "name": LEAK_NAME})

    def _enclosure(self, t: float, state, fault: Fault | None):
        c = self.config.settings["enclosure"]
        pressure = c["pressure_mbar"] + (fault.bias if fault else 0.0) + self.rng.normal(
            0.0, c["noise_mbar"])
        temperature = c["temperature_c"] + (fault.bias_c if fault else 0.0)
        return codec.raw(MSG_SCALED_PRESSURE2, {
            "time_boot_ms": int(round(t * 1000.0)) & 0xFFFFFFFF, "press_abs": pressure,
            "press_diff": 0.0, "temperature": int(round(temperature * 100)),
            "temperature_press_diff": 0})


class FaultyServos:
    """A servo driver (``board serve``) or the emulator's servo sink as the simulated board's
    ``servo`` dropout leaves it: while ``down()`` every write raises OSError, as a controller
    that stopped answering on its bus does; everything else is the wrapped one's."""

    def __init__(self, inner, down):
        self._inner, self._down = inner, down

    def __getattr__(self, name):
        return getattr(self._inner, name)

    def write(self, *args) -> None:
        if self._down():
            import errno

            raise OSError(errno.EIO, "servo driver not answering (simulated servo dropout)")
        self._inner.write(*args)


class TruthLog:
    """The model's true state, for scoring only (``--truth FILE``): CSV of board time and the
    12 states in the run CSV's columns and units (``sim.core.states.STATE_COLUMNS``), streamed
    (``sim.core.resultfile.StreamedFile``), one row every ``every`` model steps."""

    def __init__(self, path: str | Path, every: int = 1):
        import csv

        self._file = StreamedFile(path)
        self._writer = csv.writer(self._file.stream)
        self._writer.writerow(("time_s",) + STATE_COLUMNS)
        self.every = max(1, int(every))
        self._count = 0
        self._scale = np.array([1.0, 1.0, 1.0] + [180.0 / math.pi] * 3 + [1.0] * 3
                               + [180.0 / math.pi] * 3)

    def write(self, t: float, state) -> None:
        self._count += 1
        if (self._count - 1) % self.every:
            return
        self._writer.writerow([repr(float(t))] + [repr(float(v)) for v in
                                                  np.asarray(state) * self._scale])
        self._file.tick()

    def close(self) -> None:
        self._file.commit()


def read_truth(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(times s, states (n, 12) SI) of a truth log."""
    import csv
    import io

    text = require_complete(Path(path), read_text(Path(path), "truth log"), "truth log")
    rows = list(csv.DictReader(io.StringIO(text)))
    if not rows:
        raise InputError(f"{path}: the truth log has no rows")
    t = np.array([float(r["time_s"]) for r in rows])
    scale = np.array([1.0, 1.0, 1.0] + [math.pi / 180.0] * 3 + [1.0] * 3 + [math.pi / 180.0] * 3)
    states = np.array([[float(r[c]) for c in STATE_COLUMNS] for r in rows]) * scale
    return t, states


def parse_sensors_option(text: str) -> SensorConfig | None:
    """``sim`` or ``sim:FILE`` -> a SensorConfig; anything else -> None (a real sensor spec)."""
    if text == "sim":
        return SensorConfig.load()
    if text.startswith("sim:"):
        return SensorConfig.load(text[4:])
    return None


class PhysicsSensorSet:
    """``board serve --sensors sim[:FILE]``: :class:`SimulatedSensors` over a 6-DOF model
    that swims with what the board's core drives, for dry runs on the robot's computer (the
    servos are real or simulated; the water is not).  The sensor-set interface of
    ``protocols.board.sensors.SensorSet`` (``flags``, ``start``, ``stop``, ``telemetry``) plus
    :meth:`attach`, which gives it the core to read the applied wave from."""

    def __init__(self, config: SensorConfig | None = None, params=None, chart="ch4",
                 dt: float = 0.01, truth: TruthLog | None = None):
        import threading

        self.sensors = SimulatedSensors(config)
        self.sim = Simulator(params, chart, dt)
        self.dt = float(dt)
        self.truth = truth
        self.core = None
        self._boot = time.monotonic()
        self._reset_pending = False
        self._queue: list = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def flags(self) -> int:
        return self.sensors.flags

    def attach(self, core) -> PhysicsSensorSet:
        self.core = core
        return self

    def reset(self) -> None:
        """The board rebooted (its time is 0 again): the sensors' clocks restart with it --
        they had their next reading due at the old board time, and sent nothing until the new
        one caught up.  The model keeps swimming: a board's reboot does not move the robot.
        Done by the sensor thread at its next step (it alone samples)."""
        self._reset_pending = True

    def board_time(self) -> float:
        """The board's time since boot (the sensors' and the faults' clock)."""
        return time.monotonic() - (self.core.boot_t if self.core is not None else self._boot)

    def failsafe_inputs(self) -> dict:
        return self.sensors.failsafe_inputs(self.board_time())

    def wrap_driver(self, driver):
        """``board serve``'s servo driver with this board's servo faults on it (unchanged
        when it has none)."""
        if not self.sensors.has_servo_faults:
            return driver
        return FaultyServos(driver, lambda: self.sensors.servo_down(self.board_time()))

    def start(self) -> None:
        import threading

        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="sim-sensors", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
        if self.truth is not None:
            self.truth.close()

    def _command(self):
        core = self.core
        with core._lock:
            a = core.applied_wave if core.active else None
            caudal = core.caudal_deg if core.active else 0.0
            bg = core.bg_m
        if a is None:
            return FinCommand(bg_m=bg)
        return FinCommand(FinWave(a.right_freq_hz, a.right_amplitude_deg, a.right_center_deg,
                                  a.right_wave_number),
                          FinWave(a.left_freq_hz, a.left_amplitude_deg, a.left_center_deg,
                                  a.left_wave_number), caudal_deg=caudal, bg_m=bg)

    def _run(self) -> None:
        next_t = time.monotonic()
        last = FinCommand()
        while not self._stop.is_set():
            now = time.monotonic()
            if now < next_t:
                self._stop.wait(next_t - now)
                continue
            next_t = max(next_t + self.dt, now - 0.25)  # real time, never a burst
            if self.core is not None:
                command = self._command()
                if command != last:  # the same object while unchanged: no re-pack per step
                    last = command
            self.sim.step(last)
            if self._reset_pending:
                self._reset_pending = False
                self.sensors.reset()
            t = self.board_time()
            if self.truth is not None:
                self.truth.write(t, self.sim.state)
            frames = self.sensors.sample(t, self.sim.state, last)
            if frames:
                with self._lock:
                    self._queue.extend(frames)
                    del self._queue[:-500]  # a controller not reading loses old frames

    def telemetry(self, ms: int) -> list:
        with self._lock:
            out, self._queue = self._queue, []
        return out
