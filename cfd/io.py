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


def _saved_meta(path: Path) -> dict | None:
    """The settings stored in a checkpoint, or None if it is not one of ours."""
    import json

    try:
        st = load_checkpoint(path)
        return json.loads(str(st["meta"]))
    except (OSError, ValueError, KeyError):
        return None


def _differences(saved: dict, meta: dict) -> str:
    """What differs between two runs' settings, for people: ``grid coarse there, medium
    now; re 10000 there, 5000 now``."""
    def word(value):
        return "unset" if value is None else (f"{value:g}" if isinstance(value, float)
                                             else str(value))

    keys = [k for k in {**saved, **meta} if saved.get(k) != meta.get(k)]
    return "; ".join(f"{k} {word(saved.get(k))} there, {word(meta.get(k))} now" for k in keys)


def resume_checkpoint(path: Path | None, meta: dict) -> dict:
    """The checkpoint at ``path`` for ``--resume``, after checking that it exists and was
    written by a run with the same settings ``meta`` (stored in it as JSON)."""
    import json

    from sim.core.errors import InputError

    if path is None or not path.exists():
        where = f" holding {path.name}" if path is not None else ""
        raise InputError(f"--resume needs --out DIR{where} from an earlier run")
    st = load_checkpoint(path)
    saved = json.loads(str(st["meta"]))
    if saved != meta:
        raise InputError(f"the checkpoint in {path.parent} is of a run with other settings "
                         f"({_differences(saved, meta)}): resume it with its own settings, "
                         "or start this run in another --out")
    return st


def refuse_other_checkpoint(path: Path | None, meta: dict) -> None:
    """A new run (no ``--resume``) must not overwrite the checkpoint of a run with other
    settings (an interrupted run's only copy of its progress): refused, with what differs.
    A checkpoint of the same settings is this run's own and is overwritten."""
    from sim.core.errors import InputError

    if path is None or not path.exists():
        return None
    saved = _saved_meta(path)
    if saved == meta:
        return None
    what = (f"({_differences(saved, meta)})" if saved is not None
            else "(one this version cannot read)")
    raise InputError(f"{path.parent} holds a checkpoint of another run {what}: --resume it "
                     "with its own settings, or give another --out")
