"""The board emulator in-process: wave generator, servo limits, failsafe state machine."""

from __future__ import annotations

import numpy as np
import pytest

from protocols.board.emulator import BoardEmulator
from protocols.wire import codec
from protocols.wire import messages as m
from sim.core.states import IU, IX
from sim.model.kinematics import ray_angles_deg
from sim.model.params import load_preset
from tests.support.boards import Sink, armed_board, deliver

WAVE = m.FinWaveSet(1.0, 30.0, 5.0, 1.0, -0.5, 20.0, 0.0, 1.0)


def armed_emulator(physics=False, **params):
    """Armed and waving WAVE; ``params`` change the preset's."""
    return armed_board(WAVE, physics=physics,
                       params=load_preset().replace(**params) if params else None)


def test_wave_generator_is_the_sim_kinematics():
    emu = armed_emulator(servo_rate_deg_s=1e9)  # no rate limit: the rays follow the targets
    for k in range(1, 41):
        emu.tick()
        t = k * emu.dt
        right = ray_angles_deg(t, 1.0, 30.0, 5.0, 1.0)
        left = ray_angles_deg(t, -0.5, 20.0, 0.0, 1.0)
        np.testing.assert_allclose(emu.ray_angles_deg()[:17], right, atol=1e-9)
        np.testing.assert_allclose(emu.ray_angles_deg()[17:34], left, atol=1e-9)


def test_servo_rate_limit_and_fault():
    emu = armed_emulator()
    deliver(emu, 0.0, m.FinWaveSet(2.0, 60.0, 0.0, 1.0, 2.0, 60.0, 0.0, 1.0))
    limit = load_preset().servo_rate_deg_s * emu.dt
    prev = emu.ray_angles_deg()
    for _ in range(50):
        emu.tick()
        now = emu.ray_angles_deg()
        assert np.abs(now - prev).max() <= limit + 1e-9
        prev = now
    assert m.Fault.RATE_LIMITED in emu.status(0.0).faults


@pytest.mark.parametrize("frame, words", [
    (m.FinWaveSet(1.0, 60.0, 80.0, 1.0, 0.0, 0.0, 0.0, 1.0), "exceeds the servo range"),
    (m.FinWaveSet(1.0, 30.0, 0.0, 1.0, -1.0, 30.0, -65.0, 1.0), "left fin amplitude"),
    (m.CaudalAngles(50.0, 0.0), "caudal angle 50° exceeds the range ±45°"),
    (m.Trim(bg_mm=5.0), "BG 5 mm outside the adjustable range"),
    (m.RaySetpoints((0,) * 34 + (5000, 0)), "beyond the servo range ±45°"),
    (m.SimStep(251, 1), None),
])
def test_wire_commands_outside_the_envelope_are_rejected_whole(frame, words):
    """The board holds every wire command to the vehicle's envelope (sim.model.envelope), the same
    limits and words as the CLI: a frame outside is refused whole, counted, never applied."""
    from sim.model.envelope import envelope_for

    emu = armed_emulator(servo_rate_deg_s=1e9)
    for _ in range(5):
        emu.tick()
    before = (emu.applied_wave, emu.caudal_deg, emu.bg_m, emu.ray_setpoints, emu.steps)
    if words is not None:
        assert words in emu.command_problem(frame)
    deliver(emu, 0.0, frame)
    assert (emu.applied_wave, emu.caudal_deg, emu.bg_m, emu.ray_setpoints, emu.steps) == before
    st = emu.status(0.0)
    assert st.commands_rejected == 1 and m.Fault.COMMAND_REJECTED in st.faults
    if isinstance(frame, m.FinWaveSet):  # the CLI's check says the same thing
        from sim.core.errors import InputError

        env = envelope_for(emu.params)
        with pytest.raises(InputError, match=words):
            env.check_command(frame.to_fin_command())
    if isinstance(frame, m.SimStep):
        assert not any(isinstance(x, m.SimStep) for x in emu.link.sent())  # no reply


def test_disarmed_board_ignores_commands_and_stays_flat():
    emu = BoardEmulator(Sink(), physics=False)
    deliver(emu, 0.0, m.Heartbeat(), WAVE)
    for _ in range(20):
        emu.tick()
    st = emu.status(0.0)
    assert not st.armed and st.failsafe is m.Failsafe.DISARMED and st.fins_flat
    assert st.commands_received == 1


@pytest.mark.parametrize("feed, expected", [
    ("commands only", m.Failsafe.HEARTBEAT_TIMEOUT),
    ("heartbeats only", m.Failsafe.COMMAND_TIMEOUT),
])
def test_watchdog_latches_and_recovers_only_after_rearm(feed, expected):
    emu = armed_emulator()
    for _ in range(20):
        emu.tick()
    assert not emu.status(0.0).fins_flat
    timeout = emu.command_timeout_s
    # derived from the bound: 0.30 s + one 10 ms step late + 15 steps of slew from 90° + 50 ms
    # of margin = 0.5 s
    assert timeout == emu.heartbeat_timeout_s == 0.3
    t = 0.0
    while t < timeout - 0.01:  # keep one of the two alive
        t += 0.05
        deliver(emu, t, WAVE if feed == "commands only" else m.Heartbeat())
        emu.watchdog(t)
        assert emu.failsafe is m.Failsafe.NONE
    t_trip = timeout + 0.05
    deliver(emu, t_trip, WAVE if feed == "commands only" else m.Heartbeat())
    emu.watchdog(t_trip)
    assert emu.failsafe is expected
    for _ in range(15):  # 0.15 s: the rays slew flat at the servo rate (90° at 600°/s)
        emu.tick()
    st = emu.status(t_trip)
    # latched until re-armed: the board says disarmed, in status and HEARTBEAT, and why
    assert not st.armed and st.failsafe is expected and st.applied.flat and st.fins_flat
    emu.link.written.clear()
    emu.send_heartbeat()
    hb = next(x for x in emu.link.sent() if isinstance(x, m.Heartbeat))
    assert hb.base_mode & 128 == 0 and hb.system_status == 6  # disarmed, MAV_STATE_EMERGENCY
    # a fresh command alone does not move the fins: the failsafe latches ...
    deliver(emu, t_trip + 0.05, m.Heartbeat(), WAVE)
    emu.tick()
    assert emu.status(t_trip + 0.05).applied.flat
    # ... re-arming and the next valid command do
    deliver(emu, t_trip + 0.1, m.ArmDisarm(True), WAVE)
    emu.watchdog(t_trip + 0.1)
    emu.tick()
    assert emu.status(t_trip + 0.1).failsafe is m.Failsafe.NONE and emu.applied_wave == WAVE


def test_all_stop_and_arm_ack():
    emu = armed_emulator()
    acks = [x for x in emu.link.sent() if isinstance(x, m.CommandAck)]
    assert acks == [m.CommandAck(codec.MAV_CMD_COMPONENT_ARM_DISARM, 0)]
    deliver(emu, 0.1, m.AllStop(0))
    emu.tick()
    st = emu.status(0.1)
    assert st.failsafe is m.Failsafe.ALL_STOP and not st.armed and st.applied.flat


def test_signed_board_refuses_unsigned_commands():
    key = bytes(range(32))
    emu = BoardEmulator(Sink(), physics=False, signing=codec.Signing(key))
    deliver(emu, 0.0, m.Heartbeat(), m.ArmDisarm(True))
    assert not emu.armed and emu.parser.stats.unsigned_rejected == 2
    signed = codec.Encoder(signing=codec.Signing(key))
    deliver(emu, 0.0, m.Heartbeat(), m.ArmDisarm(True), encoder=signed)
    assert emu.armed


def test_telemetry_frames_ned_and_state_round_trip():
    from protocols.wire.frames import ned_to_sim, sim_to_ned

    rng = np.random.default_rng(3)
    for _ in range(50):
        state = rng.uniform(-1, 1, 12)
        att, pos = sim_to_ned(state)
        np.testing.assert_allclose(ned_to_sim(att, pos), state, atol=1e-12)
    # nose down (θ > 0 in the sim) is negative pitch in MAVLink; a left turn is negative yaw rate;
    # moving up is negative NED z velocity
    att, pos = sim_to_ned([0, 0, 0, 0, 0.1, 0, 0, 0, 0.2, 0, 0, 0.3])
    assert att[1] == pytest.approx(-0.1) and att[5] == -0.3 and pos[5] < 0
    # the wire wraps the heading to ±π; unwrap recovers the multi-turn one
    from protocols.wire.frames import unwrap

    att, _ = sim_to_ned([0, 0, 0, 0, 0, 7.0, 0, 0, 0, 0, 0, 0])
    assert -np.pi <= att[2] <= np.pi and unwrap(-att[2], 6.9) == pytest.approx(7.0)


def test_physics_moves_the_model_forward():
    emu = armed_emulator(physics=True)
    deliver(emu, 0.0, m.FinWaveSet(1.0, 45.0, 0.0, 1.0, 1.0, 45.0, 0.0, 1.0))
    for _ in range(100):
        emu.tick()
    state = emu.state()
    assert state[IU] > 0.05 and state[IX] > 0.0  # u > 0, X > 0 after 1 s at 1 Hz


def test_without_lockstep_the_board_keeps_its_clock_and_says_it_is_no_emulator():
    """``lockstep=False`` is the firmware's behaviour: SQUID_SIM_STEP gets no reply and does
    not step the model; BOARD_INFO carries no emulator flag and no model fingerprint."""
    emu = BoardEmulator(Sink(), physics=True, lockstep=False)
    deliver(emu, 0.0, m.Heartbeat(), m.ArmDisarm(True), WAVE, m.SimStep(50, 7))
    assert emu.steps == 0 and not emu.held
    assert not any(isinstance(x, m.SimStep) for x in emu.link.sent())
    info = emu.board_info()
    assert info.emulator is False and info.model_crc is None and info.physics is True
    lockstep = BoardEmulator(Sink(), physics=True)
    deliver(lockstep, 0.0, m.SimStep(50, 7))
    assert lockstep.steps == 50 and lockstep.board_info().emulator is True


def test_board_skips_frames_addressed_to_another_system():
    emu = BoardEmulator(Sink(), physics=False)
    deliver(emu, 0.0, m.Heartbeat(), m.ArmDisarm(True), encoder=codec.Encoder(target_system=7))
    assert not emu.armed and emu.parser.stats.not_for_us == 1  # heartbeat has no target
    deliver(emu, 0.0, m.ArmDisarm(True), encoder=codec.Encoder(target_system=0))  # broadcast
    assert emu.armed


# --- the state machine under random operation (hypothesis) -----------------------------------
from hypothesis import settings as _settings  # noqa: E402
from hypothesis import strategies as _st  # noqa: E402
from hypothesis.stateful import RuleBasedStateMachine, invariant, rule  # noqa: E402


class BoardRules(RuleBasedStateMachine):
    """Random arm/disarm/all-stop/commands/heartbeats/silence; after every step the board obeys
    docs/protocol.md: flat unless armed without failsafe; a failsafe latches until re-armed;
    the servos never exceed their range or rate."""

    def __init__(self):
        super().__init__()
        self.emu = BoardEmulator(Sink(), physics=False)
        self.now = 0.0
        self.latched = False  # a failsafe since the last arm
        self.prev = self.emu.ray_angles_deg()

    def _deliver(self, *msgs):
        deliver(self.emu, self.now, *msgs)

    @rule()
    def arm(self):
        self._deliver(m.ArmDisarm(True))
        self.latched = False

    @rule()
    def disarm(self):
        self._deliver(m.ArmDisarm(False))

    @rule()
    def all_stop(self):
        self._deliver(m.AllStop(0))

    @rule(freq=_st.sampled_from([-2.0, -1.0, 0.0, 0.5, 1.0, 2.0]),
          amp=_st.sampled_from([0.0, 20.0, 45.0, 60.0]), center=_st.sampled_from([-30.0, 0.0, 40.0]))
    def command(self, freq, amp, center):
        self._deliver(m.FinWaveSet(freq, amp, center, 1.0, -freq, amp, center, 1.0))

    @rule()
    def heartbeat(self):
        self._deliver(m.Heartbeat())

    @rule(ticks=_st.integers(1, 30))
    def time_passes(self, ticks):
        for _ in range(ticks):
            self.now += self.emu.dt
            self.emu.watchdog(self.now)
            if self.emu.failsafe in (m.Failsafe.COMMAND_TIMEOUT, m.Failsafe.HEARTBEAT_TIMEOUT):
                self.latched = True
            self.emu.tick()
            angles = self.emu.ray_angles_deg()
            limit = self.emu.params.servo_rate_deg_s * self.emu.dt
            assert np.abs(angles - self.prev).max() <= limit + 1e-9
            assert np.abs(angles[:34]).max() <= self.emu.params.servo_range_deg + 1e-9
            self.prev = angles

    @invariant()
    def flat_unless_active(self):
        st = self.emu.status(self.now)
        if not st.armed or st.failsafe is not m.Failsafe.NONE:
            assert st.applied.flat and st.applied.right_amplitude_deg == 0.0
        if self.latched:  # commands since the failsafe did not bring the fins back
            assert st.failsafe is not m.Failsafe.NONE and st.applied.flat


TestBoardRules = BoardRules.TestCase
TestBoardRules.settings = _settings(max_examples=40, stateful_step_count=30, deadline=None)
