"""The servo driver registry: each ``--servos NAME:ARGS`` kind registered once, with its spec
syntax, a line of help, the units it takes, its extra and the module that implements it.

The model is :mod:`protocols.links.transport`'s ``SCHEMES``, and python-can's interface registry
behind it (a name -> the module and class, imported only when used): ``board serve``,
``servo-test`` and ``calibrate`` take their ``--servos`` help, their validation and the driver
they open from here, never from a branch on the name.  This module is strings only -- no
numpy, no driver module imported -- because the CLI builds its ``--help`` from it at start-up.

A driver module offers the registry two names: ``DRIVER`` (its :class:`ServoDriver`
subclass, built as ``DRIVER(calibration, **options)``) and ``spec_options(args)`` (the text
after ``NAME:`` -> those keyword arguments, :class:`SpecError` for a mistake).  Adding a
driver is that module and one :func:`register_driver` line below (docs/design.md).
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field

from sim.core.errors import InputError


@dataclass(frozen=True)
class ServoKind:
    """One servo controller family.  ``module`` is imported only to parse a spec or open the
    driver, so listing the kinds costs nothing."""

    name: str
    syntax: str                 # what --servos takes, e.g. "maestro:PORT[,PORT2][@BAUD]"
    help: str                   # one line: the hardware behind it
    module: str                 # the driver module: DRIVER and spec_options(args)
    units: str = "us"           # "us" or "position": the calibration it needs
    extra: str | None = None    # pip install 'squidctl[EXTRA]' for its library
    needs_args: bool = True     # False: a bare NAME is a whole spec (sim)

    def load(self):
        """The driver module (imported on first use)."""
        return importlib.import_module(self.module)


@dataclass(frozen=True)
class DriverSpec:
    """A checked ``--servos`` spec: the driver's name and the keyword arguments its class
    takes beside the calibration."""

    kind: str
    options: dict = field(default_factory=dict)

    @property
    def driver(self) -> ServoKind:
        return DRIVERS[self.kind]

    @property
    def units(self) -> str:
        """What the driver's outputs are: "us" pulse widths or "position" ticks."""
        return self.driver.units


class SpecError(ValueError):
    """What a driver's ``spec_options`` says is wrong with its arguments (the registry adds
    which ``--servos`` text it was)."""


DRIVERS: dict[str, ServoKind] = {}


def register_driver(kind: ServoKind) -> ServoKind:
    """Add a servo driver; ``--servos`` help lists them in registration order.  One name, one
    registration: a second one is a programming error, not a silent override."""
    if kind.name in DRIVERS:
        raise ValueError(f"servo driver {kind.name!r} is registered twice")
    DRIVERS[kind.name] = kind
    return kind


for _kind in (
    ServoKind("sim", "sim[:LOG]", "no hardware: keeps the targets, LOG gets a JSON line an update",
              f"{__package__}.sim", needs_args=False),
    ServoKind("maestro", "maestro:PORT[,PORT2][@BAUD]",
              "two Pololu Mini Maestro 24s, daisy-chained on one port or one a port; 115200 baud",
              f"{__package__}.maestro", extra="maestro"),
    ServoKind("pca9685", "pca9685:BUS:ADDR[,ADDR…]",
              "PCA9685 PWM boards on /dev/i2c-BUS; 0x40,0x41,0x42 by default",
              f"{__package__}.pca9685", extra="pca9685"),
    ServoKind("dynamixel", "dynamixel:PORT[@BAUD]",
              "Dynamixel X servos, Protocol 2.0, IDs 1-38; 1 Mbps",
              f"{__package__}.dynamixel", units="position", extra="dynamixel"),
):
    register_driver(_kind)


def spec_syntax() -> str:
    """Every registered spec, one line: ``sim[:LOG] | maestro:PORT… | …``."""
    return " | ".join(k.syntax for k in DRIVERS.values())


def spec_help() -> str:
    """The ``--servos`` option's help: each registered driver's syntax, hardware and extra."""
    parts = [f"{k.syntax} ({k.help}" + (f"; extra {k.extra}" if k.extra else "") + ")"
             for k in DRIVERS.values()]
    return "Servo driver: " + " | ".join(parts) + "."


def parse_spec(text: str) -> DriverSpec:
    """``--servos`` text -> a checked :class:`DriverSpec` (one clear line on a mistake)."""
    name, _, rest = text.partition(":")
    kind = DRIVERS.get(name)
    if kind is None:
        raise InputError(f"--servos {text!r}: unknown driver {name!r} (use {spec_syntax()})")
    if not rest and kind.needs_args:
        raise InputError(f"--servos {text!r}: {name} needs a port or bus ({spec_syntax()})")
    try:
        options = kind.load().spec_options(rest)
    except SpecError as exc:
        raise InputError(f"--servos {text!r}: {exc}") from None
    return DriverSpec(name, options)


def make_driver(spec: DriverSpec, calibration, **overrides):
    """The (unopened) driver for a spec; ``overrides``: keyword arguments beside the spec's
    (a test's fake I²C bus, ``i2c=``)."""
    return spec.driver.load().DRIVER(calibration, **{**spec.options, **overrides})


# --- shared argument syntax ----------------------------------------------------------------------
def ports_and_baud(args: str, default_baud: int) -> tuple[list[str], int]:
    """``PORT[,PORT2…][@BAUD]`` (serial controllers) -> the ports (how many is the driver's
    check) and the baud rate."""
    ports, _, baud = args.partition("@")
    if baud and not baud.isdigit():
        raise SpecError("the baud rate after @ is a number")
    return [p for p in ports.split(",") if p], int(baud) if baud else default_baud
