"""Servo drivers and calibration for ``squidctl board serve`` (docs/hardware.md).

``--servos NAME:ARGS`` specs come from the driver registry (:mod:`.registry`: :func:`parse_spec`,
:func:`make_driver`, the help text :func:`spec_help`), which names each driver's module:

* ``sim`` or ``sim:FILE`` -- no hardware; logs targets (:mod:`.sim`);
* ``maestro:/dev/ttyACM0`` (two Mini Maestro 24 daisy-chained, devices 12 and 13) or
  ``maestro:/dev/ttyACM0,/dev/ttyACM1`` (one per port), ``@BAUD`` optional (115200) (:mod:`.maestro`);
* ``pca9685:BUS:0x40,0x41,0x42`` -- PCA9685 boards on /dev/i2c-BUS (:mod:`.pca9685`);
* ``dynamixel:/dev/ttyUSB0@1000000`` -- Dynamixel Protocol 2.0 (:mod:`.dynamixel`).

This package imports only the registry (strings: the CLI's ``--help`` is built from it); a
driver module is imported when a spec names it, and each hardware driver imports its library
only when opened, so ``squidctl --help`` and the ``sim`` driver need none of the extras.
"""

from __future__ import annotations

from protocols.board.servos.registry import (
           DRIVERS,
           DriverSpec,
           ServoKind,
           SpecError,
           make_driver,
           parse_spec,
           register_driver,
           spec_help,
           spec_syntax,
)

__all__ = ["DRIVERS", "DriverSpec", "ServoKind", "SpecError", "make_driver", "parse_spec",
           "register_driver", "spec_help", "spec_syntax"]
