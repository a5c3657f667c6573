"""sim.operator.failsafe's timers to the millisecond on given times, and the pre-arm checks' order."""

from __future__ import annotations

from sim.operator.failsafe import (
    ARMING_CHECK_BATTERY,
    ARMING_CHECK_SYSTEM,
    ArmingInputs,
    Health,
    HealthFailsafes,
    HealthSettings,
    prearm_failure,
    surface_command,
    tilt_error_deg,
)


def _run(fs, health_at, times, **kw):
    events = []
    for t in times:
        events += fs.tick(t, health_at(t), True, **kw)
    return events


def test_battery_low_acts_once_after_its_timer_and_a_break_restarts_the_timer():
    fs = HealthFailsafes(HealthSettings(batt_low_timer_s=10.0, batt_low_action=2))
    times = [k * 0.01 for k in range(2001)]
    # low from 1.0 s, a 0.2 s recovery at 5.0 s: the timer restarts at 5.2 -> acts at 15.2
    events = _run(fs, lambda t: Health(voltage_v=8.0 if t < 1.0 or 5.0 <= t < 5.2 else 6.9),
                  times)
    low = [e for e in events if e.kind == "battery_low"]
    assert len(low) == 1 and abs(low[0].at_s - 15.2) < 1e-9
    assert low[0].action == "disarm" and low[0].text.startswith("Battery 1 is low 6.90V")


def test_critical_preempts_low_and_off_thresholds_never_fire():
    fs = HealthFailsafes(HealthSettings(batt_low_timer_s=1.0, batt_crt_volt=6.5,
                                        batt_crt_action=3))
    events = _run(fs, lambda t: Health(voltage_v=6.0), [k * 0.1 for k in range(30)])
    assert [e.kind for e in events] == ["battery_critical"] and events[0].action == "surface"
    off = HealthFailsafes(HealthSettings(batt_low_volt=0.0))
    assert _run(off, lambda t: Health(voltage_v=1.0), [k * 0.1 for k in range(200)]) == []


def test_leak_warns_at_once_repeats_every_20_s_and_clears_after_2_s_dry():
    fs = HealthFailsafes()
    events = _run(fs, lambda t: Health(leak=1.0 <= t < 45.0), [k * 0.1 for k in range(600)])
    leak = [round(e.at_s, 3) for e in events if e.kind == "leak"]
    assert leak == [1.0, 21.0, 41.0]
    assert events[0].action == "warn" and events[0].text == "Leak Detected"
    cleared = [e for e in events if e.kind == "leak_cleared"]
    assert len(cleared) == 1 and abs(cleared[0].at_s - 46.9) < 1e-6  # 2 s after the last wet 44.9


def test_enclosure_and_crash_need_two_seconds_and_crash_only_in_a_stabilised_mode():
    fs = HealthFailsafes(HealthSettings(press_action=1, crash_action=2))
    times = [k * 0.01 for k in range(500)]
    events = _run(fs, lambda t: Health(enclosure_pressure_pa=110000.0 if t >= 1.0 else 101325.0),
                  times, tilt_error_deg=45.0, stabilised=True)
    at = {e.kind: round(e.at_s, 3) for e in events}
    assert at == {"pressure": 3.0, "crash": 2.0}
    manual = HealthFailsafes(HealthSettings(crash_action=2))
    assert _run(manual, lambda t: Health(), times, tilt_error_deg=45.0, stabilised=False) == []
    assert abs(tilt_error_deg(0.0, 0.5236) - 30.0) < 0.01


def test_depth_loss_is_said_once_and_only_for_a_sensor_that_was_there():
    fs = HealthFailsafes()
    assert fs.tick(0.0, Health(), True, depth_fresh=False) == []  # never had one
    fs.tick(0.1, Health(), True, depth_fresh=True)
    first = fs.tick(0.2, Health(), True, depth_fresh=False)
    assert [e.text for e in first] == ["Depth sensor error!"]
    assert fs.tick(0.3, Health(), True, depth_fresh=False) == []


def test_surface_climbs_while_under_and_stops_at_the_surface_or_without_a_depth():
    climb = surface_command(2.0)
    assert climb.right.center_deg < 0 and climb.right.freq_hz > 0  # θc < 0 rises (Fig. 4.7)
    assert surface_command(0.1) is None and surface_command(None) is None


def test_prearm_names_the_first_failing_check_and_arming_check_relaxes_it():
    low = Health(voltage_v=6.8, leak=False)
    assert prearm_failure(ArmingInputs(False, "silent 0.6 s", low)) == \
        "PreArm: Board not answering: silent 0.6 s"
    assert prearm_failure(ArmingInputs(True, None, Health(voltage_v=8.0, leak=True))) == \
        "PreArm: Leak Detected"
    assert prearm_failure(ArmingInputs(True, None, low)).startswith(
        "PreArm: Battery 1 6.80V below arming 7.00V")
    assert prearm_failure(ArmingInputs(True, None, low), arming_check=0) is None
    # only the battery bit: the board check is skipped, the battery one kept
    assert "Battery" in prearm_failure(ArmingInputs(False, None, low), ARMING_CHECK_BATTERY)
    assert prearm_failure(ArmingInputs(True, None, Health(), "ALT_HOLD needs depth: none")) == \
        "PreArm: ALT_HOLD needs depth: none"


def test_prearm_servo_driver_and_calibration_after_the_leak_and_before_the_battery():
    low = Health(voltage_v=6.8, leak=False)

    def arm(health=low, driver=True, calibrated=True, check=1):
        return prearm_failure(ArmingInputs(True, None, health, None, 7.0, driver, calibrated),
                              check)

    assert arm(driver=False) == "PreArm: Servo driver unhealthy"
    assert arm(driver=None) == "PreArm: Servo driver health unknown"  # never taken as healthy
    assert arm(calibrated=False) == "PreArm: Servo calibration not loaded"
    assert arm(calibrated=None) == "PreArm: Servo calibration unknown"
    # the order: board answering, leak, servo driver, calibration, battery
    assert arm(Health(voltage_v=6.8, leak=True), False, False) == "PreArm: Leak Detected"
    assert arm(driver=False, calibrated=False) == "PreArm: Servo driver unhealthy"
    assert prearm_failure(ArmingInputs(False, "silent 0.6 s", low, None, 7.0, False, False)) == \
        "PreArm: Board not answering: silent 0.6 s"
    assert arm().startswith("PreArm: Battery 1 ")  # both pass: the next check speaks
    # ARMING_CHECK: the system bit covers them; without it (only the battery bit) they are
    # skipped, with it alone they stay; 0 skips everything
    assert arm(driver=False, calibrated=False, check=ARMING_CHECK_BATTERY).startswith(
        "PreArm: Battery 1 ")
    assert arm(Health(voltage_v=8.0), False, check=ARMING_CHECK_SYSTEM) == \
        "PreArm: Servo driver unhealthy"
    assert arm(driver=None, calibrated=None, check=0) is None
    assert all(len(arm(driver=d, calibrated=c)) <= 50  # one STATUSTEXT each
               for d, c in ((False, True), (None, True), (True, False), (True, None)))
    # the in-process model's inputs (the defaults): no servos, nothing to refuse on them
    assert prearm_failure(ArmingInputs(True, None, Health(voltage_v=8.0))) is None
