"""The assisted-control figures of issue 15, on the default preset and on five perturbed
parameter sets (every drag, lift and added-mass coefficient × U(0.7, 1.3), seeds 1-5), with
the controller always designed on the nominal model.

    python benchmarks/assist_metrics.py [--seeds 1,2,3,4,5] [--json out.json] [--md out.md]
                                        [--plots DIR]

Each figure is printed beside its bound (nominal: the issue's bound; perturbed: twice it)
and as a ratio to it; the wall time of each closed-loop run is printed as a ratio to an
open-loop run of the same simulated length in the same process (the baseline).  Nothing here
gates CI.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from sim.control.autopilot import Autopilot  # noqa: E402
from sim.model.charts import load_chart  # noqa: E402
from sim.model.params import load_preset  # noqa: E402
from sim.runs.assist import assisted_scenario, perturbed_params, run_assisted  # noqa: E402
from sim.runs.runner import builtin_scenario, run_scenario

CURRENT = 0.05  # m/s


def cases():
    """(name, scenario, figures) with figures = [(label, extract(assist), bound, unit)]."""
    def last(a):
        return a[-1]

    heading = assisted_scenario("heading-step")
    depth = assisted_scenario("depth-step", duration_s=200.0)
    # depth hold while swimming at 0.2 m/s in a current at 45° to the track (the current
    # starts at t = 0; the figure is the largest depth error over the last 120 s of 150 s)
    c = CURRENT / math.sqrt(2)
    depth_current = assisted_scenario("depth-step", duration_s=150.0, current=(c, c, 0.0),
                                      depth_m=0.0)
    # the same current during a 1 m depth step: the largest error over the last 120 s of
    # 200 s (from 80 s, after the 2 % settling at ~40 s)
    depth_step_current = assisted_scenario("depth-step", duration_s=200.0, current=(c, c, 0.0))
    station = assisted_scenario("station-keep")  # 0.05 m/s from ahead
    station_oblique = assisted_scenario(
        "station-keep", current=(-CURRENT * math.cos(math.radians(30)),
                                 -CURRENT * math.sin(math.radians(30)), 0.0))
    station_side = assisted_scenario("station-keep", current=(0.0, -CURRENT, 0.0))
    station_vane = assisted_scenario("station-keep", current=(0.0, -CURRENT, 0.0),
                                     weathervane=True)
    brake = assisted_scenario("auto-brake")
    square = assisted_scenario("waypoints", duration_s=260.0)
    return [
        ("heading step 90° at 0.2 m/s", heading, [
            ("overshoot [%]", lambda a: last(a)["heading_deg"]["overshoot_pct"], 5.0),
            ("settling 2% [s]", lambda a: last(a)["heading_deg"]["settling_time_s"], 15.0),
            ("rise 10-90% [s]", lambda a: last(a)["heading_deg"]["rise_time_s"], None),
            ("steady error [deg]", lambda a: abs(last(a)["heading_deg"]["steady_error"]), None),
        ]),
        ("depth step 1 m at 0.2 m/s", depth, [
            ("overshoot [%]", lambda a: last(a)["depth_m"]["overshoot_pct"], 5.0),
            ("steady error [cm]", lambda a: 100 * abs(last(a)["depth_m"]["steady_error"]), 1.0),
            ("settling 2% [s]", lambda a: last(a)["depth_m"]["settling_time_s"], None),
        ]),
        ("depth hold at 0.2 m/s, 0.05 m/s current at 45°", depth_current, [
            ("held ± over the last 120 s [cm]",
             lambda a: 100 * last(a)["depth_m"]["held_max_error"], 2.0),
            ("held for [s]", lambda a: last(a)["depth_m"]["held_for_s"], None),
        ]),
        ("depth step 1 m at 0.2 m/s, 0.05 m/s current at 45°", depth_step_current, [
            ("held ± over the last 120 s [cm]",
             lambda a: 100 * last(a)["depth_m"]["held_max_error"], 2.0),
            ("overshoot [%]", lambda a: last(a)["depth_m"]["overshoot_pct"], 5.0),
            ("steady error [cm]", lambda a: 100 * abs(last(a)["depth_m"]["steady_error"]), 1.0),
        ]),
        ("station keeping, 0.05 m/s current ahead", station, [
            ("max drift after 30 s [m]", lambda a: last(a)["position"]["max_drift_m"], 0.10),
            ("max heading error [deg]",
             lambda a: last(a)["position"]["max_heading_error_deg"], 3.0),
        ]),
        ("station keeping, 0.05 m/s current 30° off the bow", station_oblique, [
            ("max drift after 30 s [m]", lambda a: last(a)["position"]["max_drift_m"], 0.10),
            ("max heading error [deg]",
             lambda a: last(a)["position"]["max_heading_error_deg"], 3.0),
        ]),
        # not a figure the issue asks for: the limit of what the fins can do (docs/assist.md)
        ("station keeping, 0.05 m/s current from the side (limit)", station_side, [
            ("max drift after 30 s [m]", lambda a: last(a)["position"]["max_drift_m"], None),
            ("max heading error [deg]",
             lambda a: last(a)["position"]["max_heading_error_deg"], None),
        ]),
        # ... and with the heading turned into the current (weathervane = true)
        ("station keeping, side current, weathervane", station_vane, [
            ("max drift after 30 s [m]", lambda a: last(a)["position"]["max_drift_m"], 0.10),
        ]),
        ("auto-brake from 0.23 m/s, 2 m ahead", brake, [
            ("stop error [cm]", lambda a: 100 * last(a)["brake"]["stop_error_m"], 2.0),
            ("brake time [s]", lambda a: last(a)["brake"]["brake_duration_s"], None),
            ("min-time predicted [s]", lambda a: last(a)["brake"]["predicted_time_s"], None),
            ("time vs predicted [%]", lambda a: 100 * abs(
                last(a)["brake"]["brake_duration_s"] / last(a)["brake"]["predicted_time_s"]
                - 1), 1.0),
        ]),
        ("4 m square of waypoints at 0.2 m/s", square, [
            ("cross-track RMS [m]", lambda a: last(a)["waypoints"]["cross_track_rms_m"], 0.10),
            ("cross-track max [m]", lambda a: last(a)["waypoints"]["cross_track_max_m"], None),
            ("time to last waypoint [s]", lambda a: last(a)["waypoints"]["time_to_last_s"],
             None),
        ]),
    ]


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--seeds", default="1,2,3,4,5")
    parser.add_argument("--json")
    parser.add_argument("--md")
    parser.add_argument("--plots")
    parser.add_argument("--only", help="run only the cases whose name contains this")
    args = parser.parse_args()
    seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
    nominal = load_preset()
    chart = load_chart("ch4")
    sets = [("nominal", nominal, None)]
    for seed in seeds:
        params, factors = perturbed_params(nominal, seed)
        sets.append((f"seed {seed}", params, factors))
    results = {"uptime": os.getloadavg(), "cases": []}
    for case_index, (name, scenario, figures) in enumerate(cases()):
        if args.only and args.only not in name:
            continue
        duration = scenario.max_duration_s
        started = time.perf_counter()
        run_scenario(builtin_scenario("straight", duration_s=duration))
        baseline = time.perf_counter() - started
        row = {"case": name, "figures": []}
        per_set = {}
        for label, params, _ in sets:
            pilot = Autopilot(nominal, chart)  # always the nominal design
            started = time.perf_counter()
            result = run_assisted(scenario, params=params, chart=chart, autopilot=pilot)
            wall = time.perf_counter() - started
            per_set[label] = (result, wall)
            if args.plots and label == "nominal":
                from sim.plots.assist import plot_assisted

                os.makedirs(args.plots, exist_ok=True)
                path = os.path.join(args.plots, f"{case_index + 1:02d}-{scenario.name}.png")
                plot_assisted(result, path)
        for fig_label, extract, bound in figures:
            values = {}
            for label, (result, _) in per_set.items():
                try:
                    values[label] = extract(result.assist)
                except (KeyError, TypeError, IndexError):
                    values[label] = None
            perturbed = {k: v for k, v in values.items() if k != "nominal" and v is not None}
            worst = max(perturbed, key=lambda k: perturbed[k]) if perturbed else None
            row["figures"].append({"figure": fig_label, "bound": bound, "values": values,
                                   "worst_seed": worst})
        row["wall_s"] = {k: w for k, (_, w) in per_set.items()}
        row["open_loop_baseline_wall_s"] = baseline
        results["cases"].append(row)
        _print_case(row, [s[0] for s in sets])
    results["factors"] = {label: f for label, _, f in sets if f}
    if args.json:
        with open(args.json, "w", encoding="utf-8") as handle:
            json.dump(results, handle, indent=1)
    if args.md:
        with open(args.md, "w", encoding="utf-8") as handle:
            handle.write(markdown(results, [s[0] for s in sets]))
    print(f"load average at the end: {os.getloadavg()}")


def _fmt(value):
    if value is None:
        return "—"
    return f"{value:.4g}"


def _verdict(value, bound, factor):
    if bound is None or value is None:
        return ""
    return "ok" if value <= bound * factor else "MISS"


def _print_case(row, labels):
    print(f"\n== {row['case']} (wall: nominal {row['wall_s']['nominal']:.1f} s, "
          f"{row['wall_s']['nominal'] / row['open_loop_baseline_wall_s']:.0f}x the open-loop "
          f"baseline {row['open_loop_baseline_wall_s']:.2f} s)")
    for fig in row["figures"]:
        values = fig["values"]
        bound = fig["bound"]
        parts = []
        for label in labels:
            factor = 1.0 if label == "nominal" else 2.0
            ratio = ("" if bound is None or values[label] is None
                     else f" ({values[label] / (bound * factor):.2f} of bound)")
            parts.append(f"{label}: {_fmt(values[label])}{ratio} "
                         f"{_verdict(values[label], bound, factor)}")
        print(f"  {fig['figure']:32s} bound {_fmt(bound)} (×2 perturbed); " + "; ".join(parts)
              + (f"; worst {fig['worst_seed']}" if fig["worst_seed"] else ""))


def markdown(results, labels):
    lines = ["| case | figure | bound (perturbed ×2) | " + " | ".join(labels) + " | worst |",
             "|---|---|---|" + "---|" * len(labels) + "---|"]
    for row in results["cases"]:
        for fig in row["figures"]:
            cells = []
            for label in labels:
                factor = 1.0 if label == "nominal" else 2.0
                value = fig["values"][label]
                mark = _verdict(value, fig["bound"], factor)
                cells.append(_fmt(value) + (" ✗" if mark == "MISS" else ""))
            lines.append(f"| {row['case']} | {fig['figure']} | {_fmt(fig['bound'])} | "
                         + " | ".join(cells) + f" | {fig['worst_seed'] or '—'} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
