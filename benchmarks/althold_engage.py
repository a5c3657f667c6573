"""ALT_HOLD (and STABILIZE's heading) engaged on the way down, as issue 23 reports it, on the
in-process model: the ground-station bridge's loop (``protocols.ground.gcs_bridge``: 50 Hz ticks,
``PilotMapper`` for MANUAL's sticks, ``ArduSubModes`` over ``Autopilot`` otherwise, two 0.01 s
model steps per tick, commands rounded as the wire rounds them) without the sockets.

    python benchmarks/althold_engage.py [--seeds 1,2,3] [--hold 90] [--settle 30] [--json F]

Cases: MANUAL_CONTROL x 700, z 200 for 10 s (swim and dive), optionally 6 s of neutral sticks,
then ALT_HOLD (custom mode 2) with neutral sticks; the same in a 0.05 m/s current from ahead,
from behind and from the side; on three perturbed models (drag, lift, added mass × U(0.7, 1.3),
``sim.runs.assist.perturbed_params``) with the autopilot on the preset; and ALT_HOLD engaged at
rest at the surface.  Figures, the model's true state as the referee:

* held ± [cm]: the largest |depth − depth at engagement| from engagement on;
* rms after settling [cm]: that error's rms from ``--settle`` s after engagement to the end;
* heading rms / max [deg]: ψ − ψ at engagement over the whole hold;
* drift [m]: horizontal distance covered during the hold (ALT_HOLD does not hold position).

The bound is the issue's (5 cm, 2 cm rms, 2°), twice it on the perturbed models.  Prints a
table; never gates CI.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from protocols.client.vehicle import SimVehicle  # noqa: E402
from protocols.ground.gcs_core import PilotInput, PilotMapper, PilotSettings  # noqa: E402
from sim.control.autopilot import Autopilot, wrap_angle  # noqa: E402
from sim.control.pilot_modes import ArduSubModes, Sticks  # noqa: E402
from sim.model import sixdof
from sim.model.current import OceanCurrent  # noqa: E402
from sim.model.params import load_preset  # noqa: E402
from sim.runs.assist import perturbed_params  # noqa: E402

RATE_HZ = 50.0
DT = 0.01
DIVE = PilotInput(x=700, z=200)
NEUTRAL = PilotInput()


def engage_run(dive_s=10.0, neutral_s=0.0, hold_s=90.0, settle_s=30.0, current=None,
               truth_params=None, mode=2, gains=None, dive=DIVE):
    """One session: MANUAL dive for ``dive_s``, neutral MANUAL for ``neutral_s``, then ``mode``
    with neutral sticks for ``hold_s``.  Returns the figures and the per-tick trace."""
    vehicle = SimVehicle(truth_params, "ch4", DT, current=current)
    mapper = PilotMapper(PilotSettings())
    modes = ArduSubModes(Autopilot(load_preset(), "ch4", gains=gains))
    vehicle.arm()
    steps = int(round(1.0 / (RATE_HZ * DT)))
    commands = []

    def tick(sample):
        s = vehicle.state
        mapper.input(sample, vehicle.time, float(s[sixdof.IU]), float(s[sixdof.IR]))
        mapper.tick(vehicle.time, float(s[sixdof.IU]), float(s[sixdof.IR]))
        command = modes.command(vehicle.time, s) if modes.mode != "MANUAL" else None
        if command is None:
            command = mapper.command()
        vehicle.set_command(command)
        commands.append(command)
        vehicle.advance(steps)

    for _ in range(int(round(dive_s * RATE_HZ))):
        tick(dive)
    for _ in range(int(round(neutral_s * RATE_HZ))):
        tick(NEUTRAL)
    s0 = vehicle.state.copy()
    t0 = vehicle.time
    depth0, psi0 = -float(s0[sixdof.IZ]), float(s0[sixdof.IPSI])
    from sim.control.autopilot import depth_rate

    engaged_at = {"depth_m": depth0, "depth_rate_m_s": depth_rate(s0), "u_m_s": float(s0[sixdof.IU]),
                  "w_m_s": float(s0[sixdof.IW]), "pitch_deg": math.degrees(float(s0[sixdof.ITHETA])),
                  "yaw_rate_deg_s": math.degrees(float(s0[sixdof.IR]))}
    problem = modes.set_mode(mode, s0, t0)
    if problem:
        raise SystemExit(problem)
    modes.sticks(Sticks())
    trace = []
    first_hold = len(commands)
    for _ in range(int(round(hold_s * RATE_HZ))):
        tick(NEUTRAL)
        s = vehicle.state
        trace.append((vehicle.time - t0, -float(s[sixdof.IZ]) - depth0,
                      wrap_angle(float(s[sixdof.IPSI]) - psi0), float(s[sixdof.IX]),
                      float(s[sixdof.IY]), float(s[sixdof.IU])))
    trace = np.array(trace)
    err = trace[:, 1]
    settled = trace[:, 0] >= settle_s
    heading = np.degrees(trace[:, 2])
    return {
        "engaged_at": engaged_at,
        "held_cm": float(np.max(np.abs(err)) * 100),
        "rms_settled_cm": float(np.sqrt(np.mean(err[settled] ** 2)) * 100),
        "final_cm": float(err[-1] * 100),
        "heading_rms_deg": float(np.sqrt(np.mean(heading ** 2))),
        "heading_max_deg": float(np.max(np.abs(heading))),
        "drift_m": float(math.hypot(trace[-1, 3] - s0[sixdof.IX], trace[-1, 4] - s0[sixdof.IY])),
    }, trace, commands, first_hold


def command_steps(commands, every=1):
    """The largest change of N [Hz], θmax [deg], θc [deg] (either fin) between commands
    ``every`` ticks apart."""
    def fields(c):
        return np.array([[c.right.freq_hz, c.right.amplitude_deg, c.right.center_deg],
                         [c.left.freq_hz, c.left.amplitude_deg, c.left.center_deg]])
    a = np.array([fields(c) for c in commands])
    if len(a) <= every:
        return [0.0, 0.0, 0.0]
    d = np.abs(a[every:] - a[:-every])
    return [float(d[:, :, k].max()) for k in range(3)]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", default="1,2,3")
    parser.add_argument("--hold", type=float, default=90.0)
    parser.add_argument("--settle", type=float, default=30.0)
    parser.add_argument("--json")
    args = parser.parse_args(argv)
    seeds = [int(s) for s in args.seeds.split(",") if s]
    c = 0.05
    cases = [
        ("dive 10 s, ALT_HOLD", {}, 1.0),
        ("dive 10 s, 6 s neutral, ALT_HOLD", {"neutral_s": 6.0}, 1.0),
        ("dive 10 s, STABILIZE (heading only)", {"mode": 0}, 1.0),
        ("at rest at the surface, ALT_HOLD", {"dive_s": 0.0}, 1.0),
        ("dive turning (r 300), ALT_HOLD", {"dive": PilotInput(x=700, z=200, r=300)}, 1.0),
        ("dive, ALT_HOLD, 0.05 m/s current from ahead",
         {"current": OceanCurrent((-c, 0.0, 0.0))}, 1.0),
        ("dive, ALT_HOLD, 0.05 m/s current from behind",
         {"current": OceanCurrent((c, 0.0, 0.0))}, 1.0),
        ("dive, ALT_HOLD, 0.05 m/s current from the side",
         {"current": OceanCurrent((0.0, c, 0.0))}, 1.0),
        ("dive, 6 s neutral, ALT_HOLD, 0.05 m/s from the side",
         {"neutral_s": 6.0, "current": OceanCurrent((0.0, c, 0.0))}, 1.0),
    ]
    preset = load_preset()
    for seed in seeds:
        params, _ = perturbed_params(preset, seed)
        cases.append((f"dive, ALT_HOLD, perturbed seed {seed}", {"truth_params": params}, 2.0))
        cases.append((f"dive, 6 s neutral, ALT_HOLD, perturbed seed {seed}",
                      {"truth_params": params, "neutral_s": 6.0}, 2.0))
    out = []
    print(f"hold {args.hold:g} s, rms from {args.settle:g} s after engagement; bounds 5 cm, "
          "2 cm rms, 2° rms (x2 perturbed)")
    print(f"{'case':52s} {'depth0':>7s} {'rate0':>7s} {'held±':>7s} {'rms':>6s} "
          f"{'final':>6s} {'ψ rms':>6s} {'ψ max':>6s} {'drift':>6s}  wall")
    for name, kw, factor in cases:
        start = time.perf_counter()
        fig, _, _, _ = engage_run(hold_s=args.hold, settle_s=args.settle, **kw)
        wall = time.perf_counter() - start
        e = fig["engaged_at"]
        ok = fig["heading_rms_deg"] <= 2 * factor
        if kw.get("mode", 2) == 2:  # STABILIZE holds no depth (throttle is a heave force)
            ok = ok and fig["held_cm"] <= 5 * factor and fig["rms_settled_cm"] <= 2 * factor
        print(f"{name:52s} {e['depth_m']:7.3f} {e['depth_rate_m_s']:+7.4f} {fig['held_cm']:7.2f} "
              f"{fig['rms_settled_cm']:6.2f} {fig['final_cm']:+6.2f} {fig['heading_rms_deg']:6.2f} "
              f"{fig['heading_max_deg']:6.2f} {fig['drift_m']:6.2f}  {wall:4.1f} s"
              f"{'' if ok else '  MISS'}")
        out.append({"case": name, "bound_factor": factor, **fig, "wall_s": wall})
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=1)
    print("load average at the end:", os.getloadavg())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
