"""OpenFOAM interchange: read the mesh points an OpenFOAM case wrote (to run our solver on
OpenFOAM's own grid motion), and (``export-foam``) write a case from our vertices.

Point order: blockMesh's single block, i fastest, then j, then k (what the anchor case of
``shared/anchors/openfoam-fin`` and :func:`write_case` use), so a points file maps onto our
vertex array (ni, nj, nk, 3) by a reshape.  createBaffles keeps the points (the baffles share
them), so the mapping holds after the plate and fin are made walls.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sim.core.errors import InputError


def read_foam_points(path) -> np.ndarray:
    """The (n, 3) array of an OpenFOAM ``points`` file, ascii or binary (little-endian
    doubles, as written by ``writeFormat binary``)."""
    raw = Path(path).read_bytes()
    m = re.search(rb"(?:^|\n)(\d+)\s*\n\(", raw)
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


# ----------------------------------------------------------------------------- export-foam
FOAM_CASES = ("flat", "model4", "blasius", "stokes")
_HEADER = ("FoamFile\n{{\n    version 2.0;\n    format ascii;\n    class {cls};\n"
           "    object {obj};\n}}\n")


def _write(path: Path, cls: str, obj: str, body: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(_HEADER.format(cls=cls, obj=obj) + body)


def _vlist(v) -> str:
    rows = "\n".join(f"({q[0]:.15g} {q[1]:.15g} {q[2]:.15g})" for q in v)
    return f"{len(v)}\n(\n{rows}\n)\n"


def poly_mesh(X: np.ndarray, blocked: np.ndarray, solid: np.ndarray | None,
              wall_patch_of_blocked) -> dict:
    """The polyMesh of our structured grid: cells = the fluid cells (i fastest, then j, k, as
    blockMesh numbers them), internal faces in upper-triangular order, then the boundary
    patches.  ``blocked`` k-faces become baffles (two wall faces, one per side, in the patch
    ``wall_patch_of_blocked(i, j)`` names); faces between a fluid and a ``solid`` cell go to
    the patch ``body``; faces with no fluid cell are dropped and unused points removed.
    Domain sides: inlet/outlet (x), sym/side (y), bottom/top (z)."""
    fluid = np.ones(tuple(n - 1 for n in X.shape[:3]), bool) if solid is None \
        else ~np.asarray(solid, bool)
    cid, n_cells = _fluid_cell_ids(fluid)
    internal, bnd = _classify_faces(X.shape[:3], cid, blocked, wall_patch_of_blocked)
    own = np.concatenate([a for a, _, _ in internal])
    nei = np.concatenate([b for _, b, _ in internal])
    fq = np.concatenate([c for _, _, c in internal])
    srt = np.lexsort((nei, own))
    own, nei, fq = own[srt], nei[srt], fq[srt]
    patches, b_own, b_q = _ordered_patches(bnd, len(own))
    faces = np.concatenate([fq] + b_q)
    owner = np.concatenate([own] + b_own)
    pts = X.transpose(2, 1, 0, 3).reshape(-1, 3)                     # P(i, j, k) order
    used = np.zeros(len(pts), bool)
    used[faces.ravel()] = True
    remap = np.cumsum(used) - 1
    return {"points": pts[used], "point_index": np.nonzero(used)[0], "faces": remap[faces],
            "owner": owner, "neighbour": nei, "patches": patches, "n_cells": n_cells,
            "cell_ijk": np.argwhere(fluid.transpose(2, 1, 0))[:, ::-1]}


def _fluid_cell_ids(fluid: np.ndarray) -> tuple[np.ndarray, int]:
    """OpenFOAM's cell number of every fluid cell (i fastest), −1 for a solid one."""
    ni, nj, nk = fluid.shape
    order = np.nonzero(fluid.transpose(2, 1, 0).ravel())[0]          # i fastest
    flat = np.full(ni * nj * nk, -1, np.int64)
    flat[order] = np.arange(len(order))
    return flat.reshape(nk, nj, ni).transpose(2, 1, 0), len(order)


_SIDES = (("inlet", "outlet"), ("sym", "side"), ("bottom", "top"))


def _classify_faces(shape_points, cid, blocked, wall_patch_of_blocked):
    """Every grid face as internal (owner, neighbour, quad) or boundary (patch → owners,
    quads with the outward normal): baffles, domain sides, the thick body's walls."""
    Ni, Nj, Nk = shape_points
    ni, nj, nk = Ni - 1, Nj - 1, Nk - 1

    def P(i, j, k):
        return i + Ni * (j + Nj * k)

    internal, bnd = [], {}

    def add_b(name, owner, quads):
        bnd.setdefault(name, []).append((owner, quads))

    # quads with the +d normal for the faces of direction d at face index (i, j, k)
    def quads(d, i, j, k):
        if d == 0:
            return np.stack([P(i, j, k), P(i, j + 1, k), P(i, j + 1, k + 1), P(i, j, k + 1)], -1)
        if d == 1:
            return np.stack([P(i, j, k), P(i, j, k + 1), P(i + 1, j, k + 1), P(i + 1, j, k)], -1)
        return np.stack([P(i, j, k), P(i + 1, j, k), P(i + 1, j + 1, k), P(i, j + 1, k)], -1)

    for d in range(3):
        shape = [ni, nj, nk]
        shape[d] += 1
        fi, fj, fk = (a.ravel() for a in np.meshgrid(*(np.arange(s) for s in shape),
                                                      indexing="ij"))
        f = [fi, fj, fk]
        q = quads(d, fi, fj, fk)
        lo = [a.copy() for a in f]
        lo[d] = f[d] - 1
        n = shape[d] - 1
        lo_ok = lo[d] >= 0
        hi_ok = f[d] < n
        c_lo = np.where(lo_ok, cid[np.clip(lo[0], 0, ni - 1), np.clip(lo[1], 0, nj - 1),
                                   np.clip(lo[2], 0, nk - 1)], -1)
        c_hi = np.where(hi_ok, cid[np.clip(f[0], 0, ni - 1), np.clip(f[1], 0, nj - 1),
                                   np.clip(f[2], 0, nk - 1)], -1)
        blk = np.zeros_like(fi, bool)
        if d == 2:
            blk = blocked[np.clip(fi, 0, ni - 1), np.clip(fj, 0, nj - 1), fk] & lo_ok & hi_ok
        both = (c_lo >= 0) & (c_hi >= 0)
        m = both & ~blk
        internal.append((c_lo[m], c_hi[m], q[m]))
        # baffles: the plate/fin faces, one wall face per side
        for idx in np.nonzero(both & blk)[0]:
            name = wall_patch_of_blocked(fi[idx], fj[idx])
            add_b(name, np.array([c_lo[idx]]), q[idx:idx + 1])            # outward +z
            add_b(name, np.array([c_hi[idx]]), q[idx:idx + 1, ::-1])      # outward −z
        # domain sides
        m = ~lo_ok & (c_hi >= 0)
        add_b(_SIDES[d][0], c_hi[m], q[m][:, ::-1])
        m = ~hi_ok & (c_lo >= 0)
        add_b(_SIDES[d][1], c_lo[m], q[m])
        # the thick body's walls (fluid on one side, solid on the other)
        m = lo_ok & hi_ok & (c_lo >= 0) & (c_hi < 0)
        add_b("body", c_lo[m], q[m])
        m = lo_ok & hi_ok & (c_lo < 0) & (c_hi >= 0)
        add_b("body", c_hi[m], q[m][:, ::-1])
    return internal, bnd


def _ordered_patches(bnd: dict, start: int):
    """The boundary faces patch by patch (domain sides first, then the walls by name), each
    patch's faces sorted by owner: (patches as (name, start face, count), owners, quads)."""
    patch_order = ["inlet", "outlet", "sym", "side", "bottom", "top"] + sorted(
        k for k in bnd if k not in ("inlet", "outlet", "sym", "side", "bottom", "top"))
    patches, b_own, b_q = [], [], []
    for name in patch_order:
        if name not in bnd:
            continue
        o = np.concatenate([a for a, _ in bnd[name]])
        qq = np.concatenate([b for _, b in bnd[name]])
        if not len(o):
            continue                            # (a thin-plate grid has no thick-body walls)
        s = np.argsort(o, kind="stable")
        b_own.append(o[s])
        b_q.append(qq[s])
        patches.append((name, start, len(o)))
        start += len(o)
    return patches, b_own, b_q


def write_poly_mesh(case: Path, mesh: dict, types: dict) -> None:
    d = case / "constant" / "polyMesh"
    n_int = len(mesh["neighbour"])
    note = (f'    note "nPoints:{len(mesh["points"])} nCells:{mesh["n_cells"]} '
            f'nFaces:{len(mesh["faces"])} nInternalFaces:{n_int}";\n')
    _write(d / "points", "vectorField", "points", _vlist(mesh["points"]))
    faces = mesh["faces"]
    rows = "\n".join(f"4({f[0]} {f[1]} {f[2]} {f[3]})" for f in faces.tolist())
    _write(d / "faces", "faceList", "faces", f"{len(faces)}\n(\n{rows}\n)\n")
    for name, arr in (("owner", mesh["owner"]), ("neighbour", mesh["neighbour"])):
        body = f"{len(arr)}\n(\n" + "\n".join(map(str, arr.tolist())) + "\n)\n"
        text = _HEADER.format(cls="labelList", obj=name).replace("}\n", note + "}\n", 1)
        (d / name).write_text(text + body)
    lines = [f"{len(mesh['patches'])}\n("]
    for name, start, n in mesh["patches"]:
        t = types.get(name, "patch")
        grp = f"        inGroups List<word> 1({t});\n" if t in ("wall", "symmetryPlane") else ""
        lines.append(f"    {name}\n    {{\n        type {t};\n{grp}        nFaces {n};\n"
                     f"        startFace {start};\n    }}")
    lines.append(")\n")
    _write(d / "boundary", "polyBoundaryMesh", "boundary", "\n".join(lines))


def export_case(out_dir, case: str = "flat", grid: str = "coarse", ar: float | None = None,
                theta: float = 30.0, n: float = 4.0, periods: int = 3,
                steps_per_period: int = 40, re: float = 1.0e4, gap: float = 0.0,
                time_scheme: str = "euler", outer_correctors: int = 1,
                nonorthogonal_correctors: int = 0, dt: float | None = None,
                t_end: float = 10.0, steps: int | None = None,
                write_interval: int | None = None, write_format: str = "ascii") -> dict:
    """Write a ready OpenFOAM (v1912, pimpleFoam) case of one of our cases on our vertices.

    ``flat``/``model4``: the fin run of ``squidctl cfd run`` (impulsive start in uniform
    flow, the fin's motion of Eqs. 2.1–2.3 as point displacement tabulated every step on the
    fin patch, displacementLaplacian for the rest of the grid, movingWallVelocity on the fin),
    forces function objects on ``body`` and ``fin``.  ``blasius``: the flat plate of ``cfd
    blasius`` (inflow ramped 0 → 1 over t = 1, patch ``plate``), forces on ``plate``.  Far
    field as docs/cfd.md.  ``stokes``: Stokes' second problem on the heaving grid of
    :mod:`cfd.stokes` (:mod:`cfd.foam_stokes`; ``grid``: whose wall spacing).  ``steps`` cuts
    the run short (a timing or a smoke test)."""
    from .solver import TIME_SCHEMES

    if case not in FOAM_CASES:
        raise InputError(f"unknown case {case!r}; choose one of {', '.join(FOAM_CASES)}")
    if time_scheme not in TIME_SCHEMES:
        raise InputError(f"unknown --time-scheme {time_scheme!r}")
    if case == "stokes":                    # its own writer: every point's motion is ours
        from .foam_stokes import export_stokes_case

        return export_stokes_case(out_dir, grid, n, re, periods, steps_per_period,
                                  time_scheme, outer_correctors, nonorthogonal_correctors,
                                  steps, write_format)
    out = Path(out_dir)
    nu = 1.0 / re
    if case == "blasius":
        setup = _plate_setup(grid, dt, t_end)
    else:
        setup = _fin_setup(case, grid, ar, theta, n, periods, steps_per_period, gap,
                           nonorthogonal_correctors)
    if steps is not None:
        setup.nsteps = min(setup.nsteps, int(steps))
    if write_interval is not None:
        setup.write_every = int(write_interval)       # 1: the moving points of every step, too
    if write_format not in ("ascii", "binary"):
        raise InputError(f"write_format must be ascii or binary, got {write_format!r}")
    mesh = poly_mesh(setup.grid.X, setup.grid.blocked_k(), setup.grid.solid_cells(),
                     setup.wall_of)
    names = [p[0] for p in mesh["patches"]]
    types = {"sym": "symmetryPlane", **{w: "wall" for w in setup.walls}}
    if setup.plate:
        types["side"] = "symmetryPlane"
    write_poly_mesh(out, mesh, types)
    _write_fields(out, setup, names, nu)
    _write_motion(out, setup, names, n, theta)
    _write_system(out, setup, names, time_scheme, outer_correctors, nonorthogonal_correctors,
                  write_format)
    _write_allrun(out)
    info = {"case": case, "dir": str(out), "grid": setup.grid.name, "cells": mesh["n_cells"],
            "faces": len(mesh["faces"]), "internal_faces": len(mesh["neighbour"]),
            "points": len(mesh["points"]),
            "patches": {nm: cnt for nm, _, cnt in mesh["patches"]}, "dt": setup.dt,
            "steps": setup.nsteps, "time_scheme": time_scheme,
            "outer_correctors": outer_correctors, "moving": setup.moving, "nu": nu}
    (out / "squidctl_case.json").write_text(__import__("json").dumps(info, indent=1))
    return info


@dataclass
class _CaseSetup:
    """What an exported case is: its grid, time steps, which blocked faces are which wall."""
    grid: object
    dt: float
    nsteps: int
    write_every: int
    moving: bool
    walls: tuple[str, ...]
    wall_of: object              # (i, j) of a blocked k-face -> its patch name
    plate: bool = False          # the Blasius plate: lateral symmetry, the ramped inflow


def _plate_setup(grid: str, dt: float | None, t_end: float) -> _CaseSetup:
    from .blasius import DEFAULT_DT
    from .grid import PRESETS, flat_plate_grid

    if grid not in PRESETS:
        raise InputError(f"unknown grid {grid!r}; choose one of {', '.join(PRESETS)}")
    g = flat_plate_grid(grid, full_span=True)
    dt = DEFAULT_DT.get(grid, 0.01) if dt is None else dt
    return _CaseSetup(g, dt, int(round(t_end / dt)), max(1, int(round(1.0 / dt))), False,
                      ("plate",), lambda i, j: "plate", plate=True)


def _fin_setup(case, grid, ar, theta, n, periods, spp, gap, nonorth) -> _CaseSetup:
    from .fin_cases import fin_case
    from .fins import case_grid, check_fin_inputs

    ar = fin_case(case).default_ar if ar is None else ar
    check_fin_inputs(ar, theta, n, periods, spp, case, grid, gap, nonorth)
    g = case_grid(case, grid, ar, 0.2, gap)
    i0, i1 = g.plate_i
    jr, jt = g.meta["fin_j"]

    def wall_of(i, j):
        return "fin" if (i0 <= i < i1 and jr <= j < jt) else "body"
    return _CaseSetup(g, 1.0 / (n * spp), (periods + 1) * spp, spp, theta != 0.0,
                      ("body", "fin"), wall_of)


def _write_fields(out: Path, setup: _CaseSetup, names: list[str], nu: float) -> None:
    """0.orig/U and p, the transport and turbulence properties."""
    walls, lateral_sym = setup.walls, setup.plate
    u_in = "    inlet  { type fixedValue; value uniform (1 0 0); }\n"
    if setup.plate:
        # U(t) = ½ − ½ cos(π t) for t < 1, then 1 (cfd.solver.ramp), tabulated
        tt = np.linspace(0.0, 1.0, 41)
        tab = " ".join(f"({t:.6g} ({0.5 - 0.5 * np.cos(np.pi * t):.12g} 0 0))" for t in tt)
        u_in = (f"    inlet  {{ type uniformFixedValue; uniformValue table ({tab} "
                f"(1e9 (1 0 0))); value uniform (0 0 0); }}\n")
    far = (u_in + "    outlet { type zeroGradient; }\n    sym    { type symmetryPlane; }\n")
    if lateral_sym:
        far += "    side   { type symmetryPlane; }\n"
    else:
        far += ("    side   { type directionMixed; refValue uniform (1 0 0); refGradient uniform "
                "(0 0 0); valueFraction uniform (1 0 0 0 0 1); value uniform (1 0 0); }\n")
    # z = ±3: u = U, v = 0 fixed, w free (the ramped inflow speed on the Blasius case)
    ramp_ref = "uniform (1 0 0)"
    far += (f"    top    {{ type directionMixed; refValue {ramp_ref}; refGradient uniform (0 0 0); "
            f"valueFraction uniform (1 0 0 1 0 0); value {ramp_ref}; }}\n    bottom {{ $top; }}\n")
    wall_u = "".join(f"    {w} {{ type {'movingWallVelocity; value uniform (0 0 0)' if w == 'fin' and setup.moving else 'noSlip'}; }}\n"
                     for w in walls if w in names)
    u0 = "(0 0 0)" if setup.plate else "(1 0 0)"
    _write(out / "0.orig" / "U", "volVectorField", "U",
           f"dimensions [0 1 -1 0 0 0 0];\ninternalField uniform {u0};\nboundaryField\n{{\n"
           + far + wall_u + "}\n")
    p_b = ("    inlet { type zeroGradient; }\n    outlet { type fixedValue; value uniform 0; }\n"
           "    sym { type symmetryPlane; }\n"
           + ("    side { type symmetryPlane; }\n" if lateral_sym
              else "    side { type zeroGradient; }\n")
           + "    top { type zeroGradient; }\n    bottom { type zeroGradient; }\n"
           + "".join(f"    {w} {{ type zeroGradient; }}\n" for w in walls if w in names))
    _write(out / "0.orig" / "p", "volScalarField", "p",
           "dimensions [0 2 -2 0 0 0 0];\ninternalField uniform 0;\nboundaryField\n{\n"
           + p_b + "}\n")
    _write(out / "constant" / "transportProperties", "dictionary", "transportProperties",
           f"transportModel Newtonian;\nnu {nu:.10g};\n")
    _write(out / "constant" / "turbulenceProperties", "dictionary", "turbulenceProperties",
           "simulationType laminar;\n")


def _write_motion(out: Path, setup: _CaseSetup, names: list[str], n: float,
                  theta: float) -> None:
    """constant/dynamicMeshDict and, on a moving case, the fin's tabulated displacement."""
    from .fin_motion import FinMotion

    if not setup.moving:
        _write(out / "constant" / "dynamicMeshDict", "dictionary", "dynamicMeshDict",
               "dynamicFvMesh staticFvMesh;\n")
        return
    g, dt, nsteps = setup.grid, setup.dt, setup.nsteps
    _write(out / "constant" / "dynamicMeshDict", "dictionary", "dynamicMeshDict",
           "dynamicFvMesh dynamicMotionSolverFvMesh;\nmotionSolverLibs (fvMotionSolvers);\n"
           "motionSolver displacementLaplacian;\n"
           "displacementLaplacianCoeffs { diffusivity quadratic inverseDistance (fin); }\n")
    motion = FinMotion(g, n, theta)
    fin0 = motion.X0[motion.i0:motion.i1 + 1, motion.jr:motion.jt + 1, motion.kp]
    fin0 = fin0.reshape(-1, 3)
    bd = out / "constant" / "boundaryData" / "fin"
    bd.mkdir(parents=True, exist_ok=True)
    (bd / "points").write_text(_vlist(fin0))
    for k in range(nsteps + 1):
        t = k * dt
        disp = motion.fin_vertices(t).reshape(-1, 3) - fin0
        (bd / (f"{t:.10g}")).mkdir(exist_ok=True)
        (bd / (f"{t:.10g}") / "pointDisplacement").write_text(_vlist(disp))
    pd = "".join(f"    {nm} {{ type fixedValue; value uniform (0 0 0); }}\n"
                 for nm in names if nm not in ("sym", "fin"))
    pd += "    sym { type symmetryPlane; }\n"
    pd += ("    fin { type timeVaryingMappedFixedValue; mapMethod nearest; setAverage false; "
           "offset (0 0 0); value uniform (0 0 0); }\n")
    _write(out / "0.orig" / "pointDisplacement", "pointVectorField", "pointDisplacement",
           "dimensions [0 1 0 0 0 0 0];\ninternalField uniform (0 0 0);\nboundaryField\n"
           "{\n" + pd + "}\n")


def _write_system(out: Path, setup: _CaseSetup, names: list[str], time_scheme: str,
                  outer_correctors: int, nonorthogonal_correctors: int,
                  write_format: str, small_mesh: bool = False) -> None:
    """system/controlDict (with the forces function objects), fvSchemes, fvSolution.
    ``small_mesh``: conjugate gradients instead of GAMG (a column of tens of cells has too few
    for GAMG's coarse levels)."""
    walls, nsteps, dt, write_every = setup.walls, setup.nsteps, setup.dt, setup.write_every
    fo = "".join(f"    forces_{w} {{ type forces; libs (forces); writeControl timeStep; "
                 f"writeInterval 1; patches ({w}); rho rhoInf; rhoInf 1; CofR (0 0 0); "
                 f"log false; }}\n" for w in walls if w in names)
    _write(out / "system" / "controlDict", "dictionary", "controlDict",
           f"application pimpleFoam;\nstartFrom startTime;\nstartTime 0;\nstopAt endTime;\n"
           f"endTime {nsteps * dt!r};\ndeltaT {dt!r};\nwriteControl timeStep;\n"
           f"writeInterval {write_every};\npurgeWrite 0;\nwriteFormat {write_format};\n"
           f"writePrecision 10;\ntimeFormat general;\ntimePrecision 10;\n"
           f"runTimeModifiable false;\nadjustTimeStep no;\nfunctions\n{{\n{fo}}}\n")
    ddt = "backward" if time_scheme == "bdf2" else "Euler"
    _write(out / "system" / "fvSchemes", "dictionary", "fvSchemes",
           f"ddtSchemes {{ default {ddt}; }}\ngradSchemes {{ default Gauss linear; }}\n"
           "divSchemes { default none; div(phi,U) Gauss linearUpwind grad(U); "
           "div((nuEff*dev2(T(grad(U))))) Gauss linear; }\n"
           "laplacianSchemes { default Gauss linear corrected; }\n"
           "interpolationSchemes { default linear; }\nsnGradSchemes { default corrected; }\n")
    p_solver = ("solver PCG; preconditioner DIC;" if small_mesh else
                "solver GAMG; smoother DICGaussSeidel;")
    p_coarsest = "" if small_mesh else " nCellsInCoarsestLevel 50;"
    disp_solver = ("solver PCG; preconditioner DIC;" if small_mesh else
                   "solver GAMG; smoother GaussSeidel;")
    _write(out / "system" / "fvSolution", "dictionary", "fvSolution",
           "solvers\n{\n"
           f"    p {{ {p_solver} tolerance 1e-7; relTol 0.01;{p_coarsest} }}\n"
           "    pFinal { $p; relTol 0; }\n"
           "    pcorr { $p; tolerance 1e-6; relTol 0; }\n    pcorrFinal { $pcorr; }\n"
           "    \"(U|UFinal)\" { solver smoothSolver; smoother symGaussSeidel; tolerance 1e-9; "
           "relTol 0; }\n"
           f"    \"cellDisplacement.*\" {{ {disp_solver} tolerance 1e-9; relTol 0; }}\n}}\n"
           f"PIMPLE\n{{\n    momentumPredictor yes;\n    nOuterCorrectors {outer_correctors};\n"
           f"    nCorrectors 2;\n    nNonOrthogonalCorrectors {nonorthogonal_correctors};\n"
           "    correctPhi yes;\n    moveMeshOuterCorrectors no;\n    checkMeshCourantNo no;\n"
           "    pRefCell 0;\n    pRefValue 0;\n}\n")


def _write_allrun(out: Path) -> None:
    allrun = out / "Allrun"
    allrun.write_text(
        "#!/bin/sh\n# squidctl cfd export-foam: check the mesh and run pimpleFoam\n"
        'cd "${0%/*}" || exit 1\n'
        "[ -n \"$WM_PROJECT_DIR\" ] || export WM_PROJECT_DIR=/usr/share/openfoam\n"
        "rm -rf 0 && cp -r 0.orig 0\n"
        "checkMesh > log.checkMesh 2>&1 || { echo 'checkMesh failed: log.checkMesh'; exit 1; }\n"
        "pimpleFoam > log.pimpleFoam 2>&1 || { echo 'pimpleFoam failed: log.pimpleFoam'; "
        "exit 1; }\n"
        "echo 'forces: postProcessing/forces_*/0/force.dat'\n")
    allrun.chmod(0o755)


def read_forces(path) -> np.ndarray:
    """Rows (t, total xyz, pressure xyz, viscous xyz) of a forces function object's force.dat."""
    rows = []
    for line in Path(path).read_text().splitlines():
        if line.startswith("#") or not line.strip():
            continue
        rows.append([float(v) for v in re.sub(r"[()]", " ", line).split()])
    return np.array(rows)
