"""Fin open characteristics (charts): the quasi-steady fin forces from the local advance.

Per fin S (r = right, l = left) with local advance speed u_S, signed frequency N_S and ray
amplitude θmax_S:

    J_S    = u_S / (N_S fL)                                            (Eqs. 3.9, 4.21)
    Kx_S   = c_x · P_x(J_S) · (θmax_S / θref)^m · (AR / AR_ref)^k      (Eqs. 3.10, 4.22, 2.22)
    f_xp,S = ρ Kx_S N_S |N_S| fL⁴                                      (Eqs. 3.12, 3.13)
    Ky_S   = ±c_y · P_y(J_S) · (θmax_S / θref)^m                       (Eq. 4.24; + right fin)
    f_yp,S = ρ Ky_S N_S² fL⁴                                           (Eq. 4.25)

Thrust follows the wave direction through N|N| (Eq. 4.23 prints N², which would push forward
while braking); the lateral force keeps N² as Eq. 4.25 prints it, because reversing the wave
mirrors the flow fore and aft: thrust flips, the inward lateral force does not (docs/design.md).
N = 0 is a flat fin and gives no force.  Both quadrants are covered: braking (N < 0 while
moving forward) gives J < 0, where the polynomials are evaluated as printed (§3.3.1).

The two printed charts are presets:

* ``ch3``: Eq. 3.10/3.11 as printed, 0.0312 J² − 0.015 J + 0.005.  With Model-4's drag it has
  no equilibrium speed (thrust outgrows Cx·u² at every speed) — kept so that can be shown.
* ``ch4``: Eq. 4.22, 0.5·(0.0132 J² − 0.015 J + 0.005), with Eq. 4.24's lateral force.  It
  reproduces Tables 3.1 and 3.2, and is the default.

A chart file (TOML, written by ``squidctl chart fit``) has the same fields under ``[chart]``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from sim.core.errors import InputError, SquidWarning
from sim.core.resultfile import read_toml

RIGHT = 1
LEFT = -1

# Eq. 4.24's lateral polynomial for the right fin (upper signs); the left fin's is its negative.
_KY_EQ424 = (-0.0009365, -0.0003031, 0.0008275)


@dataclass(frozen=True)
class FinChart:
    """A named, sourced Kx(J) (and Ky(J)) chart with its amplitude/aspect-ratio scaling."""

    name: str
    source: str
    kx: tuple[float, ...]  # polynomial in J, highest power first (numpy.polyval order)
    kx_scale: float = 1.0
    ky: tuple[float, ...] = (0.0,)  # right fin; the left fin's lateral force is mirrored
    ky_scale: float = 1.0
    theta_ref_deg: float = 30.0
    theta_exponent: float = 2.0
    aspect_ratio_ref: float | None = None  # None: no aspect-ratio scaling
    aspect_ratio_exponent: float = 3.0
    # the J range the chart was fitted on (a `chart fit` file); None: the thesis's printed
    # polynomials, which §3.3.1 evaluates in both quadrants
    j_min: float | None = None
    j_max: float | None = None

    def describe(self) -> str:
        return f"{self.name} ({self.source})"

    def check_range(self, j, where: str = "") -> None:
        """Warn (once per chart) if any advance coefficient in ``j`` lies outside the range
        the chart was fitted on: a polynomial outside its data is a guess."""
        if self.j_min is None or self.j_max is None:
            return
        j = np.asarray(j, dtype=float)
        j = j[np.isfinite(j)]
        if j.size == 0:
            return
        low, high = float(j.min()), float(j.max())
        margin = 1e-9 * max(1.0, abs(self.j_max - self.j_min))
        if low >= self.j_min - margin and high <= self.j_max + margin:
            return
        if self.name in _WARNED:
            return
        _WARNED.add(self.name)
        import warnings

        outside = np.mean((j < self.j_min - margin) | (j > self.j_max + margin))
        warnings.warn(ChartRangeWarning(
            f"{where + ': ' if where else ''}chart {self.name} is used at J {low:.3g}..{high:.3g} "
            f"({outside:.0%} of the steps), outside the J {self.j_min:.3g}..{self.j_max:.3g} it "
            "was fitted on: its forces there are an extrapolation"), stacklevel=2)

    def _scale(self, theta_max_deg, aspect_ratio):
        scale = (np.asarray(theta_max_deg, dtype=float) / self.theta_ref_deg) ** self.theta_exponent
        if self.aspect_ratio_ref is not None and aspect_ratio is not None:
            scale = scale * (aspect_ratio / self.aspect_ratio_ref) ** self.aspect_ratio_exponent
        return scale

    def kx_coefficient(self, j, theta_max_deg, aspect_ratio=None):
        """Kx at advance coefficient J (either sign) and ray amplitude θmax (deg)."""
        return self.kx_scale * np.polyval(self.kx, j) * self._scale(theta_max_deg, aspect_ratio)

    def ky_coefficient(self, j, theta_max_deg, side, aspect_ratio=None):
        """Ky of the right (side = +1) or left (side = −1) fin."""
        return side * self.ky_scale * np.polyval(self.ky, j) * self._scale(theta_max_deg, aspect_ratio)

    def fin_forces(self, u_local, n_hz, theta_max_deg, side, density_kg_m3, fin_length_m,
                   aspect_ratio=None):
        """(f_x, f_y) in N of one fin; arrays broadcast.  N = 0 gives exactly zero."""
        u_local = np.asarray(u_local, dtype=float)
        n_hz = np.asarray(n_hz, dtype=float)
        moving = n_hz != 0.0
        safe_n = np.where(moving, n_hz, 1.0)
        j = u_local / (safe_n * fin_length_m)
        scale = density_kg_m3 * fin_length_m**4
        fx = scale * self.kx_coefficient(j, theta_max_deg, aspect_ratio) * n_hz * np.abs(n_hz)
        fy = scale * self.ky_coefficient(j, theta_max_deg, side, aspect_ratio) * n_hz * n_hz
        return np.where(moving, fx, 0.0), np.where(moving, fy, 0.0)

    def thrust(self, u_local: float, n_hz: float, theta_max_deg: float, density_kg_m3: float,
               fin_length_m: float) -> float:
        """f_x of one fin as a plain float (the 1-DOF models' hot path; no numpy)."""
        if n_hz == 0.0:
            return 0.0
        j = u_local / (n_hz * fin_length_m)
        poly = 0.0
        for c in self.kx:
            poly = poly * j + c
        scale = (theta_max_deg / self.theta_ref_deg) ** self.theta_exponent
        return density_kg_m3 * fin_length_m**4 * self.kx_scale * poly * scale * n_hz * abs(n_hz)

    def to_toml(self) -> str:
        lines = ["[chart]"]
        for key, value in asdict(self).items():
            if value is None:
                continue
            if isinstance(value, tuple):
                lines.append(f"{key} = [{', '.join(repr(float(v)) for v in value)}]")
            elif isinstance(value, str):
                lines.append(f"{key} = {_quote(value)}")
            else:
                lines.append(f"{key} = {float(value)!r}")
        return "\n".join(lines) + "\n"


class ChartRangeWarning(SquidWarning):
    """A chart evaluated outside the J range of its data."""


_WARNED: set[str] = set()  # charts already warned about in this process


def _quote(text: str) -> str:
    import json

    return json.dumps(text, ensure_ascii=False)


CHARTS: dict[str, FinChart] = {
    "ch3": FinChart(
        name="ch3",
        source="Eqs. 3.10-3.13 as printed (lateral force: Eq. 4.24)",
        kx=(0.0312, -0.015, 0.005),
        ky=_KY_EQ424,
        ky_scale=2.67,
    ),
    "ch4": FinChart(
        name="ch4",
        source="Eq. 4.22 with thrust N|N| (Eq. 3.12) and Eqs. 4.24-4.25",
        kx=(0.0132, -0.015, 0.005),
        kx_scale=0.5,
        ky=_KY_EQ424,
        ky_scale=2.67,
    ),
}

_FIELDS = {f for f in FinChart.__dataclass_fields__}


def chart_from_mapping(data: dict, where: str) -> FinChart:
    table = data.get("chart")
    if not isinstance(table, dict) or set(data) - {"chart", "fit"}:
        raise InputError(f"{where}: a chart file has one [chart] table (and optionally [fit])")
    unknown = set(table) - _FIELDS
    if unknown:
        raise InputError(f"{where}: unknown chart key {sorted(unknown)[0]!r}")
    kwargs = {}
    for key, value in table.items():
        if key in ("name", "source"):
            if not isinstance(value, str):
                raise InputError(f"{where}: chart.{key} must be a string")
            kwargs[key] = value
        elif key in ("kx", "ky"):
            if (not isinstance(value, list) or not value
                    or not all(isinstance(v, int | float) and not isinstance(v, bool)
                               and math.isfinite(v) for v in value)):
                raise InputError(f"{where}: chart.{key} must be a non-empty list of numbers")
            kwargs[key] = tuple(float(v) for v in value)
        else:
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                raise InputError(f"{where}: chart.{key} must be a finite number")
            kwargs[key] = float(value)
    for key in ("name", "kx"):
        if key not in kwargs:
            raise InputError(f"{where}: chart.{key} is missing")
    kwargs.setdefault("source", f"file: {where}")
    if kwargs.get("theta_ref_deg", 30.0) <= 0:
        raise InputError(f"{where}: chart.theta_ref_deg must be > 0")
    return FinChart(**kwargs)


def load_chart(name_or_path: str | Path) -> FinChart:
    """A preset by name (``ch3``, ``ch4``) or a chart TOML file."""
    key = str(name_or_path)
    if key in CHARTS:
        return CHARTS[key]
    path = Path(key)
    if not path.exists():
        raise InputError(
            f"unknown chart {key!r}: not a preset ({', '.join(sorted(CHARTS))}) and no such file"
        )
    return chart_from_mapping(read_toml(path, "chart file"), str(path))
