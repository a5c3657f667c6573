"""``squidctl cfd``: the Navier–Stokes CFD of Chapter 2 (flat plate vs Blasius; undulating side fins)."""

from __future__ import annotations

from pathlib import Path

import typer

from ._options import format_option
from ._output import OutputFormat, note, print_json, print_table, progress_bar

app = typer.Typer(no_args_is_help=True)

# The options `cfd run`, `cfd sweep` and `cfd export-foam` share: one name, metavar and help
# each (sweep takes lists of the same quantities; its help says so).
_SCHEME_HELP = {
    "time": "euler (implicit Euler, the thesis's; OpenFOAM Euler) or bdf2 (second order, "
            "GCL-consistent grid flux; OpenFOAM backward; see docs/cfd.md).",
    "outer": "PIMPLE outer passes per step (1 = PISO; default 1 for euler, 2 for bdf2, whose "
             "second order needs one outer pass; OpenFOAM's anchor uses 3).",
    "nonorth": "Non-orthogonal correctors per PISO corrector: 0 = compact pressure Laplacian; "
               "1 = the pressure's cross terms too (two pressure solves; the fin tilts cells "
               "by up to Θ; see docs/cfd.md).",
}


def _case_option(extra: str = ""):
    return typer.Option("flat", "--case",
                        metavar="flat|model4" + ("|blasius|stokes" if extra else ""),
                        help="flat (the flat body of §2.3.3.1) or model4 (the thick Model-4 body "
                             "of §2.3.3.2)" + extra + ".")


def _ar_option(many: bool = False):
    return typer.Option(None, "--ar", metavar="AR,..." if many else "AR",
                        help=("Fin aspect ratios, comma-separated" if many else "Fin aspect ratio")
                             + ": fin width / fin length (default 0.1 flat, 0.09 model4).")


def _gap_option():
    return typer.Option(0.0, "--gap", metavar="W",
                        help="model4: spanwise gap between the body side and the fin root, open "
                             "to flow (fin lengths; §2.5.3).")


def _theta_option(many: bool = False):
    return typer.Option("30" if many else 30.0, "--theta", metavar="DEG,..." if many else "DEG",
                        help=("Maximum fin angles Θ in degrees (Eq. 2.2), comma-separated."
                              if many else "Maximum fin angle Θ in degrees (Eq. 2.2)."))


def _n_option(many: bool = False):
    return typer.Option("2.65,3.18,3.98,5.3" if many else 4.0, "--n",
                        metavar="N,..." if many else "N",
                        help=("Non-dimensional fin frequencies, comma-separated" if many
                              else "Non-dimensional fin frequency") + ": n = N L / U (J = 1/n).")


def _grid_option(extra: str = ""):
    return typer.Option("coarse", "--grid", metavar="NAME",
                        help="Fin grid: tiny, coarse, medium, fine, finer (flat only: wall spacing 0.003, 0.0022), "
                             "thesis (Table 2.2 point counts; model4: Table 2.3)" + extra + ".")


def _periods_option():
    return typer.Option(3, "--periods", metavar="P",
                        help="Periods after the first (ramp) period; means over the last one.")


def _spp_option():
    return typer.Option(40, "--steps-per-period", metavar="K", help="Time steps per fin period.")


def _re_option():
    return typer.Option(1.0e4, "--re", metavar="RE", help="Reynolds number U L / ν.")


def _time_scheme_option():
    return typer.Option("euler", "--time-scheme", metavar="euler|bdf2", help=_SCHEME_HELP["time"])


def _outer_option():
    return typer.Option(None, "--outer-correctors", metavar="K", help=_SCHEME_HELP["outer"])


def _nonorth_option():
    return typer.Option(0, "--nonorth-correctors", metavar="K", help=_SCHEME_HELP["nonorth"])



@app.command("blasius")
def blasius(
    grid: str = typer.Option("coarse", "--grid", help="Grid preset: coarse, medium, fine, thesis (Table 2.2, 3-D), thesis2d (its x-z plane)."),
    re: float = _re_option(),
    out: Path = typer.Option(None, "--out", help="Directory for checkpoint.npz and .vts snapshots."),
    plot: Path = typer.Option(None, "--plot", help="Write a PNG of the friction history and local c_f."),
    dt: float = typer.Option(None, "--dt", help="Time step (L/U); default per grid."),
    t_end: float = typer.Option(10.0, "--t-end", help="Stop at this time if not converged earlier."),
    tol: float = typer.Option(5e-4, "--tol", help="Steady when C_F changes less than this (relative) per time unit."),
    vtk_every: int = typer.Option(0, "--vtk-every", help="Write a .vts snapshot every K steps, and one at the end (0 = none; needs --out)."),
    checkpoint_every: int = typer.Option(100, "--checkpoint-every", help="Checkpoint every K steps (needs --out)."),
    resume: bool = typer.Option(False, "--resume", help="Continue the run checkpointed in --out."),
    max_steps: int = typer.Option(None, "--max-steps", help="Stop after this many more steps (checkpointed; continue with --resume)."),
    output: OutputFormat = format_option(),
) -> None:
    """Flat plate from rest (U ramped 0 → 1) to steady friction, against Blasius."""
    import math

    from cfd.blasius import run_blasius
    from cfd.grid import PRESETS
    from sim.core.errors import InputError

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
    if plot is not None:
        from sim.core.resultfile import check_png_path

        check_png_path(plot)  # before the run, not after it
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
    if plot is not None:
        note(f"plot written to {plot}")


def _run_with_progress(fn, show: bool, **kw):
    """Run with a progress bar on stderr (step, time, residuals, friction), started at the first
    step, so input errors raised before it stay one clean line."""
    if not show:
        return fn(**kw)
    with progress_bar("cfd") as update:
        res = fn(progress=lambda info, cf, total: update(info.step, total, (
            f"step {info.step}  t={info.time:.3f}  U={info.U:.3f}  "
            f"res={info.momentum_residual:.1e}  div={info.continuity:.1e}  C_F={cf:.5f}")), **kw)
    if not res.converged:
        note(f"C_F not steady to {kw.get('tol')} by t = {res.time:g}")
    return res


@app.command("run")
def run(
    case: str = _case_option(),
    ar: float = _ar_option(),
    gap: float = _gap_option(),
    theta: float = _theta_option(),
    n: float = _n_option(),
    grid: str = _grid_option(),
    periods: int = _periods_option(),
    steps_per_period: int = _spp_option(),
    re: float = _re_option(),
    out: Path = typer.Option(None, "--out", help="Directory for histories.csv, forces.png, summary.json, checkpoints, .vts."),
    vtk_every: int = typer.Option(0, "--vtk-every", help="Write a .vts snapshot every K steps (needs --out)."),
    resume: bool = typer.Option(False, "--resume", help="Continue the run checkpointed in --out."),
    no_flat: bool = typer.Option(False, "--no-flat", help="Skip the flat-fin reference run (no thrust, Kx)."),
    smooth_sweeps: int = typer.Option(0, "--smooth-sweeps", help="TTM sweeps per step after the blended grid (0 = blended only; guarded, see docs/cfd.md)."),
    nonorth: int = _nonorth_option(),
    time_scheme: str = _time_scheme_option(),
    outer: int = _outer_option(),
    output: OutputFormat = format_option(),
) -> None:
    """A body with undulating side fins (Eqs. 2.1–2.3): forces, thrust, Kx = T J², η."""
    import json

    from cfd.fin_cases import fin_case
    from cfd.fins import run_fins, write_histories_csv
    from sim.core.errors import InputError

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
        from sim.core.resultfile import write_atomic

        write_atomic(out / "summary.json", json.dumps(data, indent=2))
    if output is OutputFormat.json:
        print_json(data)
        return
    rows = [[k, data[k]] for k in keys]
    print_table(f"Undulating fins ({res.case}): AR {res.ar:g}, Θ {theta:g}°, n {n:g}",
                ["", "value"], rows)


def _scheme(time_scheme: str, outer: int | None) -> dict | None:
    """The fin run's numerics (cfd.fins.SCHEME_OPTIONS) from the CLI options; None = defaults."""
    from cfd.solver import TIME_SCHEMES
    from sim.core.errors import InputError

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
    """A progress bar on stderr, started at the first step (input errors stay one line)."""
    if not show:
        return fn(**kw)
    with progress_bar("fins") as update:
        return fn(progress=lambda step, total, t, xt: update(
            step, total, f"step {step}/{total}  t={t:.3f}  X_T={xt:+.5f}"), **kw)


def _floats(text: str, name: str) -> list[float]:
    from sim.core.errors import InputError

    try:
        vals = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise InputError(f"{name} must be a comma-separated list of numbers, got {text!r}") from None
    if not vals:
        raise InputError(f"{name} needs at least one value")
    return vals


@app.command("sweep")
def sweep(
    case: str = _case_option(),
    ar: str = _ar_option(many=True),
    gap: float = _gap_option(),
    theta: str = _theta_option(many=True),
    n: str = _n_option(many=True),
    grid: str = _grid_option(),
    periods: int = _periods_option(),
    steps_per_period: int = _spp_option(),
    jobs: int = typer.Option(1, "--jobs", help="Independent points in this many processes."),
    dask: str = typer.Option(None, "--dask", help="Run the points on a Dask distributed cluster: the scheduler's tcp://HOST:PORT (needs the 'dask' extra)."),
    out: Path = typer.Option(..., "--out", help="CSV for `squidctl chart fit` (J, Kx, theta_deg, aspect_ratio, source)."),
    plot: Path = typer.Option(None, "--plot", help="PNG of the open characteristics Kx–J, the Θ²·AR³ collapse and η–J (Figs. 2.18–2.21)."),
    nonorth: int = _nonorth_option(),
    time_scheme: str = _time_scheme_option(),
    outer: int = _outer_option(),
    output: OutputFormat = format_option(),
) -> None:
    """Open characteristics Kx(J) over AR × Θ × n (Figs. 2.18, 2.19), as a chart-fit CSV."""
    from cfd.fin_sweep import run_sweep, write_sweep_csv
    from sim.core.errors import InputError

    if jobs < 1:
        raise InputError(f"--jobs must be >= 1, got {jobs}")
    ars = None if ar is None else _floats(ar, "--ar")
    thetas, ns = _floats(theta, "--theta"), _floats(n, "--n")
    if plot is not None:
        from sim.core.resultfile import check_png_path

        plot.parent.mkdir(parents=True, exist_ok=True)
        check_png_path(plot)  # before a long sweep, not after it
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
    with progress_bar("sweep") as update:
        rows = run_sweep(ars, thetas, ns, jobs=jobs,
                         progress=(lambda done, total: update(done, total, f"run {done}/{total}"))
                         if output is OutputFormat.table else None,
                         case=case, grid=grid, periods=periods, steps_per_period=steps_per_period,
                         gap=gap, dask_address=dask, nonorthogonal_correctors=nonorth,
                         scheme=_scheme(time_scheme, outer))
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
    note(f"csv written to {out} (details: {details})")
    if plot is not None:
        note(f"plot written to {plot}")


@app.command("export-foam")
def export_foam(
    case: str = _case_option(" as `cfd run`, blasius (the plate of `cfd blasius`) or stokes "
                             "(validate's heaving Stokes plate, exact wall shear)"),
    ar: float = _ar_option(),
    gap: float = _gap_option(),
    theta: float = _theta_option(),
    n: float = _n_option(),
    grid: str = _grid_option("; blasius: coarse, medium, fine, thesis, thesis2d; stokes: "
                             "coarse, medium, thesis (that fin grid's wall spacing), resolved"),
    periods: int = _periods_option(),
    steps_per_period: int = _spp_option(),
    re: float = _re_option(),
    time_scheme: str = _time_scheme_option(),
    outer: int = _outer_option(),
    nonorth: int = _nonorth_option(),
    dt: float = typer.Option(None, "--dt", help="blasius: time step (default as `cfd blasius`)."),
    t_end: float = typer.Option(10.0, "--t-end", help="blasius: end time."),
    steps: int = typer.Option(None, "--steps", help="Stop after this many steps (a smoke test or a timing)."),
    out: Path = typer.Option(..., "--out", help="Case directory to write (created; files in it are replaced)."),
    output: OutputFormat = format_option(),
) -> None:
    """An OpenFOAM (pimpleFoam) case on our own vertices: polyMesh with the plate/fin as baffles,
    boundary conditions, fvSchemes/fvSolution, the fin's tabulated point displacement, forces
    function objects and an Allrun, to cross-check a result in OpenFOAM."""
    from cfd.foam import export_case
    from sim.core.errors import InputError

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
    output: OutputFormat = format_option(),
) -> None:
    """The CFD solver against known answers: manufactured solution order, free stream on moving
    grids, Ghia's cavity, Blasius.  Exit 1 if a check fails."""
    from cfd.validate import LEVELS, run_validation
    from sim.core.errors import InputError, SquidError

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
