"""`cfd sweep --jobs 2`: the points in two worker processes (one numba thread each) give the
one-process sweep's rows, and the flat-fin references are computed once before the points."""

import pytest

import cfd.fin_sweep as fs


def test_two_processes_give_the_one_process_rows_with_each_flat_reference_once(monkeypatch):
    kw = dict(grid="tiny", periods=1, steps_per_period=20)
    one = fs.run_sweep([0.1], [30.0, 45.0], [4.0], jobs=1, **kw)
    seen = []
    two = fs.run_sweep([0.1], [30.0, 45.0], [4.0], jobs=2,
                       progress=lambda done, total: seen.append((done, total)), **kw)
    assert len(one) == len(two) == 2
    assert seen == [(1, 3), (2, 3), (3, 3)]     # the flat reference is a run the bar counts
    for a, b in zip(one, two, strict=True):
        assert {k: v for k, v in a.items() if k != "wall_time_s"} == {
            k: v for k, v in b.items() if k != "wall_time_s"}
    # the flat phase: one task per distinct (AR, n), each returning its cache entry
    flats = []
    real = fs._flat_task

    def counting(args):
        flats.append(args[:2])
        return real(args)

    monkeypatch.setattr(fs, "_flat_task", counting)
    cache = counting((0.1, 4.0, kw))
    assert flats == [(0.1, 4.0)] and len(cache) == 1
    (xt, xf), = cache.values()
    # thrust = −(mean X_T − flat X_T): equal to rounding (a − (a − b) need not be b exactly)
    assert xt == pytest.approx(one[0]["mean_fx"] + one[0]["thrust"], rel=1e-12, abs=1e-15)
