"""Ocean current: a constant earth-frame water velocity plus an optional slowly varying part.

The 6-DOF model (``sim.model.sixdof``) takes the water's velocity V_c (earth frame, x, y, z up, m/s)
and its rate dV_c/dt through :func:`sim.model.sixdof.set_current`; the hydrodynamic terms (the fin
charts' advance J, drag, C_yuv / C_zuw lift, the tail lift of Eq. 4.19) see the relative
velocity ν_r = ν − Rᵀ V_c, the kinematics (Eqs. 4.1-4.3) the vehicle's own ν.

:class:`OceanCurrent` describes what the water does over time::

    V_c(t) = V_0 + Σ_k a_k (cos β_k, sin β_k, 0) sin(2π t / T_k + φ_k)

with ``components`` terms whose periods T_k are drawn log-uniformly from ``period_s``, whose
directions β_k and phases φ_k are uniform, and whose amplitudes a_k are equal and scaled so
that each horizontal axis has the RMS ``variation_m_s``; all drawn from ``seed``, so a run is
repeatable.  The variation is horizontal (tank and sea currents are), and slow: the stepping
loops hold V_c and its rate over one RK4 step (a 60 s period changes by 0.1% in 0.01 s).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from sim.core.errors import InputError

MAX_CURRENT_M_S = 3.0  # |velocity| of a current: more than the strongest tidal races


@dataclass(frozen=True)
class OceanCurrent:
    """The water's velocity over time (earth frame, z up)."""

    velocity_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    variation_m_s: float = 0.0  # RMS of the slowly varying part per horizontal axis
    period_s: tuple[float, float] = (60.0, 600.0)  # range of the varying part's periods
    seed: int = 0
    components: int = 4

    def __post_init__(self):
        vel = tuple(float(v) for v in self.velocity_m_s)
        if len(vel) != 3 or not all(math.isfinite(v) for v in vel):
            raise InputError(f"a current is 3 finite numbers (m/s, earth frame x, y, z up), "
                             f"got {self.velocity_m_s!r}")
        speed = math.sqrt(sum(v * v for v in vel))
        if speed > MAX_CURRENT_M_S:
            raise InputError(f"a current of {speed:.3g} m/s is beyond any sea or tank "
                             f"(at most {MAX_CURRENT_M_S:g} m/s, the strongest tidal races; "
                             "Model-4 swims about 0.3 m/s)")
        object.__setattr__(self, "velocity_m_s", vel)
        if not (math.isfinite(self.variation_m_s) and 0 <= self.variation_m_s <= MAX_CURRENT_M_S):
            raise InputError(f"current variation must be 0..3 m/s, got {self.variation_m_s!r}")
        low, high = self.period_s
        if not (math.isfinite(low) and math.isfinite(high) and 0 < low <= high):
            raise InputError(f"current periods must be 0 < low <= high s, got {self.period_s!r}")
        if int(self.components) < 1:
            raise InputError(f"current components must be >= 1, got {self.components!r}")
        rng = np.random.default_rng(int(self.seed))
        k = int(self.components)
        periods = np.exp(rng.uniform(math.log(low), math.log(high), k))
        directions = rng.uniform(0.0, 2 * math.pi, k)
        phases = rng.uniform(0.0, 2 * math.pi, k)
        # per axis: Σ a² cos²β / 2 = variation²  →  a² = 2 var² / Σ cos²β (and the same for y
        # on average); one common amplitude keeps the drawn directions' meaning
        weight = max(float(np.sum(np.cos(directions) ** 2 + np.sin(directions) ** 2) / 2), 1e-12)
        amplitude = self.variation_m_s * math.sqrt(2.0 / weight) if self.variation_m_s else 0.0
        object.__setattr__(self, "_omega", 2 * math.pi / periods)
        object.__setattr__(self, "_dirs", np.column_stack([np.cos(directions),
                                                           np.sin(directions)]))
        object.__setattr__(self, "_phases", phases)
        object.__setattr__(self, "_amplitude", amplitude)

    @property
    def steady(self) -> bool:
        """True when V_c does not change with time."""
        return self.variation_m_s == 0.0

    @property
    def zero(self) -> bool:
        return self.steady and not any(self.velocity_m_s)

    def at(self, time_s: float) -> tuple[np.ndarray, np.ndarray]:
        """(V_c, dV_c/dt) at ``time_s``: earth frame, m/s and m/s²."""
        vel = np.array(self.velocity_m_s, dtype=float)
        rate = np.zeros(3)
        if self._amplitude:
            arg = self._omega * time_s + self._phases
            vel[:2] += self._amplitude * (np.sin(arg) @ self._dirs)
            rate[:2] += self._amplitude * ((self._omega * np.cos(arg)) @ self._dirs)
        return vel, rate

    def to_dict(self) -> dict:
        return {"velocity_m_s": list(self.velocity_m_s), "variation_m_s": self.variation_m_s,
                "period_s": list(self.period_s), "seed": int(self.seed),
                "components": int(self.components)}


NO_CURRENT = OceanCurrent()


def parse_current(text: str | Sequence[float] | None) -> OceanCurrent:
    """``"0.05,0,0"`` (or a 2/3-sequence; 2 numbers mean z = 0) → a constant current."""
    if text is None:
        return NO_CURRENT
    if isinstance(text, str):
        items = [item.strip() for item in text.split(",")]
        try:
            values = [float(item) for item in items]
        except ValueError:
            raise InputError(f"current {text!r}: give X,Y[,Z] in m/s (earth frame, z up), "
                             "e.g. 0.05,0,0") from None
    else:
        values = [v for v in text]
        if not all(isinstance(v, int | float) and not isinstance(v, bool) for v in values):
            raise InputError(f"current {text!r}: give [x, y, z] numbers in m/s")
        values = [float(v) for v in values]
    if len(values) == 2:
        values.append(0.0)
    if len(values) != 3:
        raise InputError(f"current {text!r}: give 2 or 3 numbers (m/s, earth frame, z up)")
    return OceanCurrent(tuple(values))


def current_from_mapping(value, where: str) -> OceanCurrent:
    """A scenario file's ``current``: ``[x, y, z]`` or ``{ velocity = [...], variation = 0.01,
    period_s = [60, 600], seed = 1, components = 4 }``."""
    if isinstance(value, list):
        try:
            return parse_current(value)
        except InputError as exc:
            raise InputError(f"{where}: {exc}") from None
    if not isinstance(value, dict):
        raise InputError(f"{where} must be [x, y, z] (m/s) or a table with velocity = [...]")
    allowed = {"velocity", "variation", "period_s", "seed", "components"}
    extra = sorted(set(value) - allowed)
    if extra:
        raise InputError(f"{where}: unknown key {extra[0]!r} (known: {', '.join(sorted(allowed))})")
    try:
        base = parse_current(value.get("velocity", [0.0, 0.0, 0.0]))
        variation = value.get("variation", 0.0)
        period = value.get("period_s", [60.0, 600.0])
        seed = value.get("seed", 0)
        components = value.get("components", 4)
        if isinstance(variation, bool) or not isinstance(variation, int | float):
            raise InputError(f"variation must be a number of m/s, got {variation!r}")
        if (not isinstance(period, list) or len(period) != 2
                or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in period)):
            raise InputError(f"period_s must be [low, high] seconds, got {period!r}")
        for name, item in (("seed", seed), ("components", components)):
            if isinstance(item, bool) or not isinstance(item, int):
                raise InputError(f"{name} must be an integer, got {item!r}")
        return OceanCurrent(base.velocity_m_s, float(variation),
                            (float(period[0]), float(period[1])), seed, components)
    except InputError as exc:
        raise InputError(f"{where}: {exc}") from None
