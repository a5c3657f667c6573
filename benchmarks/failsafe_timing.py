"""Every vehicle failsafe three times through ``mavlink serve`` against the sensor-level
simulated board (tests/mavlink/failsafe_cases.py): the table of docs/mavlink.md, "Failsafes".

    python benchmarks/failsafe_timing.py [--runs 3]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repository (tests package)

from tests.mavlink.failsafe_cases import CASES, run_case  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=3)
    args = ap.parse_args()
    print("| failsafe | fault | parameters | action | onset→action − timeout (s), runs |"
          " fault→onset (s) | STATUSTEXT received | disarmed, fins flat after |")
    print("|---|---|---|---|---|---|---|---|")
    for name, case in CASES.items():
        results = [run_case(name) for _ in range(args.runs)]
        delays = ", ".join(f"{r.delay_s:+.2f}" for r in results)
        onsets = (", ".join(f"{r.onset_after_fault_s:.2f}" for r in results) if case.condition
                  else "0 (the fault)")
        fault = case.fault or {"pilot": "MANUAL_CONTROL stops", "gcs": "GCS HEARTBEAT stops"}[name]
        params = ", ".join(f"{k}={v:g}" for k, v in case.params.items()) or "defaults"
        after = ("disarmed, flat" if all(r.disarmed and r.fins_flat_after for r in results)
                 else "armed (warn)" if not any(r.disarmed for r in results) else
                 f"MIXED {[(r.disarmed, r.fins_flat_after) for r in results]}")
        print(f"| {name} | {fault} | {params} | timeout {case.timeout_s:g} s | {delays} | {onsets} | "
              f"{results[0].statustext} | {after} |", flush=True)


if __name__ == "__main__":
    main()
