"""Behaviour unchanged across a refactoring: the same figures from an older commit and from
this tree, measured in one run on one machine (the redesign issue's evidence).

For each check the older tree and this one run alternately (before, after), so a busy machine
slows both alike; timings are the benchmarks' own lines, figures are compared exactly:

* ``squidctl brake translational|rotational --format json`` — Tables 3.1/3.2 (every row);
* ``squidctl sim maneuver circle --format json`` — the 1.345 m steady circle (§4.4.1);
* ``squidctl cfd validate --level full --format json`` — every check's measured value;
* ``benchmarks/sim_step.py --quick`` and ``benchmarks/protocol.py`` — their timing lines.

    python benchmarks/before_after.py [REV ...]   # default 4d224a2 (before issue 18), ~6 min a REV

* ``squidctl teleop --keys`` on the in-process model and on the lockstep emulator — the logs
  byte for byte (a board on its own clock, as the sensor-level board, paces to the wall clock
  and is not reproducible run to run even within one tree; it is compared by the failsafe and
  real-robot benchmarks' figures instead).

The older commit is checked out with ``git worktree`` into a temporary directory and imported
from there (``PYTHONPATH``) by this interpreter.  Not a test.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]


def _figures(group: str, d: dict) -> dict:
    """The compared figures of one command's JSON, flat: name -> value."""
    if group == "brake":
        keys = ("stop_time_s", "distance_cm", "heading_change_deg")
        return {f"{r['strategy']} {r['brake_freq_hz']} Hz {k}": r[k]
                for r in d["rows"] for k in keys if k in r}
    if group == "sim":
        return {k: d[k] for k in ("turning_diameter_m", "steady_speed_m_s", "depth_rate_m_s")}
    return {c["name"]: c["measured"] for c in d["checks"]}


def _run(tree: Path | None, args: list[str], cwd: Path | None = None) -> tuple[str, float]:
    """``args`` run by this interpreter with ``tree`` (an older commit's checkout) first on
    the import path, or this tree's own install (``tree`` None).  The older tree is imported
    through PYTHONPATH rather than installed in a venv of its own: a venv built on the base
    interpreter would not see this one's numba (and PYTHONPATH comes before the editable
    install's finder)."""
    env = dict(os.environ)
    if tree is not None:
        env["PYTHONPATH"] = str(tree)
    cmd = [sys.executable, "-m", "squidctl"] + args[1:] if args[0] == "squidctl" \
        else [sys.executable] + args
    t0 = time.perf_counter()
    out = subprocess.run(cmd, cwd=cwd or tree or HERE, env=env, capture_output=True, text=True)
    if out.returncode != 0:
        raise SystemExit(f"{' '.join(args)} failed in {tree or HERE}:\n{out.stderr[-2000:]}")
    return out.stdout, time.perf_counter() - t0


# a key script that arms, swims, turns, dives, brakes (SPACE) and disarms: teleop's whole
# operator path, headless
KEY_SCRIPT = """0.2 m
0.5 w
0.6 w
3.0 a
5.0 s
6.5 d
8.0 space
12.0 m
"""


def _teleop_logs(trees, tmp: Path) -> bool:
    """``teleop --keys`` on the in-process model and on the lockstep emulator (loop://) in
    every tree: the logs byte for byte."""
    keys = tmp / "keys.txt"
    keys.write_text(KEY_SCRIPT)
    same = True
    for target in ("sim", "loop://"):
        digests = []
        for label, tree in trees:
            log = tmp / f"teleop-{label}-{target.strip(':/')}.csv"
            _run(tree, ["squidctl", "teleop", "--target", target, "--keys", str(keys),
                        "--record", str(log), "--format", "json"], cwd=tmp)
            data = log.read_bytes()
            digests.append((label, hashlib.sha256(data).hexdigest()[:16], len(data)))
        ok = len({d for _, d, _ in digests}) == 1
        same &= ok
        print(f"\n$ squidctl teleop --target {target} --keys keys.txt --record LOG")
        for label, digest, size in digests:
            print(f"    {label:<10} sha256 {digest}  {size} bytes")
        print(f"    {'byte-identical' if ok else 'LOGS DIFFER'}")
    return same


def _same(a, b) -> bool:
    """Equal, or both at round-off (|x| < 1e-12: a free-stream residual of 4.2e-15 vs 4.4e-15
    is the same figure)."""
    if a == b:
        return True
    return isinstance(a, float) and isinstance(b, float) and max(abs(a), abs(b)) < 1e-12


def main(argv: list[str]) -> int:
    revs = argv or ["4d224a2"]
    tmp = Path(tempfile.mkdtemp(prefix="before_after_"))
    trees = []
    for k, rev in enumerate(revs):
        old = tmp / f"tree{k}"
        subprocess.run(["git", "-C", str(HERE), "worktree", "add", "-q", "--detach", str(old),
                        rev], check=True)
        trees.append((rev, old))
    try:
        head = subprocess.run(["git", "-C", str(HERE), "rev-parse", "--short", "HEAD"],
                              capture_output=True, text=True).stdout.strip()
        print(f"before: {', '.join(revs)}   after: {head} (+ working tree)   "
              f"load {os.getloadavg()[0]:.1f}")
        same = True
        for args in (["squidctl", "brake", "translational", "--format", "json"],
                     ["squidctl", "brake", "rotational", "--format", "json"],
                     ["squidctl", "sim", "maneuver", "circle", "--format", "json"],
                     ["squidctl", "cfd", "validate", "--level", "full", "--format", "json"]):
            after, ta = _run(None, args)
            da = _figures(args[1], json.loads(after))
            olds = []
            for rev, old in trees:
                out, tb = _run(old, args)
                olds.append((rev, _figures(args[1], json.loads(out)), tb))
            print(f"\n$ {' '.join(args)}   (after {ta:.1f} s; "
                  + "; ".join(f"{rev} {tb:.1f} s" for rev, _, tb in olds) + ")")
            for k, v in da.items():
                cells = []
                for rev, db, _ in olds:
                    if k not in db:
                        cells.append(f"{rev}: (new)")
                    else:
                        ok = _same(db[k], v)
                        same &= ok
                        cells.append(f"{rev}: {'same' if db[k] == v else 'round-off' if ok else repr(db[k])}")
                print(f"    {k:<40} {v!r:<24} " + "  ".join(cells))
        same &= _teleop_logs(trees + [("after", None)], tmp)
        for args in (["benchmarks/sim_step.py", "--quick"],
                     ["benchmarks/protocol.py", "--frames", "50000", "--pings", "500"]):
            for label, tree in trees + [("after", None)]:
                out, t = _run(tree, args, cwd=tree or HERE)
                print(f"\n$ python {' '.join(args)}   [{label}, {t:.1f} s, load "
                      f"{os.getloadavg()[0]:.1f}]")
                print("\n".join("    " + ln for ln in out.strip().splitlines()))
        print("\nfigures identical before and after (round-off aside)" if same
              else "\nSOME FIGURES DIFFER")
        return 0 if same else 1
    finally:
        for _, old in trees:
            subprocess.run(["git", "-C", str(HERE), "worktree", "remove", "--force", str(old)])


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
