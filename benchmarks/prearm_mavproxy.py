"""Every pre-arm refusal as MAVProxy prints it (issue 26): for each case a sensor-level board
(`squidctl board emulate --sensors sim:CASE.toml`, the fault injected from its start), `squidctl
mavlink serve` on it, and MAVProxy (driven through a pty with pexpect) typing `arm throttle`;
the lines MAVProxy printed in reply are kept as it printed them, and the board's own status is
read after the refusal to show it never armed.

    pip install mavproxy pexpect; python benchmarks/prearm_mavproxy.py [CASE ...]

SQUID_VENV_BIN names the directory with squidctl and mavproxy.py (default: this checkout's
.venv/bin).  Binds 127.0.0.1 only; about 25 s a case.  Writes the sessions to
/tmp/prearm_out/CASE.log.
"""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import time

import pexpect

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
VENV = os.environ.get("SQUID_VENV_BIN", os.path.join(ROOT, ".venv", "bin")) + os.sep
OUT = "/tmp/prearm_out"


def _fault(sensor: str, kind: str, start_s: float = 0.0, **extra) -> str:
    lines = ["[[fault]]", f'sensor = "{sensor}"', f'kind = "{kind}"', f"start_s = {start_s}",
             "duration_s = 10000.0"]
    lines += [f"{k} = {v}" for k, v in extra.items()]
    return "\n".join(lines) + "\n"


# name -> (sensor file text, MAVProxy lines typed before `arm throttle`, what happens first)
CASES: dict[str, tuple[str, list[str], str | None]] = {
    "leak": (_fault("leak", "detected"), [], None),
    "battery-low": (_fault("battery", "bias", bias=-1.5), [], None),
    # ALT_HOLD taken while the depth sensor works; it drops out before the arm
    "mode-sensor": (_fault("depth", "dropout", start_s=12.0), ["mode ALT_HOLD"], "wait-depth"),
    # every servo write fails (the driver lost its bus): SQUID_FAULT_SERVO_DRIVER; the fault
    # starts after the board's first writes, as a controller that dies in service
    "servo-driver": (_fault("servo", "dropout", start_s=0.5), [], None),
    # the board process stopped (SIGSTOP): its link goes silent
    "board-silent": ("", [], "stop-board"),
    # the same leak, ARMING_CHECK 0: ArduPilot's "checks disabled" -- arms
    "checks-disabled": (_fault("leak", "detected"), ["param set ARMING_CHECK 0"], None),
}


def _free_port(kind) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def run_case(name: str) -> list[str]:
    sensors_text, before, first = CASES[name]
    os.makedirs(os.path.join(OUT, "mp"), exist_ok=True)
    sensors = os.path.join(OUT, f"{name}.toml")
    with open(sensors, "w") as f:
        f.write(sensors_text)
    board_port = _free_port(socket.SOCK_STREAM)
    gcs_port = _free_port(socket.SOCK_DGRAM)
    board = subprocess.Popen([VENV + "squidctl", "board", "emulate", "--listen",
                              f"socket://127.0.0.1:{board_port}", "--sensors", f"sim:{sensors}"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    board.stdout.readline()  # the URL it answers on: it is up
    serve = subprocess.Popen([VENV + "squidctl", "mavlink", "serve", "--target",
                              f"socket://127.0.0.1:{board_port}", "--gcs",
                              f"udpout:127.0.0.1:{gcs_port}", "--duration", "60"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    mp = pexpect.spawn(f"{VENV}mavproxy.py --master=udpin:127.0.0.1:{gcs_port} --no-state "
                       "--streamrate=2", encoding="utf-8", timeout=40, dimensions=(50, 200),
                       cwd=os.path.join(OUT, "mp"))
    log = open(os.path.join(OUT, f"{name}.log"), "w")  # noqa: SIM115
    mp.logfile_read = log
    started = time.time()
    try:
        mp.expect("Detected vehicle")
        mp.expect(r"Received (\d+) parameters")
        for line in before:
            mp.sendline(line)
            time.sleep(1.0)
        if first == "wait-depth":
            time.sleep(max(0.0, 14.0 - (time.time() - started)))
        elif first == "stop-board":
            board.send_signal(signal.SIGSTOP)
            time.sleep(1.5)
        mark = len(_text(log))
        mp.sendline("arm throttle")
        end = time.time() + 4.0
        while time.time() < end:
            try:
                mp.expect(pexpect.TIMEOUT, timeout=0.2)
            except pexpect.EOF:
                break
        printed = _text(log)[mark:]
        if name == "checks-disabled":
            mp.sendline("disarm")
            time.sleep(1.0)
    finally:
        mp.close(force=True)
        log.close()
        if first == "stop-board":
            board.send_signal(signal.SIGCONT)
        serve.send_signal(signal.SIGINT)
        try:
            serve.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            serve.kill()
        board_status = _board_armed(board_port) if first != "stop-board" else "(stopped)"
        board.send_signal(signal.SIGINT)
        try:
            board.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            board.kill()
    lines = [ln.strip() for ln in re.sub(r"\x1b\[[0-9;?]*[A-Za-z]", "", printed).splitlines()]
    keep = [ln for ln in lines if re.search(r"PreArm|ARM|arm|DENIED|ACCEPTED|Arming", ln)
            and "arm throttle" not in ln]
    return keep + [f"(board status afterwards: {board_status})"]


def _text(log) -> str:
    log.flush()
    with open(log.name) as f:
        return f.read()


def _board_armed(port: int) -> str:
    """The board's own armed flag after the try, read by a second client's `board status`
    (the board serves one controller: read after mavlink serve has let go)."""
    time.sleep(0.5)
    run = subprocess.run([VENV + "squidctl", "board", "status", "--target",
                          f"socket://127.0.0.1:{port}", "--format", "json"],
                         capture_output=True, text=True, timeout=30, cwd=ROOT)
    match = re.search(r'"armed":\s*(true|false)', run.stdout)
    return f"armed={match.group(1)}" if match else (run.stderr.strip() or run.stdout.strip())


def main(names: list[str]) -> None:
    for name in names or list(CASES):
        print(f"## {name}")
        for line in run_case(name):
            print(f"    {line}")
        sys.stdout.flush()


if __name__ == "__main__":
    main(sys.argv[1:])
