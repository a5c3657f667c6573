"""``squidctl fin``: the ray angles the board's position signal generator would produce."""

from __future__ import annotations

from pathlib import Path

import typer

from ._options import format_option, params_option
from ._output import OutputFormat, print_json, print_table

app = typer.Typer(no_args_is_help=True)


@app.command("rays")
def rays(
    freq: float = typer.Option(1.0, "--freq", help="Signed wave frequency N [Hz]; < 0 reverses the wave, 0 = flat."),
    amplitude: float = typer.Option(45.0, "--amplitude", help="Ray amplitude θmax [deg] (Eq. 3.2)."),
    center: float = typer.Option(0.0, "--center", help="Centre of oscillation θc [deg] (Eq. 4.20)."),
    time: list[float] = typer.Option([0.0], "--time", help="Time(s) [s]; repeat for several."),
    wave_number: float = typer.Option(None, "--wave-number", help="K·fL (default: the preset's)."),
    ramp: float = typer.Option(0.0, "--ramp", help="Start-ramp length T_ini [s] (Eq. 2.3); 0 = none."),
    params_file: Path = params_option(),
    output: OutputFormat = format_option(),
) -> None:
    """Ray angles θ_i(t) of one fin, i = 1 (leading edge) .. 17 (trailing edge)."""
    import numpy as np

    from sim.core.errors import InputError
    from sim.model.envelope import envelope_for
    from sim.model.kinematics import ray_angles_deg, ray_stations
    from sim.model.params import resolve_params

    params = resolve_params(params_file)
    k = params.wave_number_x_fin_length if wave_number is None else wave_number
    problem = envelope_for(params).wave_problem("the", freq, amplitude, center, k)
    if problem:
        raise InputError(problem)
    if not (np.isfinite(ramp) and ramp >= 0):
        raise InputError(f"--ramp must be >= 0 s, got {ramp:g}")
    from sim.model.envelope import MAX_DURATION_S

    times = np.asarray(time, dtype=float)
    if not np.all(np.isfinite(times)):
        raise InputError("--time must be finite")
    outside = times[np.abs(times) > MAX_DURATION_S]
    if outside.size:
        raise InputError(f"--time {outside[0]:g} s is beyond a run's length (|t| <= "
                         f"{MAX_DURATION_S:g} s, 24 h)")
    angles = ray_angles_deg(times, freq, amplitude, center, k, params.rays_per_fin,
                            params.amplitude_taper, ramp)
    stations = ray_stations(params.rays_per_fin) * params.fin_length_m
    if output is OutputFormat.json:
        print_json({
            "freq_hz": freq, "amplitude_deg": amplitude, "center_deg": center,
            "wave_number_x_fin_length": k, "ramp_s": ramp,
            "station_m": stations.tolist(),
            "samples": [{"time_s": float(t), "angles_deg": a.tolist()} for t, a in zip(times, angles, strict=True)],
        })
        return
    columns = ["ray", "s [m]"] + [f"θ(t={t:g} s) [deg]" for t in times]
    rows = [[i + 1, float(stations[i])] + [float(angles[j, i]) for j in range(len(times))]
            for i in range(len(stations))]
    print_table(f"Fin rays: N = {freq:g} Hz, θmax = {amplitude:g}°, θc = {center:g}°, K·fL = {k:g}",
                columns, rows)
