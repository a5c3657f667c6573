"""MAVProxy (driven through a pty with pexpect, commands typed after the heartbeat) switches
`squidctl mavlink serve` to ALT_HOLD and POSHOLD; prints the positions it reported and writes
the session to /tmp/assist_out/mavproxy_session.log (docs/assist.md has the transcript).

    pip install mavproxy pexpect; python benchmarks/assist_mavproxy.py

SQUID_VENV_BIN names the directory with squidctl and mavproxy.py (default: this checkout's
.venv/bin).  Binds 127.0.0.1 only; about 90 s.
"""

from __future__ import annotations

import os
import re
import socket
import subprocess
import time

import pexpect

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
VENV = os.environ.get("SQUID_VENV_BIN", os.path.join(ROOT, ".venv", "bin")) + os.sep
OUT = "/tmp/assist_out"


def main():
    os.makedirs(os.path.join(OUT, "mp"), exist_ok=True)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    serve = subprocess.Popen([VENV + "squidctl", "mavlink", "serve", "--gcs",
                              f"udpout:127.0.0.1:{port}", "--duration", "90", "--format", "json"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    mp = pexpect.spawn(f"{VENV}mavproxy.py --master=udpin:127.0.0.1:{port} --no-state "
                       "--streamrate=4", encoding="utf-8", timeout=30, dimensions=(50, 200),
                       cwd=os.path.join(OUT, "mp"))
    mp.logfile_read = open(os.path.join(OUT, "mavproxy_session.log"), "w")  # noqa: SIM115

    def pause(seconds):
        end = time.time() + seconds
        while time.time() < end:
            try:
                mp.expect(pexpect.TIMEOUT, timeout=0.2)
            except pexpect.EOF:
                break

    def typed(line):
        mp.logfile_read.write(f"\n### >>> {line}\n")
        mp.sendline(line)

    def position():
        typed("status LOCAL_POSITION_NED")
        mp.expect(r"LOCAL_POSITION_NED \{[^}]*\}")
        return tuple(float(re.search(rf"{axis} : ([-0-9.e]+)", mp.after).group(1))
                     for axis in ("x", "y", "z"))

    mp.expect("Detected vehicle")
    mp.expect("MANUAL>")
    mp.expect(r"Received (\d+) parameters")
    typed("mode ALT_HOLD")
    mp.expect("ALT_HOLD>")
    typed("arm throttle")
    mp.expect("ARMED")
    typed("rc 5 1900")  # ArduSub's forward channel
    pause(12)
    p0 = position()
    pause(20)
    p1 = position()
    typed("rc 5 1500")
    typed("mode POSHOLD")
    mp.expect("POSHOLD>")
    p2 = position()
    pause(25)
    p3 = position()
    pause(15)
    p4 = position()
    typed("disarm")
    pause(2)
    mp.close(force=True)
    _, err = serve.communicate(timeout=120)
    print(f"ALT_HOLD, forward stick, 20 s: NED {p0} -> {p1}; depth change {p1[2] - p0[2]:+.4f} m")
    print(f"POSHOLD engaged near {p2}; after 25 s {p3}, after 40 s {p4}; drift over the last "
          f"15 s {((p4[0] - p3[0]) ** 2 + (p4[1] - p3[1]) ** 2) ** 0.5:.4f} m")
    print(f"serve exit {serve.returncode}; its operator messages:\n{err.strip()}")


if __name__ == "__main__":
    main()
