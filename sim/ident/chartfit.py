"""Fitting fin open charts (Kx–J, Ky–J) to measured or computed points.

The model is the one the thesis's charts are written in (Eqs. 3.10, 4.22, 4.24) with the
amplitude and aspect-ratio scaling of Eq. 2.22 (Kx ∝ Θ², Kx ∝ AR³; §2.4 finds the ratios
2.25 for Θ 45°/30° and 2.37 for the aspect ratios of its two fins)::

    Kx(J, Θ, AR) = P_x(J) · (Θ / Θ_ref)^m · (AR / AR_ref)^k,   P_x(J) = Σ a_i J^i

with m = 2, k = 3 unless told otherwise.  For fixed exponents the polynomial's coefficients
enter linearly, so the fit is an ordinary linear least-squares problem on the design matrix
scale_n · J_n^i (no iteration, one answer).  Ky (the right fin's lateral coefficient, Eq. 4.24)
is fitted the same way when the data has a Ky column.  The result is a
:class:`sim.model.charts.FinChart`, written with ``FinChart.to_toml`` plus a ``[fit]`` table of
goodness-of-fit figures; ``load_chart`` reads it back, so ``squidctl sim --chart FILE`` and
``squidctl brake --chart FILE`` run with it.

The 6-DOF model and the braking tests use a chart's polynomial as it stands, i.e. at the
chart's reference aspect ratio (the parameter set has no fin aspect ratio); to model another
fin, fit with ``--aspect-ratio-ref`` set to that fin's aspect ratio.

Data file (CSV, header row; ``#`` lines are comments): ``J``, ``Kx``, optional ``Ky``,
``theta_deg`` (ray amplitude θmax; default Θ_ref), ``aspect_ratio`` (default AR_ref),
``source`` (free text, collected into the chart's source).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sim.core.errors import InputError
from sim.core.resultfile import read_text
from sim.model.charts import CHARTS, RIGHT, FinChart

REQUIRED = ("J", "Kx")
OPTIONAL = ("Ky", "theta_deg", "aspect_ratio", "source")


@dataclass(frozen=True)
class ChartData:
    path: str
    j: np.ndarray
    kx: np.ndarray
    ky: np.ndarray | None
    theta_deg: np.ndarray | None
    aspect_ratio: np.ndarray | None
    sources: tuple[str, ...]


def _float(text: str, where: str) -> float:
    try:
        value = float(text)
    except (TypeError, ValueError):
        raise InputError(f"{where}: {text!r} is not a number") from None
    if not math.isfinite(value):
        raise InputError(f"{where}: must be finite, got {text!r}")
    return value


def read_chart_data(path: str | Path) -> ChartData:
    """Read a chart-data CSV; errors name the file, the row and the column."""

    path = Path(path)
    text = read_text(path, "data file")
    lines = [line for line in text.splitlines() if line.strip() and not line.lstrip().startswith("#")]
    reader = csv.DictReader(lines)
    header = [h.strip() for h in (reader.fieldnames or [])]
    reader.fieldnames = header
    for column in REQUIRED:
        if column not in header:
            raise InputError(f"{path}: missing column {column!r} (columns: J, Kx, optional "
                             "Ky, theta_deg, aspect_ratio, source)")
    unknown = [h for h in header if h not in REQUIRED + OPTIONAL]
    if unknown:
        raise InputError(f"{path}: unknown column {unknown[0]!r}")
    values: dict[str, list[float]] = {c: [] for c in REQUIRED + OPTIONAL if c in header}
    sources: list[str] = []
    for number, row in enumerate(reader, start=2):
        for column in values:
            cell = (row.get(column) or "").strip()
            if column == "source":
                if cell and cell not in sources:
                    sources.append(cell)
                continue
            value = _float(cell, f"{path}: row {number}, column {column}")
            if column == "theta_deg" and not 0 < value < 90:
                raise InputError(f"{path}: row {number}, column theta_deg must be in (0, 90)")
            if column == "aspect_ratio" and value <= 0:
                raise InputError(f"{path}: row {number}, column aspect_ratio must be > 0")
            values[column].append(value)
    if not values["J"]:
        raise InputError(f"{path}: no data rows")

    def col(name):
        return np.array(values[name]) if name in values else None

    return ChartData(str(path), col("J"), col("Kx"), col("Ky"), col("theta_deg"),
                     col("aspect_ratio"), tuple(sources))


@dataclass(frozen=True)
class FitStats:
    coefficients: tuple[float, ...]  # highest power first
    r2: float
    rms: float
    residuals: np.ndarray


@dataclass(frozen=True)
class ChartFit:
    chart: FinChart
    kx: FitStats
    ky: FitStats | None
    data: ChartData
    degree: int
    assumptions: tuple[str, ...] = ()

    def toml(self) -> str:
        lines = [self.chart.to_toml().rstrip("\n"), "", "[fit]",
                 f"data = {_quote(self.data.path)}", f"rows = {len(self.data.j)}",
                 f"degree = {self.degree}", f"r2_kx = {self.kx.r2!r}",
                 f"rms_kx = {self.kx.rms!r}"]
        if self.ky is not None:
            lines += [f"r2_ky = {self.ky.r2!r}", f"rms_ky = {self.ky.rms!r}"]
        return "\n".join(lines) + "\n"

    def to_dict(self) -> dict:
        out = {
            "chart": {"name": self.chart.name, "source": self.chart.source,
                      "kx": list(self.chart.kx), "ky": list(self.chart.ky),
                      "theta_ref_deg": self.chart.theta_ref_deg,
                      "theta_exponent": self.chart.theta_exponent,
                      "aspect_ratio_ref": self.chart.aspect_ratio_ref,
                      "aspect_ratio_exponent": self.chart.aspect_ratio_exponent},
            "degree": self.degree, "rows": int(len(self.data.j)),
            "j_range": [self.chart.j_min, self.chart.j_max],
            "assumptions": list(self.assumptions),
            "kx": {"r2": self.kx.r2, "rms": self.kx.rms, "residuals": self.kx.residuals.tolist()},
        }
        if self.ky is not None:
            out["ky"] = {"r2": self.ky.r2, "rms": self.ky.rms,
                         "residuals": self.ky.residuals.tolist()}
        return out


def _quote(text: str) -> str:
    import json

    return json.dumps(text, ensure_ascii=False)


def scaling(data: ChartData, theta_ref_deg: float, theta_exponent: float,
            aspect_ratio_ref: float | None, aspect_ratio_exponent: float) -> np.ndarray:
    """The Eq. 2.22 factor (Θ/Θ_ref)^m (AR/AR_ref)^k of every row."""
    scale = np.ones_like(data.j)
    if data.theta_deg is not None:
        scale = scale * (data.theta_deg / theta_ref_deg) ** theta_exponent
    if data.aspect_ratio is not None and aspect_ratio_ref is not None:
        scale = scale * (data.aspect_ratio / aspect_ratio_ref) ** aspect_ratio_exponent
    return scale


def _fit(j, k, scale, degree) -> FitStats:
    powers = np.arange(degree, -1, -1)
    design = scale[:, None] * j[:, None] ** powers[None, :]
    coefficients, *_ = np.linalg.lstsq(design, k, rcond=None)
    predicted = design @ coefficients
    residuals = k - predicted
    total = float(np.sum((k - k.mean()) ** 2))
    r2 = 1.0 - float(np.sum(residuals**2)) / total if total > 0 else (
        1.0 if not residuals.any() else 0.0)
    return FitStats(tuple(float(c) for c in coefficients), r2,
                    float(np.sqrt(np.mean(residuals**2))), residuals)


def fit_chart(data: ChartData, degree: int = 2, theta_ref_deg: float = 30.0,
              theta_exponent: float = 2.0, aspect_ratio_ref: float | None = None,
              aspect_ratio_exponent: float = 3.0, name: str | None = None) -> ChartFit:
    """Least-squares chart through ``data`` (see the module docstring)."""
    if not isinstance(degree, int) or not 0 <= degree <= 7:
        raise InputError(f"polynomial degree must be an integer 0..7, got {degree!r}")
    if len(data.j) < degree + 1:
        raise InputError(f"{data.path}: {len(data.j)} rows cannot fit a degree-{degree} "
                         f"polynomial ({degree + 1} coefficients)")
    if len(np.unique(data.j)) < degree + 1:
        raise InputError(f"{data.path}: needs at least {degree + 1} distinct J values")
    if not (math.isfinite(theta_ref_deg) and theta_ref_deg > 0):
        raise InputError(f"theta_ref must be > 0 deg, got {theta_ref_deg!r}")
    if data.aspect_ratio is not None and aspect_ratio_ref is None:
        ratios = np.unique(data.aspect_ratio)
        # one aspect ratio: the chart is for that fin; several: scale to the first one's
        aspect_ratio_ref = float(data.aspect_ratio[0]) if ratios.size else None
    scale = scaling(data, theta_ref_deg, theta_exponent, aspect_ratio_ref, aspect_ratio_exponent)
    kx = _fit(data.j, data.kx, scale, degree)
    ky = _fit(data.j, data.ky, scale, degree) if data.ky is not None else None
    stem = Path(data.path).stem
    # what the fit took for granted, said in the chart's source and to the user
    assumptions = []
    if data.theta_deg is None:
        assumptions.append(f"no theta_deg column: every row taken at Θ_ref {theta_ref_deg:g}°")
    if data.aspect_ratio is None:
        assumptions.append("no aspect_ratio column: no AR scaling")
    if ky is None:
        assumptions.append("no Ky column: the lateral force is Eq. 4.24's (ch4), not fitted")
    source = f"fit: {data.path}, degree {degree}, Θ^{theta_exponent:g}"
    if aspect_ratio_ref is not None:
        source += f", AR^{aspect_ratio_exponent:g} about AR {aspect_ratio_ref:g}"
    source += f", R² {kx.r2:.6f}, J {float(data.j.min()):.4g}..{float(data.j.max()):.4g}"
    source += " (Eqs. 3.10/4.22, 2.22)"
    if assumptions:
        source += "; " + "; ".join(assumptions)
    if data.sources:
        source += "; data: " + "; ".join(data.sources)

    lateral = ({"ky": ky.coefficients} if ky is not None else
               {"ky": CHARTS["ch4"].ky, "ky_scale": CHARTS["ch4"].ky_scale})
    chart = FinChart(name=name or stem, source=source, kx=kx.coefficients, **lateral,
                     theta_ref_deg=theta_ref_deg, theta_exponent=theta_exponent,
                     aspect_ratio_ref=aspect_ratio_ref,
                     aspect_ratio_exponent=aspect_ratio_exponent,
                     j_min=float(data.j.min()), j_max=float(data.j.max()))
    return ChartFit(chart, kx, ky, data, degree, tuple(assumptions))


def chart_table(chart: FinChart, j_values: np.ndarray, theta_deg: float) -> list[dict]:
    """Kx and the right fin's Ky over J (both quadrants), at amplitude θmax."""

    kx = chart.kx_coefficient(j_values, theta_deg)
    ky = chart.ky_coefficient(j_values, theta_deg, RIGHT)
    return [{"J": float(j), "Kx": float(a), "Ky_right": float(b)}
            for j, a, b in zip(j_values, kx, ky, strict=False)]


