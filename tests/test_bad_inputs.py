"""Every bad input is one line on stderr, exit code 2, quickly, with no traceback (issue: "Ready
for a real robot", item 8).  Each case runs the installed console script in a subprocess, as a
user would; ``python tests/test_bad_inputs.py`` prints the same cases as a table with the
measured wall times."""

from __future__ import annotations

import io
import json
import os
import shutil
import stat
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.slow  # runs the console script for every case (tests/conftest.py)

SQUIDCTL = shutil.which("squidctl")
BINARY = bytes(range(256)) * 4  # not UTF-8 anywhere

# a tank's plain CSV of a straight run: Z, φ, θ constant (what a planar maneuver logs)
PLANAR_LOG = ("time_s,X_m,Y_m,Z_m,phi_deg,theta_deg,psi_deg,right_freq_hz,right_amplitude_deg,"
              "right_center_deg,left_freq_hz,left_amplitude_deg,left_center_deg\n"
              + "".join(f"{0.1 * i:.1f},{0.012 * i:.4f},0,0,0,0,0,1,45,0,1,45,0\n"
                        for i in range(200)))
DEEP_TOML = "a = " + "[" * 5000 + "]" * 5000 + "\n"  # tomllib recurses per level

# (name, arguments, words the one line must hold[, options]); options: "code" (the exit
# code: 1 for a full disk, else 2), "stdout" (a file the output goes to, e.g. "{full}")
CASES = [
    ("binary --params", ["sim", "maneuver", "straight", "--params", "{bin}"], "not a text file"),
    ("binary sim plot", ["sim", "plot", "{bin}"], "not a text file"),
    ("binary chart fit", ["chart", "fit", "{bin}"], "not a text file"),
    ("binary teleop --keys", ["teleop", "--keys", "{bin}"], "not a text file"),
    ("binary teleop --replay", ["teleop", "--replay", "{bin}"], "not a text file"),
    ("sim maneuver --duration 1e9", ["sim", "maneuver", "straight", "--duration", "1e9"], "24 h"),
    ("scenario duration = 1e9", ["sim", "run", "{long_toml}"], "24 h"),
    ("scenario amplitude 120°", ["sim", "run", "{amp_toml}"], "amplitude 120° outside 0..89°"),
    ("brake --dt 1e-7", ["brake", "translational", "--dt", "1e-7"], "outside 0.0001..0.1 s"),
    ("brake --plot out.txt", ["brake", "translational", "--plot", "{dir}/out.txt"], "ending in .png"),
    ("brake --plot a folder", ["brake", "translational", "--plot", "{dir}"], "is a folder"),
    ("sim maneuver --plot adir", ["sim", "maneuver", "straight", "--plot", "{dir}/adir"], ".png"),
    ("--dask without the extra", ["sim", "sweep", "--range", "freq=0.5:1", "--random", "2",
                                  "--duration", "2", "--dask", "tcp://127.0.0.1:9"],
     "pip install 'squidctl[dask]'"),
    ("key script 1e9 w", ["teleop", "--keys", "{k_big}"], "beyond the longest session"),
    ("teleop --duration 1e9", ["teleop", "--keys", "{k}", "--duration", "1e9"], "24 h"),
    ("unknown key in a script", ["teleop", "--keys", "{k_bad}"], "unknown key 'v'"),
    ("teleop --duration -5", ["teleop", "--keys", "{k}", "--duration", "-5"], "> 0 s"),
    ("teleop --duration nan", ["teleop", "--keys", "{k}", "--duration", "nan"], "finite"),
    ("sim maneuver --duration -5", ["sim", "maneuver", "straight", "--duration", "-5"], "> 0 s"),
    ("sim maneuver --duration nan", ["sim", "maneuver", "straight", "--duration", "nan"], "finite"),
    ("fin rays --freq nan", ["fin", "rays", "--freq", "nan"], "non-finite"),
    ("fin rays --freq inf", ["fin", "rays", "--freq", "inf"], "non-finite"),
    ("fin rays --ramp -1", ["fin", "rays", "--ramp", "-1"], "--ramp must be >= 0"),
    ("calibrate target -1", ["sim", "calibrate", "--goal", "circle_diameter_m=-1"], "> 0 m"),
    ("calibrate --coefficient mass_kg", ["sim", "calibrate", "--coefficient", "mass_kg"],
     "measured [body] property"),
    ("--record with --replay", ["teleop", "--replay", "{k}", "--record", "{dir}/x.csv"],
     "--replay takes no --record"),
    ("--joystick with --keys", ["teleop", "--keys", "{k}", "--joystick", "/dev/input/js0"],
     "--joystick drives a live session"),
    ("repeated --brake-freq", ["brake", "translational", "--brake-freq", "1", "--brake-freq", "2"],
     "more than once"),
    ("brake at amplitude 0", ["brake", "translational", "--amplitude", "0"], "give no thrust"),
    ("sim maneuver --right-freq 100", ["sim", "maneuver", "straight", "--right-freq", "100"],
     "exceeds the limit 5 Hz"),
    ("sim maneuver --bg 5", ["sim", "maneuver", "straight", "--bg", "5"], "adjustable range"),
    ("sweep amplitude to 112°", ["sim", "sweep", "--range", "amplitude=40:112", "--random", "20",
                                 "--duration", "2"], "outside 0..89°"),
    ("cfd blasius --tol -1", ["cfd", "blasius", "--tol", "-1"], "0 < tol < 1"),
    ("board emulate --duration -1", ["board", "emulate", "--listen", "socket://127.0.0.1:0",
                                     "--duration", "-1"], "--duration must be"),
    ("board wave --freq 100", ["board", "wave", "--target", "loop://", "--freq", "100"],
     "exceeds the limit 5 Hz"),
    ("board ping --target sim", ["board", "ping", "--target", "sim"], "not a board"),
    # issue 24, item 3: a closed-loop segment is held to the same envelope
    ("closed-loop duration = 1e9", ["sim", "run", "{cl_long}", "--out", "{dir}/cl.csv"], "24 h"),
    ("closed-loop dt = 1e-7", ["sim", "run", "{cl_dt}"], "outside 0.0001..0.1 s"),
    ("closed-loop 3e6 steps", ["sim", "run", "{cl_steps}"], "steps"),
    # issue 24, item 2: a planar log cannot show heave; item 9: a hold-out the fit sees
    ("identify drag_z from a planar log", ["sim", "identify", "{planar}", "--estimate",
                                           "drag_z_kg_m,pitch_damping_kg_m2"],
     "these logs excite none of drag_z_kg_m"),
    ("identify with the fit log as --holdout", ["sim", "identify", "{planar}", "--holdout",
                                                "{planar}"], "is also a fit log"),
    # item 5: a new run does not overwrite an interrupted run's checkpoint
    ("cfd run over another run's checkpoint", ["cfd", "run", "--out", "{ckpt_fins}"],
     "holds a checkpoint of another run (ar 0.2 there, 0.1 now"),
    ("cfd blasius --resume of other settings", ["cfd", "blasius", "--out", "{ckpt_plate}",
                                                "--resume"], "re 5000 there, 10000 now"),
    # item 4: a sweep beyond its stated limits, refused before anything is drawn
    ("sweep --random 1e9", ["sim", "sweep", "--range", "freq=0.5:1.5", "--random", "1000000000",
                            "--duration", "5"], "more than one sweep runs (1e+06)"),
    ("sweep 1e6 runs x 24 h", ["sim", "sweep", "--range", "freq=0.5:1.5", "--random", "1000000",
                               "--duration", "86000", "--dt", "0.1"], "vehicle steps"),
    # item 9: accepted silently before
    ("teleop --current 100,0,0", ["teleop", "--keys", "{k}", "--current", "100,0,0"],
     "a current of 100 m/s is beyond any sea"),
    ("sim run --current 0,0,50", ["sim", "run", "{amp_ok_toml}", "--current", "0,0,50"],
     "a current of 50 m/s"),
    ("fin rays --time 1e308", ["fin", "rays", "--time", "1e308"], "beyond a run's length"),
    # item 8: a fitted chart whose braking quadrant pushes forward
    ("brake --chart that pushes when reversed", ["brake", "translational", "--chart",
                                                 "{pushy}"], "gives no braking force"),
    ("brake rotational --chart that pushes", ["brake", "rotational", "--chart", "{pushy}"],
     "gives no braking force"),
    # item 6: a calibration beyond what a servo takes
    ("calibration min -5000 max 99999 µs", ["board", "servo-test", "--servos", "sim",
                                            "--calibration", "{cal_wide}"],
     "min..max -5000..99999 is outside the hobby-servo pulse range 500..2500"),
    # issue 24, item 1: a path that is not a regular file is written through, never replaced
    ("sim maneuver --out a full device", ["sim", "maneuver", "straight", "--duration", "1",
                                          "--out", "{full}"], "full: cannot write (No space",
     {"code": 1, "warm": ["sim", "maneuver", "straight", "--duration", "1"]}),
    ("sim maneuver --plot a full device", ["sim", "maneuver", "straight", "--duration", "1",
                                           "--plot", "{full_png}"], "cannot write (No space",
     {"code": 1, "warm": ["sim", "maneuver", "straight", "--duration", "1"]}),
    # item 7: every input, files and pipes included
    ("params show --params 5000 deep", ["params", "show", "--params", "{deep}"], "nested too"),
    ("sim run 5000 deep", ["sim", "run", "{deep}"], "nested too deeply"),
    ("chart show 5000 deep", ["chart", "show", "{deep}"], "nested too deeply"),
    ("servo-test --calibration 5000 deep", ["board", "servo-test", "--servos", "sim",
                                            "--calibration", "{deep}"], "nested too deeply"),
    ("params export > a full device", ["params", "export"],
     "cannot write standard output: No space left", {"code": 1, "stdout": "{full}"}),
    ("--format json > a full device", ["params", "show", "--format", "json"],
     "cannot write standard output: No space left", {"code": 1, "stdout": "{full}"}),
    ("table > a full device", ["sim", "maneuvers"],
     "cannot write standard output: No space left", {"code": 1, "stdout": "{full}"}),
]


def _files(folder: Path) -> dict[str, str]:
    files = {
        "bin": BINARY,
        "long_toml": "[[segment]]\nduration = 1e9\nfreq_hz = 1.0\n",
        "amp_toml": "[[segment]]\nduration = 5.0\nfreq_hz = 1.0\namplitude_deg = 120.0\n",
        "k": "0 w\n",
        "k_big": "1e9 w\n",
        "k_bad": "0 w\n1 v\n",
        "deep": DEEP_TOML,
        "planar": PLANAR_LOG,
        "pushy": '[chart]\nname = "pushy"\nkx = [0.02, 0.0025]\nj_min = 0.0\nj_max = 1.0\n',
        "amp_ok_toml": "[[segment]]\nduration = 5.0\nfreq_hz = 1.0\n",
        "cal_wide": 'units = "us"\n[servo."right.r1"]\nmin = -5000.0\nmax = 99999.0\n'
                    'per_unit = 1000.0\n',
        "cl_long": '[[segment]]\nduration = 1e9\nmode = "heading_hold"\nheading_deg = 10.0\n',
        "cl_dt": 'dt = 1e-7\n[[segment]]\nduration = 5.0\nmode = "depth_hold"\ndepth_m = -1\n',
        "cl_steps": '[[segment]]\nduration = 30000.0\nmode = "heading_hold"\nheading_deg = 5\n',
    }
    names = {"dir": str(folder)}
    for name, content in files.items():
        path = folder / name
        path.write_bytes(content if isinstance(content, bytes) else content.encode())
        names[name] = str(path)
    for name, (file, meta) in _CHECKPOINTS.items():  # an interrupted run's checkpoint
        (folder / name).mkdir()
        buffer = io.BytesIO()
        np.savez(buffer, meta=json.dumps(meta))
        (folder / name / file).write_bytes(buffer.getvalue())
        names[name] = str(folder / name)
    for name in ("full", "full_png"):  # copies of /dev/full's node: never the real one
        path = folder / ("full.png" if name == "full_png" else "full")
        if CAN_MKNOD:
            os.mknod(path, 0o666 | stat.S_IFCHR, os.makedev(1, 7))
        names[name] = str(path)
    return names


_CHECKPOINTS = {
    "ckpt_fins": ("fins_checkpoint.npz", {"grid": "coarse", "ar": 0.2, "theta": 30.0, "n": 4.0,
                                          "spp": 40, "re": 10000.0, "b": 0.2, "sweeps": 0}),
    "ckpt_plate": ("checkpoint.npz", {"grid": "coarse", "re": 5000.0, "dt": 0.01}),
}
CAN_MKNOD = hasattr(os, "geteuid") and os.geteuid() == 0 and os.path.exists("/dev/full")


def _needs_device(args, options) -> bool:
    return any("{full" in a for a in [*args, options.get("stdout", "")])


def run_case(args: list[str], folder: Path, options: dict | None = None
             ) -> tuple[int, str, float]:
    options = options or {}
    names = _files(folder)
    argv = [a.format(**names) for a in args]
    stdout = options.get("stdout")
    env = dict(os.environ)
    prefix = [SQUIDCTL]
    if "--dask" in argv:  # the extra not installed: hide it from this one process
        prefix = [sys.executable, "-c", "import sys; sys.modules['distributed'] = None; "
                  "sys.modules['dask'] = None; from squidctl.cli import main; main()"]
    started = time.perf_counter()
    with open(stdout.format(**names), "w") if stdout else open(os.devnull, "w") as sink:
        done = subprocess.run(prefix + argv, stdout=sink if stdout else subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True, timeout=60, env=env,
                              cwd=folder)
    return done.returncode, done.stderr, time.perf_counter() - started


@pytest.mark.skipif(SQUIDCTL is None, reason="the squidctl console script is not installed")
@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_bad_input_is_one_line_exit_2_quickly(tmp_path, case):
    name, args, words, options = (*case, {}) if len(case) == 3 else case
    if _needs_device(args, options) and not CAN_MKNOD:
        pytest.skip("a copy of /dev/full's node needs root (mknod)")
    if "warm" in options:
        # a run that fails only when it writes runs first: its kernels compile on a fresh
        # clone's first start (numba caches them), so the quick failure is timed warm
        warm = tmp_path / "warm"
        warm.mkdir()
        run_case(options["warm"], warm)
    code, stderr, wall = run_case(args, tmp_path, options)
    expected = options.get("code", 2)
    assert code == expected, stderr
    assert "Traceback" not in stderr
    lines = [line for line in stderr.splitlines() if not line.startswith("squidctl: warning:")]
    prefix = "squidctl: error: " if expected == 2 else "squidctl: failed: "
    assert len(lines) == 1 and lines[0].startswith(prefix), stderr
    assert words in lines[0]
    assert wall < 5.0, f"{wall:.2f} s"


if __name__ == "__main__":  # the closing note's table
    import tempfile

    print("| input | exit | wall s | message |\n|---|---|---|---|")
    for case in CASES:
        name, args, _, options = (*case, {}) if len(case) == 3 else case
        if _needs_device(args, options) and not CAN_MKNOD:
            continue
        with tempfile.TemporaryDirectory() as folder:
            code, stderr, wall = run_case(args, Path(folder), options)
        message = stderr.strip().splitlines()[-1] if stderr.strip() else ""
        print(f"| {name} | {code} | {wall:.2f} | {message.replace('|', '/')} |")
