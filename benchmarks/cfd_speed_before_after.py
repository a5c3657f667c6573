"""Thesis-grid fin steps, an older commit against this tree, in one run: seconds per step and
whether the fields agree bit for bit (issue 17 item 5: speed without a change of physics).

Each tree runs the same child (this file with ``--child``) in its own process, alternately
(before, after, before, after, ...), so a busy machine slows both alike: ``--steps`` moving-fin
steps (AR 0.1, Θ 30°, n 4, 40 steps a period, after ``--warm`` steps) and as many fixed-grid
steps of the flat-fin reference, on ``--threads`` numba threads (1: what each worker of
``cfd sweep --jobs 2`` gets on 2 cores).  Prints per tree and round the seconds per moving and
per fixed step, then the ratios of the medians, and the largest difference of u, p and the
forces between the trees after the same steps (0: bit-identical).

    python benchmarks/cfd_speed_before_after.py [--rev c95fa15] [--grid thesis] [--steps 5]
        [--warm 2] [--rounds 2] [--threads 1]

The older commit is checked out with ``git worktree`` into a temporary directory and imported
from there (``PYTHONPATH``).  A benchmark, not a test.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]


def child(grid: str, steps: int, warm: int, out: str) -> None:
    import numpy as np

    from cfd.fins import make_fin_solver

    try:
        from cfd.fin_motion import face_centres_k
    except ImportError:                      # before the fins split
        from cfd.fins import face_centres_k

    res, fields = {}, {}
    for name, theta in (("moving", 30.0), ("fixed", 0.0)):
        _, m, s = make_fin_solver(grid, 0.1, theta, 4.0, 40)
        s.precond_refresh_every = 40          # run_fins' schedule (gcd(40, checkpoint 40))
        cf_old = face_centres_k(m.X_prev)
        times = []
        for k in range(warm + steps):
            t0 = time.perf_counter()
            if theta:
                X = m.grid_at(s.t + s.dt)
                cf = face_centres_k(X)
                w = (cf - cf_old) / s.dt
                cf_old = cf
                s.uwall_k[:] = 0.0
                for c in range(3):
                    s.uwall_k[c][s.blocked] = w[..., c][s.blocked]
                s.step(X)
            else:
                s.step()
            s.forces()
            if k >= warm:
                times.append(time.perf_counter() - t0)
        f = s.forces()
        res[name] = float(np.mean(times))
        fields.update({f"{name}_u": s.u, f"{name}_p": s.p,
                       f"{name}_f": np.r_[f.friction, f.pressure]})
    np.savez(out, **fields)
    print(json.dumps(res))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--rev", default="c95fa15", help="the older commit (default: before cfd-speed)")
    ap.add_argument("--grid", default="thesis")
    ap.add_argument("--steps", type=int, default=5)
    ap.add_argument("--warm", type=int, default=2)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.child:
        return child(a.grid, a.steps, a.warm, a.child)
    import numpy as np

    with tempfile.TemporaryDirectory() as tmp:
        old = Path(tmp) / "before"
        subprocess.run(["git", "-C", str(HERE), "worktree", "add", "-q", "--detach", str(old),
                        a.rev], check=True)
        try:
            runs = {"before": [], "after": []}
            for r in range(a.rounds):
                for label, tree in (("before", old), ("after", HERE)):
                    env = dict(os.environ, PYTHONPATH=str(tree),
                               NUMBA_NUM_THREADS=str(a.threads))
                    out = Path(tmp) / f"{label}.npz"
                    p = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--child",
                                        str(out), "--grid", a.grid, "--steps", str(a.steps),
                                        "--warm", str(a.warm)], cwd=tree, env=env,
                                       capture_output=True, text=True)
                    if p.returncode != 0:
                        raise SystemExit(f"{label} failed:\n{p.stderr[-2000:]}")
                    d = json.loads(p.stdout.strip().splitlines()[-1])
                    runs[label].append(d)
                    load = os.getloadavg()[0]
                    print(f"round {r + 1} {label:6s}: moving {d['moving']:.3f} s/step, "
                          f"fixed {d['fixed']:.3f} s/step (load {load:.2f})", flush=True)
            med = {k: {s: float(np.median([d[s] for d in v])) for s in ("moving", "fixed")}
                   for k, v in runs.items()}
            for s in ("moving", "fixed"):
                print(f"{s}: before {med['before'][s]:.3f} s, after {med['after'][s]:.3f} s, "
                      f"after/before {med['after'][s] / med['before'][s]:.2f}")
            b, n = np.load(Path(tmp) / "before.npz"), np.load(Path(tmp) / "after.npz")
            for k in b.files:
                d = float(np.abs(b[k] - n[k]).max())
                print(f"{k}: " + ("bit-identical" if np.array_equal(b[k], n[k])
                                  else f"max |difference| {d:.3e}"))
        finally:
            subprocess.run(["git", "-C", str(HERE), "worktree", "remove", "--force", str(old)],
                           check=False)


if __name__ == "__main__":
    main()
