"""Nothing lost, nothing passed off as complete: result files are streamed to NAME.partial and
renamed with an end line; an interrupted run leaves the earlier complete file alone."""

import os
import shutil
import signal
import subprocess
import time

import pytest

from sim.core.errors import InputError, SquidError
from sim.core.resultfile import END_LINE, StreamedFile, require_complete, write_atomic
from sim.runs.runner import builtin_scenario, run_scenario
from sim.runs.scenario import read_csv

pytestmark = pytest.mark.slow  # runs the console script and signals it (tests/conftest.py)

SQUIDCTL = shutil.which("squidctl")


def test_a_streamed_file_is_renamed_only_when_complete(tmp_path):
    target = tmp_path / "run.csv"
    target.write_text("the earlier, complete result\n")
    with pytest.raises(KeyboardInterrupt), StreamedFile(target, flush_s=0.0) as out:
        out.write("a,b\n1,2\n")
        assert (tmp_path / "run.csv.partial").read_text() == "a,b\n1,2\n"  # flushed as it goes
        raise KeyboardInterrupt
    assert target.read_text() == "the earlier, complete result\n"
    partial = (tmp_path / "run.csv.partial").read_text()
    with pytest.raises(InputError, match="incomplete"):
        require_complete("run.csv.partial", partial, "run file")
    with StreamedFile(target) as out:
        out.write("a,b\n")
    assert target.read_text().endswith(END_LINE + "\n") and not (tmp_path / "run.csv.partial").exists()


def test_a_run_streams_its_rows_and_reads_back(tmp_path):
    out = tmp_path / "run.csv"
    result = run_scenario(builtin_scenario("brake", duration_s=5.0), out=out)
    columns = read_csv(out)
    assert len(columns["time_s"]) == len(result.time_s)
    assert columns["X_m"][-1] == pytest.approx(result.states[-1, 0], rel=1e-8)
    write_atomic(tmp_path / "small.json", "{}")
    assert (tmp_path / "small.json").read_text() == "{}"
    assert [p.name for p in tmp_path.iterdir()] and not list(tmp_path.glob(".*tmp"))


@pytest.mark.skipif(SQUIDCTL is None, reason="the squidctl console script is not installed")
def test_sigint_during_sim_run_keeps_the_old_file_and_leaves_no_complete_partial(tmp_path):
    out = tmp_path / "run.csv"
    assert subprocess.run([SQUIDCTL, "sim", "maneuver", "straight", "--duration", "2",
                           "--out", str(out)], capture_output=True).returncode == 0
    before = out.read_bytes()
    scenario = tmp_path / "long.toml"
    scenario.write_text("[[segment]]\nduration = 19000.0\nfreq_hz = 1.0\n")  # 1.9e6 steps
    run = subprocess.Popen([SQUIDCTL, "sim", "run", str(scenario), "--out", str(out)],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    partial = tmp_path / "run.csv.partial"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and (not partial.exists() or partial.stat().st_size < 10_000):
        time.sleep(0.05)  # the run is writing (and flushing) its rows
    assert partial.exists() and partial.stat().st_size >= 10_000, run.stderr
    run.send_signal(signal.SIGINT)
    _, err = run.communicate(timeout=60)
    assert run.returncode == 130 and "aborted" in err and "Traceback" not in err
    assert out.read_bytes() == before  # the complete earlier result is untouched
    assert END_LINE not in partial.read_text()
    plot = subprocess.run([SQUIDCTL, "sim", "plot", str(partial), "--out",
                           str(tmp_path / "p.png")], capture_output=True, text=True)
    assert plot.returncode == 2 and "incomplete" in plot.stderr
    assert os.path.getsize(out) == len(before)


def test_a_closed_loop_run_streams_its_rows_too(tmp_path):
    """The assisted runner (closed-loop segments) writes the same complete CSV."""
    from sim.runs.scenario import scenario_from_mapping

    scenario = scenario_from_mapping({"segment": [
        {"duration": 3.0, "freq_hz": 1.0},
        {"duration": 3.0, "mode": "heading_hold", "heading_deg": 10.0, "speed_m_s": 0.2},
    ]}, "hold.toml")
    out = tmp_path / "hold.csv"
    result = run_scenario(scenario, out=out)
    columns = read_csv(out)
    assert len(columns["time_s"]) == len(result.time_s) > 500


# --- issue 24: paths that are not regular files, the user's umask ---------------------------
CAN_MKNOD = hasattr(os, "geteuid") and os.geteuid() == 0


@pytest.mark.skipif(not CAN_MKNOD, reason="a copy of /dev/null's node needs root (mknod)")
def test_a_device_is_written_through_never_replaced(tmp_path):
    import stat

    null = tmp_path / "null"
    os.mknod(null, 0o666 | stat.S_IFCHR, os.makedev(1, 3))
    run_scenario(builtin_scenario("straight", duration_s=1.0), out=null)
    write_atomic(null, "{}")
    assert stat.S_ISCHR(os.stat(null).st_mode) and os.stat(null).st_rdev == os.makedev(1, 3)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["null"]  # no partial, no temporary
    full = tmp_path / "full"
    os.mknod(full, 0o666 | stat.S_IFCHR, os.makedev(1, 7))
    with pytest.raises(SquidError, match="full: cannot write .No space left") as caught:
        run_scenario(builtin_scenario("straight", duration_s=1.0), out=full)
    assert not isinstance(caught.value, InputError)  # a full disk is exit 1, not bad input
    assert stat.S_ISCHR(os.stat(full).st_mode)


def test_a_fifo_is_written_through(tmp_path):
    import threading

    fifo = tmp_path / "rows"
    os.mkfifo(fifo)
    got = []
    reader = threading.Thread(target=lambda: got.append(fifo.read_text()))
    reader.start()
    with StreamedFile(fifo) as out:
        out.write("a,b\n1,2\n")
    reader.join(10)
    assert got == ["a,b\n1,2\n" + END_LINE + "\n"]
    assert fifo.is_fifo() and sorted(p.name for p in tmp_path.iterdir()) == ["rows"]


def test_a_symlink_keeps_pointing_at_the_replaced_file(tmp_path):
    real = tmp_path / "real.json"
    real.write_text("old")
    link = tmp_path / "link.json"
    link.symlink_to(real)
    write_atomic(link, "new")
    with StreamedFile(link) as out:
        out.write("rows\n")
    assert link.is_symlink() and real.read_text() == "rows\n" + END_LINE + "\n"


@pytest.mark.parametrize("mask", [0o022, 0o077, 0o002])
def test_result_files_keep_the_users_umask(tmp_path, mask):
    old = os.umask(mask)
    try:
        write_atomic(tmp_path / "small.toml", "a = 1\n")
        with StreamedFile(tmp_path / "run.csv") as out:
            out.write("a\n")
    finally:
        os.umask(old)
    for name in ("small.toml", "run.csv"):
        assert (tmp_path / name).stat().st_mode & 0o777 == 0o666 & ~mask, name


def test_a_refused_run_opens_no_result_file(tmp_path):
    out = tmp_path / "run.csv"
    with pytest.raises(InputError, match="24 h"):
        run_scenario(builtin_scenario("straight", duration_s=1e9), out=out)
    assert list(tmp_path.iterdir()) == []


def test_a_closed_loop_run_streams_as_it_goes_and_is_checked_first(tmp_path):
    """issue 24, item 3: the assisted runner hands its rows out while it runs (every 2000
    rows and each segment's end), not once at the end, and a refused closed-loop scenario
    opens no file."""
    from sim.runs.assist import run_assisted
    from sim.runs.scenario import scenario_from_mapping

    scenario = scenario_from_mapping({"segment": [
        {"duration": 25.0, "freq_hz": 1.0},
        {"duration": 25.0, "mode": "heading_hold", "heading_deg": 10.0, "speed_m_s": 0.2},
    ]}, "hold.toml")
    seen = []
    result = run_assisted(scenario, on_rows=lambda *arrays: seen.append(arrays[-1]))
    assert seen == sorted(seen) and seen[-1] == len(result.time_s)
    assert len(seen) >= 3 and seen[0] <= 2000  # streamed during the run
    too_long = scenario_from_mapping({"segment": [
        {"duration": 1e9, "mode": "heading_hold", "heading_deg": 10.0}]}, "long.toml")
    with pytest.raises(InputError, match="24 h"):
        run_scenario(too_long, out=tmp_path / "long.csv")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.skipif(SQUIDCTL is None, reason="the squidctl console script is not installed")
def test_ctrl_c_on_a_large_sweep_is_answered_quickly_and_names_what_it_left(tmp_path):
    """issue 24, items 4 and 12: Ctrl-C took 6-15 s (one kernel call for a fiftieth of the
    sweep) and named a .partial that did not exist."""
    run = subprocess.Popen([SQUIDCTL, "sim", "sweep", "--range", "freq=0.5:1.5", "--random",
                            "100000", "--duration", "60", "--out", str(tmp_path / "s.csv")],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    partial = tmp_path / "s.csv.partial"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and (not partial.exists() or partial.stat().st_size < 2000):
        time.sleep(0.05)  # streaming: the first chunks' rows are in the file
    assert partial.exists() and partial.stat().st_size >= 2000
    sent = time.monotonic()
    run.send_signal(signal.SIGINT)
    _, err = run.communicate(timeout=60)
    assert time.monotonic() - sent < 3.0
    # the whole stderr on a failure: once in five fresh-clone CI runs it exited 1 (not
    # reproduced warm, cold or under load) -- what it said is the next clue
    assert run.returncode == 130 and "Traceback" not in err, (run.returncode, err)
    assert f"left incomplete: {partial}" in err and not (tmp_path / "s.csv").exists()
