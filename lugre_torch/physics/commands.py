"""Reference commands: velocity v_ref(t) with its acceleration a_ref and position x_ref.

Families of the paper:
- motion start (eq 42): v = a (1 - exp(-m t)), a in 25-40 mm/s, m in 2-9 1/s;
- velocity reversal: v = A sin(2 pi f t), A in 30-40 mm/s, f in 0.5-5 Hz;
- evaluation: 40 sin(pi t), 40 sin(0.4 pi t), 70 sin(2 pi t) mm/s (Tables 2-5).
Every command may be delayed by ``start_time`` (zero before it).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np

from ..errors import ConfigError, require

MM = 1e-3  # m per mm
MAX_START_POSITION = 1.0  # m: the largest |x| a run may start from on the guide


def check_start_position(x: float, field: str) -> None:
    """ConfigError naming ``field`` unless x is a finite start position within +-MAX_START_POSITION (m)."""
    require(math.isfinite(x) and abs(x) <= MAX_START_POSITION, field,
            f"in [-{MAX_START_POSITION:g}, {MAX_START_POSITION:g}] m", x)

# name -> (amplitude mm/s, angular frequency rad/s) of the paper's evaluation sinusoids
EVALUATION_COMMANDS = {
    "sin_pi": (40.0, np.pi),  # Tables 2 and 3
    "sin_0.4pi": (40.0, 0.4 * np.pi),  # Table 4
    "sin_2pi": (70.0, 2.0 * np.pi),  # Table 5
}
COMMAND_KINDS = ("start", "sine", *EVALUATION_COMMANDS)


@dataclass
class Command:
    """One velocity command, all arrays of shape (N,), SI units."""

    t: np.ndarray
    v: np.ndarray
    a: np.ndarray
    x: np.ndarray
    label: str


def format_number(x: float, digits: int = 3) -> str:
    """``x`` to ``digits`` significant digits for a label, without trailing zeros or an exponent in the usual
    range: 36.2176 -> '36.2', 7.29068 -> '7.29', 40.0 -> '40', 0.4 -> '0.4', 125.6 -> '126'."""
    text = f"{float(x):.{digits}g}"
    if "e" in text:  # 3.62e+03: written out when it is a whole number of at most 6 digits
        value = float(text)
        if value == int(value) and abs(value) < 1e6:
            text = str(int(value))
    return text


def time_grid(duration: float, dt: float) -> np.ndarray:
    require(duration > 0, "duration", "> 0", duration)
    require(dt > 0, "dt", "> 0", dt)
    return np.arange(int(round(duration / dt))) * dt


def motion_start(t: np.ndarray, amplitude_mm_s: float, rate: float, start_time: float = 0.0) -> Command:
    """Eq 42: v = a (1 - exp(-m (t - t0))) for t >= t0."""
    require(amplitude_mm_s > 0, "amplitude_mm_s", "> 0", amplitude_mm_s)
    require(rate > 0, "rate", "> 0", rate)
    a = amplitude_mm_s * MM
    tau = np.maximum(t - start_time, 0.0)
    on = t >= start_time
    v = np.where(on, a * (1.0 - np.exp(-rate * tau)), 0.0)
    acc = np.where(on, a * rate * np.exp(-rate * tau), 0.0)
    x = np.where(on, a * (tau - (1.0 - np.exp(-rate * tau)) / rate), 0.0)
    return Command(t, v, acc, x, f"start a={format_number(amplitude_mm_s)} mm/s m={format_number(rate)} 1/s")


def sine(t: np.ndarray, amplitude_mm_s: float, omega: float, start_time: float = 0.0) -> Command:
    """v = A sin(omega (t - t0)) for t >= t0."""
    require(amplitude_mm_s > 0, "amplitude_mm_s", "> 0", amplitude_mm_s)
    require(omega > 0, "omega", "> 0", omega)
    A = amplitude_mm_s * MM
    tau = np.maximum(t - start_time, 0.0)
    on = t >= start_time
    v = np.where(on, A * np.sin(omega * tau), 0.0)
    acc = np.where(on, A * omega * np.cos(omega * tau), 0.0)
    x = np.where(on, A / omega * (1.0 - np.cos(omega * tau)), 0.0)
    k = format_number(omega / np.pi)
    return Command(t, v, acc, x, f"{format_number(amplitude_mm_s)} sin({'' if k == '1' else k + ' '}pi t) mm/s")


def make_command(name: str, t: np.ndarray, amplitude_mm_s: float | None = None, rate: float | None = None,
                 frequency_hz: float | None = None, start_time: float = 0.0) -> Command:
    """Build a command by name: 'start', 'sine' or an evaluation name in EVALUATION_COMMANDS."""
    if name in EVALUATION_COMMANDS:
        amp, omega = EVALUATION_COMMANDS[name]
        return sine(t, amp, omega, start_time)
    if name == "start":
        return motion_start(t, amplitude_mm_s or 40.0, rate or 4.0, start_time)
    if name == "sine":
        return sine(t, amplitude_mm_s or 40.0, 2 * np.pi * (frequency_hz or 1.0), start_time)
    raise ConfigError(f"command.name: must be one of {', '.join(COMMAND_KINDS)} (got {name!r})")


def command_frequency_hz(name: str, frequency_hz: float | None = None) -> float | None:
    """The frequency (Hz) of a sinusoidal command by name (None for 'start', which has no period)."""
    if name in EVALUATION_COMMANDS:
        return EVALUATION_COMMANDS[name][1] / (2 * np.pi)
    return (frequency_hz or 1.0) if name == "sine" else None


def check_sampling(frequency_hz: float | None, dt: float, field: str) -> None:
    """A sinusoid sampled at dt needs at least 10 samples per period (1 / (10 dt) Hz; Nyquist is 1 / (2 dt)).

    ``field`` names the setting to change: the frequency itself, or plant.dt for a named command.
    """
    if frequency_hz is None:
        return
    if field == "plant.dt":
        require(10 * frequency_hz * dt <= 1.0, field, f"<= {1 / (10 * frequency_hz):g} s: at least 10 samples per "
                f"period of the {frequency_hz:g} Hz command", dt)
    else:
        require(10 * frequency_hz * dt <= 1.0, field, f"<= {1 / (10 * dt):g} Hz: at least 10 samples per period at "
                f"plant.dt = {dt:g} s (the Nyquist limit is {1 / (2 * dt):g} Hz)", frequency_hz)


def stack(commands: list[Command]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(v, a, x) arrays of shape (batch, N) from commands on one time grid."""
    return (np.stack([c.v for c in commands]), np.stack([c.a for c in commands]),
            np.stack([c.x for c in commands]))
@dataclass
class CommandConfig:
    """A velocity command: an evaluation sinusoid by name, or 'start' (eq 42) / 'sine'."""

    name: str = "sin_pi"
    duration: float = 2.5  # s
    amplitude_mm_s: Optional[float] = None
    rate: Optional[float] = None  # 1/s, for 'start'
    frequency_hz: Optional[float] = None  # for 'sine'
    start_time: float = 0.0  # s
    start_position: float = 0.0  # m, where on the guide the stage stands at rest at t = 0

    def validate(self, path: str = "command") -> "CommandConfig":
        require(self.name in COMMAND_KINDS, f"{path}.name", f"one of {', '.join(COMMAND_KINDS)}", self.name)
        require(self.duration > 0 and self.duration < 1e4, f"{path}.duration", "in (0, 1e4) s", self.duration)
        for key in ("amplitude_mm_s", "rate", "frequency_hz"):
            val = getattr(self, key)
            if val is not None:
                require(val > 0 and val < 1e6, f"{path}.{key}", "> 0 and finite", val)
        require(0 <= self.start_time < self.duration, f"{path}.start_time", f"in [0, duration = {self.duration})",
                self.start_time)
        check_start_position(self.start_position, f"{path}.start_position")
        return self

    def check_samples(self, dt: float, path: str = "command") -> "CommandConfig":
        """ConfigError unless the command lasts at least one sample time ``dt`` (``plant.dt``)."""
        require(self.duration >= dt, f"{path}.duration", f">= one sample, plant.dt = {dt:g} s", self.duration)
        return self
