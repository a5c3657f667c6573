"""The conformance suite for any board that speaks the Model-4 dialect (docs/protocol.md):
``squidctl board conformance --target URL [--key FILE]``.

It talks to the board frame by frame (its own encoder and parser, not the client library,
so it can send garbage, flipped bits, forged signatures and replays) and checks what the
board answers against docs/protocol.md, each check with the figure it measured:

identity and version (HEARTBEAT as MAV_TYPE_SUBMARINE, SQUID_BOARD_INFO), telemetry rates,
the failsafe inputs in the status (supply = the battery monitor's, LEAK bit = the detector's,
servo driver healthy),
TIMESYNC round trip, a safe state before anyone arms, ARM/DISARM acknowledged, every command
message of the dialect applied and reported (SQUID_FIN_WAVE, SQUID_CAUDAL, SQUID_TRIM,
SQUID_RAY_SETPOINTS, SQUID_ALL_STOP, COMMAND_LONG request / unsupported / reboot,
SQUID_SIM_STEP answered only by an emulator), value limits rejected whole (counted, not
applied), resynchronisation after garbage, bit flips and a corrupted length, command and
sequence counting, the failsafe (fins flat within 0.5 s of the last frame, read from the
board's own SQUID_BOARD_STATUS: its ``last_command_age``), signing when keyed (unsigned,
wrong key and replayed frames refused) and, over TCP, busy/takeover (a second controller
gets SQUID_BOARD_BUSY and moves nothing).

A firmware author runs it against Model-4's own board over the XPort
(``--target socket://XPORT:10001``) after porting the dialect.  It moves the fins (up to 45°
at 1 Hz): run it with the robot in the water or on a stand, never with hands near the rays.
"""

from __future__ import annotations

import math
import os
import statistics
import threading
import time
from dataclasses import dataclass

from protocols.links.transport import open_link, tcp_exchange
from protocols.wire import codec
from protocols.wire import messages as m

SUBMARINE = 12
# every message dataclass of the dialect (messages.BOUND) -> the step that checks it; a new
# message gets its check here (tests/protocols/wire/test_wire_declared.py holds them in step).
# ATTITUDE and LOCAL_POSITION_NED depend on the board's sensors and SYS_STATUS is not
# checked yet: None, listed so that the gap is visible
MESSAGE_CHECKS = {
    m.FinWaveSet: "_fin_wave", m.RaySetpoints: "_ray_setpoints", m.CaudalAngles: "_caudal",
    m.Trim: "_trim", m.AllStop: "_all_stop", m.SimStep: "_sim_step", m.ArmDisarm: "_arm",
    m.Heartbeat: "_identity", m.CommandAck: "_arm", m.Timesync: "_timesync",
    m.BoardStatus: "_safe_at_start", m.RayAngles: "_telemetry", m.BoardInfo: "_identity",
    m.BoardBusy: "_busy", m.SysStatus: None, m.Attitude: None, m.LocalPositionNed: None,
}
WAVE = m.FinWaveSet(1.0, 45.0, 0.0, 1.0, 1.0, 45.0, 0.0, 1.0)
FLAT_LIMIT_S = 0.5
# the failsafe inputs a board reports beside its status (docs/protocol.md, "Sensor telemetry")
MSG_BATTERY_STATUS = 147
MSG_NAMED_VALUE_INT = 252
# a status's supply and a BATTERY_STATUS are two readings of one pack a few hundred ms apart
# at rest (the simulated one: 10 mV noise, 20 mV sag at idle): they agree this closely
SUPPLY_MATCH_V = 0.25


@dataclass
class Check:
    name: str
    passed: bool | None      # None: skipped
    figure: str = ""
    detail: str = ""

    def to_dict(self) -> dict:
        return {"check": self.name, "result": self.result, "figure": self.figure,
                "detail": self.detail}

    @property
    def result(self) -> str:
        return "skip" if self.passed is None else "pass" if self.passed else "FAIL"


class _Probe:
    """One controller connection: an encoder, a parser, a reader thread, frames stamped."""

    def __init__(self, url: str, baud: int, signing: codec.Signing | None):
        self.url = url
        self.link = open_link(url, baud, reconnect=False)
        self.signing = signing
        self.encoder = codec.Encoder(signing=signing)
        self.parser = codec.Parser(signing=signing)
        self.seq = codec.SequenceTracker()
        self.frames: list[tuple[float, codec.Received]] = []
        self._cond = threading.Condition()
        self._stop = threading.Event()
        self.streaming = False       # heartbeats at 20 Hz
        self.command: list | None = None  # messages re-sent at 20 Hz
        self.last_sent_t = 0.0
        self._send_lock = threading.Lock()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._sender = threading.Thread(target=self._send_loop, daemon=True)
        self._reader.start()
        self._sender.start()

    def _read(self):
        while not self._stop.is_set():
            try:
                data = self.link.read(0.02)
            except (OSError, ConnectionError):
                time.sleep(0.02)
                continue
            if data:
                t = time.monotonic()
                got = self.parser.feed(data)
                with self._cond:
                    for r in got:
                        self.seq.update(r.sysid, r.compid, r.seq)
                        self.frames.append((t, r))
                    self._cond.notify_all()

    def _send_loop(self):
        while not self._stop.is_set():
            if self.streaming:
                msgs = [m.Heartbeat()] + (self.command or [])
                self.send(*msgs)
            self._stop.wait(0.05)

    def send(self, *msgs, encoder: codec.Encoder | None = None) -> None:
        enc = encoder or self.encoder
        with self._send_lock:
            self.send_raw(b"".join(enc.encode(x) for x in msgs))

    def send_raw(self, data: bytes) -> None:
        self.link.write(data)
        self.last_sent_t = time.monotonic()

    def mark(self) -> int:
        with self._cond:
            return len(self.frames)

    def wait(self, predicate, timeout: float, since: int = 0):
        """The first received message (after index ``since``) with predicate true, or None."""
        deadline = time.monotonic() + timeout
        with self._cond:
            i = since
            while True:
                while i < len(self.frames):
                    t, r = self.frames[i]
                    i += 1
                    if predicate(r.msg):
                        return r.msg
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(left)

    def messages(self, since: int = 0, kind=None) -> list[tuple[float, object]]:
        with self._cond:
            return [(t, r.msg) for t, r in self.frames[since:]
                    if kind is None or isinstance(r.msg, kind)]

    def status(self, since: int | None = None, timeout: float = 1.0,
               predicate=lambda s: True) -> m.BoardStatus | None:
        since = self.mark() if since is None else since
        return self.wait(lambda x: isinstance(x, m.BoardStatus) and predicate(x), timeout, since)

    def ack(self, command: int, since: int, timeout: float = 1.0) -> m.CommandAck | None:
        return self.wait(lambda x: isinstance(x, m.CommandAck) and x.command == command,
                         timeout, since)

    def arm(self, arm: bool = True, timeout: float = 1.5) -> m.CommandAck | None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:  # retried every 0.3 s, as a controller does
            i = self.mark()
            self.send(m.ArmDisarm(arm))
            ack = self.ack(codec.MAV_CMD_COMPONENT_ARM_DISARM, i, 0.3)
            if ack is not None:
                return ack
        return None

    def command_long(self, command: int, param1: float = 0.0) -> None:
        request = codec.raw(codec.MSG_COMMAND_LONG, {
            "target_system": 1, "target_component": 1, "command": command, "param1": param1})
        with self._send_lock:
            self.send_raw(self.encoder.encode(request))

    def close(self):
        self._stop.set()
        self._reader.join(1)
        self._sender.join(1)
        self.link.close()


class Suite:
    """Runs every check in order against ``url``; :meth:`run` returns the list of checks."""

    STEPS = ("_identity", "_safe_at_start", "_telemetry", "_timesync", "_sim_step", "_arm",
             "_fin_wave", "_caudal", "_trim", "_ray_setpoints", "_requests", "_limits",
             "_resync", "_counting", "_all_stop", "_failsafe", "_command_timeout",
             "_full_deflection", "_signing_checks", "_busy", "_reboot")

    def __init__(self, url: str, key: bytes | None = None, baud: int = 115200):
        self.url = url
        self.key = key
        self.baud = baud
        self.checks: list[Check] = []
        self.info: m.BoardInfo | None = None

    def _signing(self, key: bytes | None = None) -> codec.Signing | None:
        key = key if key is not None else self.key
        return None if key is None else codec.Signing(key)

    def add(self, name, passed, figure="", detail=""):
        self.checks.append(Check(name, passed, figure, detail))

    def run(self) -> list[Check]:
        p = _Probe(self.url, self.baud, self._signing())
        try:
            for step in [getattr(self, name) for name in self.STEPS]:
                try:
                    step(p)
                except Exception as exc:  # noqa: BLE001 - a check that crashes fails, named
                    self.add(step.__name__.strip("_").replace("_", " "), False, "",
                             f"{type(exc).__name__}: {exc}")
        finally:
            try:
                p.streaming, p.command = False, None
                p.send(m.ArmDisarm(False))
                time.sleep(0.05)
            finally:
                p.close()
        return self.checks

    # --- checks ---------------------------------------------------------------------------
    def _identity(self, p: _Probe):
        p.streaming = True
        i = p.mark()
        # 1 Hz heartbeats: 3.5 s leave room for a busy board computer
        hb = p.wait(lambda x: isinstance(x, m.Heartbeat) and x.type == SUBMARINE, 3.5, 0)
        p.command_long(codec.MAV_CMD_REQUEST_MESSAGE, float(codec.MSG_BOARD_INFO))
        info = p.wait(lambda x: isinstance(x, m.BoardInfo), 1.5, i)
        self.info = info
        ok = hb is not None and info is not None and info.rays_per_fin == m.N_RAYS_PER_FIN
        figure = "" if info is None else (f"dt {info.dt_s * 1e3:g} ms, range ±{info.servo_range_deg:g}°, "
                                          f"rate {info.servo_rate_deg_s:g}°/s, "
                                          f"{'emulator' if info.emulator else 'board'}")
        detail = ("no HEARTBEAT as MAV_TYPE_SUBMARINE" if hb is None else
                  "no SQUID_BOARD_INFO on MAV_CMD_REQUEST_MESSAGE" if info is None else
                  f"{info.rays_per_fin} rays per fin (Model-4: {m.N_RAYS_PER_FIN})"
                  if info.rays_per_fin != m.N_RAYS_PER_FIN else
                  "MAVLink 2 heartbeat, dialect squid.xml (42100-42109)")
        self.add("identity and version", ok, figure, detail)

    def _safe_at_start(self, p: _Probe):
        st = p.status(timeout=1.5)
        ok = st is not None and (not st.armed or st.failsafe is not m.Failsafe.NONE) and st.fins_flat
        self.add("safe before anyone arms", ok,
                 "" if st is None else f"armed {int(st.armed)}, failsafe {st.failsafe.name.lower()}",
                 "no SQUID_BOARD_STATUS" if st is None else
                 "disarmed or in failsafe, fins flat" if ok else "active or fins not flat")

    def _telemetry(self, p: _Probe):
        i = p.mark()
        time.sleep(2.05)
        msgs = p.messages(i)
        span = 2.05

        def rate(kind):
            return sum(isinstance(x, kind) for _, x in msgs) / span

        st, ra, hb = rate(m.BoardStatus), rate(m.RayAngles), rate(m.Heartbeat)
        ok = st >= 8.0 and ra >= 8.0 and 0.4 <= hb <= 2.0
        # one check (one line) for what these 2 s show: the rates, and the failsafe inputs
        inputs_problems, inputs_figure = self._failsafe_inputs(msgs)
        self.add("telemetry rates and failsafe inputs", ok and not inputs_problems,
                 f"status {st:.1f} Hz, ray angles {ra:.1f} Hz, heartbeat {hb:.1f} Hz; "
                 + inputs_figure,
                 "; ".join(inputs_problems) or "docs: 10 Hz, 10 Hz, 1 Hz; supply = battery "
                 "monitor, LEAK bit = detector, servo driver healthy")

    def _failsafe_inputs(self, msgs) -> tuple[list[str], str]:
        """Whether the status's failsafe inputs agree with the board's own reports of them
        in the same 2 s at rest (no extra wait): its supply is its battery monitor's voltage,
        its LEAK bit is its leak detector's reading (none without a detector), and its servo
        driver is healthy (a board under test must be driving its servos).  (problems,
        figure)."""
        statuses = [x for _, x in msgs if isinstance(x, m.BoardStatus)]
        battery = [x.fields["voltages"][0] / 1000.0 for _, x in msgs
                   if isinstance(x, m.RawMessage) and x.msg_id == MSG_BATTERY_STATUS
                   and x.fields["voltages"][0] != 0xFFFF]
        leaks = [bool(x.fields["value"]) for _, x in msgs
                 if isinstance(x, m.RawMessage) and x.msg_id == MSG_NAMED_VALUE_INT
                 and bytes(x.fields["name"]).rstrip(b"\0") == b"LEAK"]
        if not statuses:
            return ["no SQUID_BOARD_STATUS"], ""
        problems = []
        if battery:
            lo, hi = min(battery) - SUPPLY_MATCH_V, max(battery) + SUPPLY_MATCH_V
            off = [s.supply_voltage_v for s in statuses
                   if s.supply_voltage_v is None or not lo <= s.supply_voltage_v <= hi]
            if off:
                problems.append(f"supply {off[0]} V against BATTERY_STATUS "
                                f"{min(battery):.2f}-{max(battery):.2f} V")
        wet = [m.Fault.LEAK in s.faults for s in statuses]
        if not leaks and any(wet):
            problems.append("SQUID_FAULT_LEAK set without a leak detector's report")
        elif leaks and len(set(leaks)) == 1 and any(w != leaks[0] for w in wet):
            problems.append(f"SQUID_FAULT_LEAK disagrees with LEAK = {int(leaks[0])}")
        sick = sum(m.Fault.SERVO_DRIVER in s.faults for s in statuses)
        if sick:
            problems.append(f"SQUID_FAULT_SERVO_DRIVER in {sick} of {len(statuses)} statuses")
        info = getattr(self, "info", None)
        figure = (f"supply {statuses[-1].supply_voltage_v} V"
                  + (f", battery {battery[-1]:.2f} V" if battery else ", no battery monitor")
                  + (f", leak {int(leaks[-1])}" if leaks else ", no leak detector")
                  + ("" if info is None else
                     f", calibration {'loaded' if info.calibrated else 'NOT loaded'}"))
        return problems, figure

    def _timesync(self, p: _Probe):
        rtts = []
        for _ in range(10):
            i = p.mark()
            t0 = time.monotonic_ns()
            p.send(m.Timesync(0, t0))
            ans = p.wait(lambda x, t0=t0: isinstance(x, m.Timesync) and x.ts1 == t0 and x.tc1 != 0,
                         1.0, i)
            if ans is not None:
                rtts.append((time.monotonic_ns() - t0) / 1e6)
        ok = len(rtts) == 10
        self.add("TIMESYNC answered", ok,
                 f"RTT median {statistics.median(rtts):.2f} ms, max {max(rtts):.2f} ms" if rtts else "",
                 f"{len(rtts)}/10 answered")

    def _sim_step(self, p: _Probe):
        i = p.mark()
        p.send(m.SimStep(3, 4242))
        reply = p.wait(lambda x: isinstance(x, m.SimStep) and x.request_id == 4242, 1.0, i)
        p.send(m.SimStep(m.SimStep.RELEASE, 0))  # the board's own clock again
        emulator = bool(self.info and self.info.emulator)
        ok = (reply is not None) == emulator
        self.add("SQUID_SIM_STEP", ok, "answered" if reply is not None else "no reply",
                 "the emulator answers, a board ignores it" if ok else
                 "answer does not match BOARD_INFO's emulator flag")

    def _arm(self, p: _Probe):
        ack = p.arm(True)
        st = p.status(timeout=1.0, predicate=lambda s: s.armed)
        ok = ack is not None and ack.result == 0 and st is not None and st.failsafe is m.Failsafe.NONE
        self.add("ARM acknowledged", ok, "" if ack is None else f"COMMAND_ACK result {ack.result}",
                 "no COMMAND_ACK" if ack is None else "" if ok else "status not armed/active")

    def _fin_wave(self, p: _Probe):
        p.command = [WAVE, m.CaudalAngles(0.0, 0.0)]
        t0 = time.monotonic()
        st = p.status(timeout=1.5, predicate=lambda s: s.applied == WAVE and s.max_ray_angle_deg > 20.0)
        self.add("SQUID_FIN_WAVE applied and reported", st is not None,
                 "" if st is None else f"rays at {st.max_ray_angle_deg:.1f}° after "
                 f"{(time.monotonic() - t0) * 1e3:.0f} ms", "" if st else "status never showed the wave")

    def _caudal(self, p: _Probe):
        p.command = [WAVE, m.CaudalAngles(20.0, 20.0)]
        st = p.status(timeout=1.5, predicate=lambda s: abs(s.caudal_deg - 20.0) < 0.5)
        self.add("SQUID_CAUDAL applied", st is not None,
                 "" if st is None else f"caudal {st.caudal_deg:.1f}°", "")
        p.command = [WAVE, m.CaudalAngles(0.0, 0.0)]

    def _trim(self, p: _Probe):
        st0 = p.status()
        p.send(m.Trim(bg_mm=2.0))
        st = p.status(timeout=1.0, predicate=lambda s: st0 is not None
                      and s.commands_rejected == st0.commands_rejected
                      and s.commands_received > st0.commands_received)
        self.add("SQUID_TRIM accepted", st is not None, "BG 2 mm",
                 "" if st else "not counted as a valid command")

    def _ray_setpoints(self, p: _Probe):
        angles = tuple([1500] * 17 + [-1000] * 17 + [0, 0])
        p.command = [m.RaySetpoints(angles)]
        i = p.mark()
        got = p.wait(lambda x: isinstance(x, m.RayAngles) and x.angles_cdeg[:34] == angles[:34],
                     1.5, i)
        self.add("SQUID_RAY_SETPOINTS driven and reported", got is not None,
                 "rays at +15° / −10°" if got else "", "" if got else "SQUID_RAY_ANGLES never matched")
        p.command = [WAVE, m.CaudalAngles(0.0, 0.0)]

    def _requests(self, p: _Probe):
        i = p.mark()
        p.command_long(31999, 0.0)  # no such command
        ack = p.ack(31999, i)
        self.add("unknown COMMAND_LONG answered", ack is not None and ack.result == 3,
                 "" if ack is None else f"result {ack.result} (3 UNSUPPORTED)")

    def _limits(self, p: _Probe):
        p.command = [WAVE, m.CaudalAngles(0.0, 0.0)]
        base = p.status(timeout=1.0, predicate=lambda s: s.applied == WAVE)
        bad = [m.FinWaveSet(1.0, 60.0, 80.0, 1.0, 1.0, 45.0, 0.0, 1.0),   # θmax + |θc| > range
               m.CaudalAngles(80.0, 80.0),                                # beyond the caudal range
               m.Trim(bg_mm=50.0)]                                       # BG outside Table 2.1
        before = p.status()  # the stream goes on: valid frames are not rejected ones
        with p._send_lock:
            frames = b"".join(p.encoder.encode(x) for x in bad)
            # field limits the encoder refuses to build from a FinWaveSet: a NaN frequency and
            # 9 Hz, sent as a RawMessage (packed by its XML field names, no value checks)
            for freq in (math.nan, 9.0):
                frames += p.encoder.encode(codec.raw(codec.MSG_FIN_WAVE, {
                    "right_freq": freq, "right_amplitude": 30.0, "right_wave_number": 1.0,
                    "left_wave_number": 1.0, "target_system": 1, "target_component": 1}))
            p.send_raw(frames)
        after = p.status(timeout=1.0, predicate=lambda s: before is not None and
                         s.commands_rejected >= before.commands_rejected + 5)
        time.sleep(0.15)
        last = p.status()
        p.command = [WAVE, m.CaudalAngles(0.0, 0.0)]
        ok = (base is not None and after is not None and last is not None
              and last.commands_rejected - before.commands_rejected == 5
              and last.applied == WAVE and abs(last.caudal_deg) < 0.5)
        self.add("value limits rejected whole", ok,
                 "" if after is None or before is None else
                 f"{last.commands_rejected - before.commands_rejected}/5 rejected, wave unchanged "
                 f"{last.applied == WAVE}", "5 frames: reach 140°, caudal 80°, BG 50 mm, NaN, 9 Hz")

    def _resync(self, p: _Probe):
        target = m.FinWaveSet(0.75, 30.0, 5.0, 1.0, 0.75, 30.0, 5.0, 1.0)
        garbage = bytes(b for b in os.urandom(120) if b != 0xFD) + b"\xfd\x05\x00"
        p.command = [m.CaudalAngles(0.0, 0.0)]  # feeds the watchdog, leaves the wave alone
        time.sleep(0.1)
        before = p.status()
        with p._send_lock:  # encoded here: a signed frame's timestamp must be the newest
            flipped = bytearray(p.encoder.encode(m.FinWaveSet(1.5, 40.0, 0.0, 1.0, 1.5, 40.0,
                                                              0.0, 1.0)))
            flipped[14] ^= 0x10  # one bit of the payload: CRC must catch it
            bad_len = bytearray(p.encoder.encode(WAVE))
            bad_len[1] = 200      # a corrupted LEN must not swallow the good frame behind it
            good = p.encoder.encode(target)
            p.send_raw(garbage + bytes(flipped) + bytes(bad_len) + good)
        t0 = time.monotonic()
        st = p.status(timeout=1.0, predicate=lambda s: s.applied == target)
        dt = time.monotonic() - t0
        p.command = [target]
        ok = st is not None and before is not None and st.commands_rejected > before.commands_rejected
        self.add("resync after garbage, bit flip, bad length", ok,
                 "" if st is None else f"good frame applied {dt * 1e3:.0f} ms later, "
                 f"{st.commands_rejected - before.commands_rejected} rejected",
                 "" if ok else "the good frame behind the damage was not applied")

    def _counting(self, p: _Probe):
        p.command = None
        time.sleep(0.1)
        before = p.status()
        n = 20
        for _ in range(n):
            p.send(m.Heartbeat(), WAVE)
            time.sleep(0.01)
        time.sleep(0.25)
        after = p.status()
        p.command = [WAVE]
        counted = None if before is None or after is None else after.commands_received - before.commands_received
        self.add("command counting", counted == n, f"{counted}/{n} counted", "")
        lost, received = p.seq.lost, p.seq.received
        self.add("sequence / loss counting", lost == 0 and received > 0,
                 f"{lost} lost of {received + lost} board frames", "a loopback or LAN link loses none")
        self._sequence_advances(p)

    def _sequence_advances(self, p: _Probe):
        """Every frame of the board's carries the next sequence number (+1 mod 256): a number
        that repeats or runs backwards is not a loss the counter above sees, it hides one."""
        with p._cond:
            seqs: dict[tuple[int, int], list[int]] = {}
            for _, r in p.frames:
                seqs.setdefault((r.sysid, r.compid), []).append(r.seq)
        deltas = [(b - a) & 0xFF for s in seqs.values() for a, b in zip(s, s[1:], strict=False)]
        stuck = sum(1 for d in deltas if d == 0 or d >= 128)
        ok = len(deltas) >= 10 and stuck == 0
        self.add("sequence number advances", ok,
                 f"{len(deltas) - stuck} of {len(deltas)} steps +1..127" if deltas else "no frames",
                 "each frame +1 (mod 256)" if ok else
                 f"{stuck} repeated or backward sequence numbers")

    def _all_stop(self, p: _Probe):
        p.arm(True)
        p.command = [WAVE]
        p.status(timeout=1.0, predicate=lambda s: s.max_ray_angle_deg > 20.0)
        p.command = None
        p.send(m.AllStop(0))
        st = p.status(timeout=1.0, predicate=lambda s: s.failsafe is m.Failsafe.ALL_STOP
                      and s.fins_flat)
        self.add("SQUID_ALL_STOP", st is not None and not st.armed,
                 "" if st is None else "disarmed, fins flat", "")

    def _armed_and_waving(self, p: _Probe, name: str) -> bool:
        """Arm and wave (rays past 20°) before a failsafe check; False (the check failed,
        said) if the board would not."""
        ack = p.arm(True)
        p.command = [WAVE]
        moving = p.status(timeout=1.5, predicate=lambda s: s.max_ray_angle_deg > 20.0 and s.armed)
        if ack is None or moving is None:
            self.add(name, False, "", "could not arm and wave first")
            return False
        return True

    def _failsafe(self, p: _Probe):
        name = "failsafe: fins flat ≤ 0.5 s"
        if self._armed_and_waving(p, name):
            self._silence_check(p, name, heartbeats=False)  # the controller goes silent

    def _silence_check(self, p: _Probe, name: str, heartbeats: bool, expect=None,
                       caudal: bool = False, pose: str = ""):
        """The controller stops its commands (and its heartbeats unless ``heartbeats``); the
        first SQUID_BOARD_STATUS whose ``last_command_age`` is >= 0.5 s must show the fins
        flat and a failsafe (``expect``: that one).  The board's own clock, its 10 Hz status:
        a board late by more than one status period fails for sure, by less it may pass."""
        i = p.mark()
        p.command = None
        p.streaming = heartbeats
        time.sleep(1.2)
        statuses = [s for _, s in p.messages(i, m.BoardStatus) if s.last_command_age_ms is not None]

        def flat(s):
            return s.fins_flat and (not caudal or abs(s.caudal_deg) < 0.5)

        late = [s for s in statuses if s.last_command_age_ms >= FLAT_LIMIT_S * 1000]
        first_flat = next((s for s in statuses if flat(s) and s.failsafe is not m.Failsafe.NONE), None)
        moving = [s.last_command_age_ms for s in statuses if not flat(s) and (
            first_flat is None or s.last_command_age_ms < first_flat.last_command_age_ms)]
        ok = (bool(late) and flat(late[0]) and late[0].failsafe is not m.Failsafe.NONE
              and (expect is None or late[0].failsafe is expect))
        figure = pose + ("never flat" if first_flat is None else
                         f"moving at {max(moving) if moving else 0} ms, flat at "
                         f"{first_flat.last_command_age_ms} ms ({first_flat.failsafe.name.lower()}; "
                         "board status, age of its last command)")
        detail = ("no status after 0.5 s of silence" if not late else
                  f"at {late[0].last_command_age_ms} ms: max ray {late[0].max_ray_angle_deg:.1f}°, "
                  f"caudal {late[0].caudal_deg:.1f}°, failsafe {late[0].failsafe.name.lower()}"
                  + ("" if expect is None or late[0].failsafe is expect else
                     f" (expected {expect.name.lower()})"))
        self.add(name, ok, figure, detail)
        p.streaming = True
        p.arm(False)

    def _command_timeout(self, p: _Probe):
        """Heartbeats go on, commands stop: the command watchdog alone must trip (a board
        that waves on as long as heartbeats come passed the silent check above)."""
        name = "failsafe: COMMAND_TIMEOUT on heartbeats alone"
        p.streaming = True
        if self._armed_and_waving(p, name):
            self._silence_check(p, name, heartbeats=True, expect=m.Failsafe.COMMAND_TIMEOUT)

    def _full_deflection(self, p: _Probe):
        """Every ray at the servo range (right +, left −) and both caudal servos at the caudal
        range, held until SQUID_RAY_ANGLES shows them there; then silence: flat within 0.5 s
        from the pose that takes longest to leave."""
        name = "failsafe: flat ≤ 0.5 s from full deflection"
        rng = self.info.servo_range_deg if self.info else 90.0
        crng = self.info.caudal_range_deg if self.info else 45.0
        ray = int(math.floor(rng * 100 + 1e-6))
        cau = int(math.floor(crng * 100 + 1e-6))
        setpoints = m.RaySetpoints(tuple([ray] * 17 + [-ray] * 17 + [cau, cau]))
        p.streaming = True
        ack = p.arm(True)
        p.command = [setpoints]
        i = p.mark()
        last: list = [None]

        def settled(x):  # two SQUID_RAY_ANGLES alike: the servos are where they will stay
            # (the set-point, or a calibration's mechanical stop short of it)
            if not isinstance(x, m.RayAngles):
                return False
            same = last[0] == x.angles_cdeg and min(abs(a) for a in x.angles_cdeg[:34]) >= 1000
            last[0] = x.angles_cdeg
            return same

        held = p.wait(settled, 2.5, i)
        if ack is None or held is None:
            self.add(name, False, "", "could not arm and hold the rays at the servo range "
                     f"±{rng:g}° (SQUID_RAY_ANGLES never settled there)")
            p.command = None
            p.arm(False)
            return
        self._silence_check(p, name, heartbeats=False, caudal=True,
                            pose=f"from ±{min(abs(a) for a in held.angles_cdeg[:34]) / 100:g}°: ")

    def _signing_checks(self, p: _Probe):
        if self.key is None:
            for name in ("signing: unsigned refused", "signing: wrong key refused",
                         "signing: replay refused"):
                self.add(name, None, "", "no --key given")
            return
        p.arm(False)
        plain = codec.Encoder()
        wrong = codec.Encoder(signing=codec.Signing(bytes(32) if self.key != bytes(32) else b"\1" * 32))
        for name, enc in (("signing: unsigned refused", plain), ("signing: wrong key refused", wrong)):
            i = p.mark()
            p.send(m.ArmDisarm(True), encoder=enc)
            ack = p.ack(codec.MAV_CMD_COMPONENT_ARM_DISARM, i, 0.6)
            st = p.status()
            ok = ack is None and st is not None and not st.armed
            self.add(name, ok, "no ACK, not armed" if ok else "armed or acknowledged", "")
        i = p.mark()
        with p._send_lock:
            arm_frame = p.encoder.encode(m.ArmDisarm(True))
            p.send_raw(arm_frame)
        first = p.ack(codec.MAV_CMD_COMPONENT_ARM_DISARM, i, 0.6)
        p.arm(False)
        i = p.mark()
        with p._send_lock:
            p.send_raw(arm_frame)  # the very same bytes again
        again = p.ack(codec.MAV_CMD_COMPONENT_ARM_DISARM, i, 0.6)
        st = p.status()
        ok = first is not None and again is None and st is not None and not st.armed
        self.add("signing: replay refused", ok, "replayed ARM ignored" if ok else "",
                 "" if first is not None else "the signed ARM itself was not acknowledged")

    def _busy(self, p: _Probe):
        if not self.url.lower().startswith("socket://"):
            self.add("busy / takeover", None, "", "not a TCP target")
            return
        p.arm(False)
        enc = codec.Encoder(signing=self._signing())
        data, closed, t_closed = tcp_exchange(
            self.url, enc.encode(m.Heartbeat()) + enc.encode(m.ArmDisarm(True)) + enc.encode(WAVE),
            1.5)
        got = [r.msg for r in codec.Parser(signing=self._signing()).feed(data)]
        busy = any(isinstance(x, m.BoardBusy) for x in got)
        time.sleep(0.2)
        st = p.status()
        ok = busy and closed and st is not None and not st.armed
        self.add("busy / takeover", ok,
                 f"SQUID_BOARD_BUSY, closed after {t_closed * 1e3:.0f} ms" if busy else "",
                 "" if ok else ("no SQUID_BOARD_BUSY" if not busy else
                                "second connection not closed" if not closed else
                                "the second controller's ARM was applied"))

    def _reboot(self, p: _Probe):
        i = p.mark()
        p.command_long(246, 1.0)  # MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN
        ack = p.ack(246, i, 1.5)
        st = p.status(timeout=2.0, since=i, predicate=lambda s: not s.armed)
        ok = ack is not None and ack.result == 0 and st is not None and st.failsafe is m.Failsafe.DISARMED
        self.add("reboot: back disarmed", ok, "" if st is None else
                 f"board time {st.time_boot_ms} ms after", "" if ack else "no COMMAND_ACK")


def run(url: str, key: bytes | None = None, baud: int = 115200) -> list[Check]:
    return Suite(url, key, baud).run()
