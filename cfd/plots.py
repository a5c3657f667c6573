"""Figures of the undulating-fin runs (matplotlib, headless Agg; the caller names the file).

* :func:`surface_snapshot` — what Figs. 2.16/2.17 (and 2.31/2.32 for Model-4) show at one
  instant: on every blocked face of the plate/fin surface, the pressure difference
  p_upper − p_lower between the cells on its two sides and the x-directional force per unit
  area, as thrust (−f_x/|S|, over ρU²; "the method of thrust calculation" of Fig. 2.16: the
  pressure difference on the tilted surface element projected on x, plus its friction).
* :func:`plot_fin_distributions` — those fields over the body's plan (x, y of the undeformed
  surface) at several instants of one period, one column each (Fig. 2.17).
* :func:`plot_blasius` — the flat plate's friction history and local c_f (Fig. 2.7's check);
  :func:`plot_fin_forces` — the fin runs' force histories (Figs. 2.8, 2.10).
* :func:`plot_open_characteristics` — Kx against J per (AR, Θ) series (Figs. 2.18, 2.19, 2.33),
  the efficiency η against J (Fig. 2.20) and Kx divided by Θ²·AR³, normalised to the first
  series, which collapses the curves where Eq. 2.22's scaling holds (Fig. 2.21).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass
class SurfaceSnapshot:
    """One instant of the surface fields; ``dp`` and ``thrust`` are (ni, nj) over the index box
    of the blocked faces (NaN where a face is not a wall), ``xv``/``yv`` its (ni+1, nj+1)
    vertices in the undeformed plan."""

    t: float
    phase: float          # t·n modulo 1: where in the fin's period the instant lies
    xv: np.ndarray
    yv: np.ndarray
    dp: np.ndarray
    thrust: np.ndarray

    def to_arrays(self, prefix: str) -> dict:
        return {f"{prefix}{k}": np.asarray(getattr(self, k))
                for k in ("t", "phase", "xv", "yv", "dp", "thrust")}

    @classmethod
    def from_arrays(cls, arrays, prefix: str) -> SurfaceSnapshot:
        get = {k: np.asarray(arrays[f"{prefix}{k}"])
               for k in ("t", "phase", "xv", "yv", "dp", "thrust")}
        return cls(t=float(get["t"]), phase=float(get["phase"]), xv=get["xv"], yv=get["yv"],
                   dp=get["dp"], thrust=get["thrust"])


def surface_snapshot(solver, X0: np.ndarray, n: float) -> SurfaceSnapshot:
    """The pressure difference and thrust per area on the blocked k-faces of ``solver`` now.

    ``X0`` is the undeformed grid (plan coordinates of the faces); ``n`` the fin frequency
    (for the phase).  Faces on the most populated k plane are taken: the plate and its fins."""
    ii, jj, kk, fv, fp = solver.face_forces()
    if ii.size == 0:
        raise ValueError("the solver has no blocked faces: nothing to draw")
    k = int(np.bincount(kk).argmax())
    on = kk == k
    ii, jj, fv, fp = ii[on], jj[on], fv[:, on], fp[:, on]
    i0, i1, j0, j1 = int(ii.min()), int(ii.max()), int(jj.min()), int(jj.max())
    S = solver.geom.S[2][ii, jj, k]
    area = np.sqrt((S * S).sum(axis=-1))
    p = solver.p
    dp = np.full((i1 - i0 + 1, j1 - j0 + 1), np.nan)
    thrust = np.full_like(dp, np.nan)
    dp[ii - i0, jj - j0] = p[ii + 1, jj + 1, k + 1] - p[ii + 1, jj + 1, k]   # upper − lower
    thrust[ii - i0, jj - j0] = -(fv[0] + fp[0]) / area
    xv = X0[i0:i1 + 2, j0:j1 + 2, k, 0].copy()
    yv = X0[i0:i1 + 2, j0:j1 + 2, k, 1].copy()
    return SurfaceSnapshot(t=float(solver.t), phase=float(solver.t * n % 1.0), xv=xv, yv=yv,
                           dp=dp, thrust=thrust)


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _finish(plt, fig, title: str, path, dpi: int = 110) -> Path:
    if title:
        fig.suptitle(title)
    from sim.core.resultfile import save_figure  # whole or not at all, the user's umask

    try:
        return Path(save_figure(fig, path, dpi))
    finally:
        plt.close(fig)


def _symmetric_limit(fields) -> float:
    finite = np.concatenate([f[np.isfinite(f)].ravel() for f in fields])
    lim = float(np.percentile(np.abs(finite), 99)) if finite.size else 1.0
    return lim if lim > 0 else 1.0


def plot_fin_distributions(snapshots: list[SurfaceSnapshot], path, title: str = "",
                           fin_root_y: float | None = None) -> Path:
    """Fig. 2.17: p_upper − p_lower (top row) and thrust per area (bottom row) on the surface
    at each snapshot; one colour scale per row, symmetric about zero."""
    plt = _pyplot()
    if not snapshots:
        raise ValueError("no snapshots to draw")
    cols = len(snapshots)
    first = snapshots[0]
    aspect = float(np.ptp(first.yv) / max(np.ptp(first.xv), 1e-12))
    to_scale = aspect >= 0.2   # a narrow strip (the Model-4 fin alone) is stretched to be seen
    panel_h = 3.2 * max(aspect, 0.2)
    fig, axes = plt.subplots(2, cols, figsize=(3.2 * cols + 1.6, 2 * (panel_h + 0.9) + 0.5),
                             squeeze=False,
                             sharex=True, sharey=True, constrained_layout=True)
    rows = (("dp", r"$p_{upper}-p_{lower}$ / $\rho U^2$"),
            ("thrust", r"thrust per area $-f_x/|S|$ / $\rho U^2$"))
    for r, (field, label) in enumerate(rows):
        lim = _symmetric_limit([getattr(s, field) for s in snapshots])
        mesh = None
        for c, snap in enumerate(snapshots):
            ax = axes[r][c]
            data = np.ma.masked_invalid(getattr(snap, field))
            mesh = ax.pcolormesh(snap.xv, snap.yv, data, cmap="RdBu_r", vmin=-lim, vmax=lim,
                                 shading="flat")
            if fin_root_y is not None:
                ax.axhline(fin_root_y, color="k", lw=0.6, ls="--")
            if r == 0:  # the end of the period reads 1.00, not 0.00
                ax.set_title(f"t/T = {snap.phase if snap.phase > 1e-6 else 1.0:.2f}")
            if r == 1:
                ax.set_xlabel("x / L")
            if c == 0:
                ax.set_ylabel("y / L")
            if to_scale:
                ax.set_aspect("equal")
        fig.colorbar(mesh, ax=list(axes[r]), label=label, shrink=0.9)
    return _finish(plt, fig, title, path)


def _series(rows):
    groups: dict[tuple, list[dict]] = {}
    for row in rows:
        key = (row.get("case", ""), float(row["aspect_ratio"]), float(row["theta_deg"]))
        groups.setdefault(key, []).append(row)
    return {k: sorted(v, key=lambda r: float(r["J"])) for k, v in sorted(groups.items())}


def plot_open_characteristics(rows: list[dict], path, title: str = "") -> Path:
    """Kx–J per (case, AR, Θ) series; η–J where the rows carry ``efficiency``; and Kx/(Θ²AR³)
    normalised to the first series (Eq. 2.22's scaling makes the series collapse)."""
    plt = _pyplot()
    groups = _series(rows)
    if not groups:
        raise ValueError("no sweep points to draw")
    has_eff = any(np.isfinite(float(r.get("efficiency", np.nan))) for r in rows)
    panels = 3 if has_eff else 2
    fig, axes = plt.subplots(1, panels, figsize=(5.0 * panels, 4.2), constrained_layout=True)
    (case0, ar0, th0) = next(iter(groups))
    with_pressure = False
    for (case, ar, th), pts in groups.items():
        j = np.array([float(p["J"]) for p in pts])
        kx = np.array([float(p["Kx"]) for p in pts])
        label = f"{case + ', ' if case else ''}AR {ar:g}, Θ {th:g}°"
        axes[0].plot(j, kx, "o-", label=label)
        scale = (th / th0) ** 2 * (ar / ar0) ** 3
        (line,) = axes[1].plot(j, kx / scale, "o-", label=label)
        kxp = np.array([float(p.get("kx_pressure", np.nan)) for p in pts])
        if np.isfinite(kxp).any():
            # the fin's pressure part: the integral Eq. 2.22 is derived from
            axes[1].plot(j, kxp / scale, "s--", ms=3, color=line.get_color(), alpha=0.7)
            with_pressure = True
        if has_eff:
            eff = np.array([float(p.get("efficiency", np.nan)) for p in pts])
            axes[2].plot(j, eff, "o-", label=label)
    axes[0].set_ylabel("Kx = T J²")
    axes[0].set_title("fin open characteristics")
    axes[1].set_ylabel(f"Kx / [(Θ/{th0:g}°)² (AR/{ar0:g})³]")
    axes[1].set_title("Eq. 2.22 scaling: the series collapse where it holds"
                      + ("\n(solid: net Kx; dashed: the fin's pressure part)" if with_pressure
                         else ""), fontsize=10)
    if has_eff:
        axes[2].set_ylabel("η = P_E / P_D")
        axes[2].set_title("efficiency")
    for ax in axes:
        ax.set_xlabel("J = 1/n")
        ax.axhline(0.0, color="0.6", lw=0.6)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    return _finish(plt, fig, title, path)


def plot_blasius(res, path) -> Path:
    """The flat plate: C_F history beside Blasius (with the trailing-edge term) and the local
    c_f along the plate beside 0.664/√Re_x (``cfd.blasius.BlasiusResult``)."""
    plt = _pyplot()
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
    return _finish(plt, fig, "", path, dpi=120)


def plot_fin_forces(res, path) -> Path:
    """Fig. 2.8: X_F, X_P, X_T histories (and the flat fins' mean X_T), y and z forces."""
    plt = _pyplot()
    h = {k: np.asarray(v) for k, v in res.history.items()}
    fig, (a, b) = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
    a.plot(h["t"], h["xf"], label="$X_F$ (friction)")
    a.plot(h["t"], h["xp"], label="$X_P$ (pressure)")
    a.plot(h["t"], h["xt"], "k", label="$X_T$ (total)")
    if np.isfinite(res.flat_fx):
        a.axhline(res.flat_fx, ls=":", c="gray", label="flat fins: mean $X_T$")
    a.set_ylabel("x force / ρU²L² (+ = resistance)")
    a.legend(fontsize=8)
    b.plot(h["t"], h["yf"] + h["yp"], label="y force (one fin; cancels with its mirror)")
    b.plot(h["t"], h["zf"] + h["zp"], label="z force")
    b.set_xlabel("t (L/U)")
    b.set_ylabel("force / ρU²L²")
    b.legend(fontsize=8)
    from .fin_cases import fin_case

    label = fin_case(res.case).label
    body = label[0].upper() + label[1:]
    fig.suptitle(f"{body} + undulating fin: AR {res.ar:g}, Θ {res.theta_deg:g}°, n {res.n:g} "
                 f"(J {res.j:.3g}), Kx {res.kx:.3g}, grid {res.grid} ({res.cells} cells)")
    fig.tight_layout()
    return _finish(plt, fig, "", path, dpi=110)
