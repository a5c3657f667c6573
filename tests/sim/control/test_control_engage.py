"""Engaging a hold while the vehicle moves (issue 23): ALT_HOLD after a dive holds the depth
where it was engaged, the heading where it was engaged, also in a current and on a perturbed
model; from rest at the surface nothing moves.

The loop is the ground-station bridge's (protocols.ground.gcs_bridge ``tick``/``_push_command``)
without sockets: 50 Hz, MANUAL's fin command from ``PilotMapper``, the assisted modes'
from ``ArduSubModes``, two 0.01 s model steps per tick.  The model's true state is the
referee; ``benchmarks/althold_engage.py`` prints the full table."""

from __future__ import annotations

import math

import numpy as np
import pytest

from protocols.client.vehicle import SimVehicle
from protocols.ground.gcs_core import PilotInput, PilotMapper
from sim.control.autopilot import Autopilot, wrap_angle
from sim.control.pilot_modes import ArduSubModes, Sticks
from sim.model import sixdof
from sim.model.current import OceanCurrent
from sim.model.params import load_preset
from sim.runs.assist import perturbed_params

DIVE = PilotInput(x=700, z=200)  # the MANUAL_CONTROL: forward 0.7, throttle down
NEUTRAL = PilotInput()


def _session(dive_s=10.0, neutral_s=0.0, hold_s=60.0, mode=2, current=None, truth=None,
             dive=DIVE):
    """(time since engagement, depth − depth at engagement, ψ − ψ at engagement) per tick."""
    vehicle = SimVehicle(truth, "ch4", 0.01, current=current)
    mapper = PilotMapper()
    modes = ArduSubModes(Autopilot(load_preset(), "ch4"))
    vehicle.arm()

    def tick(sample):
        s = vehicle.state
        mapper.input(sample, vehicle.time, float(s[sixdof.IU]), float(s[sixdof.IR]))
        mapper.tick(vehicle.time, float(s[sixdof.IU]), float(s[sixdof.IR]))
        command = modes.command(vehicle.time, s) if modes.mode != "MANUAL" else None
        vehicle.set_command(command if command is not None else mapper.command())
        vehicle.advance(2)

    for _ in range(int(dive_s * 50)):
        tick(dive)
    for _ in range(int(neutral_s * 50)):
        tick(NEUTRAL)
    t0, s0 = vehicle.time, vehicle.state.copy()
    assert modes.set_mode(mode, s0, t0) is None
    modes.sticks(Sticks())
    rows = []
    for _ in range(int(hold_s * 50)):
        tick(NEUTRAL)
        s = vehicle.state
        rows.append((vehicle.time - t0, float(s0[sixdof.IZ] - s[sixdof.IZ]),
                     wrap_angle(float(s[sixdof.IPSI] - s0[sixdof.IPSI]))))
    return np.array(rows), s0


def _figures(rows, settle_s=30.0):
    err = rows[:, 1]
    late = rows[:, 0] >= settle_s
    return float(np.abs(err).max()), float(np.sqrt(np.mean(err[late] ** 2)))


@pytest.mark.parametrize("neutral_s", [0.0, 6.0])
def test_alt_hold_after_a_dive_holds_the_depth_of_engagement(neutral_s):
    rows, s0 = _session(neutral_s=neutral_s)
    # the dive is under way at engagement (sinking in the body frame, nose up, swimming)
    assert -s0[sixdof.IZ] > 0.1 and s0[sixdof.IU] > 0.1 and s0[sixdof.IW] < -0.03
    held, rms = _figures(rows)
    # before: 0.56-0.78 m below and still going after 40 s
    assert held <= 0.05
    assert rms <= 0.02
    assert abs(rows[-1, 1]) < 0.01


def test_alt_hold_after_a_dive_in_a_current():
    rows, _ = _session(current=OceanCurrent((-0.05, 0.0, 0.0)))  # from ahead
    held, rms = _figures(rows)
    assert held <= 0.05 and rms <= 0.02


def test_alt_hold_on_a_perturbed_model_within_twice_the_bounds():
    truth, _ = perturbed_params(load_preset(), 2)  # the fastest sink at engagement of 1-3
    rows, s0 = _session(truth=truth)
    held, rms = _figures(rows)
    assert held <= 0.10 and rms <= 0.04


def test_alt_hold_from_rest_at_the_surface_stays_put():
    rows, _ = _session(dive_s=0.0, hold_s=20.0)
    assert np.abs(rows[:, 1]).max() < 1e-6
    assert np.abs(rows[:, 2]).max() < 1e-6


def test_heading_held_where_engaged_while_turning():
    # turning at engagement (yaw stick 0.3 during the dive): the heading reference used to
    # start with the yaw rate and coast r²/(2·accel) past before turning back (rms 3.9°)
    rows, s0 = _session(hold_s=60.0, dive=PilotInput(x=700, z=200, r=300))
    assert abs(s0[sixdof.IR]) > math.radians(3.0)
    rms = math.degrees(float(np.sqrt(np.mean(rows[:, 2] ** 2))))
    assert rms <= 2.0
    assert math.degrees(abs(rows[-1, 2])) < 0.5
