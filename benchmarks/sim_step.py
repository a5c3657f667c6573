"""How fast the 6-DOF model steps, against its baselines measured in the same run.

Measured (after compilation, best of ``--repeat``):

1. **Compiled RK4, one vehicle**: µs per step of ``sim.model.sixdof.integrate`` (the loop that
   scenario runs use) on the side-fin spiral (all six degrees of freedom move).
2. **Simulator.step**: µs per call of the Python stepping API (what teleop and the board
   emulator call once per tick).
3. **Batched**: vehicle-steps/s of ``sim.runs.sweep.sweep_kernel`` (numba prange, all cores),
   beside the same runs on one core (``sweep_kernel_serial``), and of ``replay_kernel`` (the
   logged-command replays system identification runs, ``sim.ident.identify``) beside its serial
   twin.  The ratio "× one vehicle" is the batched rate over the rate of (1) measured in the
   same interleaved rounds; the issue's goal is ≥ 1.8× on 2 cores.  On a shared machine the
   parallel gain is what the other jobs leave: the load average is printed before and after.
4. **solve_ivp (RK45)** on the same compiled derivative: (a) with ``max_step = dt``, the same
   step size as the fixed RK4 (the per-step comparison), and (b) adaptive at rtol 1e-6,
   which on this smooth model takes steps of ~0.1-0.3 s, for the same simulated time.
5. **numpy reference**: the same RK4 with ``derivative_reference`` (plain numpy).

Ratios are printed against (1).  The issue's goals: ≤ 2 µs per RK4 step, ≥ 10⁶ batched
vehicle-steps/s on 2 cores, ≥ 100× faster than solve_ivp.  Timings depend on what else the
machine runs; rerun on a quiet machine before quoting them.

    python benchmarks/sim_step.py               # ~1 minute on 2 cores
    python benchmarks/sim_step.py --quick       # smaller counts, a few seconds
    python benchmarks/sim_step.py --quick --against 4d224a2   # (1) beside an older commit's

``--against REV`` first times (1) of the commit REV and of this tree (working changes
included), and of this tree with a steady ocean current (``--current``), each in a process of
its own taking turns step block by step block (best of ``--rounds``), and says whether REV and
this tree end the no-current run on the same state to the bit.  Beside it, the same steps
through ``sim.runs.sweep.run_summary``, which calls ``rk4_step_prepared`` once a step (the sweep
and replay kernels' way) instead of looping inside the model.  REV is checked out with
``git worktree`` into a temporary directory and imported from there (``PYTHONPATH``) by this
interpreter, so both trees run on the same numba and numpy.

Not a test.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def interleaved_best(repeat, fns):
    """Best wall time of each function over ``repeat`` rounds, the functions taking turns in
    every round: a burst of load from other jobs then slows all of them alike, so the ratios
    between them hold better than with one block of repeats per function."""
    best = [float("inf")] * len(fns)
    for _ in range(repeat):
        for i, fn in enumerate(fns):
            started = time.perf_counter()
            fn()
            best[i] = min(best[i], time.perf_counter() - started)
    return best


HERE = Path(__file__).resolve().parents[1]

# The compiled-RK4 timing of (1) as a process of its own, run in a tree (this one or an older
# commit's; only API that 4d224a2 already had, plus set_current for a current, under either
# layout of sim/): it compiles,
# prints its sim package's path and the final state's bytes, then times one block of steps
# through integrate and one through sweep.run_summary for every line it reads.
_WORKER = """
import sys, time
import numpy as np
import sim
try:
    from sim.core.commands import FinCommand
    from sim.model import sixdof
    from sim.model.params import load_preset
    from sim.runs import sweep
except ImportError:  # a tree before sim/ was cut into wings (issue 27)
    from sim import sixdof, sweep
    from sim.commands import FinCommand
    from sim.params import load_preset
steps = int(sys.argv[1])
params = load_preset()
p = sixdof.pack_params(params, "ch4")
if len(sys.argv) > 2:
    sixdof.set_current(p, [float(c) for c in sys.argv[2].split(",")])
command = sixdof.pack_command(FinCommand.differential(1.0, 0.5, 45.0, center_deg=15.0), params)
empty, empty_f, previous = np.zeros((0, 12)), np.zeros((0, 4)), np.zeros(12)
def run():
    state = np.zeros(12)
    sixdof.integrate(state, command, p, 0.01, steps, sixdof.STOP_NONE, 0.0, empty, empty_f,
                     0, 0, previous)
    return state
summary = np.empty(15)
def run_summary():
    sweep.run_summary(command, p, 0.01, steps, steps // 6, summary)
run_summary()
print(sim.__file__, run().tobytes().hex(), flush=True)
for _ in sys.stdin:
    started = time.perf_counter()
    run()
    middle = time.perf_counter()
    run_summary()
    print(middle - started, time.perf_counter() - middle, flush=True)
"""


def _worker(tree: Path, steps: int, current: str | None = None) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(tree))
    args = [sys.executable, "-c", _WORKER, str(steps)] + ([current] if current else [])
    return subprocess.Popen(args, cwd=tree, env=env, stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True)


def against(rev: str, steps: int, rounds: int, current: str) -> None:
    """(1) of ``rev`` and of this tree (and this tree with ``current``), interleaved."""
    tmp = Path(tempfile.mkdtemp(prefix="sim_step_"))
    old = tmp / "tree"
    subprocess.run(["git", "-C", str(HERE), "worktree", "add", "-q", "--detach", str(old), rev],
                   check=True)
    try:
        labels = [rev, "this tree", f"this tree, current {current} m/s"]
        workers = [_worker(old, steps), _worker(HERE, steps), _worker(HERE, steps, current)]
        first = [w.stdout.readline().split() for w in workers]
        for label, (where, _), tree in zip(labels, first, (old, HERE, HERE), strict=True):
            if not Path(where).resolve().is_relative_to(tree):
                raise SystemExit(f"{label}: imported sim from {where}, not from {tree}")
        load_before = os.getloadavg()[0]
        best = [[float("inf")] * 2 for _ in workers]
        for _ in range(rounds):
            for i, w in enumerate(workers):
                w.stdin.write("\n")
                w.stdin.flush()
                best[i] = [min(b, float(t)) for b, t in zip(best[i], w.stdout.readline().split(),
                                                           strict=True)]
        for w in workers:
            w.stdin.close()
            w.wait()
        us = [[b / steps * 1e6 for b in pair] for pair in best]
        print(f"compiled RK4 step, {steps} steps a block, best of {rounds} interleaved rounds "
              f"(1-min load average {load_before:.2f} before, {os.getloadavg()[0]:.2f} after)")
        print(f"  {'':<36} {'integrate':>18}            {'sweep.run_summary':>18}")
        for label, (t, ts) in zip(labels, us, strict=True):
            print(f"  {label:<36} {t:8.3f} µs/step {t / us[0][0]:6.3f}× {rev}   "
                  f"{ts:8.3f} µs/step {ts / us[0][1]:6.3f}× {rev}")
        same = first[0][1] == first[1][1]
        print(f"  no current: {rev} and this tree end on the same state "
              f"{'to the bit' if same else '-- NOT to the bit'}\n")
    finally:
        subprocess.run(["git", "-C", str(HERE), "worktree", "remove", "--force", str(old)],
                       check=False)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="small counts (smoke run)")
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--against", metavar="REV",
                        help="first time (1) of commit REV beside this tree's, interleaved")
    parser.add_argument("--rounds", type=int, default=40, help="interleaved rounds of --against")
    parser.add_argument("--current", default="0.1,0.05,0",
                        help="--against's steady current for this tree, earth frame m/s (x,y,z)")
    args = parser.parse_args()
    if args.against:
        against(args.against, 20_000 if args.quick else 200_000, args.rounds, args.current)

    import numba
    from scipy.integrate import solve_ivp

    from sim.core.commands import FinCommand
    from sim.model import sixdof
    from sim.model.params import load_preset
    from sim.runs.sweep import (
        replay_kernel,
        replay_kernel_serial,
        sweep_kernel,
        sweep_kernel_serial,
    )

    params = load_preset()
    p = sixdof.pack_params(params, "ch4")
    command_obj = FinCommand.differential(1.0, 0.5, 45.0, center_deg=15.0)
    command = sixdof.pack_command(command_obj, params)
    dt = 0.01
    steps = 20_000 if args.quick else 200_000
    runs = 200 if args.quick else 2_000
    batch_steps = 1_000 if args.quick else 6_000
    ivp_time = 10.0 if args.quick else 60.0
    numpy_steps = 500 if args.quick else 3_000

    empty = np.zeros((0, sixdof.N_STATE))
    empty_f = np.zeros((0, 4))
    previous = np.zeros(sixdof.N_STATE)

    def compiled():
        state = np.zeros(sixdof.N_STATE)
        sixdof.integrate(state, command, p, dt, steps, sixdof.STOP_NONE, 0.0, empty, empty_f,
                         0, 0, previous)

    compiled()  # compile / load the cache

    sim = sixdof.Simulator(params, "ch4", dt)
    api_steps = steps // 10

    def api():
        sim.reset()
        for _ in range(api_steps):
            sim.step(command_obj)

    api()

    commands = np.tile(command, (runs, 1))
    plist = np.tile(p, (runs, 1))
    out = np.empty((runs, 15))
    sweep_kernel(commands[:2], plist[:2], dt, 10, 5, out[:2])  # compile / load

    sweep_kernel_serial(commands[:2], plist[:2], dt, 10, 5, out[:2])

    def batched():
        sweep_kernel(commands, plist, dt, batch_steps, batch_steps // 6, out)

    def batched_serial():
        sweep_kernel_serial(commands, plist, dt, batch_steps, batch_steps // 6, out)

    # replays: `runs` segments of batch_steps // 10 logged rows at 10 steps per row
    rows = batch_steps // 10
    log_commands = np.tile(command, (runs * rows, 1))
    starts = np.arange(runs) * rows
    stops = starts + rows
    x0 = np.zeros((runs, sixdof.N_STATE))
    replay_out = np.empty((1, runs * rows, sixdof.N_STATE))
    run_set = np.zeros(runs, dtype=np.int64)
    run_segment = np.arange(runs)
    p_rows = p[None, :]

    def replay():
        replay_kernel(x0, starts, stops, log_commands, p_rows, run_set, run_segment, dt, 10,
                      replay_out)

    def replay_serial():
        replay_kernel_serial(x0, starts, stops, log_commands, p_rows, run_set, run_segment, dt,
                             10, replay_out)

    replay()
    replay_serial()

    def rhs(t, y):
        return sixdof.derivative(y, command, p)

    calls = {}

    def ivp_fixed():
        sol = solve_ivp(rhs, (0.0, ivp_time / 10), np.zeros(sixdof.N_STATE), method="RK45",
                        max_step=dt, rtol=1e-6, atol=1e-9)
        calls["fixed_steps"] = len(sol.t) - 1

    def ivp_adaptive():
        sol = solve_ivp(rhs, (0.0, ivp_time), np.zeros(sixdof.N_STATE), method="RK45",
                        rtol=1e-6, atol=1e-9)
        calls["nfev"] = sol.nfev
        calls["steps"] = len(sol.t) - 1


    def numpy_rk4():
        state = np.zeros(sixdof.N_STATE)
        for _ in range(numpy_steps):
            k1 = sixdof.derivative_reference(state, command, p)
            k2 = sixdof.derivative_reference(state + 0.5 * dt * k1, command, p)
            k3 = sixdof.derivative_reference(state + 0.5 * dt * k2, command, p)
            k4 = sixdof.derivative_reference(state + dt * k3, command, p)
            state = state + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)

    load_before = os.getloadavg()[0]
    times = interleaved_best(args.repeat, [compiled, api, batched, ivp_fixed, ivp_adaptive,
                                           numpy_rk4, batched_serial, replay, replay_serial])
    t_rk4 = times[0] / steps
    t_api = times[1] / api_steps
    batched_rate = runs * batch_steps / times[2]
    t_ivp_step = times[3] / calls["fixed_steps"]
    t_ivp_per_sim_step = times[4] / (ivp_time / dt)  # per dt of simulated time
    t_numpy = times[5] / numpy_steps
    serial_rate = runs * batch_steps / times[6]
    replay_steps = runs * (rows - 1) * 10
    replay_rate = replay_steps / times[7]
    replay_serial_rate = replay_steps / times[8]

    threads = numba.get_num_threads()
    print(f"6-DOF model benchmark (cores {os.cpu_count()}, numba threads {threads}, dt {dt} s, "
          f"best of {args.repeat} interleaved rounds, 1-min load average {load_before:.2f} before, "
          f"{os.getloadavg()[0]:.2f} after)")
    print(f"  compiled RK4, one vehicle     {t_rk4 * 1e6:10.3f} µs/step   (goal ≤ 2 µs)")
    print(f"  Simulator.step (Python API)   {t_api * 1e6:10.3f} µs/call   "
          f"({t_api / t_rk4:.1f}× the compiled step)")
    print(f"  batched sweep kernel          {batched_rate:10.3g} vehicle-steps/s "
          f"({runs} vehicles × {batch_steps} steps; goal ≥ 1e6)  "
          f"= {batched_rate * t_rk4:.2f}× one vehicle (goal ≥ 1.8×)")
    print(f"  batched sweep, one core       {serial_rate:10.3g} vehicle-steps/s "
          f"= {serial_rate * t_rk4:.2f}× one vehicle; parallel gain "
          f"{batched_rate / serial_rate:.2f}× on {threads} threads")
    print(f"  batched replay kernel         {replay_rate:10.3g} vehicle-steps/s "
          f"({runs} segments × {rows} logged rows × 10 steps) = {replay_rate * t_rk4:.2f}× one "
          f"vehicle; one core {replay_serial_rate:.3g} ({replay_rate / replay_serial_rate:.2f}× "
          f"parallel gain)")
    print(f"  solve_ivp RK45, max_step = dt {t_ivp_step * 1e6:10.3f} µs/step   "
          f"→ compiled RK4 is {t_ivp_step / t_rk4:.0f}× faster per step (goal ≥ 100×)")
    print(f"  solve_ivp RK45, adaptive      {t_ivp_per_sim_step * 1e6:10.3f} µs per {dt} s "
          f"simulated ({calls['steps']} steps, {calls['nfev']} rhs calls for {ivp_time:g} s)  "
          f"→ compiled RK4 is {t_ivp_per_sim_step / t_rk4:.1f}× faster for the same span")
    print(f"  numpy reference RK4           {t_numpy * 1e6:10.3f} µs/step   "
          f"→ compiled RK4 is {t_numpy / t_rk4:.0f}× faster")


if __name__ == "__main__":
    main()
