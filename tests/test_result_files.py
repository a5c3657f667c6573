"""Nothing lost, nothing passed off as complete: result files are streamed to NAME.partial and
renamed with an end line; an interrupted run leaves the earlier complete file alone."""

import os
import shutil
import signal
import subprocess
import time

import pytest

from sim.errors import InputError
from sim.resultfile import END_LINE, StreamedFile, require_complete, write_atomic
from sim.scenario import builtin_scenario, read_csv, run_scenario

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


@pytest.mark.slow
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
    from sim.scenario import scenario_from_mapping

    scenario = scenario_from_mapping({"segment": [
        {"duration": 3.0, "freq_hz": 1.0},
        {"duration": 3.0, "mode": "heading_hold", "heading_deg": 10.0, "speed_m_s": 0.2},
    ]}, "hold.toml")
    out = tmp_path / "hold.csv"
    result = run_scenario(scenario, out=out)
    columns = read_csv(out)
    assert len(columns["time_s"]) == len(result.time_s) > 500
