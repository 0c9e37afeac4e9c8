"""The vocabulary of the CSV importer: the signals a mapping names and the units each may be in.

``_SIGNALS``: signal -> (the format's column, its unit table, the unit the format wants, what it is).
A unit table maps a spelling to (unit as printed, multiplier, divisor) to the format's unit;
``_Column`` converts a column's values with them.  Used by ``_csvmapping`` (reading a mapping),
``_csvconvert`` (converting the columns) and ``_csvimport`` (naming the columns in messages).
"""

from __future__ import annotations

import dataclasses
import math
import re

_PI = math.pi

# --------------------------------------------------------------------------------------------------
# Units: spelling -> (unit as printed, multiplier, divisor) to the format's unit.  A sub-multiple is a
# divisor so that an exact decimal stays exact (3 ms / 1000 is the float nearest 0.003, as is the
# text "0.003"; 3 * 1e-3 is not).
# --------------------------------------------------------------------------------------------------

_Unit = tuple[str, float, float]
_TIME: dict[str, _Unit] = {
    "s": ("s", 1.0, 1.0),
    "ms": ("ms", 1.0, 1e3),
    "us": ("us", 1.0, 1e6),
    "ns": ("ns", 1.0, 1e9),
    "min": ("min", 60.0, 1.0),
}
_ANGLE: dict[str, _Unit] = {
    "rad": ("rad", 1.0, 1.0),
    "mrad": ("mrad", 1.0, 1e3),
    "deg": ("deg", _PI / 180, 1.0),
    "rev": ("rev", 2 * _PI, 1.0),
    "counts": ("counts", math.nan, 1.0),  # needs counts_per_rev; written as gimbal_angle_counts
}
_SPEED: dict[str, _Unit] = {  # flywheel speed -> rpm
    "rpm": ("rpm", 1.0, 1.0),
    "krpm": ("krpm", 1e3, 1.0),
    "hz": ("Hz (rev/s)", 60.0, 1.0),
    "rad/s": ("rad/s", 60.0, 2 * _PI),
}
_FREQUENCY: dict[str, _Unit] = {"hz": ("Hz", 1.0, 1.0), "khz": ("kHz", 1e3, 1.0), "mhz": ("MHz", 1e6, 1.0)}
_VOLTAGE: dict[str, _Unit] = {"v": ("V", 1.0, 1.0), "mv": ("mV", 1.0, 1e3), "kv": ("kV", 1e3, 1.0)}
_PHASE: dict[str, _Unit] = {"rad": ("rad", 1.0, 1.0), "deg": ("deg", _PI / 180, 1.0)}
_RATE: dict[str, _Unit] = {  # gimbal rates -> rad/s
    "rad/s": ("rad/s", 1.0, 1.0),
    "mrad/s": ("mrad/s", 1.0, 1e3),
    "deg/s": ("deg/s", _PI / 180, 1.0),
    "rpm": ("rpm", 2 * _PI, 60.0),
}
_ALIASES = {
    "sec": "s",
    "second": "s",
    "seconds": "s",
    "msec": "ms",
    "µs": "us",
    "μs": "us",
    "usec": "us",
    "degree": "deg",
    "degrees": "deg",
    "°": "deg",
    "radian": "rad",
    "radians": "rad",
    "turn": "rev",
    "turns": "rev",
    "count": "counts",
    "cnt": "counts",
    "ticks": "counts",
    "rps": "hz",
    "rev/s": "hz",
    "1/s": "hz",
    "rad/sec": "rad/s",
    "dps": "deg/s",
    "°/s": "deg/s",
    "deg/sec": "deg/s",
    "vpp": "v",
    "volt": "v",
    "volts": "v",
}

# signal -> (the format's column, its unit table, the unit the format wants, what it is)
_SIGNALS: dict[str, tuple[str, dict[str, _Unit], str, str]] = {
    "time": ("time_s", _TIME, "s", "time"),
    "angle": ("gimbal_angle_rad", _ANGLE, "rad", "gimbal (encoder) angle"),
    "speed": ("flywheel_speed_rpm", _SPEED, "rpm", "flywheel speed"),
    "frequency": ("drive_frequency_Hz", _FREQUENCY, "Hz", "USM drive frequency"),
    "voltage": ("drive_voltage_V", _VOLTAGE, "V", "USM drive voltage amplitude"),
    "phase": ("drive_phase_rad", _PHASE, "rad", "USM drive phase difference"),
    "gimbal_rate": ("gimbal_rate_rad_s", _RATE, "rad/s", "logged gimbal rate"),
    "reference_rate": ("reference_rate_rad_s", _RATE, "rad/s", "speed-loop reference rate"),
}
_INPUTS = ("speed", "frequency", "voltage", "phase")  # a column or a constant
_EXAMPLE = {
    "time": "'Time [ms]:ms'",
    "angle": "Encoder:counts",
    "speed": "Tacho:rpm",
    "frequency": "F_drive:kHz",
    "voltage": "U_drive:V",
    "phase": "Phase:deg",
    "gimbal_rate": "Rate:deg/s",
    "reference_rate": "Ref:deg/s",
}
_CONST_EXAMPLE = {"speed": "4500rpm", "frequency": "45kHz", "voltage": "400V", "phase": "90deg"}


def _norm_unit(u: str) -> str:
    s = u.strip().lower().replace(" ", "").replace("_per_", "/").replace("_", "/")
    return _ALIASES.get(s, s)


def _unit(table: dict[str, _Unit], u: str) -> _Unit | None:
    return table.get(_norm_unit(u))


def _units_of(table: dict[str, _Unit]) -> str:
    return ", ".join(v[0] for v in table.values())


@dataclasses.dataclass(frozen=True)
class _Column:
    column: str
    unit: str  # as printed
    mul: float
    div: float

    def convert(self, x):
        if self.mul != 1.0:
            x = x * self.mul
        if self.div != 1.0:
            x = x / self.div
        return x

    def how(self) -> str:
        if self.mul == 1.0 and self.div == 1.0:
            return "as is"
        parts = []
        if self.mul != 1.0:
            parts.append({_PI / 180: "pi/180", 2 * _PI: "2 pi"}.get(self.mul, f"{self.mul:g}"))
        if self.div != 1.0:
            parts.append("/ " + {2 * _PI: "2 pi"}.get(self.div, f"{self.div:g}"))
        return "x " + " ".join(parts) if self.mul != 1.0 else parts[0].replace("/ ", "divided by ")


_CONST = re.compile(r"\s*([+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)\s*(.*?)\s*")
