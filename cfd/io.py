"""Output: VTK structured grids (.vts, ParaView) and atomic checkpoints."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .metrics import Geometry
from .solver import Solver, gradient_walls


def vorticity(s: Solver) -> np.ndarray:
    """ω = ∇ × u at the cell centres (Gauss gradients with the no-slip value on every wall
    face: the plate or fin, and a thick body's box; zero inside the body)."""
    G = s.geom
    grad = np.empty((3, 3) + G.shape)
    for c in range(3):
        gradient_walls(s.u[c], *G.S, G.V, s.wall_i, s.wall_j, s.wall_k, s.solid, 1,
                       s.uwall_k[c], grad[c])
    return np.stack([grad[2, 1] - grad[1, 2], grad[0, 2] - grad[2, 0], grad[1, 0] - grad[0, 1]])


def write_vts(path: str | Path, s: Solver) -> str:
    """Velocity, pressure and vorticity as cell data on the vertex grid (``path`` without
    extension; pyevtk appends .vts).  Returns the file written."""
    from pyevtk.hl import gridToVTK

    G: Geometry = s.geom
    E = G.E[1:-1, 1:-1, 1:-1]
    inner = (slice(1, -1),) * 3
    w = vorticity(s)
    u = s.u[(slice(None),) + inner]
    cell = {
        "velocity": tuple(np.ascontiguousarray(u[c]) for c in range(3)),
        "pressure": np.ascontiguousarray(s.p[inner]),
        "vorticity": tuple(np.ascontiguousarray(w[c]) for c in range(3)),
    }
    return gridToVTK(str(path), np.ascontiguousarray(E[..., 0]), np.ascontiguousarray(E[..., 1]),
                     np.ascontiguousarray(E[..., 2]), cellData=cell)


def save_checkpoint(path: str | Path, arrays: dict) -> None:
    """Write to a temporary file and rename: a crash never leaves a half-written checkpoint."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez(tmp, **arrays)
    os.replace(tmp, path)


def load_checkpoint(path: str | Path) -> dict:
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


def resume_checkpoint(path: Path | None, meta: dict) -> dict:
    """The checkpoint at ``path`` for ``--resume``, after checking that it exists and was
    written by a run with the same settings ``meta`` (stored in it as JSON)."""
    import json

    from sim.errors import InputError

    if path is None or not path.exists():
        where = f" holding {path.name}" if path is not None else ""
        raise InputError(f"--resume needs --out DIR{where} from an earlier run")
    st = load_checkpoint(path)
    saved = json.loads(str(st["meta"]))
    if saved != meta:
        raise InputError(f"checkpoint in {path.parent} is for {saved}, not {meta}")
    return st
