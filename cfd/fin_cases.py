"""The fin cases as one registry: what ``cfd run``, ``cfd sweep``, ``cfd export-foam``, the
plots and the flat-fin references look up instead of testing a case's name.

A case is a body the undulating fin of ``cfd.fin_motion`` is attached to:

* ``flat`` — §2.3.3.1's zero-thickness flat body (Table 2.2 grids, ``cfd.fin_grid``);
* ``model4`` — §2.3.3.2's thick Model-4 body (Table 2.3 grids, ``cfd.model4``), optionally with
  a body–fin gap (§2.5.3).

Each :class:`FinCase` carries its grid builder, its preset registry, its default aspect ratio,
the extra history columns and summary keys a run of it reports, its body length in fin lengths
(for J and Kx on the body length) and its labels.  A new case is a grid builder with presets
and one :func:`register_case` call; a new grid for a study is one :func:`register_preset`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from sim.core.errors import InputError

from .fin_grid import DEFAULT_AR as FLAT_DEFAULT_AR
from .fin_grid import FIN_PRESETS, FlatFinPreset, fin_grid
from .grid import Grid
from .model4 import BODY_LENGTH, MODEL4_AR, MODEL4_PRESETS, Model4Preset, model4_grid


@dataclass(frozen=True)
class FinCase:
    name: str
    label: str                          # "flat body", "Model-4 body": titles and CSV sources
    default_ar: float                   # fin width / fin length when --ar is not given
    presets: dict                       # grid name -> preset (a NamedTuple of ``preset_type``)
    preset_type: type
    # (preset, ar, body_half_width, gap) -> Grid; body_half_width is the flat body's only
    build_grid: Callable[[str, float, float, float], Grid]
    body_length: float = 1.0            # body length L_b over the fin length L_f
    takes_gap: bool = False             # a body side a gap can open from (--gap)
    history_keys: tuple[str, ...] = ()  # history columns beyond cfd.fins.HIST_KEYS
    summary_keys: tuple[str, ...] = ()  # `cfd run` summary keys beyond the common ones
    # False for the flat body: its checkpoints and flat-reference files were named before there
    # were cases, and keep their keys (a case records its name and gap in them otherwise)
    records_case: bool = True

    def body_label(self, gap: float = 0.0) -> str:
        return f"{self.label} (gap {gap:g})" if self.takes_gap and gap > 0 else self.label

    def grid(self, preset: str, ar: float, body_half_width: float = 0.2,
             gap: float = 0.0) -> Grid:
        return self.build_grid(preset, ar, body_half_width, gap)


CASES: dict[str, FinCase] = {}


def register_case(case: FinCase) -> FinCase:
    if case.name in CASES:
        raise ValueError(f"fin case {case.name!r} is registered already")
    CASES[case.name] = case
    return case


def fin_case(name: str) -> FinCase:
    """The registered case ``name``, or the one-line error a user sees."""
    try:
        return CASES[name]
    except KeyError:
        raise InputError(f"unknown case {name!r}; choose one of {', '.join(CASES)}") from None


def register_preset(case: str, name: str, preset) -> None:
    """Add a grid preset to a case (a study's own wall spacing, say): a preset of the case's
    type, under a name not taken."""
    spec = fin_case(case)
    if not isinstance(preset, spec.preset_type):
        raise TypeError(f"a {case} grid preset is a {spec.preset_type.__name__}, "
                        f"got {type(preset).__name__}")
    if name in spec.presets and spec.presets[name] != preset:
        raise ValueError(f"{case} grid {name!r} exists with other values")
    spec.presets[name] = preset


FLAT = register_case(FinCase(
    name="flat", label="flat body", default_ar=FLAT_DEFAULT_AR, presets=FIN_PRESETS,
    preset_type=FlatFinPreset,
    build_grid=lambda preset, ar, b, gap: fin_grid(preset, ar, b),
    records_case=False))

MODEL4 = register_case(FinCase(
    name="model4", label="Model-4 body", default_ar=MODEL4_AR, presets=MODEL4_PRESETS,
    preset_type=Model4Preset,
    # the Model-4 body has its own half-width (Table 2.1): the flat body's b does not apply
    build_grid=lambda preset, ar, b, gap: model4_grid(preset, ar, gap),
    body_length=BODY_LENGTH, takes_gap=True,
    history_keys=("xt_fin",),          # the fin's faces alone (Fig. 2.27); xt is body + fin
    summary_keys=("case", "gap", "mean_fx_fin", "mean_fx_body", "j_body_length",
                  "kx_body_length")))
