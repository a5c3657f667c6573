"""The fin's motion and the moving grid (thesis Eqs. 2.1–2.3, §2.3.3.1).

The fin's vertices rotate about the fin root line (y = b/2, z = 0) by the angle of
Eqs. 2.1–2.3 in non-dimensional form

    θ(x, t)  = θm(x) sin(2π n t − 2π x)                          (2.1)
    θm(x)    = arcsin[(1 − 0.905 (x − 0.5)²) sin Θ] · I(t)       (2.2)
    I(t)     = ½ − ½ cos(π t / T_ini) for t < T_ini, then 1     (2.3)

with n = N L / U and T_ini = one period 1/n (the fin forms from the flat plate during the
first period, Fig. 2.4).  The envelope and the ramp are ``sim.model.kinematics``'s
(``amplitude_envelope_rad``, ``start_ramp``): the same functions the rays and the board use.

Grid motion per step: the fin vertices are placed exactly; every other vertex gets the fin's
displacement blended away from the fin with smooth cosine weights in x, y and z (algebraic,
so cells keep their near-wall shape: the first cells above the fin translate with it); the TTM
elliptic smoother of ``cfd.grid`` then relaxes the interior with a few sweeps started from this
step's blended grid (warm-starting from the previous smoothed grid, ``warm_from_previous``,
lets unconverged sweeps accumulate and fold cells on the thesis grid: measured), and a smoothed
grid worse than half the blended one's minimum volume ratio is refused.
"""

from __future__ import annotations

import numpy as np

from sim.model.kinematics import amplitude_envelope_rad, start_ramp

from .grid import EllipticSmoother, Grid
from .metrics import cell_volumes


def fin_angle(x: np.ndarray, t: float, n: float, theta_deg: float,
              t_ini: float | None = None) -> np.ndarray:
    """θ(x, t) in radians, Eqs. 2.1–2.3 (T_ini defaults to one period 1/n)."""
    t_ini = 1.0 / n if t_ini is None else t_ini
    theta_m = amplitude_envelope_rad(x, theta_deg) * float(start_ramp(t, t_ini))
    return theta_m * np.sin(2.0 * np.pi * n * t - 2.0 * np.pi * np.asarray(x))


def _cos_weight(d: np.ndarray, length: float) -> np.ndarray:
    """1 at d = 0, 0 for d >= length, smooth (½ + ½ cos) in between."""
    s = np.clip(d / length, 0.0, 1.0)
    return 0.5 + 0.5 * np.cos(np.pi * s)


class FinMotion:
    """Moves a fin grid (``cfd.fin_grid.fin_grid`` or ``cfd.model4.model4_grid``: any grid
    with a plate and meta ``fin_j``) with the fin (see the module docstring)."""

    def __init__(self, grid: Grid, n: float, theta_deg: float, smooth_sweeps: int = 0,
                 blend=(0.6, 1.2, 1.5)):
        self.grid = grid
        self.n, self.theta_deg = n, theta_deg
        self.X0 = grid.X.copy()
        i0, i1 = grid.plate_i
        jr, jt = grid.meta["fin_j"]
        kp = grid.plate_k
        self.i0, self.i1, self.jr, self.jt, self.kp = i0, i1, jr, jt, kp
        fin = self.X0[i0:i1 + 1, jr:jt + 1, kp]
        self.fx = fin[..., 0]                       # x of the fin vertices
        self.fr = fin[..., 1] - fin[0:1, 0:1, 1]    # distance from the root line
        self.yroot = float(fin[0, 0, 1])
        X = self.X0
        ni, nj, nk = X.shape[:3]
        # source fin vertex of every grid vertex (clamped index) and its blending weight:
        # in x and y the distance outside the fin, in z the distance from the plate plane
        ia = np.clip(np.arange(ni), i0, i1) - i0
        ja = np.clip(np.arange(nj), jr, jt) - jr
        xv, yv, zv = X[:, 0, 0, 0], X[0, :, 0, 1], X[0, 0, :, 2]
        lx, ly, lz = blend
        # domain boundaries must not move: the blending lengths stay inside the domain
        lx = min(lx, 0.9 * (0.0 - xv[0]), 0.9 * (xv[-1] - 1.0))
        ly = min(ly, 0.9 * (yv[-1] - yv[jt]))
        lz = min(lz, 0.9 * zv[-1], 0.9 * -zv[0])
        wx = _cos_weight(np.maximum(xv[i0] - xv, 0.0) + np.maximum(xv - xv[i1], 0.0), lx)
        wy = _cos_weight(np.maximum(yv - yv[jt], 0.0), ly)
        wz = _cos_weight(np.abs(zv - zv[kp]), lz)
        self.W = (wx[:, None, None] * wy[None, :, None] * wz[None, None, :])[..., None]
        self.ia, self.ja = ia, ja
        self.smoother = EllipticSmoother(grid)
        self.smooth_sweeps = smooth_sweeps
        self.warm_from_previous = False
        self.fixed = grid.fixed_vertices()
        self.X_alg_prev = self.X0.copy()
        self.X_prev = self.X0.copy()
        self._D = np.zeros_like(self.X0)
        self.V0 = _cell_volumes(self.X0)
        self.fallbacks = 0              # steps where the smoothed grid was refused
        self.min_volume_ratio = 1.0     # worst min V/V0 of the grids handed to the solver

    def fin_vertices(self, t: float) -> np.ndarray:
        """Fin vertex positions (i0..i1, jr..jt, 3) at time t: rotation about the root line."""
        th = fin_angle(self.fx, t, self.n, self.theta_deg)
        out = np.empty(self.fx.shape + (3,))
        out[..., 0] = self.fx
        out[..., 1] = self.yroot + self.fr * np.cos(th)
        out[..., 2] = self.X0[self.i0, self.jr, self.kp, 2] + self.fr * np.sin(th)
        return out

    def algebraic(self, t: float) -> np.ndarray:
        """Reference grid + fin displacement blended away from the fin."""
        d = self.fin_vertices(t) - self.X0[self.i0:self.i1 + 1, self.jr:self.jt + 1, self.kp]
        D = d[self.ia][:, self.ja]                       # (ni, nj, 3): column displacement
        np.multiply(self.W, D[:, :, None, :], out=self._D)
        return self.X0 + self._D

    def grid_at(self, t: float) -> np.ndarray:
        """The smoothed grid at time t (advances the warm-start state: call once per step)."""
        Xa = self.algebraic(t)
        if self.warm_from_previous:
            # previous smoothed grid + this step's algebraic increment (never a grid that the
            # fin has moved through), fixed vertices (boundary, plate, fin) exact
            X = self.X_prev + (Xa - self.X_alg_prev)
            X[self.fixed] = Xa[self.fixed]
        else:
            # default: start from this step's blended grid.  Warm-starting from the previous
            # smoothed grid lets the unconverged sweeps accumulate step after step: measured on
            # the thesis grid, min V/V0 0.72 after 10 steps, 0.35 after 20 and folded cells
            # after 31 (Θ = 45°); 0.31 at Θ = 30°.  From the blended grid the smoothed grid is a
            # function of t alone (no drift, no step-to-step jitter in the swept volumes).
            X = Xa.copy()
        if self.smooth_sweeps > 0:
            self.smoother.smooth(X, tol=1e-9, max_sweeps=self.smooth_sweeps,
                                 block=min(10, self.smooth_sweeps))
            # guard: with control functions frozen from the reference grid the smoother can
            # squeeze and fold cells next to a strongly tilted fin (measured on the thesis grid
            # at Θ = 45°: min V/V0 0.35 after 20 steps, folded after 31, while the blended grid
            # alone keeps 0.70).  A smoothed grid worse than half the blended one's quality is
            # refused: the blended grid is used and the warm start restarts from it.
            qa = float((_cell_volumes(Xa) / self.V0).min())
            qs = float((_cell_volumes(X) / self.V0).min())
            if qs < 0.5 * qa:
                X = Xa.copy()
                qs = qa
                self.fallbacks += 1
        else:
            qs = float((_cell_volumes(X) / self.V0).min())
        self.min_volume_ratio = min(self.min_volume_ratio, qs)
        self.X_alg_prev, self.X_prev = Xa, X.copy()
        return X


def _cell_volumes(X: np.ndarray) -> np.ndarray:
    """Volumes of the cells of vertex array X (the exact ⅓ Σ x̄·S of cfd.metrics; its numba
    kernel, bit-identical to the numpy one: 0.12 s → 5 ms per step on the thesis grid)."""
    return cell_volumes(X)


def face_centres_k(X: np.ndarray) -> np.ndarray:
    """Centres of the k-faces (ni-1, nj-1, nk, 3): mean of the four corners."""
    return 0.25 * (X[:-1, :-1] + X[1:, :-1] + X[:-1, 1:] + X[1:, 1:])
