"""The pure core of the MAVLink face: stick mapping, failsafe state machine, parameter table,
URL and home parsing -- no sockets, times passed in."""

from __future__ import annotations

import pytest

from protocols.ground import gcs_core as core
from protocols.ground.gcs_bridge import ned_to_global, parse_home
from protocols.ground.gcs_params import BRIDGE_PARAMS, VEHICLE_PARAM_IDS, ParamTable, as_float32
from protocols.links.transport import parse_gcs_url
from sim.core.errors import InputError
from sim.model.params import SPECS, load_preset


def _mapped(**sticks):
    m = core.PilotMapper()
    m.input(core.PilotInput(**sticks), 0.0)
    return m.command()


def test_forward_stick_sets_both_frequencies():
    s = core.PilotSettings()
    full, half, back = _mapped(x=1000), _mapped(x=500), _mapped(x=-1000)
    assert full.right.freq_hz == full.left.freq_hz == s.max_freq_hz
    assert half.right.freq_hz == half.left.freq_hz == s.max_freq_hz / 2
    assert back.right.freq_hz == back.left.freq_hz == -s.max_freq_hz  # reversed wave backs up
    neutral = _mapped()
    assert neutral.right.freq_hz == neutral.left.freq_hz == 0.0
    assert neutral.right.center_deg == 0.0 and neutral.right.amplitude_deg == s.amplitude_deg


def test_yaw_right_speeds_the_left_fin_and_in_place_gives_opposite_waves():
    s = core.PilotSettings()
    spin = _mapped(r=1000)  # right turn in place: the model's r < 0 needs the left fin pushing
    assert spin.left.freq_hz == s.yaw_freq_hz and spin.right.freq_hz == -s.yaw_freq_hz
    turn = _mapped(x=500, r=500)  # differential while running
    assert turn.left.freq_hz > turn.right.freq_hz > 0.0
    assert turn.left.freq_hz - turn.right.freq_hz == pytest.approx(s.yaw_freq_hz)
    mirrored = _mapped(x=500, r=-500)
    assert mirrored == turn.mirrored()


def test_z_below_500_tilts_the_centre_down_for_depth():
    s = core.PilotSettings()
    assert _mapped(z=0).right.center_deg == s.max_center_deg  # θc > 0 descends (Fig. 4.7)
    assert _mapped(z=1000).left.center_deg == -s.max_center_deg
    assert _mapped(z=250).right.center_deg == s.max_center_deg / 2


def test_out_of_range_sticks_are_clipped():
    sample = core.input_from_manual_control(5000, -5000, -3, 9999, 0x1FFFF)
    assert (sample.x, sample.y, sample.z, sample.r, sample.buttons) == (1000, -1000, 0, 1000, 0xFFFF)


def test_an_axis_marked_invalid_is_neutral_not_full_deflection():
    """MANUAL_CONTROL's INT16_MAX means "this axis is not driven": x must not become full
    ahead (it did, clipped to 1000), z is ArduSub's neutral 500."""
    inv = core.INVALID_AXIS
    sample = core.input_from_manual_control(inv, inv, inv, inv, 0)
    assert (sample.x, sample.y, sample.z, sample.r) == (0, 0, 500, 0)
    mixed = core.input_from_manual_control(inv, 300, 700, -200, 0)
    assert (mixed.x, mixed.y, mixed.z, mixed.r) == (0, 300, 700, -200)


def test_buttons_arm_disarm_on_press_only_and_stop_waits_for_centred_sticks():
    s = core.PilotSettings()
    m = core.PilotMapper(s)
    assert m.input(core.PilotInput(buttons=1 << s.arm_button), 0.0) == ["arm"]
    assert m.input(core.PilotInput(buttons=1 << s.arm_button), 0.1) == []  # held: no repeat
    assert m.input(core.PilotInput(buttons=1 << s.disarm_button), 0.2) == ["disarm"]
    m.input(core.PilotInput(x=1000), 0.3)
    assert m.command().right.freq_hz == s.max_freq_hz
    m.input(core.PilotInput(x=1000, buttons=1 << s.stop_button), 0.4)
    assert m.command().right.freq_hz == 0.0
    m.input(core.PilotInput(x=1000), 0.5)  # stick still held: stays stopped
    assert m.command().right.freq_hz == 0.0
    m.input(core.PilotInput(), 0.6)
    m.input(core.PilotInput(x=1000), 0.7)  # centred once: drives again
    assert m.command().right.freq_hz == s.max_freq_hz


def test_brake_reverses_the_waves_until_the_vehicle_stops():
    s = core.PilotSettings()
    m = core.PilotMapper(s)
    m.input(core.PilotInput(x=1000), 0.0)
    m.input(core.PilotInput(buttons=1 << s.brake_button), 1.0, surge_speed=0.5)
    braking = m.command()
    assert braking.right.freq_hz == braking.left.freq_hz == -s.max_freq_hz
    m.tick(1.1, surge_speed=0.2, yaw_rate=0.0)
    assert m.command().right.freq_hz == -s.max_freq_hz
    m.tick(1.5, surge_speed=-0.001, yaw_rate=0.0)  # through zero speed: flat
    assert m.command().right.freq_hz == m.command().left.freq_hz == 0.0


def test_rc_override_uses_ardusub_channels():
    p = core.input_from_rc_override([1500, 1500, 1100, 1900, 1700, 1500, 0, 0], core.PilotInput())
    assert (p.x, p.y, p.z, p.r) == (500, 0, 0, 1000)
    q = core.input_from_rc_override([65535] * 8, p)  # UINT16_MAX: unchanged
    assert q == p
    released = core.input_from_rc_override([0] * 8, p)  # 0: back to neutral
    assert (released.x, released.z, released.r) == (0, 500, 0)


def test_pilot_failsafe_fires_once_at_the_timeout_while_armed():
    fs = core.Failsafes(pilot_timeout_s=3.0)
    assert fs.tick(0.0, armed=False) == []
    assert fs.tick(10.0, armed=False) == []  # disarmed: nothing to protect
    assert fs.tick(10.0, armed=True) == []  # arming restarts the timer
    fs.pilot_input(11.0)
    assert fs.tick(13.99, armed=True) == []
    events = fs.tick(14.0, armed=True)
    assert [e.kind for e in events] == ["pilot_lost"] and events[0].action == "neutral"
    assert len(events[0].text) <= 50
    assert fs.tick(20.0, armed=True) == []  # announced once
    regained = fs.pilot_input(21.0)
    assert [e.kind for e in regained] == ["pilot_regained"]
    fs.pilot_action = core.FS_PILOT_DISARM
    assert fs.tick(24.0, armed=True)[0].action == "disarm"


def test_gcs_failsafe_only_after_a_heartbeat_was_seen():
    fs = core.Failsafes(pilot_action=core.FS_PILOT_DISABLED, gcs_timeout_s=5.0)
    assert fs.tick(100.0, armed=True) == []  # never seen a GCS: no failsafe
    fs.gcs_heartbeat(101.0)
    assert fs.tick(105.99, armed=True) == []
    events = fs.tick(106.0, armed=True)
    assert [(e.kind, e.action) for e in events] == [("gcs_lost", "stop")]
    assert fs.active and fs.tick(200.0, armed=False) == []
    assert [e.kind for e in fs.gcs_heartbeat(201.0)] == ["gcs_regained"]
    fs.gcs_action = core.FS_GCS_DISABLED
    assert fs.tick(300.0, armed=True) == []


class _Bridge:
    def __init__(self):
        self.pilot = core.PilotSettings()
        self.failsafe = core.Failsafes()


def test_every_coefficient_has_a_short_unique_stable_param_id():
    names = [spec.name for spec in SPECS]
    assert sorted(VEHICLE_PARAM_IDS) == sorted(names)
    ids = list(VEHICLE_PARAM_IDS.values()) + [b.param_id for b in BRIDGE_PARAMS]
    assert len(set(ids)) == len(ids)
    assert all(len(i) <= 16 and i == i.upper() and i.isascii() for i in ids)
    # saved GCS parameter files rely on these names (docs/mavlink.md)
    assert VEHICLE_PARAM_IDS["mass_kg"] == "BODY_MASS"
    assert VEHICLE_PARAM_IDS["yaw_lift_arm_body_lengths"] == "HYD_YAW_LIFT_ARM"


def test_param_table_reads_and_checked_writes():
    params = load_preset()
    changed = []
    table = ParamTable(params, _Bridge(), on_vehicle_change=changed.append)
    assert len(table) == len(SPECS) + len(BRIDGE_PARAMS)
    first = table.entry(0)
    assert first.param_id == "BODY_MASS" and first.value == as_float32(params.mass_kg)
    assert table.entry("FIN_RAYS").param_type == 6 and table.entry("FIN_RAYS").value == 17
    entry, problem = table.set("HYD_DRAG_Y", 50.0)
    assert problem is None and entry.value == 50.0 and changed[-1].drag_y_kg_m == 50.0
    assert changed[-1].coefficient("drag_y_kg_m").source.startswith("set over MAVLink")
    for pid, value in (("BODY_MASS", -1.0), ("FIN_RAYS", 20), ("FS_PILOT_INPUT", 1.5),
                       ("FS_PILOT_TIMEOUT", 0.0), ("PILOT_MAX_HZ", float("nan"))):
        before = table.entry(pid).value
        entry, problem = table.set(pid, value)
        assert problem and entry.value == before, pid
    assert table.set("NO_SUCH_PARAM", 1.0) == (None, "unknown parameter NO_SUCH_PARAM")
    board = ParamTable(params, _Bridge(), writable_vehicle=False)
    assert "read-only" in board.set("BODY_MASS", 60.0)[1]
    assert board.set("FS_GCS_ENABLE", 0)[1] is None


def test_gcs_urls_and_home_points():
    assert parse_gcs_url("udpout:127.0.0.1:14550") == ("udpout", "127.0.0.1", 14550)
    assert parse_gcs_url("udpin::14551") == ("udpin", "127.0.0.1", 14551)
    assert parse_gcs_url("tcpin:5760") == ("tcpin", "127.0.0.1", 5760)
    for bad in ("udp:127.0.0.1:14550", "udpout:127.0.0.1:0", "udpin:127.0.0.1:70000",
                "tcpin:host:port", "udpout:127.0.0.1"):
        with pytest.raises(InputError):
            parse_gcs_url(bad)
    assert parse_home("34.8,135.5") == (34.8, 135.5, 0.0)
    for bad in ("34.8", "a,b", "91,0", "0,181", "nan,0"):
        with pytest.raises(InputError):
            parse_home(bad)
    lat, lon, alt = ned_to_global((34.8, 135.5, 0.0), 111.32, 0.0, 2.0)
    assert lat - 34.8 == pytest.approx(0.001, rel=1e-3) and lon == 135.5 and alt == -2.0


def test_pilot_parameters_are_held_against_the_command_envelope():
    """The same limits as a CLI flag: |N| max of the parameter set, θmax + θc within the
    servo range."""
    params = load_preset().replace(max_freq_hz=3.0)
    table = ParamTable(params, _Bridge())
    assert table.set("PILOT_MAX_HZ", 3.0)[1] is None
    assert "above the |N| limit 3 Hz" in table.set("PILOT_MAX_HZ", 4.0)[1]
    assert table.entry("PILOT_MAX_HZ").value == 3.0
    assert "servo range" in table.set("PILOT_AMP_DEG", 70.0)[1]  # 70 + 30 > 90
    assert table.set("PILOT_AMP_DEG", 60.0)[1] is None
    assert "servo range" in table.set("PILOT_CTR_DEG", 35.0)[1]
