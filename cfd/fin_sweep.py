"""Sweeps of fin runs over AR × Θ × n: the open characteristics Kx(J) of Figs. 2.18–2.21,
as the CSV ``squidctl chart fit`` reads (one row per point: J, Kx, Θ, AR, source) and its
details beside it.  Independent points run in processes or as Dask tasks
(``sim.runs.distributed``); in one process, and between the processes of ``jobs`` > 1, each distinct
flat-fin reference is computed once and shared by the points.
"""

from __future__ import annotations

import inspect
import multiprocessing
import os
from pathlib import Path

from .fin_cases import fin_case
from .fins import check_fin_inputs, flat_reference_forces, run_fins

_RUN_DEFAULTS = {k: p.default for k, p in inspect.signature(run_fins).parameters.items()}


def _sweep_point(args):
    ar, theta, n, kw = args
    r = run_fins(ar=ar, theta=theta, n=n, **kw)
    body = fin_case(r.case).body_label(r.gap)
    return {"J": r.j, "Kx": r.kx, "theta_deg": theta, "aspect_ratio": ar, "n": n,
            "mean_fx": r.mean_fx, "thrust": r.thrust, "efficiency": r.efficiency,
            "kx_pressure": r.kx_pressure, "pressure_thrust": r.pressure_thrust,
            "friction_rise": r.friction_rise, "wall_time_s": r.wall_time_s,
            "source": f"squidctl cfd sweep, {body}, grid {r.grid} ({r.cells} cells), "
                      f"{r.periods}+1 periods x {r.steps_per_period} steps"}


def _flat_task(args):
    """One flat-fin reference (the same call run_fins makes): {its cache key: (X_T, X_F)}."""
    ar, n, kw = args
    o = {k: kw.get(k, _RUN_DEFAULTS[k]) for k in ("grid", "periods", "steps_per_period", "re",
                                                  "body_half_width", "case", "gap", "scheme")}
    cache: dict = {}
    flat_reference_forces(o["grid"], ar, n, o["periods"], o["steps_per_period"], o["re"],
                          o["body_half_width"], None, cache, o["case"], o["gap"], o["scheme"])
    return cache


def _worker_threads(n: int) -> None:
    import numba

    numba.set_num_threads(n)


def run_sweep(ars, thetas, ns, jobs: int = 1, progress=None, dask_address: str | None = None,
              **kw) -> list[dict]:
    """Every (AR, Θ, n) point; independent points in ``jobs`` processes, or one task each on
    the Dask cluster at ``dask_address``.  Rows for the CSV that ``squidctl chart fit`` reads
    (J, Kx, theta_deg, aspect_ratio, source).  ``ars`` None: the case's default aspect ratio.
    ``progress(done, total)`` after every finished run (with ``jobs`` > 1 the flat-fin
    references count as runs, done first)."""
    if ars is None:
        ars = [fin_case(kw.get("case", "flat")).default_ar]
    for ar in ars:
        for th in thetas:
            for n in ns:
                check_fin_inputs(ar, th, n, kw.get("periods", 3),
                                 kw.get("steps_per_period", 40), kw.get("case", "flat"),
                                 kw.get("grid", "coarse"), kw.get("gap", 0.0),
                                 kw.get("nonorthogonal_correctors", 0))
    kw.pop("out_dir", None)
    pts = [(ar, th, n, kw) for ar in ars for th in thetas for n in ns]
    rows = []
    if dask_address is not None:
        from sim.runs.distributed import map_on_dask

        # each task computes its own flat-fin reference (workers share no cache)
        return map_on_dask(dask_address, _sweep_point, [(p,) for p in pts], progress)
    if jobs <= 1:
        cache: dict = {}
        for p in pts:
            rows.append(_sweep_point((p[0], p[1], p[2], dict(kw, _flat_cache=cache))))
            if progress is not None:
                progress(len(rows), len(pts))
    else:
        from concurrent.futures import ProcessPoolExecutor

        # the cores shared out between the workers: a worker on two numba threads beside
        # another one oversubscribes the cores (the pressure solve is serial anyway)
        cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (
            os.cpu_count() or 1)
        # spawned, not forked: a parent that has run numba's OpenMP threads cannot fork safely
        with ProcessPoolExecutor(max_workers=jobs, initializer=_worker_threads,
                                 initargs=(max(1, cores // jobs),),
                                 mp_context=multiprocessing.get_context("spawn")) as ex:
            cache: dict = {}
            flats = sorted({(p[0], p[2]) for p in pts}) if kw.get("flat_reference", True) else []
            total = len(flats) + len(pts)      # progress counts the references' runs too
            # each distinct flat-fin reference once, before the points (a point computes its
            # own otherwise: the thesis sweep's 6 references would run 12 times)
            for done, c in enumerate(ex.map(_flat_task, [(ar, n, kw) for ar, n in flats]), 1):
                cache.update(c)
                if progress is not None:
                    progress(done, total)
            for row in ex.map(_sweep_point, [(p[0], p[1], p[2], dict(kw, _flat_cache=cache))
                                             for p in pts]):
                rows.append(row)
                if progress is not None:
                    progress(len(flats) + len(rows), total)
    return rows


CHART_COLUMNS = ("J", "Kx", "theta_deg", "aspect_ratio", "source")   # what chart fit reads
DETAIL_COLUMNS = ("J", "Kx", "theta_deg", "aspect_ratio", "n", "mean_fx", "thrust", "efficiency",
                  "kx_pressure", "pressure_thrust", "friction_rise", "wall_time_s", "source")


def write_sweep_csv(rows: list[dict], path: Path) -> Path:
    """``path``: exactly the columns ``squidctl chart fit`` accepts (it refuses unknown ones);
    ``<stem>_details.csv`` beside it: n, mean X_T, thrust, η and wall time too.  Both are
    result files (``sim.core.resultfile.StreamedFile``: ``NAME.partial`` renamed with the end line,
    a comment ``chart fit`` skips)."""
    import csv

    from sim.core.resultfile import StreamedFile

    path = Path(path)
    details = path.with_name(path.stem + "_details.csv")
    for p, cols in ((path, CHART_COLUMNS), (details, DETAIL_COLUMNS)):
        with StreamedFile(p) as out:
            w = csv.DictWriter(out.stream, fieldnames=cols)
            w.writeheader()
            for r in rows:
                w.writerow({k: r[k] for k in cols})
    return details
