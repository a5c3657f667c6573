"""`squidctl cfd sweep --dask ADDRESS --plot FILE`: points as tasks on a Dask LocalCluster over
TCP on 127.0.0.1 give the local sweep's rows; the open-characteristics figure is written."""

import json

import pytest

distributed = pytest.importorskip("distributed")


def test_cfd_sweep_on_dask_equals_the_local_sweep_and_plots(cli, tmp_path):
    args = ["cfd", "sweep", "--grid", "tiny", "--ar", "0.1", "--theta", "30,45", "--n", "4",
            "--periods", "1", "--steps-per-period", "8", "--format", "json"]
    local = json.loads(cli(*args, "--out", str(tmp_path / "local.csv")).stdout)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  protocol="tcp://", host="127.0.0.1", dashboard_address=None) \
            as cluster:
        result = cli(*args, "--out", str(tmp_path / "dask.csv"), "--dask",
                     cluster.scheduler_address, "--plot", str(tmp_path / "kxj.png"))
    assert result.exit_code == 0, result.stderr
    remote = json.loads(result.stdout)
    assert remote["backend"].startswith("dask tcp://127.0.0.1:")
    # the same solver on the same inputs: the same numbers, point by point
    for a, b in zip(local["points"], remote["points"], strict=True):
        assert (a["theta_deg"], a["n"]) == (b["theta_deg"], b["n"])
        assert a["Kx"] == b["Kx"] and a["kx_pressure"] == b["kx_pressure"]
    assert (tmp_path / "kxj.png").stat().st_size > 10_000 and remote["plot"].endswith("kxj.png")


def test_unreachable_scheduler_is_one_line(cli, tmp_path):
    result = cli("cfd", "sweep", "--grid", "tiny", "--n", "4", "--periods", "1",
                 "--out", str(tmp_path / "x.csv"), "--dask", "tcp://127.0.0.1:1")
    assert result.exit_code == 2 and "Dask scheduler" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
