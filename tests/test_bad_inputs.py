"""Every bad input is one line on stderr, exit code 2, quickly, with no traceback (issue: "Ready
for a real robot", item 8).  Each case runs the installed console script in a subprocess, as a
user would; ``python tests/test_bad_inputs.py`` prints the same cases as a table with the
measured wall times."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

SQUIDCTL = shutil.which("squidctl")
BINARY = bytes(range(256)) * 4  # not UTF-8 anywhere

# (name, arguments, files to create {name: bytes|str}, words the one line must hold)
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
    ("board wave --freq 100", ["board", "wave", "--target", "sim", "--freq", "100"],
     "exceeds the limit 5 Hz"),
]


def _files(folder: Path) -> dict[str, str]:
    files = {
        "bin": BINARY,
        "long_toml": "[[segment]]\nduration = 1e9\nfreq_hz = 1.0\n",
        "amp_toml": "[[segment]]\nduration = 5.0\nfreq_hz = 1.0\namplitude_deg = 120.0\n",
        "k": "0 w\n",
        "k_big": "1e9 w\n",
        "k_bad": "0 w\n1 v\n",
    }
    names = {"dir": str(folder)}
    for name, content in files.items():
        path = folder / name
        path.write_bytes(content if isinstance(content, bytes) else content.encode())
        names[name] = str(path)
    return names


def run_case(args: list[str], folder: Path) -> tuple[int, str, float]:
    names = _files(folder)
    argv = [a.format(**names) for a in args]
    env = dict(os.environ)
    prefix = [SQUIDCTL]
    if "--dask" in argv:  # the extra not installed: hide it from this one process
        prefix = [sys.executable, "-c", "import sys; sys.modules['distributed'] = None; "
                  "sys.modules['dask'] = None; from squidctl.cli import main; main()"]
    started = time.perf_counter()
    done = subprocess.run(prefix + argv, capture_output=True, text=True, timeout=60, env=env,
                          cwd=folder)
    return done.returncode, done.stderr, time.perf_counter() - started


@pytest.mark.slow
@pytest.mark.skipif(SQUIDCTL is None, reason="the squidctl console script is not installed")
@pytest.mark.parametrize("name, args, words", CASES, ids=[c[0] for c in CASES])
def test_bad_input_is_one_line_exit_2_quickly(tmp_path, name, args, words):
    code, stderr, wall = run_case(args, tmp_path)
    assert code == 2, stderr
    assert "Traceback" not in stderr
    lines = [line for line in stderr.splitlines() if not line.startswith("squidctl: warning:")]
    assert len(lines) == 1 and lines[0].startswith("squidctl: error: "), stderr
    assert words in lines[0]
    assert wall < 5.0, f"{wall:.2f} s"


if __name__ == "__main__":  # the closing note's table
    import tempfile

    print("| input | exit | wall s | message |\n|---|---|---|---|")
    for name, args, _ in CASES:
        with tempfile.TemporaryDirectory() as folder:
            code, stderr, wall = run_case(args, Path(folder))
        message = stderr.strip().splitlines()[-1] if stderr.strip() else ""
        print(f"| {name} | {code} | {wall:.2f} | {message.replace('|', '/')} |")
