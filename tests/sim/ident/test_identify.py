"""System identification: log readers, the smoother, and small fits against a known truth.

The fits here are short (40-60 s of 10 Hz log, two or three coefficients) so the suite stays
fast; the full check (10 min of logs, every coefficient, three seeds) is
``benchmarks/identify_truth.py``."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from sim.core.commands import FinCommand, FinWave
from sim.core.errors import InputError
from sim.ident.flightlog import FlightLog, body_rates, read_flight_log, smooth_log
from sim.ident.identify import identify, parse_keys
from sim.model import sixdof
from sim.model.charts import load_chart
from sim.model.params import load_params, load_preset
from sim.runs.runner import run_scenario
from sim.runs.scenario import Scenario, Segment

PARAMS = load_preset()
CHART = load_chart("ch4")
TRUTH = PARAMS.replace(source="test truth", drag_x_kg_m=PARAMS.drag_x_kg_m * 1.2,
                       yaw_damping_kg_m2=PARAMS.yaw_damping_kg_m2 * 0.8,
                       lift_zuw_kg_m=PARAMS.lift_zuw_kg_m * 1.15)


def _scenario(log_every=10):
    """Surge, a turn, heave with the centres, coasting: 48 s at 10 Hz."""
    segments = [
        Segment(FinCommand.both(1.2, 45.0), 8.0, label="surge"),
        Segment(FinCommand.differential(1.2, -0.4, 40.0), 6.0, label="turn"),
        Segment(FinCommand.both(1.0, 40.0, 25.0), 10.0, label="heave"),
        Segment(FinCommand(), 6.0, label="coast"),
        Segment(FinCommand(FinWave(-0.6, 40.0, -20.0), FinWave(1.4, 45.0, -20.0)), 8.0,
                label="turn-heave"),
        Segment(FinCommand.both(0.8, 45.0, caudal_deg=20.0), 10.0, label="pitch"),
    ]
    return Scenario("test", tuple(segments), 0.01, log_every=log_every)


def _noisy(result, seed=0, sigma_m=0.005, sigma_deg=0.5):
    rng = np.random.default_rng(seed)
    pose = result.states[:, :6].copy()
    pose[:, :3] += rng.normal(0, sigma_m, (len(pose), 3))
    pose[:, 3:] += rng.normal(0, math.radians(sigma_deg), (len(pose), 3))
    return FlightLog("synthetic", result.time_s.copy(), pose, result.commands.copy())


def _write_plain(path, log):
    header = "time_s,X_m,Y_m,Z_m,phi_deg,theta_deg,psi_deg,right_freq_hz,right_amplitude_deg," \
             "right_center_deg,left_freq_hz,left_amplitude_deg,left_center_deg,caudal_deg"
    c = log.commands
    table = np.column_stack([log.time_s, log.pose[:, :3], np.degrees(log.pose[:, 3:]),
                             c[:, 0], np.degrees(c[:, 1:3]), c[:, 3], np.degrees(c[:, 4:7])])
    np.savetxt(path, table, delimiter=",", header=header, comments="", fmt="%.10g")


def test_sim_run_csv_reads_back_as_a_flight_log(tmp_path):
    result = run_scenario(_scenario(), params=PARAMS, chart=CHART)
    result.write_csv(tmp_path / "run.csv")
    log = read_flight_log(tmp_path / "run.csv", PARAMS.bg_m)
    assert log.sample_s == pytest.approx(0.1)
    np.testing.assert_allclose(log.pose, result.states[:, :6], rtol=1e-8, atol=1e-9)
    np.testing.assert_allclose(log.velocities, result.states[:, 6:], rtol=1e-8, atol=1e-9)
    np.testing.assert_allclose(log.commands, result.commands, rtol=1e-8, atol=1e-12)


def test_plain_csv_without_velocities_or_bg_takes_the_sets_bg(tmp_path):
    result = run_scenario(_scenario(), params=PARAMS, chart=CHART)
    _write_plain(tmp_path / "plain.csv", _noisy(result, sigma_m=0.0, sigma_deg=0.0))
    log = read_flight_log(tmp_path / "plain.csv", default_bg_m=0.002)
    assert log.velocities is None
    assert np.all(log.commands[:, sixdof.C_BG] == 0.002)
    np.testing.assert_allclose(log.commands[:, :7], result.commands[:, :7], atol=1e-9)


def test_teleop_record_is_a_flight_log(tmp_path):
    from sim.operator.realtime import Recorder

    sim = sixdof.Simulator(PARAMS, CHART, dt=0.01)
    recorder = Recorder(tmp_path / "teleop.csv")
    command = FinCommand.differential(1.0, 0.5, 45.0)
    for _ in range(50):
        state = sim.step(command)
        recorder.write(sim.time, state, command, armed=True, key="")
    recorder.close()
    log = read_flight_log(tmp_path / "teleop.csv", PARAMS.bg_m)
    assert len(log.time_s) == 50 and log.sample_s == pytest.approx(0.01)
    assert np.all(log.commands[:, sixdof.C_BG] == PARAMS.bg_m)  # the record's BG is NaN
    np.testing.assert_allclose(log.pose[-1], state[:6], rtol=1e-12)


@pytest.mark.parametrize("edit, message", [
    (lambda text: text.replace("psi_deg", "heading"), "no column 'psi_deg'"),
    (lambda text: text.replace("\n0.2", "\n0.25", 1), "not equally spaced"),
    (lambda text: "\n".join(text.splitlines()[:5]), "too short"),
])
def test_bad_logs_are_one_line_errors(tmp_path, edit, message):
    result = run_scenario(_scenario(), params=PARAMS, chart=CHART)
    _write_plain(tmp_path / "plain.csv", _noisy(result, sigma_m=0.0, sigma_deg=0.0))
    bad = tmp_path / "bad.csv"
    bad.write_text(edit((tmp_path / "plain.csv").read_text()))
    with pytest.raises(InputError, match=message):
        read_flight_log(bad, PARAMS.bg_m)


def test_body_rates_invert_the_kinematics_and_the_smoother_recovers_velocities():
    result = run_scenario(_scenario(), params=PARAMS, chart=CHART)
    states = result.states
    rates = np.array([sixdof.derivative_reference(s, c, sixdof.pack_params(PARAMS, CHART))[:6]
                      for s, c in zip(states, result.commands, strict=True)])
    np.testing.assert_allclose(body_rates(states[:, :6], rates), states[:, 6:], atol=1e-12)
    smooth = smooth_log(FlightLog("exact", result.time_s, states[:, :6], result.commands))
    inner = slice(20, -20)
    assert np.max(np.abs(smooth.states[inner, 6:9] - states[inner, 6:9])) < 0.01  # m/s


def test_identify_recovers_three_coefficients_from_a_noisy_positions_only_log():
    truth_run = run_scenario(_scenario(), params=TRUTH, chart=CHART)
    log = _noisy(truth_run, seed=4)
    keys = ["drag_x_kg_m", "yaw_damping_kg_m2", "lift_zuw_kg_m"]
    result = identify([log], PARAMS, CHART, keys, segment_s=20.0)
    for i, key in enumerate(keys):
        truth = getattr(TRUTH, key)
        assert result.estimate[i] == pytest.approx(truth, rel=0.05), key
        # within 3σ: a 95% interval misses one truth in twenty by design, so one fixed
        # seed checks the interval's size, and the benchmark counts the misses over seeds
        assert abs(result.estimate[i] - truth) <= 3 * result.std[i], key
        assert result.std[i] < 0.02 * truth, key
    assert result.noise[:3] == pytest.approx([0.005] * 3, rel=0.15)
    assert np.allclose(np.diag(result.correlation), 1.0)
    fit = result.fit_errors[0]
    assert fit.fitted_position_rms_m < 0.5 * fit.base_position_rms_m
    source = result.params.coefficient("drag_x_kg_m").source
    assert source.startswith("identified from synthetic")
    assert result.params.coefficient("drag_y_kg_m").source == PARAMS.coefficient(
        "drag_y_kg_m").source


def test_parse_keys():
    assert "kx_scale" in parse_keys("all-hydro") and len(parse_keys(None)) == 10
    assert parse_keys("drag_x_kg_m, added_mass_z_kg") == ["drag_x_kg_m", "added_mass_z_kg"]
    with pytest.raises(InputError, match="not an estimable"):
        parse_keys("drag_x_kg_m,mass_kg")


def test_identify_cli_writes_a_parameter_file_with_identified_sources(cli, tmp_path):
    truth_run = run_scenario(_scenario(), params=TRUTH, chart=CHART)
    _write_plain(tmp_path / "fit.csv", _noisy(truth_run, seed=1))
    _write_plain(tmp_path / "hold.csv", _noisy(truth_run, seed=2))
    out = tmp_path / "fitted.toml"
    result = cli("sim", "identify", str(tmp_path / "fit.csv"), "--holdout",
                 str(tmp_path / "hold.csv"), "--estimate", "drag_x_kg_m,yaw_damping_kg_m2",
                 "--segment", "20", "--out", str(out), "--format", "json", "--heading-offset")
    assert result.exit_code == 0, result.stderr
    data = json.loads(result.stdout)
    assert set(data["coefficients"]) == {"drag_x_kg_m", "yaw_damping_kg_m2"}
    # the offset per fit log, in degrees (these logs have none), never in the parameter file
    [offset] = data["heading_offset"]
    assert offset["log"].endswith("fit.csv") and offset["unit"] == "deg"
    assert abs(offset["estimate"]) < 0.2
    assert len(data["holdout_replay"]) == 1 and data["params_file"] == str(out)
    fitted = load_params(out)
    assert fitted.drag_x_kg_m == pytest.approx(data["coefficients"]["drag_x_kg_m"]["estimate"])
    assert "identified from fit.csv" in fitted.coefficient("drag_x_kg_m").source


def test_identify_cli_bad_input_is_one_line_exit_2(cli, tmp_path):
    missing = cli("sim", "identify", str(tmp_path / "nope.csv"))
    assert missing.exit_code == 2 and "no such log file" in missing.stderr
    assert len(missing.stderr.strip().splitlines()) == 1
    (tmp_path / "x.csv").write_text("a,b\n1,2\n")
    bad = cli("sim", "identify", str(tmp_path / "x.csv"), "--estimate", "wobble")
    assert bad.exit_code == 2 and "not an estimable coefficient" in bad.stderr


def test_a_planar_log_estimates_what_it_excites_and_names_the_rest(tmp_path):
    """issue 24, item 2: a `sim maneuver straight` log holds Z, φ, θ (and v, w, p, q, r)
    constant; the fit used to divide by their zero noise and end in a LAPACK traceback."""
    from sim.runs.runner import builtin_scenario

    out = tmp_path / "straight.csv"
    run_scenario(builtin_scenario("straight", duration_s=30.0), out=out)
    log = read_flight_log(out, PARAMS.bg_m)
    result = identify([log], PARAMS, CHART, parse_keys("all-hydro"))
    assert result.keys == ["drag_x_kg_m", "kx_scale"]
    assert set(result.not_estimated) == {"drag_y_kg_m", "drag_z_kg_m", "roll_damping_kg_m2",
                                         "pitch_damping_kg_m2", "yaw_damping_kg_m2",
                                         "lift_yuv_kg_m", "lift_zuw_kg_m", "ky_scale"}
    assert "heave speed w" in result.not_estimated["drag_z_kg_m"]
    assert np.all(np.isfinite(result.estimate))
    assert result.params.drag_z_kg_m == PARAMS.drag_z_kg_m  # kept at its base value
    # the model's own log: the estimate is the base value
    assert result.estimate[0] == pytest.approx(PARAMS.drag_x_kg_m, rel=1e-3)
    with pytest.raises(InputError, match="excite none of drag_z_kg_m"):
        identify([log], PARAMS, CHART, ["drag_z_kg_m", "pitch_damping_kg_m2"])


def test_a_log_of_a_board_that_measured_nothing_is_refused_in_one_line(tmp_path):
    """A teleop record against a board without sensors has empty state cells (never zeros):
    identification says what is missing instead of fitting made-up numbers."""
    import math

    import numpy as np
    import pytest

    from sim.core.commands import FinCommand
    from sim.core.errors import InputError
    from sim.ident.flightlog import read_flight_log
    from sim.operator.realtime import Recorder

    log = tmp_path / "rec.csv"
    rec = Recorder(log)
    for k in range(50):
        rec.write(0.01 * (k + 1), np.full(12, math.nan), FinCommand.both(1.0, 45.0), True,
                  session_time_s=0.01 * (k + 1), sigma=np.full(12, math.nan))
    rec.close()
    with pytest.raises(InputError, match="X_m is unknown in every row"):
        read_flight_log(log, 0.003)


# --- the heading offset (a compass's bias: logged ψ = true ψ + δ) -------------------------
OFFSET_KEYS = ["drag_x_kg_m", "drag_y_kg_m", "yaw_damping_kg_m2"]  # Cy: what a bias moves


@pytest.fixture(scope="module")
def offset_logs():
    """One noisy log of the truth, as it is and with a 3° heading offset added: the exact
    answer for the offset is 3° and 0°, for the coefficients the truth's."""
    truth_run = run_scenario(_scenario(), params=TRUTH, chart=CHART)
    clean = _noisy(truth_run, seed=5)
    biased = FlightLog("biased", clean.time_s, clean.pose.copy(), clean.commands)
    biased.pose[:, 5] += math.radians(3.0)
    return clean, biased


def test_the_heading_offsets_jacobian_column_is_the_residuals_derivative(offset_logs):
    from sim.ident.identify import OFFSET_SCALE, _prepare, _Replayer

    clean, biased = offset_logs
    data = _prepare([clean, biased], 20.0, 1.5)
    replayer = _Replayer(data, [], np.zeros(0), sixdof.pack_params(PARAMS, CHART), PARAMS,
                         heading_offsets=True)
    poses = data.smoothed  # any replayed poses: the offset's effect is the same
    base = replayer.residual_of(poses)
    jac = replayer.offset_jacobian()
    for log in range(2):
        replayer.offsets[:] = 0.0
        replayer.offsets[log] = 1e-3 * OFFSET_SCALE
        np.testing.assert_allclose((replayer.residual_of(poses) - base) / 1e-3, jac[:, log],
                                   rtol=1e-6, atol=1e-6)
    assert np.count_nonzero(jac[:, 0]) == np.count_nonzero(data.log_of_row[replayer.compare] == 0)


@pytest.fixture(scope="module")
def offset_fits(offset_logs):
    """The three fits the offset tests check (module scope: ~2 s each)."""
    clean, biased = offset_logs

    def fit(log, heading_offset):
        return identify([log], PARAMS, CHART, OFFSET_KEYS, segment_s=20.0,
                        heading_offset=heading_offset)

    return {"biased": fit(biased, True), "clean": fit(clean, True),
            "clean without": fit(clean, False)}


def test_a_heading_offset_is_recovered_within_its_interval_and_the_coefficients_unbiased(
        offset_fits):
    result = offset_fits["biased"]
    offset = math.degrees(result.heading_offsets[0])
    sigma = math.degrees(result.heading_offset_std[0])
    # within 3σ (one seed: see test_identify_recovers_three_coefficients...) and tight
    assert abs(offset - 3.0) <= 3 * sigma and sigma < 0.1, (offset, sigma)
    for i, key in enumerate(OFFSET_KEYS):
        truth = getattr(TRUTH, key)
        assert result.estimate[i] == pytest.approx(truth, rel=0.01), key
        assert abs(result.estimate[i] - truth) <= 3 * result.std[i], key
    # the offset is exactly a shift of the logged heading: the same log without it gives
    # the same coefficients and an offset 3° less (to the optimiser's tolerance)
    clean = offset_fits["clean"]
    np.testing.assert_allclose(result.estimate, clean.estimate, rtol=1e-3)
    assert offset - math.degrees(clean.heading_offsets[0]) == pytest.approx(3.0, abs=1e-3)
    entry = result.to_dict()["heading_offset"][0]
    assert entry["unit"] == "deg" and entry["ci95"][0] < entry["estimate"] < entry["ci95"][1]
    assert set(entry["correlation"]) == set(OFFSET_KEYS)
    # the fitted model's heading is compared as the compass reads it: no 3° left in it
    assert result.fit_errors[0].fitted_attitude_rms_deg < 1.5


def test_a_log_without_a_heading_offset_estimates_none_and_the_same_coefficients(offset_fits):
    without, with_offset = offset_fits["clean without"], offset_fits["clean"]
    assert without.heading_offsets is None and without.to_dict()["heading_offset"] is None
    offset = math.degrees(with_offset.heading_offsets[0])
    sigma = math.degrees(with_offset.heading_offset_std[0])
    assert abs(offset) <= 3 * sigma and abs(offset) < 0.15, (offset, sigma)
    # one more free parameter moves each coefficient by less than its σ, and the interval
    # hardly widens
    np.testing.assert_allclose(with_offset.estimate, without.estimate, rtol=0.005)
    assert np.all(np.abs(with_offset.estimate - without.estimate) <= without.std)
    assert np.all(with_offset.std <= 1.2 * without.std)


def test_a_log_that_only_turns_in_place_shows_no_heading_offset_and_keeps_it_at_0(offset_logs):
    """Without horizontal motion the positions do not see the heading: each segment's ψ₀
    takes any offset, and a fitted one would wander (it reached 1458° before this check)."""
    from sim.ident.identify import _prepare, _Replayer

    spin = Scenario("spin", (Segment(FinCommand(FinWave(-1.0, 40.0), FinWave(1.0, 40.0)), 10.0),
                             Segment(FinCommand(), 6.0)), 0.01, log_every=10)
    spun = _noisy(run_scenario(spin, params=TRUTH, chart=CHART), seed=3)
    data = _prepare([spun, offset_logs[1]], 20.0, 1.5)
    p = sixdof.pack_params(TRUTH, CHART)  # the model that made the logs: δ exact, 0° and 3°
    offsets, shown = _Replayer(data, [], np.zeros(0), p, TRUTH,
                               heading_offsets=True).first_offsets(p)
    assert shown.tolist() == [False, True]
    assert offsets[0] == 0.0 and abs(math.degrees(offsets[1]) - 3.0) < 0.5
