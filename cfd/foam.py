"""OpenFOAM interchange: read the mesh points an OpenFOAM case wrote (to run our solver on
OpenFOAM's own grid motion), and (``export-foam``) write a case from our vertices.

Point order: blockMesh's single block, i fastest, then j, then k (what the anchor case of
``shared/anchors/openfoam-fin`` and :func:`write_case` use), so a points file maps onto our
vertex array (ni, nj, nk, 3) by a reshape.  createBaffles keeps the points (the baffles share
them), so the mapping holds after the plate and fin are made walls.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from sim.errors import InputError


def read_foam_points(path) -> np.ndarray:
    """The (n, 3) array of an OpenFOAM ``points`` file, ascii or binary (little-endian
    doubles, as written by ``writeFormat binary``)."""
    raw = Path(path).read_bytes()
    m = re.search(rb"\n(\d+)\s*\n\(", raw)
    if m is None:
        raise InputError(f"{path}: not an OpenFOAM points file")
    n, start = int(m.group(1)), m.end()
    header = raw[:start]
    if re.search(rb"format\s+binary", header):
        return np.frombuffer(raw[start:start + 24 * n], dtype="<f8").reshape(n, 3).copy()
    body = raw[start:].decode()
    vals = np.array(re.findall(r"\(([^()]*)\)", body)[:n], dtype=object)
    return np.array([[float(v) for v in s.split()] for s in vals])


def points_to_vertices(points: np.ndarray, shape: tuple) -> np.ndarray:
    """blockMesh order (i fastest, k slowest) → our (ni, nj, nk, 3)."""
    ni, nj, nk = shape
    if points.shape != (ni * nj * nk, 3):
        raise InputError(f"{len(points)} points do not fit a {ni} x {nj} x {nk} vertex grid")
    return points.reshape(nk, nj, ni, 3).transpose(2, 1, 0, 3).copy()


class FoamGridMotion:
    """Vertices at time t from the ``<time>/polyMesh/points`` an OpenFOAM run wrote every step
    (``writeInterval 1``): a grid motion for :func:`cfd.fins.run_fins` (``grid_motion``).  The
    plate and fin vertices are replaced by ``exact`` ones (OpenFOAM's equal them to ~1e-10)."""

    def __init__(self, case_dir, shape, dt: float, exact=None):
        self.case = Path(case_dir)
        self.shape, self.dt, self.exact = shape, dt, exact
        self.times = {}
        for d in self.case.iterdir():
            try:
                t = float(d.name)
            except ValueError:
                continue
            if (d / "polyMesh" / "points").exists():
                self.times[int(round(t / dt))] = d
        if not self.times:
            raise InputError(f"{case_dir}: no <time>/polyMesh/points (run with writeInterval 1)")

    def __call__(self, t: float) -> np.ndarray:
        k = int(round(t / self.dt))
        if k not in self.times:
            raise InputError(f"{self.case}: no points at step {k} (t = {t:g})")
        X = points_to_vertices(read_foam_points(self.times[k] / "polyMesh" / "points"),
                               self.shape)
        if self.exact is not None:
            X = self.exact(t, X)
        return X
