"""The state estimator's cost per step beside the 6-DOF model's, in one run.

The estimator (``sim.model.estimation.StateEstimator``: filterpy's UKF, 25 sigma points each
integrated by the compiled RK4 step) runs in a board client's reader thread: one prediction
of 10 ms per IMU frame (100 Hz) and one update.  Printed: µs per prediction step, per attitude
update and per depth update, the model's own compiled ``Simulator.step`` in the same process,
and their ratio; the share of one core the filter takes at the IMU's 100 Hz.

    python benchmarks/estimator_step.py [--steps 2000]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from sim.core.commands import FinCommand
from sim.model.estimation import StateEstimator
from sim.model.sixdof import Simulator


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--steps", type=int, default=2000)
    args = parser.parse_args()
    n = args.steps
    sim = Simulator()
    command = FinCommand.both(1.0, 45.0)
    for _ in range(100):  # compiled, warm
        sim.step(command)
    started = time.perf_counter()
    for _ in range(n):
        sim.step(command)
    model_us = 1e6 * (time.perf_counter() - started) / n

    est = StateEstimator()
    est.attitude(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    est.set_command(command, 0.0)
    t = 0.0
    for _ in range(50):
        t += 0.01
        est.attitude(t, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    predict, attitude, depth = [], [], []
    est.pressure(t, 1013.25, disarmed=True)
    for _ in range(n):
        t += 0.01
        a = time.perf_counter()
        est.estimate(t)  # the prediction to t alone
        b = time.perf_counter()
        est.attitude(t, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        c = time.perf_counter()
        est.pressure(t, 1013.3, disarmed=False)
        d = time.perf_counter()
        predict.append(b - a)
        attitude.append(c - b)
        depth.append(d - c)
    p, a, z = (1e6 * float(np.median(x)) for x in (predict, attitude, depth))
    print(f"6-DOF Simulator.step (compiled RK4, 10 ms):     {model_us:8.2f} us")
    print(f"estimator prediction of 10 ms (25 sigma points): {p:8.1f} us  "
          f"({p / model_us:.0f}x the model step)")
    print(f"estimator attitude update (6 values):            {a:8.1f} us")
    print(f"estimator depth update (1 value):                {z:8.1f} us")
    print(f"at 100 Hz IMU + 20 Hz pressure: {100 * (p + a) * 1e-6 * 100 + 100 * z * 1e-6 * 20:.1f} "
          "% of one core")


if __name__ == "__main__":
    main()
