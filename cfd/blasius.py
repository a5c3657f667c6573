"""Cases: the flat plate of §2.3.3.1 run to steady state and compared with Blasius.

Friction coefficient C_F = X_F / (ρ U² L²) summed over both sides of the plate, per unit span
(the half-domain friction divided by the half-span), so that for a spanwise-uniform flow it is
comparable with Blasius 2 × 0.664/√Re = 1.328/√Re and, with the trailing-edge (triple-deck)
correction of Jobe & Burggraf (1974), 1.328/√Re + 2.661 Re^(−7/8) (0.01412 at Re = 10⁴).

A run starts from rest with the inflow ramped 0 → 1 (Fig. 2.7), checkpoints every K steps
(atomically; the last good one survives a divergence), can resume bit-identically from its
checkpoint, writes .vts snapshots every M steps, and stops when C_F has changed by less than
``tol`` (relative) over one time unit.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from sim.core.errors import InputError

from .grid import PRESETS, flat_plate_grid
from .io import refuse_other_checkpoint, resume_checkpoint, save_checkpoint, write_vts
from .metrics import Geometry
from .solver import DivergenceError, Solver, flat_plate_bcs


def blasius(re: float) -> tuple[float, float]:
    """(1.328/√Re, 1.328/√Re + 2.661 Re^(−7/8))."""
    b = 1.328 / np.sqrt(re)
    return float(b), float(b + 2.661 * re ** (-7.0 / 8.0))


@dataclass
class BlasiusResult:
    friction_coefficient: float
    blasius: float
    blasius_te: float
    error_vs_blasius_te_pct: float
    grid: str
    cells: int
    steps: int
    wall_time_s: float
    converged: bool
    re: float
    dt: float
    time: float
    history_t: list = field(default_factory=list)
    history_cf: list = field(default_factory=list)
    strip_x: list = field(default_factory=list)
    strip_cf: list = field(default_factory=list)     # local c_f = τ_w/(½ρU²) per side
    checkpoint: str | None = None

    def to_dict(self) -> dict:
        return asdict(self)


DEFAULT_DT = {"coarse": 0.01, "medium": 0.01, "fine": 0.01, "thesis": 0.01, "thesis2d": 0.01,
              "small3d": 0.01}


def make_plate_solver(preset: str, re: float, dt: float, t_ramp: float = 1.0):
    if preset not in PRESETS:
        raise InputError(f"unknown grid {preset!r}; choose one of {', '.join(PRESETS)}")
    if not (re > 0 and np.isfinite(re)):
        raise InputError(f"--re must be a positive number, got {re}")
    if not (dt > 0 and np.isfinite(dt)):
        raise InputError(f"--dt must be a positive number, got {dt}")
    g = flat_plate_grid(preset, full_span=True)
    s = Solver(Geometry.from_vertices(g.X), g.blocked_k(), flat_plate_bcs("symmetry"), re=re,
               dt=dt, t_ramp=t_ramp)
    s.set_uniform(0.0)
    return g, s


def run_blasius(preset: str = "coarse", re: float = 1.0e4, dt: float | None = None,
                t_end: float = 10.0, tol: float = 5e-4, out_dir: str | Path | None = None,
                resume: bool = False, checkpoint_every: int = 100, vtk_every: int = 0,
                progress=None, max_steps: int | None = None) -> BlasiusResult:
    """Run the flat plate from rest to a steady friction force (see the module docstring)."""
    dt = DEFAULT_DT.get(preset, 0.01) if dt is None else dt
    g, s = make_plate_solver(preset, re, dt)
    span = float(g.X[0, -1, 0, 1] - g.X[0, 0, 0, 1])
    out = Path(out_dir) if out_dir is not None else None
    ckpt = out / "checkpoint.npz" if out is not None else None
    meta = {"grid": preset, "re": re, "dt": dt}
    hist_t: list[float] = []
    hist_cf: list[float] = []
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    if resume:
        st = resume_checkpoint(ckpt, meta)
        s.load_state(st)
        hist_t, hist_cf = list(st["hist_t"]), list(st["hist_cf"])
    else:
        refuse_other_checkpoint(ckpt, meta)
    n_total = int(round(t_end / dt))
    if max_steps is not None:
        n_total = min(n_total, s.step_count + max_steps)
    per_unit = max(1, int(round(1.0 / dt)))
    t0 = time.perf_counter()
    converged = False

    def checkpoint():
        if ckpt is not None:
            arrays = {k: np.asarray(v) for k, v in s.state().items()}
            arrays.update(meta=np.array(json.dumps(meta)), hist_t=np.array(hist_t),
                          hist_cf=np.array(hist_cf))
            save_checkpoint(ckpt, arrays)

    while s.step_count < n_total:
        try:
            info = s.step()
        except DivergenceError as exc:
            where = f"; last good checkpoint: {ckpt}" if ckpt is not None and ckpt.exists() else ""
            raise DivergenceError(f"{exc}{where}") from None
        cf = info.friction_x / span
        hist_t.append(info.time)
        hist_cf.append(cf)
        if progress is not None:
            progress(info, cf, n_total)
        if out is not None and vtk_every and s.step_count % vtk_every == 0:
            write_vts(out / f"flow_{s.step_count:06d}", s)
        if ckpt is not None and s.step_count % checkpoint_every == 0:
            checkpoint()
        if (info.time > s.t_ramp + 2.0 and len(hist_cf) > per_unit
                and abs(hist_cf[-1] - hist_cf[-1 - per_unit]) < tol * abs(hist_cf[-1])):
            converged = True
            break
    checkpoint()
    if out is not None and vtk_every:
        write_vts(out / "flow_final", s)
    f = s.forces()
    width = np.diff(g.X[g.plate_i[0]:g.plate_i[1] + 1, 0, 0, 0])
    b, bte = blasius(re)
    cf = hist_cf[-1] if hist_cf else float("nan")
    return BlasiusResult(
        friction_coefficient=cf, blasius=b, blasius_te=bte,
        error_vs_blasius_te_pct=100.0 * (cf / bte - 1.0), grid=preset, cells=g.n_cells,
        steps=s.step_count, wall_time_s=time.perf_counter() - t0, converged=converged, re=re,
        dt=dt, time=s.t, history_t=hist_t, history_cf=hist_cf,
        strip_x=f.strip_x.tolist(), strip_cf=(f.strip_friction_x / span / width).tolist(),
        checkpoint=str(ckpt) if ckpt is not None else None)
