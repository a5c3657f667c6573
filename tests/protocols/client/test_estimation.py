"""The state estimator (sim.model.estimation) on what a board measures: the simulated sensors'
frames (protocols.board.sensors.simulated) through the real codec into the filter, on the model's
own time (no wall clock), scored against the model's true state, which the filter never sees."""

from __future__ import annotations

import math

import numpy as np
import pytest

from protocols.board.sensors.simulated import SensorConfig, SimulatedSensors
from protocols.client.vehicle import measurement_into
from protocols.wire import codec
from sim.core.commands import FinCommand
from sim.model.estimation import Estimate, Quality, StateEstimator
from sim.model.sixdof import Simulator


def _fly(schedule, config=None, board_params=None, current=None, est_params=None, dt=0.01):
    """(times, true states, estimates) of ``schedule`` [(seconds, FinCommand)] flown on the
    model with the sensors' frames encoded, decoded and fed to a fresh estimator."""
    sim = Simulator(board_params, dt=dt, current=current)
    sensors = SimulatedSensors(config or SensorConfig.load())
    encoder, parser = codec.Encoder(), codec.Parser()
    est = StateEstimator(est_params)
    t = 0.0
    times, truth, estimates = [], [], []
    for _ in range(100):  # 1 s disarmed at the surface: the surface pressure is taken
        t += dt
        for frame in sensors.sample(t, sim.state):
            data = encoder.encode(frame)
            for r in parser.feed(data):
                measurement_into(est, r.msg, disarmed=True, board_now=t)
    for seconds, command in schedule:
        est.set_command(command, t)
        for _ in range(int(round(seconds / dt))):
            sim.step(command)
            t += dt
            for frame in sensors.sample(t, sim.state):
                data = encoder.encode(frame)
                for r in parser.feed(data):
                    measurement_into(est, r.msg, disarmed=False, board_now=t)
            times.append(t)
            truth.append(sim.state)
            estimates.append(est.estimate(t))
    return np.array(times), np.array(truth), estimates


STRAIGHT_TURN_BRAKE = [(15.0, FinCommand.both(1.0, 45.0)),
                       (8.0, FinCommand.differential(1.0, 0.5, 45.0)),
                       (1.2, FinCommand.both(-1.0, 45.0)),
                       (4.0, FinCommand.both(0.0))]


@pytest.mark.slow  # a long physics run (over 2 s on one core)
def test_imu_and_depth_give_surge_speed_depth_and_attitude():
    times, truth, estimates = _fly(STRAIGHT_TURN_BRAKE)
    mean = np.array([e.mean for e in estimates])
    u_rms = math.sqrt(np.mean((mean[:, 6] - truth[:, 6]) ** 2))
    z_rms = math.sqrt(np.mean((mean[:, 2] - truth[:, 2]) ** 2))
    assert u_rms <= 0.02, u_rms  # issue 23: ≤ 0.02 m/s over straight, turn and brake
    assert z_rms <= 0.005, z_rms  # depth from pressure: millimetres
    # the heading carries the BNO055's bias (2° clockwise, as a compass reads: ψ, which
    # turns left, reads 2° less) and drift: the estimate follows the sensor
    psi_err = np.degrees(mean[:, 5] - truth[:, 5])
    assert abs(np.median(psi_err) + 2.0) < 1.0
    last = estimates[-1]
    assert last.quality[2] == Quality.MEASURED and last.quality[6] == Quality.ESTIMATED
    assert not last.fresh("position") and last.sigma[0] > 0  # dead reckoning: no fix


def test_a_position_fix_bounds_the_drift_and_a_dvl_measures_the_speed():
    config = SensorConfig.load(dvl={"enabled": True}, position={"enabled": True})
    times, truth, estimates = _fly(STRAIGHT_TURN_BRAKE, config)
    mean = np.array([e.mean for e in estimates])
    drift = np.hypot(mean[:, 0] - truth[:, 0], mean[:, 1] - truth[:, 1])
    assert drift[len(drift) // 2:].max() < 0.1, drift.max()
    u_rms = math.sqrt(np.mean((mean[:, 6] - truth[:, 6]) ** 2))
    assert u_rms < 0.01
    assert estimates[-1].quality[6] == Quality.MEASURED and estimates[-1].fresh("position")


def test_a_sensor_dropout_makes_its_components_unknown_not_stale():
    config = SensorConfig.load(fault=[{"sensor": "depth", "kind": "dropout", "start_s": 5.0,
                                       "duration_s": 3.0}])
    times, truth, estimates = _fly([(10.0, FinCommand.both(1.0, 45.0))], config)
    z_quality = np.array([e.quality[2] for e in estimates])
    during = (times > 5.0 + 0.5) & (times < 8.0)  # 0.5 s after the last reading: unknown
    assert np.all(z_quality[during] == Quality.UNKNOWN)
    assert np.all(z_quality[(times > 3.0) & (times < 5.0)] == Quality.MEASURED)
    assert z_quality[-1] == Quality.MEASURED  # back after the dropout
    # unknown once the last reading is older than the source's stale limit (0.4 s)
    lost = times[np.argmax(z_quality == Quality.UNKNOWN)]
    assert 5.0 + 0.3 <= lost <= 5.0 + 0.5


def test_truth_and_unknown_estimates_say_what_they_are():
    e = Estimate.truth(np.arange(12.0), 1.5)
    assert e.all_known and not e.sigma.any() and e.fresh("position")
    u = Estimate.unknown(2.0)
    assert not any(u.valid(i) for i in range(12))
    assert np.all(np.isnan(u.state_or_nan()))


@pytest.mark.slow  # a long physics run (over 2 s on one core)
def test_the_filter_survives_many_turns_in_place():
    """The heading is unwrapped through several turns (the sigma points must not fold it)."""
    times, truth, estimates = _fly([(40.0, FinCommand.differential(1.0, -1.0, 45.0))])
    mean = np.array([e.mean for e in estimates])
    assert abs(truth[-1, 5]) > 4 * math.pi
    assert np.all(np.isfinite(mean))
    assert abs(math.degrees(mean[-1, 5] - truth[-1, 5])) < 5.0


@pytest.mark.parametrize("bias", [0.5])
def test_a_biased_pressure_sensor_shows_as_a_depth_offset(bias):
    config = SensorConfig.load(fault=[{"sensor": "depth", "kind": "bias", "start_s": 0.0,
                                       "duration_s": 100.0, "bias": bias}])
    times, truth, estimates = _fly([(3.0, FinCommand.both(0.0))], config)
    # biased from boot: the surface calibration takes it up (the sensor is only offset)
    assert abs(estimates[-1].mean[2] - truth[-1, 2]) < 0.005
