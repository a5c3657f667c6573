"""The moving fin's friction rise and Kx, ours beside OpenFOAM's on the same vertices (issue 17).

    python benchmarks/cfd_fins_foam_table.py [--grids coarse,medium] [--ars 0.1,0.075]
        [--foam-cases DIR [--run-foam]] [--outer] [--preset NAME=v1,...,v9]

OpenFOAM's side is the anchor's measured table (``shared/anchors/openfoam-fin``:
pimpleFoam, PIMPLE 3 outer, Laplacian grid motion, Euler, Δt = T/40, ramp + 3 periods), or,
where ``--foam-cases DIR`` holds both runs of a point (``<grid>_pts_ar<AR>_t<Θ>`` — or, forces
only, ``<grid>_ar<AR>_t<Θ>`` — and the flat fin ``<grid>_ar<AR>_t0``; ``--run-foam`` makes them
with the same setting), their forces.
``--preset`` registers a flat-fin grid of its own (the nine fields of
``cfd.fin_grid.FlatFinPreset``), e.g. ``f3=14,31,21,6,10,12,21,0.003,0.012``: wall spacing
0.003, the finest on which OpenFOAM's Laplacian motion keeps every cell valid at Θ 30°.  Ours,
same grid, Δt, start and periods, in up to four variants:

* ``old``: the predictor convecting with the lagged absolute flux (before issue 17);
* ``new``: the lagged relative flux with the continuity fix (today's default; PISO);
* ``new, OF motion``: the same on OpenFOAM's own moving vertices, read from ``--foam-cases
  DIR/<grid>_pts_ar<AR>_t<Θ>/<time>/polyMesh/points`` (an anchor case run with writeInterval 1
  and binary output); the grid motion is then no longer a difference.  ``--run-foam`` makes
  those cases first (``cfd export-foam`` of the anchor's setting — PIMPLE 3 outer, one
  non-orthogonal corrector — with the points of every step; it reproduces the anchor's mesh
  and forces), where they are missing and OpenFOAM is installed;
* ``--outer``: also ``new`` with 3 PIMPLE outer passes on OpenFOAM's motion (its setting).

Prints ΔX_F = X_F − X_F,flat, the fin's pressure thrust Tp, T and Kx = T J² per row, each
code's ΔX_F over OpenFOAM's, and Kx(AR 0.1)/Kx(AR 0.075), net and pressure part.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cfd.fin_grid import fin_grid  # noqa: E402
from cfd.fin_motion import FinMotion  # noqa: E402
from cfd.fins import run_fins  # noqa: E402
from cfd.foam import FoamGridMotion  # noqa: E402


def _anchor_dir() -> Path:
    if "FOAM_ANCHOR" in os.environ:
        return Path(os.environ["FOAM_ANCHOR"])
    for p in Path(__file__).resolve().parents:          # ../shared beside the checkout
        if (p / "shared" / "anchors" / "openfoam-fin").exists():
            return p / "shared" / "anchors" / "openfoam-fin"
    return Path("shared/anchors/openfoam-fin")


ANCHOR = _anchor_dir()
N, SPP, PERIODS = 4.0, 40, 3
J2 = 1.0 / N ** 2


def anchor_rows(path: Path) -> dict:
    out = {}
    for line in path.read_text().splitlines():
        d = json.loads(line)
        out[os.path.basename(d["case"])] = d
    return out


def make_foam_run(case: Path, grid: str, ar: float, theta: float) -> None:
    """The anchor's OpenFOAM run, exported by ``cfd export-foam``; a moving fin (θ > 0) writes
    its points every step (binary) for ``ours on OpenFOAM's motion``, the flat fin forces only."""
    import shutil
    import subprocess

    from cfd.foam import export_case

    if shutil.which("pimpleFoam") is None:
        raise SystemExit("--run-foam: pimpleFoam not found (apt-get install openfoam)")
    points = {"write_interval": 1, "write_format": "binary"} if theta else {}
    export_case(case, case="flat", grid=grid, ar=ar, theta=theta, n=N, periods=PERIODS,
                steps_per_period=SPP, outer_correctors=3, nonorthogonal_correctors=1, **points)
    env = dict(os.environ, WM_PROJECT_DIR=os.environ.get("WM_PROJECT_DIR",
                                                          "/usr/share/openfoam"))
    subprocess.run(["./Allrun"], cwd=case, env=env, check=True)


def foam_case_row(case: Path) -> dict | None:
    """Last-period means of an exported fin case's x forces, the anchor table's keys (X_F,
    X_P, X_T of body + fin, the fin's X_P, each wall's X_F), or None where the run is missing
    or unfinished."""
    from cfd.foam import read_forces

    try:
        b = read_forces(case / "postProcessing" / "forces_body" / "0" / "force.dat")
        f = read_forces(case / "postProcessing" / "forces_fin" / "0" / "force.dat")
    except FileNotFoundError:
        return None
    if len(b) < (PERIODS + 1) * SPP or len(f) != len(b):
        return None
    last = slice(len(b) - SPP, len(b))
    xp, xf = float((b[last, 4] + f[last, 4]).mean()), float((b[last, 7] + f[last, 7]).mean())
    return {"XF": xf, "XP": xp, "XT": xp + xf, "XP_fin": float(f[last, 4].mean()),
            "XF_fin": float(f[last, 7].mean()), "XF_body": float(b[last, 7].mean())}


def register_presets(specs) -> None:
    from cfd.fin_cases import register_preset
    from cfd.fin_grid import FlatFinPreset

    for spec in specs:
        name, vals = spec.split("=")
        v = vals.split(",")
        register_preset("flat", name, FlatFinPreset(*[int(q) for q in v[:7]],
                                                    float(v[7]), float(v[8])))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grids", default="coarse,medium")
    ap.add_argument("--ars", default="0.1,0.075")
    ap.add_argument("--theta", type=float, default=30.0)
    ap.add_argument("--foam-cases", type=Path, default=None)
    ap.add_argument("--anchor", type=Path, default=ANCHOR / "results_foam.jsonl")
    ap.add_argument("--outer", action="store_true")
    ap.add_argument("--run-foam", action="store_true",
                    help="make the --foam-cases runs that are missing (needs pimpleFoam)")
    ap.add_argument("--preset", action="append", default=[],
                    help="NAME=v1,...,v9: a flat-fin grid preset of this study's own")
    a = ap.parse_args()
    register_presets(a.preset)
    if not a.anchor.exists():
        ap.exit(2, f"no OpenFOAM anchor table at {a.anchor}: give --anchor FILE or set "
                   "FOAM_ANCHOR to shared/anchors/openfoam-fin\n")
    of = anchor_rows(a.anchor)
    th = a.theta
    rows = []
    print(f"{'grid':7} {'AR':>6} {'code':22} {'dX_F':>9} {'Tp':>9} {'T':>9} {'Kx':>10} "
          f"{'dX_F/OF':>8} {'s':>6}")
    for grid in a.grids.split(","):
        for ar in (float(v) for v in a.ars.split(",")):
            case = (a.foam_cases / f"{grid}_pts_ar{ar:g}_t{th:g}") if a.foam_cases else None
            flat = (a.foam_cases / f"{grid}_ar{ar:g}_t0") if a.foam_cases else None
            if case is not None and a.run_foam and not case.exists():
                make_foam_run(case, grid, ar, th)
            if flat is not None and a.run_foam and not flat.exists():
                make_foam_run(flat, grid, ar, 0.0)
            label = "OpenFOAM (anchor)"
            fo = of.get(f"{grid}_ar{ar:g}_t{th:g}")
            ff = of.get(f"{grid}_ar{ar:g}_t0")
            forces_only = (a.foam_cases / f"{grid}_ar{ar:g}_t{th:g}") if a.foam_cases else None
            moving = case if case is not None and foam_case_row(case) else forces_only
            if moving is not None and foam_case_row(moving) and foam_case_row(flat):
                label, fo, ff = "OpenFOAM (this run)", foam_case_row(moving), foam_case_row(flat)
            if fo is None or ff is None:
                print(f"no OpenFOAM row for {grid} AR {ar:g} (anchor or --foam-cases)")
                continue
            d_of = fo["XF"] - ff["XF"]
            t_of = -(fo["XT"] - ff["XT"])
            res = {label: (d_of, -fo["XP_fin"], t_of, t_of * J2, 0.0)}
            variants = [("ours old (abs. flux)", dict(convecting_flux="absolute",
                                                       continuity_fix=False), None),
                        ("ours new", {}, None)]
            if case is not None and case.exists():
                g = fin_grid(grid, ar)
                fm = FinMotion(g, N, th)

                def exact(t, X, fm=fm):
                    X[fm.i0:fm.i1 + 1, fm.jr:fm.jt + 1, fm.kp] = fm.fin_vertices(t)
                    return X

                motion = FoamGridMotion(case, g.X.shape[:3], 1.0 / (N * SPP), exact)
                variants.append(("ours new, OF motion", {}, motion))
                if a.outer:
                    variants.append(("ours new, OF mot., 3 outer", {"n_outer": 3}, motion))
            cache: dict = {}
            for name, scheme, motion in variants:
                t0 = time.perf_counter()
                r = run_fins(ar=ar, theta=th, n=N, grid=grid, periods=PERIODS,
                             steps_per_period=SPP, scheme=scheme or None, grid_motion=motion,
                             _flat_cache=cache)
                res[name] = (r.friction_rise, r.pressure_thrust, r.thrust, r.kx,
                             time.perf_counter() - t0)
            for name, (dxf, tp, t, kx, sec) in res.items():
                print(f"{grid:7} {ar:6g} {name:22} {dxf:9.6f} {tp:9.6f} {t:9.6f} {kx:10.4e} "
                      f"{dxf / d_of:8.3f} {sec:6.1f}", flush=True)
                rows.append(dict(grid=grid, ar=ar, theta=th, code=name, friction_rise=dxf,
                                 pressure_thrust=tp, thrust=t, kx=kx, kx_pressure=tp * J2))
    print("\nKx(AR 0.1)/Kx(AR 0.075) at Θ", th)
    for grid in a.grids.split(","):
        for code in dict.fromkeys(r["code"] for r in rows):
            hi = [r for r in rows if r["grid"] == grid and r["code"] == code and r["ar"] == 0.1]
            lo = [r for r in rows if r["grid"] == grid and r["code"] == code and r["ar"] == 0.075]
            if hi and lo:
                print(f"{grid:7} {code:26} net {hi[0]['kx'] / lo[0]['kx']:.3f}   pressure part "
                      f"{hi[0]['kx_pressure'] / lo[0]['kx_pressure']:.3f}")
    print(json.dumps(rows))


if __name__ == "__main__":
    main()
