"""sim.runs.sweep's kernels against their plain-numpy references (RK4 on sixdof.derivative_reference),
and sim.ident.identify's batch kernel (the derivative along a log's rows, beside the replays it fits).

The kernels step the compiled derivative, the references ``sixdof.derivative_reference`` (the
same equations in matrix form, summed in another order), so they agree to round-off, not to
the bit.  The tolerance is the bound the two derivatives are held to, rtol 1e-10
(tests/sim/model/test_sixdof.py), with atol 1e-13 for the figures that start at zero (y, z, the
angles); over these short runs from rest the largest difference measured is ~5e-15 relative,
while a window one step off moves the summary figures by ~1e-2."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.ident import identify
from sim.model import sixdof
from sim.model.charts import load_chart
from sim.model.params import load_preset
from sim.runs.sweep import (
    replay_kernel,
    replay_kernel_serial,
    replay_reference,
    replay_segment,
    replay_segment_reference,
    run_summary,
    run_summary_reference,
    sweep_kernel,
    sweep_kernel_serial,
    sweep_reference,
)

PARAMS = load_preset().replace(lift_yuv_kg_m=12.5, lift_zuw_kg_m=30.0)
DT = 0.02
RTOL, ATOL = 1e-10, 1e-13


def _inputs(current: bool):
    """Four runs: a left and a right turn with a caudal angle and a tilted centre (climbing or
    descending), a straight run (both fins alike, r = 0: the NaN diameter) and a brake; two
    parameter rows (the second with 30 % more surge drag), a current on both or neither."""
    deg = math.radians
    commands = np.array([
        # N_R, amp_R, cen_R, N_L, amp_L, cen_L, caudal, BG
        [1.4, deg(40), deg(15), 0.8, deg(30), deg(15), deg(10), PARAMS.bg_m],
        [0.6, deg(25), deg(-20), 1.2, deg(45), deg(-10), deg(-15), PARAMS.bg_m],
        [1.0, deg(35), 0.0, 1.0, deg(35), 0.0, 0.0, PARAMS.bg_m],
        [-1.0, deg(30), 0.0, -0.5, deg(20), 0.0, 0.0, PARAMS.bg_m],
    ])
    base = sixdof.pack_params(PARAMS, load_chart("ch4"))
    params = np.tile(base, (4, 1))
    params[1::2, sixdof.P_CX] *= 1.3
    if current:
        for row in params:
            sixdof.set_current(row, (0.05, -0.03, 0.01), (0.002, 0.0, -0.001))
    return commands, params


@pytest.mark.parametrize("current", [False, True], ids=["still", "current"])
def test_run_summary_and_both_sweep_kernels_equal_the_numpy_reference(current):
    commands, params = _inputs(current)
    n_steps, window = 60, 20                     # 1.2 s from rest, the last 0.4 s the window
    ref = sweep_reference(commands, params, DT, n_steps, window)
    assert np.isnan(ref[2, 13]) and np.isfinite(ref[[0, 1], 13]).all()  # straight vs turning
    assert np.all(np.abs(ref[:, sixdof.IU]) > 0.01)                      # the runs moved
    one = np.empty(15)
    for i in range(len(commands)):
        run_summary(commands[i], params[i], DT, n_steps, window, one)
        expected = run_summary_reference(commands[i], params[i], DT, n_steps, window)
        np.testing.assert_allclose(one, expected, rtol=RTOL, atol=ATOL)
        np.testing.assert_array_equal(expected, ref[i])   # the sweep reference is its rows
    for kernel in (sweep_kernel, sweep_kernel_serial):
        out = np.empty((len(commands), 15))
        kernel(commands, params, DT, n_steps, window, out)
        np.testing.assert_allclose(out, ref, rtol=RTOL, atol=ATOL)


@pytest.mark.parametrize("current", [False, True], ids=["still", "current"])
def test_replay_segment_and_both_replay_kernels_equal_the_numpy_reference(current):
    commands, params = _inputs(current)
    rows, substeps = 6, 3
    log = np.repeat(commands[:3], rows, axis=0)  # segment s holds command s ...
    log[1::2] = commands[3]                      # ... alternating with the brake, row by row
    starts = np.arange(3) * rows
    stops = starts + rows
    rng = np.random.default_rng(7)
    x0 = rng.normal(size=(4, sixdof.N_STATE)) * 0.05
    x0[:, sixdof.IU] += 0.2
    run_set = np.array([0, 0, 1, 1])             # parameter set 0: segments 0, 2; set 1: 1, 2
    run_segment = np.array([0, 2, 1, 2])
    untouched = np.full((2, 3 * rows, sixdof.N_STATE), 7.0)  # set 0's segment 1 etc. stay 7
    ref = replay_reference(x0, starts, stops, log, params[:2], run_set, run_segment, DT,
                           substeps, untouched)
    assert np.all(ref[0, starts[1]:stops[1]] == 7.0) and np.all(ref[1, :rows] == 7.0)
    one = np.empty((rows, sixdof.N_STATE))
    for k, (s, j) in enumerate(zip(run_segment, run_set, strict=True)):
        seg = log[starts[s]:stops[s]]
        replay_segment(x0[k], seg, params[j], DT, substeps, one)
        expected = replay_segment_reference(x0[k], seg, params[j], DT, substeps)
        assert np.array_equal(one[0], x0[k]) and np.array_equal(expected[0], x0[k])
        np.testing.assert_allclose(one, expected, rtol=RTOL, atol=ATOL)
        np.testing.assert_array_equal(expected, ref[j, starts[s]:stops[s]])
    for kernel in (replay_kernel, replay_kernel_serial):
        out = untouched.copy()
        kernel(x0, starts, stops, log, params[:2], run_set, run_segment, DT, substeps, out)
        np.testing.assert_allclose(out, ref, rtol=RTOL, atol=ATOL)


@pytest.mark.parametrize("current", [False, True], ids=["still", "current"])
def test_identify_derivatives_along_a_log_equal_the_numpy_reference(current):
    """``identify._derivatives_along`` (a compiled loop over ``sixdof.derivative_into``) is
    ``sixdof.derivative_reference`` row by row, within the derivatives' own rtol 1e-10."""
    commands, params = _inputs(current)
    rng = np.random.default_rng(8)
    states = rng.normal(size=(12, sixdof.N_STATE)) * 0.3
    states[:, sixdof.IU] += 0.3
    rows = np.repeat(commands, 3, axis=0)
    got = identify._derivatives_along(states, rows, params[0])
    ref = np.array([sixdof.derivative_reference(s, c, params[0])
                    for s, c in zip(states, rows, strict=True)])
    np.testing.assert_allclose(got, ref, rtol=RTOL, atol=ATOL)
