"""Fin allocation: a demanded force and moment → the fin command that makes it (Chapter 4).

The demand is the actuators' share of the body-frame wrench (X, Y, Z forces in N, K, M, N
moments about x, y, z in N·m; x forward, y to port, z up): what the side fins and the caudal
fin add to the hydrodynamics of the vehicle with flat fins and the caudal fin at 0°.  The
allocator inverts the model's own actuator forces, read from the packed parameter vector that
``sim.model.sixdof`` integrates (so a fitted chart or parameter file changes both alike):

* per fin S (right +1, left −1), at its local advance u_S = u ± l r (Eq. 4.21, l = bB/2 + fB):
  J = u_S/(N fL), f_x = ρ fL⁴ kx·Px(J)·(θmax/θref)²·N|N|, F = |f_y| = ρ fL⁴ ky·Py(J)·(θmax/θref)²·N²
  (Eqs. 4.22-4.25; thrust with N|N| as Eq. 3.12);
* θc turns F: lateral part F cos θc towards the centre line (+y for the right fin), vertical
  part F·sin(−θc) (Eq. 4.15);
* X = f_x,r + f_x,l, N = l (f_x,r − f_x,l) (Eq. 4.18), Z = F_z,r + F_z,l,
  K = (bB/2)(F_z,l − F_z,r) (Eq. 4.16 with the derived sign), Y = F_y,r + F_y,l (Eq. 4.14);
* the caudal fin: F_tail(ang) − F_tail(0) = −0.161·u²·ang[deg] in Z, times bL/2 + tL/4 in M
  (Eqs. 4.17, 4.19), with its induced drag −sign(u)|F_tail||tan ang| in X (Eq. 4.13).

What one fin can give: the ratio f_x/F depends on N only (J), the size on θmax² only, so N
picks the direction in the (f_x, F) plane and θmax the length.  Kx > 0 everywhere on the
printed charts, so a fin never makes vertical or lateral force without thrust: |f_x| ≥
R_min·F with R_min ≈ 0.3-1.1 (it depends on the speed).  The allocator uses the chart only
where Kx > 0 and Ky > 0 and |J| ≤ ``max_advance`` (the printed polynomials are quadratic fits;
beyond that they turn the lateral force outwards).

Priority (documented, tested): **yaw N, then heave Z and roll K, then pitch M, then surge X,
then sway Y**.  In order:

1. pitch M goes to the caudal fin (it is the only pitch actuator; none below ``min_speed``);
   its lift's Z and drag's X are subtracted from what the side fins must give;
2. f_x,r, f_x,l follow from X and N; F_z,r, F_z,l from Z and K;
3. a fin that must give F_z needs |f_x| ≥ R_min·|F_z|: if not, both fins get the same extra
   thrust δ (the smallest |δ| that serves both) — surge is given up for heave;
4. the lateral parts are then chosen so that F_y,r + F_y,l = Y as far as the fins' ranges
   allow (sway is given up first) and otherwise as small as possible (least wasted force);
5. per fin, N solves f_x/F = R(N) (bracketed root), θmax follows from |f_x|; if θmax would
   pass its limit (servo range − |θc|, ``max_amplitude_deg``, the servo rate |N|·θmax·2π ≤
   ``servo_rate_deg_s``), surge is scaled back first, then the whole demand.

:func:`allocate` returns the command, the wrench the model makes with it (``achieved``),
whether it saturated and, axis by axis, what was given up.  It uses the velocity it is
given (a controller passes the vehicle's own velocity: it cannot know the water's), so in a
current the achieved wrench differs from the demand by the chart's change with J, which the
controllers' integral terms take up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sim.core.commands import FinCommand, FinWave
from sim.model import sixdof
from sim.model.envelope import envelope_for
from sim.model.params import VehicleParams

AXES = ("X", "Y", "Z", "K", "M", "N")
PRIORITY = ("N", "Z", "K", "M", "X", "Y")


@dataclass(frozen=True)
class AllocationLimits:
    """The command envelope the allocator keeps to (the vehicle's servos and the chart)."""

    max_freq_hz: float = 2.0  # |N|; Tables 3.1/3.2 brake at up to 2 Hz
    min_freq_hz: float = 0.2  # below this a fin is left flat rather than crawling
    max_amplitude_deg: float = 60.0  # θmax (Eq. 3.2 needs < 90°)
    servo_range_deg: float = 90.0  # θmax + |θc|
    servo_rate_deg_s: float = 600.0  # peak ray speed 2π N θmax
    max_center_deg: float = 40.0  # |θc|
    caudal_range_deg: float = 30.0  # |ang|: Eq. 4.19's lift is linear, §4.4.3 uses 30°
    max_advance: float = 0.6  # |J| the chart is used up to
    min_speed_m_s: float = 0.03  # the caudal fin needs flow: no pitch from it below this

    @classmethod
    def from_params(cls, params: VehicleParams, **overrides) -> AllocationLimits:
        """The vehicle's command envelope (``sim.model.envelope``, the one place for its limits),
        narrowed where the allocator keeps a margin (2 Hz, 60°, caudal 30°)."""

        env = envelope_for(params)
        values = dict(max_freq_hz=min(2.0, env.max_freq_hz),
                      max_amplitude_deg=min(60.0, env.max_amplitude_deg),
                      servo_range_deg=env.servo_range_deg,
                      servo_rate_deg_s=env.servo_rate_deg_s,
                      caudal_range_deg=min(30.0, env.caudal_range_deg))
        values.update(overrides)
        return cls(**values)


@dataclass
class Allocation:
    """What :func:`allocate` decided."""

    command: FinCommand
    demand: np.ndarray  # (X, Y, Z, K, M, N)
    achieved: np.ndarray  # what the model makes with ``command`` at the given state
    saturated: bool
    notes: list[str] = field(default_factory=list)

    @property
    def given_up(self) -> dict[str, float]:
        """Demand − achieved, per axis (N or N·m)."""
        return {axis: float(d - a) for axis, d, a in zip(AXES, self.demand, self.achieved,
                                                          strict=True)}

    def to_dict(self) -> dict:
        return {"demand": dict(zip(AXES, map(float, self.demand), strict=True)),
                "achieved": dict(zip(AXES, map(float, self.achieved), strict=True)),
                "given_up": self.given_up, "saturated": self.saturated, "notes": self.notes}


class FinAllocator:
    """Inverts the model's actuator forces for one parameter set and chart."""

    def __init__(self, param_vector: np.ndarray, limits: AllocationLimits | None = None,
                 bg_m: float | None = None, grid: int = 48):
        p = np.asarray(param_vector, dtype=float)
        self.p = p
        self.limits = limits or AllocationLimits()
        self.bg_m = bg_m
        self.lever = float(p[sixdof.P_THRUST_ARM])
        self.roll_arm = float(p[sixdof.P_ROLL_ARM])
        self.tail_arm = float(p[sixdof.P_TAIL_ARM])
        self.tail_lift = float(p[sixdof.P_TAIL_LIFT])
        self.fl = float(p[sixdof.P_FL])
        self.kx = p[sixdof.P_KX0:sixdof.P_KX0 + int(p[sixdof.P_KX_N])].copy()
        self.ky = p[sixdof.P_KY0:sixdof.P_KY0 + int(p[sixdof.P_KY_N])].copy()
        self._kx_list = [float(c) for c in self.kx]
        self._ky_list = [float(c) for c in self.ky]
        self.base = float(p[sixdof.P_RHO]) * self.fl ** 4
        self.kx_scale = float(p[sixdof.P_KX_SCALE])
        self.ky_scale = float(p[sixdof.P_KY_SCALE])
        self.theta_ref = math.degrees(float(p[sixdof.P_THETA_REF]))
        self.theta_exp = float(p[sixdof.P_THETA_EXP])
        lim = self.limits
        self._grid = np.geomspace(lim.min_freq_hz, lim.max_freq_hz, grid)

    # --- one fin --------------------------------------------------------------------------
    def _per_theta(self, u_local, n):
        """(f_x, F) per unit (θmax/θref)^m at frequency ``n`` (arrays)."""
        n = np.asarray(n, dtype=float)
        j = u_local / (n * self.fl)
        fx = self.base * self.kx_scale * np.polyval(self.kx, j) * n * np.abs(n)
        fy = self.base * self.ky_scale * np.polyval(self.ky, j) * n * n
        return fx, fy, j

    def _usable(self, u_local, sign):
        """Frequencies of one wave direction where the chart is used, their ratios f_x/F and
        force per unit amplitude factor."""
        n = sign * self._grid
        fx, fy, j = self._per_theta(u_local, n)
        ok = (np.abs(j) <= self.limits.max_advance) & (fy > 0) & (sign * fx > 0)
        return n[ok], np.abs(fx[ok]) / fy[ok], np.abs(fx[ok])

    def ratio_range(self, u_local: float, sign: float) -> tuple[float, float]:
        """(R_min, R_max) of |f_x|/F a fin can give with this wave direction (inf, inf: none)."""
        _, ratio, _ = self._usable(u_local, sign)
        if ratio.size == 0:
            return math.inf, math.inf
        return float(ratio.min()), float(ratio.max())

    def _theta_limit(self, n, center_deg):
        lim = self.limits
        return np.minimum.reduce([
            np.full_like(np.asarray(n, dtype=float), lim.max_amplitude_deg),
            np.full_like(np.asarray(n, dtype=float), lim.servo_range_deg - abs(center_deg)),
            lim.servo_rate_deg_s / (2 * math.pi * np.maximum(np.abs(n), 1e-9)),
        ])

    def solve_fin(self, u_local: float, fx: float, force: float, center_deg: float):
        """(N, θmax, scale, use) making thrust ``fx`` and |f_y| = ``force`` (scale < 1: the
        largest fraction of both the fin reaches; use: θmax needed over its limit), or
        (0, 0, 1, 0) for a flat fin."""
        if abs(fx) < 1e-9 and force < 1e-9:
            return 0.0, 0.0, 1.0, 0.0
        sign = 1.0 if fx >= 0 else -1.0
        n, ratio, _ = self._usable(u_local, sign)
        if n.size == 0:
            return 0.0, 0.0, 0.0, math.inf
        target = abs(fx) / max(force, 1e-12)
        exp = self.theta_exp
        candidates = []
        diff = ratio - target
        for k in np.nonzero(np.sign(diff[:-1]) != np.sign(diff[1:]))[0]:
            candidates.append(self._refine(u_local, n[k], n[k + 1], target))
        if not candidates:  # outside the reachable ratios: the nearest end
            candidates.append(float(n[int(np.argmin(np.abs(diff)))]))
        best = None
        for n_c in candidates:
            fx_unit, _, _ = self._per_theta(u_local, n_c)
            fx_unit = abs(float(fx_unit))
            if fx_unit <= 0:
                continue
            theta = self.theta_ref * (abs(fx) / fx_unit) ** (1.0 / exp)
            limit = float(self._theta_limit(n_c, center_deg))
            use = theta / max(limit, 1e-9)
            if best is None or use < best[0]:
                best = (use, n_c, theta, limit)
        if best is None:
            return 0.0, 0.0, 0.0, math.inf
        use, n_c, theta, limit = best
        if use <= 1.0:
            return n_c, theta, 1.0, use
        return n_c, limit, (limit / theta) ** exp, use

    def _ratio_scalar(self, u_local: float, n: float) -> float:
        """|f_x|/F at one frequency, in plain floats (the root finder's hot path; the same
        polynomials as :meth:`_per_theta`)."""
        j = u_local / (n * self.fl)
        px = 0.0
        for c in self._kx_list:
            px = px * j + c
        py = 0.0
        for c in self._ky_list:
            py = py * j + c
        return abs(self.kx_scale * px) / (self.ky_scale * py)

    def _refine(self, u_local, a, b, target):
        from scipy.optimize import brentq

        def gap(n):
            return self._ratio_scalar(u_local, n) - target

        try:
            return float(brentq(gap, a, b, xtol=1e-12, rtol=1e-12))
        except ValueError:  # the root is an end of the bracket (to round-off): the nearer one
            return float(a) if abs(gap(a)) <= abs(gap(b)) else float(b)

    # --- the whole vehicle ------------------------------------------------------------------
    def allocate(self, demand, state) -> Allocation:
        """The command for ``demand`` = (X, Y, Z, K, M, N) at ``state`` (12-vector, SI)."""
        demand = np.asarray(demand, dtype=float).reshape(6)
        state = np.asarray(state, dtype=float)
        u = float(state[sixdof.IU])
        w = float(state[sixdof.IW])
        r = float(state[sixdof.IR])
        notes: list[str] = []
        lim = self.limits
        # 1. pitch → caudal fin (Eq. 4.19: the lift change is −c u² ang[deg])
        caudal_deg = 0.0
        x_tail = z_tail = 0.0
        if abs(demand[4]) > 0 and abs(u) >= lim.min_speed_m_s:
            tail = demand[4] / self.tail_arm
            caudal_deg = -tail / (self.tail_lift * u * u)
            if abs(caudal_deg) > lim.caudal_range_deg:
                caudal_deg = math.copysign(lim.caudal_range_deg, caudal_deg)
                notes.append("pitch: caudal fin at its limit")
            base = 0.0 if u == 0 else math.degrees(math.atan(w / u))
            lift_total = -self.tail_lift * u * u * (caudal_deg + base)
            z_tail = -self.tail_lift * u * u * caudal_deg
            x_tail = -math.copysign(1.0, u) * abs(lift_total) * abs(math.tan(
                math.radians(caudal_deg)))
        elif abs(demand[4]) > 0:
            notes.append(f"pitch: no caudal lift below {lim.min_speed_m_s:g} m/s")
        rest = demand.copy()
        rest[0] -= x_tail
        rest[2] -= z_tail
        u_right = u + self.lever * r
        u_left = u - self.lever * r

        def fits(sway, surge_scale, total_scale):
            plan = self._plan(rest, u_right, u_left, sway, surge_scale, total_scale)
            return plan, plan["scale"] >= 1.0 - 1e-9

        def bisect(test):
            lo, hi = 0.0, 1.0
            for _ in range(20):
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if test(mid) else (lo, mid)
            return lo

        # the priority order, as fallbacks: everything; sway given up; surge scaled back;
        # the rest scaled back (yaw, heave, roll keep their proportions)
        plan, ok = fits(True, 1.0, 1.0)
        if not ok:
            plan, ok = fits(False, 1.0, 1.0)
            notes.append("saturated: sway given up")
        if not ok:
            if fits(False, 0.0, 1.0)[1]:
                scale = bisect(lambda k: fits(False, k, 1.0)[1])
                plan, _ = fits(False, scale, 1.0)
                notes.append(f"saturated: surge scaled to {scale:.2f}")
            else:
                scale = bisect(lambda k: fits(False, 0.0, k)[1])
                plan, _ = fits(False, 0.0, scale)
                notes.append(f"saturated: surge given up, the rest scaled to {scale:.2f}")
        bg = self.bg_m
        command = FinCommand(
            right=FinWave(plan["n"][0], plan["theta"][0], plan["center"][0]),
            left=FinWave(plan["n"][1], plan["theta"][1], plan["center"][1]),
            caudal_deg=caudal_deg, bg_m=bg)
        notes.extend(plan["notes"])
        achieved = actuator_wrench(state, command, self.p)
        saturated = not within(achieved, demand)
        return Allocation(command, demand, achieved, saturated, notes)

    def _plan(self, rest, u_right, u_left, sway, surge_scale, total_scale):
        x_dem, y_dem, z_dem, k_dem, _, n_dem = rest * total_scale
        x_dem *= surge_scale
        plan_notes: list[str] = []
        fx = np.array([x_dem / 2 + n_dem / (2 * self.lever), x_dem / 2 - n_dem / (2 * self.lever)])
        fz = np.array([z_dem / 2 - k_dem / (2 * self.roll_arm),
                       z_dem / 2 + k_dem / (2 * self.roll_arm)])
        u_fin = (u_right, u_left)
        fx = self._surge_for_heave(fx, fz, u_fin, plan_notes)
        if not sway:
            return self._plan_without_sway(fx, fz, u_fin, y_dem, plan_notes)
        # 4. lateral parts: F_y,r − F_y,l = Y within each fin's range, else as small as possible
        lo, hi = self._lateral_range(fx, fz, u_fin)
        y_lo, y_hi = lo[0] - hi[1], hi[0] - lo[1]
        y_use = min(max(y_dem, y_lo), y_hi)
        if abs(y_use - y_dem) > 1e-9:
            plan_notes.append(f"sway: {y_use:+.3f} N of {y_dem:+.3f} N reachable")
        best, split = self._lateral_split(fx, fz, u_fin, lo, hi, y_use)
        n_out, theta_out, center_out = [0.0, 0.0], [0.0, 0.0], [0.0, 0.0]
        worst = 1.0
        for s, (center, n_s, theta_s, scale, _) in enumerate(split(best)):
            n_out[s], theta_out[s], center_out[s] = n_s, theta_s, center
            worst = min(worst, scale)
        return {"n": n_out, "theta": theta_out, "center": center_out, "scale": worst,
                "notes": plan_notes}

    def _surge_for_heave(self, fx, fz, u_fin, plan_notes):
        """Step 3: the per-fin surge forces, shifted together (the smallest shift) where a fin
        needs more thrust to tilt its force into the demanded heave."""
        # 3. enough thrust on each fin for its vertical force: R(N) |F_z| / sin(θc,max) ≤ |f_x|
        # at a frequency whose amplitude can make it (:meth:`heave_thrust`)
        need = []
        for s in range(2):
            if abs(fz[s]) < 1e-12:
                need.append((0.0, 0.0))
                continue
            need.append((self.heave_thrust(u_fin[s], 1.0, abs(fz[s])),
                         self.heave_thrust(u_fin[s], -1.0, abs(fz[s]))))

        def feasible(delta):
            for s in range(2):
                value = fx[s] + delta / 2
                plus, minus = need[s]
                if plus == 0.0 and minus == 0.0:
                    continue
                if not (value >= plus - 1e-12 or value <= -minus + 1e-12):
                    return False
            return True

        if not feasible(0.0):
            options = [0.0]
            for s in range(2):
                plus, minus = need[s]
                options += [2 * (plus - fx[s]), 2 * (-minus - fx[s])]
            options = sorted((o for o in options if math.isfinite(o)), key=abs)
            delta = next((o for o in options if feasible(o)), None)
            if delta is None:
                delta = 0.0
                plan_notes.append("heave: no thrust reaches it")
            else:
                plan_notes.append(f"surge: {delta:+.3f} N added so the fins can give heave")
            fx = fx + delta / 2
        return fx

    def heave_thrust(self, u_local: float, sign: float, fz: float) -> float:
        """The least thrust |f_x| (N) with which one fin, waving in direction ``sign``, makes the
        vertical force ``fz`` (N, > 0) at full tilt θc,max: min over N of R(N)·fz/sin θc,max
        among the frequencies whose θmax for that thrust stays within its limit; inf if none.

        Not R_min·fz/sin θc,max alone: at low speed R is smallest at the lowest frequency
        (the largest advance J), where the force per unit amplitude is a hundredth of 2 Hz's,
        so the thrust R_min asks for cannot be made there -- the allocator then scaled the
        whole demand down to the heave of a 0.2 Hz wave (0.15 N at 0.05 m/s, where 2 Hz gives
        several N), and a depth hold engaged while slowing down kept sinking."""
        n, ratio, fx_unit = self._usable(u_local, sign)
        if n.size == 0:
            return math.inf
        fx = ratio * fz / math.sin(math.radians(self.limits.max_center_deg))
        theta = self.theta_ref * (fx / fx_unit) ** (1.0 / self.theta_exp)
        ok = theta <= self._theta_limit(n, self.limits.max_center_deg) * (1.0 - 1e-9)
        return float(fx[ok].min()) if np.any(ok) else math.inf

    def _lateral_range(self, fx, fz, u_fin):
        """Step 4a: the range [lo, hi] of each fin's lateral force magnitude that its surge and
        heave parts leave within the chart's force ratios and the θc limit."""
        lo = np.zeros(2)
        hi = np.zeros(2)
        for s in range(2):
            sign = 1.0 if fx[s] >= 0 else -1.0
            r_min, r_max = self.ratio_range(u_fin[s], sign)
            if abs(fx[s]) < 1e-12 or not math.isfinite(r_min):
                lo[s] = hi[s] = 0.0
                continue
            f_lo, f_hi = abs(fx[s]) / r_max, abs(fx[s]) / r_min
            lo[s] = max(math.sqrt(max(f_lo ** 2 - fz[s] ** 2, 0.0)),
                        abs(fz[s]) / math.tan(math.radians(self.limits.max_center_deg)))
            hi[s] = math.sqrt(max(f_hi ** 2 - fz[s] ** 2, 0.0))
            hi[s] = max(hi[s], lo[s])
        return lo, hi

    def _lateral_split(self, fx, fz, u_fin, lo, hi, y_use):
        """Step 4b: the split of the sway ``y_use`` between the fins that needs the least of
        their amplitude range; returns (the left fin's lateral force, the split function)."""
        first = max(lo[1], lo[0] - y_use)
        last = max(first, min(hi[1], hi[0] - y_use))

        def split(fy_left):
            fy = (max(y_use + fy_left, 0.0), max(fy_left, 0.0))
            out = []
            for s in range(2):
                force = math.hypot(fy[s], fz[s])
                center = -math.degrees(math.atan2(fz[s], fy[s])) if force > 1e-12 else 0.0
                center = max(-self.limits.max_center_deg,
                             min(self.limits.max_center_deg, center))
                out.append((center,) + self.solve_fin(u_fin[s], fx[s], force, center))
            return out

        def usage(fy_left):
            return max(item[4] for item in split(fy_left))

        if last - first > 1e-9:
            grid = np.linspace(first, last, 9)
            uses = [usage(g) for g in grid]
            k = int(np.argmin(uses))
            best = float(grid[k])
            if uses[k] > 0.5:  # only worth refining when the range is in question
                from scipy.optimize import minimize_scalar

                a, b = grid[max(k - 1, 0)], grid[min(k + 1, len(grid) - 1)]
                refined = minimize_scalar(usage, bounds=(a, b), method="bounded",
                                          options={"xatol": 1e-6 * max(last, 1e-3)})
                if refined.fun < uses[k]:
                    best = float(refined.x)
        else:
            best = first
        return best, split

    def _plan_without_sway(self, fx, fz, u_fin, y_dem, plan_notes):
        """Both fins over their frequency grids at once: every pair that keeps within the
        amplitude limits while giving f_x and F_z exactly, and of those the one whose lateral
        forces come nearest the sway demand (sway is what is given up, as little as may be)."""
        tilt = math.sin(math.radians(self.limits.max_center_deg))
        exp = self.theta_exp
        options = []
        for s in range(2):
            if abs(fx[s]) < 1e-12 and abs(fz[s]) < 1e-12:
                options.append(None)
                continue
            sign = 1.0 if fx[s] >= 0 else -1.0
            n, ratio, fx_unit = self._usable(u_fin[s], sign)
            if n.size == 0:
                return {"n": [0.0, 0.0], "theta": [0.0, 0.0], "center": [0.0, 0.0],
                        "scale": 0.0, "notes": plan_notes}
            theta = self.theta_ref * (abs(fx[s]) / fx_unit) ** (1.0 / exp)
            force = abs(fx[s]) / ratio
            center = -np.degrees(np.arcsin(np.clip(fz[s] / force, -1.0, 1.0)))
            lateral = np.sqrt(np.maximum(force ** 2 - fz[s] ** 2, 0.0))
            use = theta / np.maximum(self._theta_limit(n, center), 1e-9)
            use = np.where(force * tilt >= abs(fz[s]) - 1e-12, use, np.inf)
            options.append((n, theta, center, lateral, use))
        if options[0] is None and options[1] is None:
            return {"n": [0.0, 0.0], "theta": [0.0, 0.0], "center": [0.0, 0.0], "scale": 1.0,
                    "notes": plan_notes}
        flat = (np.zeros(1), np.zeros(1), np.zeros(1), np.zeros(1), np.zeros(1))
        right = options[0] or flat
        left = options[1] or flat
        use = np.maximum(right[4][:, None], left[4][None, :])
        lateral_y = right[3][:, None] - left[3][None, :]
        fits = use <= 1.0
        if np.any(fits):
            score = np.where(fits, np.abs(lateral_y - y_dem), np.inf)
            i, k = np.unravel_index(int(np.argmin(score)), score.shape)
            worst = 1.0
        else:
            i, k = np.unravel_index(int(np.argmin(use)), use.shape)
            worst = float((1.0 / use[i, k]) ** exp) if math.isfinite(use[i, k]) else 0.0
        if not math.isfinite(float(use[i, k])):
            plan_notes.append("heave: a fin's lateral force is too small for it")
        n_out, theta_out, center_out = [0.0, 0.0], [0.0, 0.0], [0.0, 0.0]
        for s, (option, j) in enumerate(((options[0], i), (options[1], k))):
            if option is None:
                continue
            n, theta, center, _, _ = option
            limit = float(self._theta_limit(n[j], center[j]))
            n_out[s], center_out[s] = float(n[j]), float(center[j])
            theta_out[s] = min(float(theta[j]), limit)
        return {"n": n_out, "theta": theta_out, "center": center_out, "scale": worst,
                "notes": plan_notes}


def within(achieved, demand, rel: float = 0.01) -> bool:
    """Every axis within ``rel`` of its demand, forces and moments each measured against
    their largest demanded component (an axis demanded as 0 is not held to 1% of 0)."""
    achieved = np.asarray(achieved, dtype=float)
    demand = np.asarray(demand, dtype=float)
    floor_f = 1e-6 + 0.1 * rel * float(np.max(np.abs(demand[:3])))
    floor_m = 1e-6 + 0.1 * rel * float(np.max(np.abs(demand[3:])))
    floor = np.array([floor_f] * 3 + [floor_m] * 3)
    return bool(np.all(np.abs(achieved - demand) <= rel * np.abs(demand) + floor))


def actuator_wrench(state, command: FinCommand | np.ndarray, p: np.ndarray,
                    params: VehicleParams | None = None) -> np.ndarray:
    """The actuators' share of the body wrench (X, Y, Z, K, M, N) that the model (the compiled
    kernel) makes with ``command`` at ``state``: the derivative with the command minus the
    derivative with flat fins and the caudal fin at 0° (same BG), times the masses/inertias."""
    state = np.asarray(state, dtype=float)
    if isinstance(command, FinCommand):
        vec = sixdof.pack_command(command, params)
    else:
        vec = np.asarray(command, dtype=float)
    passive = vec.copy()
    passive[sixdof.C_NR] = passive[sixdof.C_NL] = 0.0
    passive[sixdof.C_CAUDAL] = 0.0
    d_cmd = sixdof.derivative(state, vec, p)
    d_passive = sixdof.derivative(state, passive, p)
    masses = np.array([p[sixdof.P_MASS_X], p[sixdof.P_MASS_Y], p[sixdof.P_MASS_Z],
                       p[sixdof.P_INERTIA_X], p[sixdof.P_INERTIA_Y], p[sixdof.P_INERTIA_Z]])
    return (d_cmd[6:12] - d_passive[6:12]) * masses
