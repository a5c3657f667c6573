"""How fast the autopilot's fin commands change (issue 23, item 6): the largest change of N
[Hz], θmax [deg] and θc [deg] between consecutive commands (per 0.01 s model step) and over
0.1 s (one control period), either fin, in each built-in assisted maneuver
(``sim.runs.assist.ASSISTED_MANEUVERS``), beside what the servos can follow.

    python benchmarks/command_slew.py [--only heading-step] [--json F]

The auto-brake's rows include the min-time strategy's own reversed wave, a step the
autopilot sends as it is (at the brake's start; the hold after it is slewed from it).
Prints a table; never gates CI.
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

from sim.model import sixdof
from sim.runs.assist import ASSISTED_MANEUVERS, assisted_scenario, run_assisted  # noqa: E402

FIELDS = ((sixdof.C_NR, sixdof.C_NL, 1.0, "N [Hz]"),
          (sixdof.C_AMP_R, sixdof.C_AMP_L, 180.0 / math.pi, "θmax [deg]"),
          (sixdof.C_CEN_R, sixdof.C_CEN_L, 180.0 / math.pi, "θc [deg]"))


def largest_steps(commands: np.ndarray, every: int) -> list[float]:
    """Per field: the largest |change| between rows ``every`` apart, either fin."""
    out = []
    for right, left, scale, _ in FIELDS:
        a = commands[:, [right, left]] * scale
        out.append(float(np.abs(a[every:] - a[:-every]).max()) if len(a) > every else 0.0)
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--only")
    parser.add_argument("--json")
    args = parser.parse_args(argv)
    rows = []
    print(f"{'maneuver':14s} {'':8s} " + " ".join(f"{f[3]:>11s}" for f in FIELDS)
          + "   (per 0.01 s step | per 0.1 s)")
    for name in ASSISTED_MANEUVERS:
        if args.only and args.only not in name:
            continue
        scenario = assisted_scenario(name)
        start = time.perf_counter()
        result = run_assisted(scenario)
        wall = time.perf_counter() - start
        commands = result.commands[1:]  # row 0 is the segment's placeholder command
        step, period = largest_steps(commands, 1), largest_steps(commands, 10)
        print(f"{name:14s} {'step':8s} " + " ".join(f"{v:11.3f}" for v in step))
        print(f"{'':14s} {'0.1 s':8s} " + " ".join(f"{v:11.3f}" for v in period)
              + f"   ({wall:.1f} s wall)")
        rows.append({"maneuver": name, "per_step": dict(zip([f[3] for f in FIELDS], step, strict=True)),
                     "per_0_1_s": dict(zip([f[3] for f in FIELDS], period, strict=True))})
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
