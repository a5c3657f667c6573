"""``squidctl cfd``: the Navier–Stokes CFD of Chapter 2 (flat plate vs Blasius; undulating side fins)."""

from __future__ import annotations

from pathlib import Path

import typer

from ._output import OutputFormat, note, print_json, print_table

app = typer.Typer(no_args_is_help=True)


@app.command("blasius")
def blasius(
    grid: str = typer.Option("coarse", "--grid", help="Grid preset: coarse, medium, fine, thesis (Table 2.2, 3-D), thesis2d (its x-z plane)."),
    re: float = typer.Option(1.0e4, "--re", help="Reynolds number U L / ν."),
    out: Path = typer.Option(None, "--out", help="Directory for checkpoint.npz and .vts snapshots."),
    plot: Path = typer.Option(None, "--plot", help="Write a PNG of the friction history and local c_f."),
    dt: float = typer.Option(None, "--dt", help="Time step (L/U); default per grid."),
    t_end: float = typer.Option(10.0, "--t-end", help="Stop at this time if not converged earlier."),
    tol: float = typer.Option(5e-4, "--tol", help="Steady when C_F changes less than this (relative) per time unit."),
    vtk_every: int = typer.Option(0, "--vtk-every", help="Write a .vts snapshot every K steps, and one at the end (0 = none; needs --out)."),
    checkpoint_every: int = typer.Option(100, "--checkpoint-every", help="Checkpoint every K steps (needs --out)."),
    resume: bool = typer.Option(False, "--resume", help="Continue the run checkpointed in --out."),
    max_steps: int = typer.Option(None, "--max-steps", help="Stop after this many more steps (checkpointed; continue with --resume)."),
    output: OutputFormat = typer.Option(OutputFormat.table, "--format"),
) -> None:
    """Flat plate from rest (U ramped 0 → 1) to steady friction, against Blasius."""
    import math

    from cfd.blasius import run_blasius
    from cfd.grid import PRESETS
    from sim.errors import InputError

    if grid not in PRESETS:
        raise InputError(f"unknown grid {grid!r}; choose one of {', '.join(PRESETS)}")
    if not (math.isfinite(t_end) and t_end > 0):
        raise InputError(f"--t-end must be positive, got {t_end}")
    if not (math.isfinite(tol) and 0 < tol < 1):
        raise InputError(f"--tol is a relative change per time unit: 0 < tol < 1, got {tol:g}")
    if not (math.isfinite(re) and re > 0):
        raise InputError(f"--re must be positive, got {re:g}")
    if vtk_every < 0 or checkpoint_every < 1:
        raise InputError("--vtk-every must be >= 0 and --checkpoint-every >= 1")
    if max_steps is not None and max_steps < 1:
        raise InputError(f"--max-steps must be >= 1, got {max_steps}")
    if vtk_every and out is None:
        raise InputError("--vtk-every needs --out DIR")
    res = _run_with_progress(run_blasius, output is OutputFormat.table, preset=grid, re=re,
                             dt=dt, t_end=t_end, tol=tol, out_dir=out, resume=resume,
                             checkpoint_every=checkpoint_every, vtk_every=vtk_every,
                             max_steps=max_steps)
    if plot is not None:
        from cfd.plots import plot_blasius

        plot_blasius(res, plot)
    keys = ["friction_coefficient", "blasius", "blasius_te", "error_vs_blasius_te_pct", "grid",
            "cells", "steps", "wall_time_s"]
    if output is OutputFormat.json:
        d = res.to_dict()
        data = {k: d[k] for k in keys}
        data.update(converged=res.converged, re=res.re, dt=res.dt, time=res.time,
                    error_vs_blasius_pct=100.0 * (res.friction_coefficient / res.blasius - 1.0),
                    friction_history={"t": res.history_t, "cf": res.history_cf},
                    local_cf={"x": res.strip_x, "cf": res.strip_cf,
                              "definition": "tau_w/(0.5 rho U^2) per side, per plate strip"})
        if plot is not None:
            data["plot"] = str(plot)
        print_json(data)
        return
    n = len(res.history_t)
    picks = sorted({int(round(i * (n - 1) / 10)) for i in range(11)}) if n else []
    print_table("Friction force history (both sides, per unit span, over ρU²L²)",
                ["t", "C_F"], [[res.history_t[i], res.history_cf[i]] for i in picks])
    rows = [["computed C_F", res.friction_coefficient, ""],
            ["Blasius 1.328/√Re", res.blasius,
             f"{100 * (res.friction_coefficient / res.blasius - 1):+.2f} %"],
            ["Blasius + 2.661 Re^-7/8", res.blasius_te, f"{res.error_vs_blasius_te_pct:+.2f} %"]]
    print_table(f"Flat plate, Re = {res.re:g}, grid {res.grid} ({res.cells} cells), "
                f"{res.steps} steps of {res.dt:g}, {res.wall_time_s:.1f} s",
                ["", "value", "computed vs"], rows,
                caption=None if res.converged else "not converged to --tol by --t-end")


def _run_with_progress(fn, show: bool, **kw):
    """Run with a rich progress bar on stderr (step, time, residuals, friction).  The bar starts
    at the first step, so input errors raised before it stay one clean line."""
    if not show:
        return fn(**kw)
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from ._output import console

    state = {}

    def progress(info, cf, total):
        if "bar" not in state:
            bar = Progress(TextColumn("{task.description}"), BarColumn(), TimeElapsedColumn(),
                           console=console(stderr=True), transient=True)
            bar.start()
            state["bar"], state["task"] = bar, bar.add_task("cfd", total=total)
        state["bar"].update(state["task"], total=total, completed=info.step, description=(
            f"step {info.step}  t={info.time:.3f}  U={info.U:.3f}  "
            f"res={info.momentum_residual:.1e}  div={info.continuity:.1e}  C_F={cf:.5f}"))

    try:
        res = fn(progress=progress, **kw)
    finally:
        if "bar" in state:
            state["bar"].stop()
    if not res.converged:
        note(f"C_F not steady to {kw.get('tol')} by t = {res.time:g}")
    return res


@app.command("run")
def run(
    case: str = typer.Option("flat", "--case", help="flat (the flat body of §2.3.3.1) or model4 (the thick Model-4 body of §2.3.3.2)."),
    ar: float = typer.Option(None, "--ar", help="Fin aspect ratio: fin width / fin length (default 0.1 flat, 0.09 model4)."),
    gap: float = typer.Option(0.0, "--gap", help="model4: spanwise gap between the body side and the fin root, open to flow (fin lengths; §2.5.3)."),
    theta: float = typer.Option(30.0, "--theta", help="Maximum fin angle Θ in degrees (Eq. 2.2)."),
    n: float = typer.Option(4.0, "--n", help="Non-dimensional fin frequency n = N L / U (J = 1/n)."),
    grid: str = typer.Option("coarse", "--grid", help="Fin grid: tiny, coarse, medium, thesis (Table 2.2 point counts; model4: Table 2.3)."),
    periods: int = typer.Option(3, "--periods", help="Periods after the first (ramp) period; means over the last one."),
    steps_per_period: int = typer.Option(40, "--steps-per-period", help="Time steps per fin period."),
    re: float = typer.Option(1.0e4, "--re", help="Reynolds number U L / ν."),
    out: Path = typer.Option(None, "--out", help="Directory for histories.csv, forces.png, summary.json, checkpoints, .vts."),
    vtk_every: int = typer.Option(0, "--vtk-every", help="Write a .vts snapshot every K steps (needs --out)."),
    resume: bool = typer.Option(False, "--resume", help="Continue the run checkpointed in --out."),
    no_flat: bool = typer.Option(False, "--no-flat", help="Skip the flat-fin reference run (no thrust, Kx)."),
    smooth_sweeps: int = typer.Option(0, "--smooth-sweeps", help="TTM sweeps per step after the blended grid (0 = blended only; guarded, see docs/cfd.md)."),
    nonorth: int = typer.Option(0, "--nonorth-correctors", help="Non-orthogonal correctors per PISO corrector: 0 = compact pressure Laplacian; 1 = the pressure's cross terms too (two pressure solves; the fin tilts cells by up to Θ; see docs/cfd.md)."),
    time_scheme: str = typer.Option("euler", "--time-scheme", help="euler (implicit Euler, the thesis's) or bdf2 (second order, GCL-consistent grid flux; see docs/cfd.md)."),
    outer: int = typer.Option(None, "--outer-correctors", help="PIMPLE outer passes per step (1 = PISO; default 1 for euler, 2 for bdf2, whose second order needs one outer pass; OpenFOAM's anchor uses 3)."),
    output: OutputFormat = typer.Option(OutputFormat.table, "--format"),
) -> None:
    """A body with undulating side fins (Eqs. 2.1–2.3): forces, thrust, Kx = T J², η."""
    import json

    from cfd.fin_cases import fin_case
    from cfd.fins import run_fins, write_histories_csv
    from sim.errors import InputError

    if vtk_every < 0:
        raise InputError("--vtk-every must be >= 0")
    if (vtk_every or resume) and out is None:
        raise InputError("--vtk-every and --resume need --out DIR")
    if not (re > 0):
        raise InputError(f"--re must be positive, got {re}")
    if smooth_sweeps < 0:
        raise InputError(f"--smooth-sweeps must be >= 0, got {smooth_sweeps}")
    res = _run_fins_with_progress(run_fins, output is OutputFormat.table, case=case, ar=ar,
                                  theta=theta, n=n, grid=grid, periods=periods,
                                  steps_per_period=steps_per_period, re=re, out_dir=out,
                                  resume=resume, vtk_every=vtk_every,
                                  flat_reference=not no_flat, smooth_sweeps=smooth_sweeps,
                                  gap=gap, nonorthogonal_correctors=nonorth,
                                  scheme=_scheme(time_scheme, outer))
    keys = ["j", "kx", "mean_fx", "mean_fy", "mean_fz", "efficiency", "grid", "wall_time_s",
            "thrust", "flat_fx", "mean_friction_x", "mean_pressure_x", "flat_friction_x",
            "friction_rise", "kx_pressure",
            "pressure_thrust", "peak_fz", "power_delivered",
            "grid_min_volume_ratio",
            "smoother_fallbacks", "ar", "theta_deg", "n", "cells",
            "steps", "periods", "steps_per_period"]
    keys += list(fin_case(res.case).summary_keys)       # the case's own figures
    d = res.to_dict()
    data = {k: d[k] for k in keys}
    data["mean_fy_note"] = "one fin of the half domain; the mirrored fin cancels it"
    sch = _scheme(time_scheme, outer) or {}
    data.update(time_scheme=sch.get("time_scheme", "euler"), outer_correctors=sch.get("n_outer", 1))
    if out is not None:
        from cfd.plots import plot_fin_distributions, plot_fin_forces

        write_histories_csv(res, out / "histories.csv")
        plot_fin_forces(res, out / "forces.png")
        data.update(histories=str(out / "histories.csv"), plot=str(out / "forces.png"))
        if res.surface:
            plot_fin_distributions(
                res.surface, out / "surface.png", fin_root_y=res.fin_root_y,
                title=f"{res.case} body: AR {res.ar:.3g}, Θ {res.theta_deg:g}°, n {res.n:g} — "
                      "last period (Fig. 2.17)")
            data["surface_plot"] = str(out / "surface.png")
        (out / "summary.json").write_text(json.dumps(data, indent=2))
    if output is OutputFormat.json:
        print_json(data)
        return
    rows = [[k, data[k]] for k in keys]
    print_table(f"Undulating fins ({res.case}): AR {res.ar:g}, Θ {theta:g}°, n {n:g}",
                ["", "value"], rows)


def _scheme(time_scheme: str, outer: int | None) -> dict | None:
    """The fin run's numerics (cfd.fins.SCHEME_OPTIONS) from the CLI options; None = defaults."""
    from cfd.solver import TIME_SCHEMES
    from sim.errors import InputError

    if time_scheme not in TIME_SCHEMES:
        raise InputError(f"unknown --time-scheme {time_scheme!r}; choose one of "
                         f"{', '.join(TIME_SCHEMES)}")
    if outer is None:
        outer = 2 if time_scheme == "bdf2" else 1
    if not (1 <= outer <= 10):
        raise InputError(f"--outer-correctors must be in 1..10, got {outer}")
    scheme = {}
    if time_scheme != "euler":
        scheme["time_scheme"] = time_scheme
    if outer != 1:
        scheme["n_outer"] = outer
    return scheme or None


def _run_fins_with_progress(fn, show: bool, **kw):
    """Rich progress bar on stderr, started at the first step (input errors stay one line)."""
    if not show:
        return fn(**kw)
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from ._output import console

    state = {}

    def progress(step, total, t, xt):
        if "bar" not in state:
            bar = Progress(TextColumn("{task.description}"), BarColumn(), TimeElapsedColumn(),
                           console=console(stderr=True), transient=True)
            bar.start()
            state["bar"], state["task"] = bar, bar.add_task("fins", total=total)
        state["bar"].update(state["task"], completed=step,
                            description=f"step {step}/{total}  t={t:.3f}  X_T={xt:+.5f}")

    try:
        return fn(progress=progress, **kw)
    finally:
        if "bar" in state:
            state["bar"].stop()


def _floats(text: str, name: str) -> list[float]:
    from sim.errors import InputError

    try:
        vals = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise InputError(f"{name} must be a comma-separated list of numbers, got {text!r}") from None
    if not vals:
        raise InputError(f"{name} needs at least one value")
    return vals


@app.command("sweep")
def sweep(
    case: str = typer.Option("flat", "--case", help="flat or model4 (the thick Model-4 body)."),
    ar: str = typer.Option(None, "--ar", help="Aspect ratios, comma-separated (default 0.1 flat, 0.09 model4)."),
    gap: float = typer.Option(0.0, "--gap", help="model4: body–fin gap (fin lengths)."),
    theta: str = typer.Option("30", "--theta", help="Maximum fin angles Θ (deg), comma-separated."),
    n: str = typer.Option("2.65,3.18,3.98,5.3", "--n", help="Frequencies n = NL/U, comma-separated."),
    grid: str = typer.Option("coarse", "--grid", help="Fin grid: tiny, coarse, medium, thesis."),
    periods: int = typer.Option(3, "--periods"),
    steps_per_period: int = typer.Option(40, "--steps-per-period"),
    jobs: int = typer.Option(1, "--jobs", help="Independent points in this many processes."),
    dask: str = typer.Option(None, "--dask", help="Run the points on a Dask distributed cluster: the scheduler's tcp://HOST:PORT (needs the 'dask' extra)."),
    out: Path = typer.Option(..., "--out", help="CSV for `squidctl chart fit` (J, Kx, theta_deg, aspect_ratio, source)."),
    plot: Path = typer.Option(None, "--plot", help="PNG of the open characteristics Kx–J, the Θ²·AR³ collapse and η–J (Figs. 2.18–2.21)."),
    nonorth: int = typer.Option(0, "--nonorth-correctors", help="Non-orthogonal correctors per PISO corrector: 0 = compact pressure Laplacian; 1 = the pressure's cross terms too (two pressure solves; the fin tilts cells by up to Θ; see docs/cfd.md)."),
    time_scheme: str = typer.Option("euler", "--time-scheme", help="euler (implicit Euler, the thesis's) or bdf2 (second order, GCL-consistent grid flux; see docs/cfd.md)."),
    outer: int = typer.Option(None, "--outer-correctors", help="PIMPLE outer passes per step (1 = PISO; default 1 for euler, 2 for bdf2, whose second order needs one outer pass; OpenFOAM's anchor uses 3)."),
    output: OutputFormat = typer.Option(OutputFormat.table, "--format"),
) -> None:
    """Open characteristics Kx(J) over AR × Θ × n (Figs. 2.18, 2.19), as a chart-fit CSV."""
    from cfd.fin_sweep import run_sweep, write_sweep_csv
    from sim.errors import InputError

    if jobs < 1:
        raise InputError(f"--jobs must be >= 1, got {jobs}")
    ars = None if ar is None else _floats(ar, "--ar")
    thetas, ns = _floats(theta, "--theta"), _floats(n, "--n")
    for path in (out, plot):  # before a long sweep, not after it
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
    show = output is OutputFormat.table
    state = {}

    def progress(done, total):
        if not show:
            return
        if "bar" not in state:
            from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

            from ._output import console

            bar = Progress(TextColumn("{task.description}"), BarColumn(), TimeElapsedColumn(),
                           console=console(stderr=True), transient=True)
            bar.start()
            state["bar"], state["task"] = bar, bar.add_task("sweep", total=total)
        state["bar"].update(state["task"], completed=done, description=f"point {done}/{total}")

    try:
        rows = run_sweep(ars, thetas, ns, jobs=jobs, progress=progress, case=case, grid=grid,
                         periods=periods, steps_per_period=steps_per_period, gap=gap,
                         dask_address=dask, nonorthogonal_correctors=nonorth,
                         scheme=_scheme(time_scheme, outer))
    finally:
        if "bar" in state:
            state["bar"].stop()
    out.parent.mkdir(parents=True, exist_ok=True)
    details = write_sweep_csv(rows, out)
    result = {"csv": str(out), "details": str(details), "backend": f"dask {dask}" if dask
              else f"{jobs} process{'es' if jobs > 1 else ''}", "points": rows}
    if plot is not None:
        from cfd.plots import plot_open_characteristics

        plot_open_characteristics([dict(r, case=case) for r in rows], plot,
                                  title=f"{case} body, grid {grid}")
        result["plot"] = str(plot)
    if output is OutputFormat.json:
        print_json(result)
        return
    print_table(f"Fin open characteristics ({case}, {grid}) → {out}",
                ["AR", "Θ", "n", "J", "Kx", "mean X_T"],
                [[r["aspect_ratio"], r["theta_deg"], r["n"], r["J"], r["Kx"], r["mean_fx"]]
                 for r in rows])


@app.command("export-foam")
def export_foam(
    case: str = typer.Option("flat", "--case", help="flat, model4 (the fin runs of `cfd run`) or blasius (the plate of `cfd blasius`)."),
    ar: float = typer.Option(None, "--ar", help="Fin aspect ratio (default 0.1 flat, 0.09 model4)."),
    gap: float = typer.Option(0.0, "--gap", help="model4: body–fin gap (fin lengths)."),
    theta: float = typer.Option(30.0, "--theta", help="Maximum fin angle Θ in degrees (0: a fixed mesh)."),
    n: float = typer.Option(4.0, "--n", help="Fin frequency n = N L / U."),
    grid: str = typer.Option("coarse", "--grid", help="Grid preset of the case (fins: tiny, coarse, medium, thesis; blasius: coarse, medium, fine, thesis, thesis2d)."),
    periods: int = typer.Option(3, "--periods", help="Periods after the ramp period."),
    steps_per_period: int = typer.Option(40, "--steps-per-period"),
    re: float = typer.Option(1.0e4, "--re", help="Reynolds number U L / ν."),
    time_scheme: str = typer.Option("euler", "--time-scheme", help="euler (OpenFOAM Euler) or bdf2 (backward)."),
    outer: int = typer.Option(None, "--outer-correctors", help="PIMPLE nOuterCorrectors (default as `cfd run`: 1 for euler, 2 for bdf2)."),
    nonorth: int = typer.Option(0, "--nonorth-correctors", help="nNonOrthogonalCorrectors."),
    dt: float = typer.Option(None, "--dt", help="blasius: time step (default as `cfd blasius`)."),
    t_end: float = typer.Option(10.0, "--t-end", help="blasius: end time."),
    steps: int = typer.Option(None, "--steps", help="Stop after this many steps (a smoke test or a timing)."),
    out: Path = typer.Option(..., "--out", help="Case directory to write (created; files in it are replaced)."),
    output: OutputFormat = typer.Option(OutputFormat.table, "--format"),
) -> None:
    """An OpenFOAM (pimpleFoam) case on our own vertices: polyMesh with the plate/fin as baffles,
    boundary conditions, fvSchemes/fvSolution, the fin's tabulated point displacement, forces
    function objects and an Allrun, to cross-check a result in OpenFOAM."""
    from cfd.foam import export_case
    from sim.errors import InputError

    if not (re > 0):
        raise InputError(f"--re must be positive, got {re}")
    if steps is not None and steps < 1:
        raise InputError(f"--steps must be >= 1, got {steps}")
    if dt is not None and not dt > 0:
        raise InputError(f"--dt must be positive, got {dt}")
    sch = _scheme(time_scheme, outer) or {}
    info = export_case(out, case=case, grid=grid, ar=ar, theta=theta, n=n, periods=periods,
                       steps_per_period=steps_per_period, re=re, gap=gap,
                       time_scheme=time_scheme, outer_correctors=sch.get("n_outer", 1),
                       nonorthogonal_correctors=nonorth, dt=dt, t_end=t_end, steps=steps)
    if output is OutputFormat.json:
        print_json(info)
        return
    rows = [[k, info[k]] for k in ("case", "grid", "cells", "faces", "points", "dt", "steps",
                                   "time_scheme", "outer_correctors", "moving")]
    rows += [[f"patch {k}", v] for k, v in info["patches"].items()]
    print_table(f"OpenFOAM case → {info['dir']} (run ./Allrun)", ["", "value"], rows)


@app.command("validate")
def validate(
    level: str = typer.Option("quick", "--level", help="quick: operators, GCL, cavity, coarse plate (≈ 10 s); full: also the skewed cavity and the thesis and finest plate grids (≈ 40 s)."),
    output: OutputFormat = typer.Option(OutputFormat.table, "--format"),
) -> None:
    """The CFD solver against known answers: manufactured solution order, free stream on moving
    grids, Ghia's cavity, Blasius.  Exit 1 if a check fails."""
    from cfd.validate import LEVELS, run_validation
    from sim.errors import InputError, SquidError

    if level not in LEVELS:
        raise InputError(f"unknown --level {level!r}; choose one of {', '.join(LEVELS)}")
    status = None
    if output is OutputFormat.table:
        from ._output import console

        status = console(stderr=True).status("validating")
        status.start()

    def progress(k, total, name):
        if status is not None:
            status.update(f"check {k + 1}/{total}: {name.replace('_', ' ')}")

    try:
        checks = run_validation(level, progress)
    finally:
        if status is not None:
            status.stop()
    failed = [c.name for c in checks if not c.passed]
    if output is OutputFormat.json:
        print_json({"level": level, "passed": not failed, "checks": [c.to_dict() for c in checks]})
    else:
        print_table(f"CFD validation ({level}): {len(checks) - len(failed)} of {len(checks)} pass",
                    ["check", "quantity", "measured", "reference", "tolerance", "result", "s",
                     "note"],
                    [[c.name, c.quantity, c.measured, c.reference, c.tolerance,
                      "pass" if c.passed else "FAIL", round(c.seconds, 1), c.source]
                     for c in checks])
    if failed:
        raise SquidError(f"{len(failed)} of {len(checks)} validation checks failed: "
                         + ", ".join(failed))
