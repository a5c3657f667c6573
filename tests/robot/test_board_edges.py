"""The board at its edges (issue 25, items 3, 5, 6, 7, 10): the failsafe bound from full
deflection at every rate, only accepted commands feed the watchdog (lockstep included), each
caudal servo from its own field, link requests answered behind a SIM_STEP burst, and the
ballast rule (set-points held through disarm and failsafe)."""

from __future__ import annotations

import time

import numpy as np
import pytest

from protocols.board.core import (
    FLAT_BOUND_S,
    FLAT_MARGIN_S,
    MIN_FAILSAFE_TIMEOUT_S,
    check_failsafe_timeout,
    failsafe_timeout_s,
    ticks_to_flat,
)
from protocols.board.emulator import BoardEmulator
from protocols.wire import codec
from protocols.wire import messages as m
from sim.core.errors import InputError
from tests.support.boards import Sink, armed_board
from tests.support.boards import deliver as _deliver

FULL = m.RaySetpoints(tuple([9000] * 17 + [-9000] * 17 + [4500, -4500]))


def _armed(dt=0.01, **kw):
    return armed_board(dt=dt, **kw)


# --- item 3: the bound from full deflection, at every rate ----------------------------------
@pytest.mark.parametrize("rate", [10, 20, 25, 50, 100, 200])
def test_flat_within_the_bound_from_full_deflection_at_every_rate(rate):
    """Simulated: the last frame at a random phase of the control step, the watchdog checked
    once a step as the servo loop does, from every ray at ±90°: the step that writes every
    output neutral comes at most bound - margin after the last frame."""
    dt = 1.0 / rate
    board = _armed(dt=dt)
    _deliver(board, 0.0, m.Heartbeat(), FULL)
    t = 0.0
    while np.abs(board.ray_angles_deg()[:34]).min() < 90.0 - 1e-9:
        t += dt
        _deliver(board, t, m.Heartbeat(), FULL)
        board.watchdog(t)
        board.tick()
    worst = 0.0
    for phase in np.linspace(0.0, 0.999, 7):  # where in a step the last frame fell
        b = _armed(dt=dt)
        b._angles[:] = board._angles
        b.ray_setpoints = FULL
        last = t + phase * dt
        _deliver(b, last, m.Heartbeat(), FULL)
        tick = t + dt
        while np.abs(b.ray_angles_deg()).max() > 0.0:
            b.watchdog(tick)
            b.tick()
            tick += dt
        worst = max(worst, tick - dt - last)
    assert worst <= FLAT_BOUND_S - FLAT_MARGIN_S + 1e-9, (rate, worst)
    assert b.command_timeout_s == failsafe_timeout_s(dt) >= MIN_FAILSAFE_TIMEOUT_S


def test_the_threshold_is_derived_from_the_bound_not_beside_it():
    # 50 Hz: 12° a step, 8 steps from 90°; a Maestro update (86 bytes at 115200 baud)
    assert ticks_to_flat(0.02, 90.0, 600.0) == 8
    assert failsafe_timeout_s(0.02, 90.0, 600.0, 86 / 11520) == pytest.approx(
        0.5 - 0.05 - 0.16 - 86 / 11520)
    # a slower servo leaves less time to notice: the threshold shrinks with it
    assert failsafe_timeout_s(0.02, 90.0, 300.0) < failsafe_timeout_s(0.02, 90.0, 600.0)


def test_a_rate_too_slow_for_the_bound_is_refused_naming_the_lowest():
    with pytest.raises(InputError, match=r"--rate 5 Hz cannot keep the fins flat.*--rate 8 or more"):
        check_failsafe_timeout(1 / 5, 90.0, 600.0, what="--rate")
    assert check_failsafe_timeout(1 / 8, 90.0, 600.0, what="--rate") >= MIN_FAILSAFE_TIMEOUT_S


# --- item 5: only an accepted command feeds the watchdog ------------------------------------
class _Feed(Sink):
    """A link that hands the board queued bytes on its next reads (the lockstep batch)."""

    def __init__(self):
        super().__init__()
        self.queue: list[bytes] = []

    def read(self, timeout):
        return self.queue.pop(0) if self.queue else b""


def test_refused_commands_during_a_sim_step_batch_feed_no_watchdog():
    link = _Feed()
    board = BoardEmulator(link, physics=False)
    enc = codec.Encoder()
    t0 = time.monotonic()
    for r in board.parser.feed(enc.encode(m.Heartbeat()) + enc.encode(m.ArmDisarm(True))):
        board.handle(r, t0)
    bad = m.FinWaveSet(1.0, 60.0, 80.0, 1.0, 1.0, 45.0, 0.0, 1.0)  # θmax + |θc| 140°: refused
    # during the batch the controller keeps sending heartbeats and refused commands only
    link.queue = [enc.encode(m.Heartbeat()) + enc.encode(bad) for _ in range(100)]
    time.sleep(board.command_timeout_s + 0.05)  # no accepted command since the ARM
    board.receive(enc.encode(m.SimStep(250, 7)), time.monotonic())
    assert board.failsafe is m.Failsafe.COMMAND_TIMEOUT  # before: fed by the refused ones
    assert board.rejected_by_board >= 1  # the refused frames, handled after the batch


# --- item 6: each caudal servo from its own field -------------------------------------------
def test_each_caudal_servo_is_driven_from_its_own_field():
    board = _armed()
    _deliver(board, 0.0, m.CaudalAngles(20.0, -10.0))
    for _ in range(20):
        board.tick()
    angles = board.ray_angles_deg()
    assert angles[34] == pytest.approx(20.0) and angles[35] == pytest.approx(-10.0)
    assert board.status(0.0).caudal_deg == pytest.approx(5.0)  # status: their mean (Eq. 4.19)


def test_each_caudal_servo_reaches_its_own_pulse_at_the_driver():
    from protocols.board.runtime import BoardRuntime
    from protocols.board.servos.calibration import Calibration
    from protocols.board.servos.sim import SimDriver

    driver = SimDriver(Calibration.default())
    board = BoardRuntime(Sink(), driver, rate_hz=50.0)
    core = board.core
    _deliver(core, 0.0, m.Heartbeat(), m.ArmDisarm(True), m.CaudalAngles(20.0, -10.0))
    driver.open()
    try:
        for _ in range(10):
            angles, pistons = core.compute_tick()
            board.sink.write(angles, pistons)
        assert driver.last[34] == pytest.approx(1700.0) and driver.last[35] == pytest.approx(1400.0)
    finally:
        driver.close()


# --- item 7: link requests answered behind a SIM_STEP burst ---------------------------------
def test_a_sim_step_burst_is_bounded_and_timesync_is_answered():
    link = Sink()
    board = BoardEmulator(link, physics=False)
    enc = codec.Encoder()
    burst = b"".join(enc.encode(m.SimStep(250, i)) for i in range(2000))
    t0 = time.monotonic()
    board.receive(burst + enc.encode(m.Timesync(0, 42)), time.monotonic())
    took = time.monotonic() - t0
    got = link.sent()
    assert any(isinstance(x, m.Timesync) and x.ts1 == 42 for x in got)
    replies = [x for x in got if isinstance(x, m.SimStep)]
    from protocols.board.emulator import MAX_QUEUED_SIM_STEPS

    assert len(replies) == 1 + MAX_QUEUED_SIM_STEPS   # the rest refused whole, counted
    assert board.status().commands_rejected == 2000 - len(replies)
    assert took < 2.0


# --- item 10: ballast holds its set-point through disarm and failsafe -----------------------
@pytest.mark.parametrize("how", ["disarm", "all_stop", "failsafe"])
def test_ballast_keeps_its_trim_set_point_when_the_fins_go_neutral(how):
    board = _armed()
    _deliver(board, 0.0, m.Heartbeat(), m.Trim(piston_fore_ml=20.0, piston_aft_ml=-10.0),
             m.FinWaveSet(1.0, 30.0, 0.0, 1.0, 1.0, 30.0, 0.0, 1.0), m.CaudalAngles(10.0, 10.0))
    for _ in range(30):
        board.tick()
    if how == "disarm":
        _deliver(board, 0.1, m.ArmDisarm(False))
    elif how == "all_stop":
        _deliver(board, 0.1, m.AllStop(0))
    else:
        board.watchdog(1.0)
        assert board.failsafe is m.Failsafe.COMMAND_TIMEOUT or board.failsafe is m.Failsafe.HEARTBEAT_TIMEOUT
    for _ in range(30):
        board.tick()
    assert np.abs(board.ray_angles_deg()).max() == 0.0        # rays and caudal neutral
    assert list(board.pistons_ml) == [20.0, -10.0]             # ballast: buoyancy, held
    _deliver(board, 2.0, m.Trim(piston_fore_ml=0.0))           # a trim while disarmed: counted,
    assert list(board.pistons_ml) == [20.0, -10.0]             # not applied
    board.reboot(3.0)
    assert list(board.pistons_ml) == [0.0, 0.0]                # a reboot: everything neutral
