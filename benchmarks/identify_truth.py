"""System identification against a known truth, end to end through the CLI (issue 16).

For each seed:

1. a "truth" parameter file and chart: every coefficient ``--estimate all-hydro`` fits (Cx,
   Cy, Cz, Cφ, Cθ, Cψ, C_yuv, C_zuw of the model4 preset, the Kx and Ky scales of chart ch4)
   scaled by a seeded factor in 0.7-1.3.  The preset's C_yuv is 0 (calibrated onto its
   bound), which no factor moves, so its truth is the factor times 10 kg/m.  The tail-lift
   slope stays at Eq. 4.19's 0.161 (it is not in all-hydro);
2. three excitation plans from ``squidctl sim excite`` (300 s each, box 8×4×4 m, designed on
   the *base* model as a user would): two to fit (10 min of logs), one held out;
3. ``squidctl sim run PLAN --params truth.toml --chart truth_chart.toml --out raw.csv``
   (10 Hz: the plans log every 10th 0.01 s step);
4. positions-only logs: time, X, Y, Z, φ, θ, ψ and the commands, with Gaussian noise of
   σ 5 mm on the positions and 0.5° on the angles (velocity columns dropped);
5. ``squidctl sim identify FIT1 FIT2 --holdout HOLD --estimate all-hydro --format json``
   from the base preset, timed as a whole process.

Printed: per coefficient the truth, the estimate, the error and whether the truth is inside the
95% interval; the hold-out replay error of the fitted and the base model; the wall time; the
issue's criteria (drag within 5%, C_yuv and C_zuw within 15%, truths inside their intervals,
hold-out ratio ≤ 1/5, ≤ 60 s).

    python benchmarks/identify_truth.py                 # seeds 1 2 3, ~2-4 min on 2 cores
    python benchmarks/identify_truth.py --seeds 4 --keep /tmp/idt   # keep the files
    python benchmarks/identify_truth.py --heading-offset both  # each fit without and with
                                        # --heading-offset, on the same logs (no bias in them)

Not a test.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HYDRO = ("drag_x_kg_m", "drag_y_kg_m", "drag_z_kg_m", "roll_damping_kg_m2",
         "pitch_damping_kg_m2", "yaw_damping_kg_m2", "lift_yuv_kg_m", "lift_zuw_kg_m")
CHART_SCALES = ("kx_scale", "ky_scale")
DRAG = HYDRO[:6]
LIFT = ("lift_yuv_kg_m", "lift_zuw_kg_m")
C_YUV_REFERENCE = 10.0  # kg/m: the truth's C_yuv is factor × this (the preset has 0)
KEEP_COLUMNS = ("time_s", "X_m", "Y_m", "Z_m", "phi_deg", "theta_deg", "psi_deg",
                "right_freq_hz", "right_amplitude_deg", "right_center_deg", "left_freq_hz",
                "left_amplitude_deg", "left_center_deg", "caudal_deg", "bg_m")


def squidctl(*args: str) -> str:
    exe = Path(sys.executable).with_name("squidctl")
    done = subprocess.run([str(exe), *args], capture_output=True, text=True,
                          env={**os.environ, "COLUMNS": "160"})
    if done.returncode != 0:
        raise SystemExit(f"squidctl {' '.join(args)} failed: {done.stderr.strip()}")
    return done.stdout


def truth_files(params_path: Path, chart_path: Path, seed: int) -> dict[str, float]:
    from dataclasses import replace

    from sim.model.charts import load_chart
    from sim.model.params import dumps_toml, load_preset

    base = load_preset()
    chart = load_chart("ch4")
    rng = np.random.default_rng(1000 + seed)
    factors = rng.uniform(0.7, 1.3, len(HYDRO) + len(CHART_SCALES))
    values = {}
    for key, factor in zip(HYDRO, factors, strict=False):
        reference = getattr(base, key) or C_YUV_REFERENCE
        values[key] = float(reference * factor)
    source = f"synthetic truth, seed {seed} (benchmarks/identify_truth.py)"
    params_path.write_text(dumps_toml(base.replace(source=source, **values)), encoding="utf-8")
    scales = {key: float(getattr(chart, key) * factor)
              for key, factor in zip(CHART_SCALES, factors[len(HYDRO):], strict=True)}
    chart_path.write_text(replace(chart, name="truth", source=source, **scales).to_toml(),
                          encoding="utf-8")
    return {**values, **scales}


def noisy_log(raw: Path, out: Path, rng: np.random.Generator) -> float:
    """Positions-only copy of ``raw`` with the issue's noise; returns max |X|, |Y|, |Z|."""
    from sim.runs.scenario import read_csv  # the run file's own reader (end-of-file line and all)

    columns = read_csv(raw)
    table = np.column_stack([columns[c] for c in KEEP_COLUMNS])
    extent = np.abs(table[:, 1:4]).max(axis=0)
    table[:, 1:4] += rng.normal(0.0, 0.005, (len(table), 3))
    table[:, 4:7] += rng.normal(0.0, 0.5, (len(table), 3))
    np.savetxt(out, table, delimiter=",", header=",".join(KEEP_COLUMNS), comments="",
               fmt="%.9g")
    return extent


def run_seed(seed: int, work: Path, duration: float, offset_modes=(False,)) -> list[dict]:
    work.mkdir(parents=True, exist_ok=True)
    truth = truth_files(work / "truth.toml", work / "truth_chart.toml", seed)
    rng = np.random.default_rng(2000 + seed)
    logs, extents = [], []
    for k, role in enumerate(("fit1", "fit2", "holdout")):
        plan = work / f"{role}_plan.toml"
        squidctl("sim", "excite", "--duration", f"{duration:g}", "--seed", str(10 * seed + k),
                 "--out", str(plan), "--format", "json")
        raw = work / f"{role}_raw.csv"
        squidctl("sim", "run", str(plan), "--params", str(work / "truth.toml"), "--chart",
                 str(work / "truth_chart.toml"), "--out", str(raw), "--format", "json")
        log = work / f"{role}.csv"
        extents.append(noisy_log(raw, log, rng))
        logs.append(log)
    runs = []
    for heading_offset in offset_modes:
        started = time.perf_counter()
        out = squidctl("sim", "identify", str(logs[0]), str(logs[1]), "--holdout", str(logs[2]),
                       "--estimate", "all-hydro", "--out", str(work / "fitted.toml"),
                       "--format", "json",
                       "--heading-offset" if heading_offset else "--no-heading-offset")
        wall = time.perf_counter() - started
        runs.append({"seed": seed, "truth": truth, "result": json.loads(out), "wall_s": wall,
                     "extent": np.max(extents, axis=0).tolist(),
                     "heading_offset": heading_offset})
    return runs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    parser.add_argument("--duration", type=float, default=300.0, help="each log [s]")
    parser.add_argument("--keep", type=Path, help="keep the files under this folder")
    parser.add_argument("--heading-offset", choices=("off", "on", "both"), default="off",
                        help="sim identify --heading-offset: off, on, or both on the same logs")
    args = parser.parse_args()
    modes = {"off": (False,), "on": (True,), "both": (False, True)}[args.heading_offset]
    root = args.keep or Path(tempfile.mkdtemp(prefix="identify_truth_"))
    print(f"identification against a known truth (load average {os.getloadavg()[0]:.2f}, "
          f"{os.cpu_count()} cores); logs 2 × {args.duration:g} s fit + {args.duration:g} s "
          f"hold-out at 10 Hz, noise 5 mm / 0.5°")
    verdicts = []
    try:
        for run in (run for number in args.seeds
                    for run in run_seed(number, root / f"seed{number}", args.duration, modes)):
            seed = run["seed"]
            result = run["result"]
            print(f"\nseed {seed}{' --heading-offset' if run['heading_offset'] else ''}: "
                  f"identify wall {run['wall_s']:.1f} s (whole process), "
                  f"{result['iterations']} Jacobians, truth tracks within |X|,|Y|,|Z| ≤ "
                  + ", ".join(f"{v:.2f}" for v in run["extent"]) + " m")
            print(f"  {'coefficient':22s} {'truth':>10s} {'estimate':>10s} {'error':>8s} "
                  f"{'95% interval':>24s}  inside  criterion")
            ok = True
            for key, entry in result["coefficients"].items():
                truth = run["truth"][key]
                estimate = entry["estimate"]
                low, high = entry["ci95"]
                error = estimate / truth - 1
                inside = low <= truth <= high
                limit = 0.05 if key in DRAG else 0.15 if key in LIFT else None
                passed = limit is None or (abs(error) <= limit and inside)
                ok &= passed
                crit = ("—" if limit is None else
                        f"|err| ≤ {limit:.0%} & inside: {'pass' if passed else 'FAIL'}")
                print(f"  {key:22s} {truth:10.4g} {estimate:10.4g} {error:+8.2%} "
                      f"[{low:10.4g}, {high:10.4g}]  {'yes' if inside else 'NO ':3s}     {crit}")
            for kind in ("fit_replay", "holdout_replay"):
                for e in result[kind]:
                    print(f"  {kind:15s} {Path(e['log']).name:12s} position RMS base "
                          f"{e['base_position_rms_m']:.4f} m, fitted "
                          f"{e['fitted_position_rms_m']:.4f} m (ratio "
                          f"{e['fitted_over_base']:.3f}); attitude base "
                          f"{e['base_attitude_rms_deg']:.2f}°, fitted "
                          f"{e['fitted_attitude_rms_deg']:.2f}°"
                          + ("" if e["converged"] else " (an initial-state fit hit its limit)"))
            for entry in result.get("heading_offset") or []:
                print(f"  heading offset  {Path(entry['log']).name:12s} {entry['estimate']:+.3f}° "
                      f"[{entry['ci95'][0]:+.3f}, {entry['ci95'][1]:+.3f}] (truth 0: "
                      f"{'inside' if entry['ci95'][0] <= 0 <= entry['ci95'][1] else 'OUTSIDE'})")
            ratio = result["holdout_replay"][0]["fitted_over_base"]
            for warning in result["warnings"]:
                print(f"  warning: {warning}")
            verdicts.append((f"{seed}{' --heading-offset' if run['heading_offset'] else ''}",
                             ok, ratio <= 0.2, run["wall_s"] <= 60.0))
    finally:
        if args.keep is None:
            shutil.rmtree(root, ignore_errors=True)
    print(f"\nload average now {os.getloadavg()[0]:.2f}")
    for seed, coefficients, holdout, wall in verdicts:
        print(f"seed {seed}: coefficient criteria {'pass' if coefficients else 'FAIL'}; "
              f"hold-out ≤ 1/5 of base {'pass' if holdout else 'FAIL'}; wall ≤ 60 s "
              f"{'pass' if wall else 'FAIL'}")


if __name__ == "__main__":
    main()
