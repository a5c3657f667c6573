"""`squidctl sim sweep --dask`: the same runs on a Dask LocalCluster over TCP on 127.0.0.1."""

import json

import pytest

pytestmark = pytest.mark.slow  # starts a dask LocalCluster (tests/conftest.py)

distributed = pytest.importorskip("distributed")


def test_dask_sweep_equals_the_local_sweep(cli):
    args = ["sim", "sweep", "--grid", "right_freq=0.5:1.5:4", "--grid", "left_freq=0.5,1.0",
            "--duration", "5", "--format", "json"]
    local = json.loads(cli(*args).stdout)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  protocol="tcp://", host="127.0.0.1", dashboard_address=None) \
            as cluster:
        result = cli(*args, "--dask", cluster.scheduler_address)
    assert result.exit_code == 0, result.stderr
    remote = json.loads(result.stdout)
    assert remote["backend"].startswith("dask tcp://127.0.0.1:")
    assert remote["runs"] == local["runs"] == 8
    assert remote["rows"] == local["rows"]  # the same kernel: identical results, row by row


def test_unreachable_scheduler_is_one_line(cli):
    result = cli("sim", "sweep", "--grid", "freq=1", "--duration", "1",
                 "--dask", "tcp://127.0.0.1:1")
    assert result.exit_code == 2 and "Dask scheduler" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
