"""``squidctl cfd``: the Navier–Stokes CFD of Chapter 2 (flat plate now; undulating fins next)."""

from __future__ import annotations

from pathlib import Path

import typer

from ._output import OutputFormat, note, print_json, print_table

app = typer.Typer(no_args_is_help=True)


def _plot(res, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    a.plot(res.history_t, res.history_cf, label="computed")
    a.axhline(res.blasius, ls="--", c="k", label="Blasius 1.328/√Re")
    a.axhline(res.blasius_te, ls=":", c="r", label="+ trailing-edge 2.661 Re$^{-7/8}$")
    a.set_ylim(0, 3 * res.blasius_te)
    a.set_xlabel("t (L/U)")
    a.set_ylabel("$C_F = X_F/(ρU^2L^2)$ per unit span, both sides")
    a.legend()
    x = np.asarray(res.strip_x)
    # strip_cf = both sides' τ_w/(ρU²) per unit area = one side's τ_w/(½ρU²)
    b.loglog(x, np.asarray(res.strip_cf), "o-", ms=3, label="computed")
    b.loglog(x, 0.664 / np.sqrt(res.re * x), "k--", label="Blasius 0.664/√Re$_x$")
    b.set_xlabel("x/L")
    b.set_ylabel("local $c_f = τ_w/(½ρU^2)$")
    b.legend()
    fig.suptitle(f"Flat plate, Re = {res.re:g}, grid {res.grid} ({res.cells} cells)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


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
    from sim.errors import InputError

    from cfd.cases import run_blasius
    from cfd.grid import PRESETS

    if grid not in PRESETS:
        raise InputError(f"unknown grid {grid!r}; choose one of {', '.join(PRESETS)}")
    if t_end <= 0:
        raise InputError(f"--t-end must be positive, got {t_end}")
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
        _plot(res, plot)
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
