"""Auto-brake from 0.23 m/s on the nominal model and five perturbed ones (drag, lift, added mass
× U(0.7, 1.3), seeds 1-5; the controller always designed on the nominal): the brake's duration
against the min-time strategy's prediction for the nominal model (what the controller knows) and
for the vehicle it actually brakes (sim.control.autopilot.BrakePredictor on the perturbed parameters)."""

from sim.control.autopilot import Autopilot, BrakePredictor
from sim.model.charts import load_chart
from sim.model.params import load_preset
from sim.runs.assist import assisted_scenario, perturbed_params, run_assisted

nominal, chart = load_preset(), load_chart("ch4")
for seed in (None, 1, 2, 3, 4, 5):
    params = nominal if seed is None else perturbed_params(nominal, seed)[0]
    pilot = Autopilot(nominal, chart)
    r = run_assisted(assisted_scenario("auto-brake"), params=params, chart=chart, autopilot=pilot)
    b = [a for a in r.assist if a.get("brake")][-1]["brake"]
    g = pilot.gains
    true = BrakePredictor(params, chart, g.brake_freq_hz, g.brake_amplitude_deg).time(b["start_speed_m_s"])
    print(seed, f"brake {b['brake_duration_s']:.5f} s, nominal prediction {b['predicted_time_s']:.5f} s "
          f"({100*(b['brake_duration_s']/b['predicted_time_s']-1):+.2f}%), true model's min-time {true:.5f} s "
          f"({100*(b['brake_duration_s']/true-1):+.3f}%), stop error {100*b['stop_error_m']:.3f} cm")
