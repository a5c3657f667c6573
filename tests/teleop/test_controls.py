"""Operator controls and the real-time loop: behaviour an operator relies on."""

import numpy as np
import pytest

from sim.core.errors import InputError
from sim.core.states import IPSI, IU
from sim.model.sixdof import Simulator
from sim.operator.controls import OperatorControls
from sim.operator.realtime import (
    OperatorSession,
    Pacer,
    Recorder,
    parse_key_script,
    read_log,
    replay,
    run_scripted,
)


def test_latching_surge_and_turn_steps():
    c = OperatorControls(armed=True)  # the motion logic; arming has its own tests
    for _ in range(4):
        c.press("w", 0.0)
    c.press("a", 0.0)
    cmd = c.command()
    assert cmd.right.freq_hz == pytest.approx(1.125) and cmd.left.freq_hz == pytest.approx(0.875)
    for _ in range(20):
        c.press("w", 0.0)
    assert c.command().right.freq_hz == 2.0  # clamped at the limit


def test_held_turn_in_place_never_flickers_between_repeats():
    c = OperatorControls(armed=True)  # the motion logic; arming has its own tests
    t = 0.0
    c.press("z", t)
    # A terminal's auto-repeat: first repeat after 0.5 s, then every 33 ms.
    repeats = [0.5 + 0.033 * k for k in range(30)]
    states = []
    for step in range(int(2.5 / 0.01)):
        t = step * 0.01
        while repeats and repeats[0] <= t:
            c.press("z", repeats.pop(0))
        c.update(t, 0.0, 0.0)
        states.append(c.command().right.freq_hz)
    held_until = 0.5 + 0.033 * 29 + c.settings.hold_timeout_s
    on = [f for step, f in enumerate(states) if step * 0.01 <= held_until - 0.02]
    assert set(on) == {1.0}  # on the whole time the key is held, no zero in between
    assert states[-1] == 0.0  # and off after the timeout once released
    assert c.command().left.freq_hz == 0.0


def test_brake_reverses_then_goes_flat_at_rest():
    c = OperatorControls(armed=True)  # the motion logic; arming has its own tests
    for _ in range(4):
        c.press("w", 0.0)
    c.press("space", 1.0, surge_speed=0.2)
    assert c.braking and c.command().right.freq_hz == -1.0
    c.update(1.1, 0.05, 0.0)
    assert c.braking
    c.update(1.2, -0.001, 0.0)
    assert not c.braking and c.command().right.freq_hz == 0.0 and c.command().left.freq_hz == 0.0


def test_disarm_and_all_stop_give_flat_fins():
    c = OperatorControls(armed=True)  # the motion logic; arming has its own tests
    c.press("w", 0.0)
    c.press("m", 0.0)
    assert not c.armed and c.command().right.freq_hz == 0.0
    c.press("m", 0.0)
    c.press("w", 0.0)
    c.press("x", 0.0)
    assert c.command().right.freq_hz == 0.0


def test_depth_amplitude_and_limits():
    c = OperatorControls(armed=True)  # the motion logic; arming has its own tests
    c.press("f", 0.0)
    assert c.command().right.center_deg == 5.0  # dive: centre of oscillation up (§4.3.2)
    for _ in range(40):
        c.press("f", 0.0)
    assert c.center_deg + c.amplitude_deg <= c.settings.servo_range_deg


def test_pacer_schedule_with_a_fake_clock():
    now = [0.0]
    pacer = Pacer(100.0, clock=lambda: now[0], sleep=lambda s: now.__setitem__(0, now[0] + s))
    pacer.start()
    assert pacer.realtime_factor() == 1.0  # nothing served yet: not "behind"
    pacer.wait()
    now[0] += 0.009  # the screen samples just before the next tick is due
    assert pacer.realtime_factor() == pytest.approx(1.0, abs=1e-9)  # not 1/2 on tick 1
    for _ in range(99):
        pacer.wait()
    assert pacer.realtime_factor() == pytest.approx(1.0, abs=0.01)
    assert pacer.lateness_percentile(99) < 1e-3
    now[0] += 1.0  # a one-second stall: the pacer gives up the missed ticks
    pacer.wait()
    assert pacer.dropped >= 90
    assert pacer.realtime_factor() < 0.6


def test_scripted_run_records_and_replays_exactly(tmp_path):
    keys = tmp_path / "k.txt"
    keys.write_text("0 m\n0 w\n0 w\n0 w\n0 w\n10 a\n15 space\n")
    log = tmp_path / "log.csv"
    sim = Simulator(dt=0.01)
    recorder = Recorder(log)
    session = OperatorSession(sim, OperatorControls(), recorder)
    run_scripted(session, parse_key_script(keys), 25.0)
    assert session.ever_armed
    recorder.close()
    run = read_log(log)
    assert len(run.commands) == 2500
    assert run.states[999, 6] > 0.15  # moving forward at 10 s
    assert run.states[1499, 11] > 0  # turning left
    # Braked: the reversed wave ran until u crossed zero, then flat fins.  What is left is the
    # slow decay of the turn (sway and yaw feed surge through (M + My)·r·v, Eq. 4.7).
    brake_end = next(i for i in range(1500, 2500) if run.commands[i].right.freq_hz == 0.0)
    assert all(c.right.freq_hz < 0 for c in run.commands[1500:brake_end])
    assert abs(run.states[brake_end, 6]) < 0.005
    assert abs(run.states[-1, 6]) < 0.05 * run.states[1499, 6]
    again = replay(run, Simulator(dt=0.01))
    assert np.max(np.abs(again - run.states)) <= 1e-9


@pytest.mark.parametrize("text", ["0 w extra\n", "x w\n", "2 w\n1 s\n", "-1 w\n"])
def test_bad_key_scripts(tmp_path, text):
    path = tmp_path / "k.txt"
    path.write_text(text)
    with pytest.raises(InputError, match="k.txt"):
        parse_key_script(path)


def test_controls_start_disarmed_and_a_session_that_never_arms_moves_nothing(tmp_path):
    c = OperatorControls()
    assert not c.armed
    for _ in range(4):
        c.press("w", 0.0)
    assert c.command().right.freq_hz == c.command().left.freq_hz == 0.0
    keys = tmp_path / "k.txt"
    keys.write_text("0 w\n0 w\n1 a\n")
    session = OperatorSession(Simulator(dt=0.01), OperatorControls())
    run_scripted(session, parse_key_script(keys), 3.0)
    assert not session.ever_armed and np.all(session.state == 0.0)


@pytest.mark.parametrize("text, words", [("0 w\n1 v\n", "unknown key 'v'"),
                                         ("1e9 w\n", "beyond the longest session")])
def test_key_script_keys_and_times_are_checked(tmp_path, text, words):
    path = tmp_path / "k.txt"
    path.write_text(text)
    with pytest.raises(InputError, match=words):
        parse_key_script(path)


def _assisted_session(current=None):
    from sim.control.autopilot import Autopilot

    return OperatorSession(Simulator(dt=0.01, current=current), OperatorControls(),
                           autopilot=Autopilot())


def test_heading_hold_keys_turn_the_setpoint_and_space_is_a_true_auto_brake(tmp_path):
    """h holds heading, depth and speed; a/d then move the heading set-point 15° a press;
    SPACE brakes to a stop at the point where it was pressed (the autopilot's min-time brake,
    then it holds the point)."""
    import math

    session = _assisted_session()
    script = [(0.0, "m")] + [(0.0, "w")] * 4 + [(10.0, "h")] + [(10.0, "a")] * 6
    run_scripted(session, script, 40.0)
    assert session.assist_mode == "heading_hold"
    assert math.degrees(session.state[IPSI]) == pytest.approx(90.0, abs=3.0)
    assert "ψ 90°" in session.assist_text()
    pressed_at = session.state[:2].copy()
    assert session.state[IU] > 0.15  # still swimming at the held speed
    run_scripted(session, [(40.0, "space")], 50.0)
    assert session.assist_mode == "auto_brake"
    assert abs(session.state[IU]) < 0.005
    assert np.hypot(*(session.state[:2] - pressed_at)) < 0.02  # stopped within 2 cm of it


def test_station_keeping_from_the_keyboard_holds_against_a_current():
    from sim.model.current import parse_current

    session = _assisted_session(current=parse_current("0.05,0,0"))
    run_scripted(session, [(0.0, "m"), (0.0, "k")], 60.0)
    assert session.assist_mode == "station_keep"
    assert np.hypot(*session.state[:2]) < 0.10
    run_scripted(session, [(60.0, "k")], 61.0)  # k again: manual (flat fins)
    assert session.assist_mode is None and session.command.right.freq_hz == 0.0


def test_disarm_ends_the_assist_and_without_an_autopilot_h_does_nothing():
    session = _assisted_session()
    run_scripted(session, [(0.0, "m"), (0.0, "h"), (1.0, "m")], 2.0)
    assert session.assist_mode is None and not session.controls.armed
    plain = OperatorSession(Simulator(dt=0.01), OperatorControls())
    run_scripted(plain, [(0.0, "m"), (0.0, "h"), (0.0, "w")], 1.0)
    assert plain.controls.assist is None and plain.command.right.freq_hz == 0.25
