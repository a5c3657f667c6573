"""TE MS5837 pressure sensor (Blue Robotics Bar30 = MS5837-30BA, Bar02 = MS5837-02BA) on
Linux I²C through ``smbus2``: ``squidctl[sensors]``.

No maintained package does this on PyPI (Blue Robotics' ``ms5837-python`` is a script on
GitHub, not a package), so the datasheet's procedure is followed here:

* reset (0x1E), then the factory calibration PROM: seven 16-bit words at 0xA0 + 2·i; word 0's
  top four bits are a CRC-4 over the PROM (AN520), checked;
* per reading: convert D1 (pressure, 0x40 + 2·OSR index) and D2 (temperature, 0x50 + …),
  wait the conversion time (OSR 8192: 17 ms), read each as 24 bits at ADC 0x00;
* first-order compensation (datasheet "Pressure and temperature calculation"):
  dT = D2 − C5·2⁸, TEMP = 2000 + dT·C6/2²³,
  30BA: OFF = C2·2¹⁶ + C4·dT/2⁷, SENS = C1·2¹⁵ + C3·dT/2⁸, P = (D1·SENS/2²¹ − OFF)/2¹³ (0.1 mbar);
  02BA: OFF = C2·2¹⁷ + C4·dT/2⁶, SENS = C1·2¹⁶ + C3·dT/2⁷, P = (D1·SENS/2²¹ − OFF)/2¹⁵ (0.01 mbar);
  then the datasheet's second-order correction (below 20 °C; 30BA also above).
  Tested against both datasheets' worked examples (30BA: TEMP 1981 = 19.81 °C, P 39998 =
  3999.8 mbar; 02BA: TEMP 2000, P 110002 = 1100.02 mbar, first order).

Depth = (P − P_surface) / (ρ·g), ρ = 997 kg/m³ fresh water (1029 for sea water), P_surface
taken at start-up unless given.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from sim.core.errors import InputError

ADDRESS = 0x76
CMD_RESET = 0x1E
CMD_ADC_READ = 0x00
CMD_PROM = 0xA0
OSR = {256: 0, 512: 1, 1024: 2, 2048: 3, 4096: 4, 8192: 5}
CONVERSION_S = {256: 0.0006, 512: 0.0011, 1024: 0.0021, 2048: 0.0042, 4096: 0.0082, 8192: 0.0165}
G = 9.80665


def crc4(prom: list[int]) -> int:
    """AN520's CRC-4 over the seven PROM words (word 0's CRC bits taken as 0)."""
    n = list(prom[:7]) + [0]
    n[0] &= 0x0FFF
    rem = 0
    for cnt in range(16):
        rem ^= (n[cnt >> 1] & 0x00FF) if cnt % 2 else (n[cnt >> 1] >> 8)
        for _ in range(8):
            rem = ((rem << 1) ^ 0x3000) if rem & 0x8000 else rem << 1
            rem &= 0xFFFF
    return (rem >> 12) & 0x000F


@dataclass(frozen=True)
class Reading:
    pressure_mbar: float
    temperature_c: float


def compensate(prom: list[int], d1: int, d2: int, model: str = "30BA",
               second_order: bool = True) -> Reading:
    """The datasheet's calculation (integer arithmetic, as its reference tables)."""
    c = prom
    dt = d2 - c[5] * 256
    temp = 2000 + dt * c[6] // 2**23
    if model == "30BA":
        off = c[2] * 2**16 + (c[4] * dt) // 2**7
        sens = c[1] * 2**15 + (c[3] * dt) // 2**8
    elif model == "02BA":
        off = c[2] * 2**17 + (c[4] * dt) // 2**6
        sens = c[1] * 2**16 + (c[3] * dt) // 2**7
    else:
        raise InputError(f"MS5837 model must be 30BA (Bar30) or 02BA (Bar02), got {model!r}")
    ti = offi = sensi = 0
    if second_order:
        if model == "30BA":
            if temp < 2000:
                ti = 3 * dt * dt // 2**33
                offi = 3 * (temp - 2000) ** 2 // 2
                sensi = 5 * (temp - 2000) ** 2 // 2**3
                if temp < -1500:
                    offi += 7 * (temp + 1500) ** 2
                    sensi += 4 * (temp + 1500) ** 2
            else:
                ti = 2 * dt * dt // 2**37
                offi = (temp - 2000) ** 2 // 2**4
                sensi = 0
        elif temp < 2000:
            ti = 11 * dt * dt // 2**35
            offi = 31 * (temp - 2000) ** 2 // 2**3
            sensi = 63 * (temp - 2000) ** 2 // 2**5
    off2, sens2 = off - offi, sens - sensi
    if model == "30BA":
        p = (d1 * sens2 // 2**21 - off2) // 2**13
        pressure = p / 10.0
    else:
        p = (d1 * sens2 // 2**21 - off2) // 2**15
        pressure = p / 100.0
    return Reading(pressure, (temp - ti) / 100.0)


class MS5837:
    """One sensor on an ``smbus2.SMBus``-like ``bus`` (write_byte, read_word_data,
    read_i2c_block_data)."""

    def __init__(self, bus, model: str = "30BA", address: int = ADDRESS, osr: int = 8192,
                 fluid_density: float = 997.0, sleep=time.sleep):
        if osr not in OSR:
            raise InputError(f"MS5837 oversampling must be one of {sorted(OSR)}")
        self.bus, self.model, self.address, self.osr = bus, model, address, osr
        self.fluid_density = fluid_density
        self.sleep = sleep
        self.prom: list[int] | None = None
        self.surface_mbar: float | None = None

    def init(self) -> MS5837:
        self.bus.write_byte(self.address, CMD_RESET)
        self.sleep(0.01)
        prom = []
        for i in range(7):
            w = self.bus.read_word_data(self.address, CMD_PROM + 2 * i)
            prom.append(((w & 0xFF) << 8) | (w >> 8))  # SMBus words are little-endian
        if crc4(prom) != prom[0] >> 12:
            raise InputError(f"MS5837 at 0x{self.address:02x}: PROM CRC mismatch (not an MS5837, "
                             "or a bad bus)")
        self.prom = prom
        return self

    def _adc(self, command: int) -> int:
        self.bus.write_byte(self.address, command)
        self.sleep(CONVERSION_S[self.osr] + 0.0005)
        d = self.bus.read_i2c_block_data(self.address, CMD_ADC_READ, 3)
        return d[0] << 16 | d[1] << 8 | d[2]

    def read(self) -> Reading:
        if self.prom is None:
            self.init()
        d1 = self._adc(0x40 + 2 * OSR[self.osr])
        d2 = self._adc(0x50 + 2 * OSR[self.osr])
        return compensate(self.prom, d1, d2, self.model)

    def depth_m(self, reading: Reading) -> float:
        if self.surface_mbar is None:
            self.surface_mbar = reading.pressure_mbar  # started at the surface
        return (reading.pressure_mbar - self.surface_mbar) * 100.0 / (self.fluid_density * G)
