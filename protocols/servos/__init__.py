"""Servo drivers and calibration for ``squidctl board serve`` (docs/hardware.md).

``--servos`` specs (:func:`parse_spec`, :func:`make_driver`):

* ``sim`` or ``sim:FILE`` -- no hardware; logs targets (:mod:`.sim`);
* ``maestro:/dev/ttyACM0`` (two Mini Maestro 24 daisy-chained, devices 12 and 13) or
  ``maestro:/dev/ttyACM0,/dev/ttyACM1`` (one per port), ``@BAUD`` optional (115200) (:mod:`.maestro`);
* ``pca9685:BUS:0x40,0x41,0x42`` -- PCA9685 boards on /dev/i2c-BUS (:mod:`.pca9685`);
* ``dynamixel:/dev/ttyUSB0@1000000`` -- Dynamixel Protocol 2.0 (:mod:`.dynamixel`).

Each hardware driver imports its library only when opened, so ``squidctl --help`` and the
``sim`` driver need none of the extras.
"""

from __future__ import annotations

from dataclasses import dataclass

from sim.errors import InputError

from .calibration import Calibration

KINDS = ("sim", "maestro", "pca9685", "dynamixel")
SPEC_HELP = ("sim[:LOG] | maestro:PORT[,PORT2][@BAUD] | pca9685:BUS:ADDR[,ADDR…] | "
             "dynamixel:PORT[@BAUD]")


@dataclass(frozen=True)
class DriverSpec:
    kind: str
    ports: tuple[str, ...] = ()
    baud: int | None = None
    bus: int | None = None
    addresses: tuple[int, ...] = ()
    log: str | None = None

    @property
    def units(self) -> str:
        return "position" if self.kind == "dynamixel" else "us"


def parse_spec(text: str) -> DriverSpec:
    """``--servos`` text -> a checked :class:`DriverSpec` (one clear line on a mistake)."""
    kind, _, rest = text.partition(":")
    if kind not in KINDS:
        raise InputError(f"--servos {text!r}: unknown driver {kind!r} (use {SPEC_HELP})")
    if kind == "sim":
        return DriverSpec("sim", log=rest or None)
    if not rest:
        raise InputError(f"--servos {text!r}: {kind} needs a port or bus ({SPEC_HELP})")
    if kind == "pca9685":
        bus, _, addrs = rest.partition(":")
        if not bus.isdigit():
            raise InputError(f"--servos {text!r}: the I²C bus is a number (/dev/i2c-N)")
        try:
            addresses = tuple(int(a, 0) for a in (addrs or "0x40,0x41,0x42").split(","))
        except ValueError:
            raise InputError(f"--servos {text!r}: addresses like 0x40,0x41,0x42") from None
        if any(not 0x40 <= a <= 0x7F for a in addresses) or len(set(addresses)) != len(addresses):
            raise InputError(f"--servos {text!r}: PCA9685 addresses are distinct, 0x40..0x7f")
        return DriverSpec("pca9685", bus=int(bus), addresses=addresses)
    ports, _, baud = rest.partition("@")
    default_baud = 1_000_000 if kind == "dynamixel" else 115200
    if baud and not baud.isdigit():
        raise InputError(f"--servos {text!r}: the baud rate after @ is a number")
    port_list = tuple(p for p in ports.split(",") if p)
    if kind == "dynamixel" and len(port_list) != 1:
        raise InputError(f"--servos {text!r}: one Dynamixel bus (dynamixel:PORT@BAUD)")
    if not port_list:
        raise InputError(f"--servos {text!r}: no port")
    return DriverSpec(kind, ports=port_list, baud=int(baud) if baud else default_baud)


def load_calibration(spec: DriverSpec, path=None) -> Calibration:
    if path is None:
        return Calibration.default(spec.units)
    return Calibration.load(path, units=spec.units)


def make_driver(spec: DriverSpec, calibration: Calibration, i2c=None):
    """The (unopened) driver for a spec."""
    if spec.kind == "sim":
        from .sim import SimDriver

        return SimDriver(calibration, spec.log)
    if spec.kind == "maestro":
        from .maestro import MaestroDriver

        return MaestroDriver(calibration, list(spec.ports), spec.baud)
    if spec.kind == "pca9685":
        from .pca9685 import PCA9685Driver

        return PCA9685Driver(calibration, spec.bus, spec.addresses, i2c=i2c)
    from .dynamixel import DynamixelDriver

    return DynamixelDriver(calibration, spec.ports[0], spec.baud)
