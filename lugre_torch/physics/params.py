"""Physical parameter sets of the stage and its LuGre friction (SI units).

These dataclasses are both the physics layer's parameter objects and the
schemas of the Hydra ``plant`` config group (whose options are the files ``configs/plant/*.yaml``).
Defaults are the paper's Table 1.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, is_dataclass
from typing import List

from ..errors import ConfigError, require
from .layout import N_RIPPLE


def _finite(path: str, obj) -> None:
    """Every float field of a (nested) dataclass must be finite."""
    for f in fields(obj):
        val = getattr(obj, f.name)
        if is_dataclass(val):
            _finite(f"{path}.{f.name}", val)
        elif isinstance(val, float) and not math.isfinite(val):
            raise ConfigError(f"{path}.{f.name}: must be a finite number (got {val!r})")


@dataclass
class LuGre:
    """LuGre friction (eqs 2-6), Table 1 values.

    g(v) = Fc + (Fs - Fc) exp(-(|v|/vs)^delta); dz/dt = v - sigma0 |v| z / g(v);
    F = sigma0 z + sigma1 dz/dt + sigma2 v. The paper writes eq 6 with
    delta = 1; Canudas de Wit et al. (1995) use delta = 2.
    """

    Fs: float = 21.49  # N, stick (break-away) force
    Fc: float = 13.02  # N, Coulomb force
    vs: float = 5.01e-3  # m/s, Stribeck velocity
    sigma0: float = 2.61e6  # N/m, bristle stiffness
    sigma1: float = 1.28e4  # N s/m, bristle damping
    sigma2: float = 0.0  # N s/m, viscous term inside F (the stage's B is separate)
    stribeck_exponent: float = 1.0  # delta in g(v)

    def validate(self, path: str = "friction") -> "LuGre":
        _finite(path, self)
        require(self.Fc > 0, f"{path}.Fc", "> 0", self.Fc)
        require(self.Fs >= self.Fc, f"{path}.Fs", f">= Fc = {self.Fc}", self.Fs)
        require(self.vs > 0, f"{path}.vs", "> 0", self.vs)
        require(self.sigma0 > 0, f"{path}.sigma0", "> 0", self.sigma0)
        require(self.sigma1 >= 0, f"{path}.sigma1", ">= 0", self.sigma1)
        require(self.sigma2 >= 0, f"{path}.sigma2", ">= 0", self.sigma2)
        require(self.stribeck_exponent > 0, f"{path}.stribeck_exponent", "> 0", self.stribeck_exponent)
        return self


MAX_RIPPLE_HARMONICS = N_RIPPLE  # the plant vector's ripple fields (physics.layout)


@dataclass
class Effects:
    """What a real linear-motor stage has and the analytic LuGre prior lacks; all neutral by default.

    With the levels L(x, v, t) = (1 + coulomb_variation sin(2 pi x / coulomb_wavelength))
    (1 + drift_rate t), and for v < 0 the factors negative_coulomb, negative_static:
        g(v) = Fc_L + (Fs_L - Fc_L) exp(-(|v|/vs)^delta),  Fc_L = Fc L (x negative_coulomb),
        Fs_L = Fs L (x negative_static),
        J dv/dt = u - B v - F_LuGre - sum_k A_k sin(2 pi k x / pitch + phi_k).
    Each is switched off by its neutral value (0 amplitude, variation, drift; factor 1). Typical sizes
    (docs/design.md): cogging and commutation ripple a few % of an ironcore motor's rated force at
    the magnet pitch (20-30 mm) and its harmonics; Coulomb friction varying ~10 % along a guide
    (preload, lubrication, straightness); direction asymmetry of 5-15 %; friction drifting with
    temperature over minutes (here compressed into a run so that one record sees it).
    """

    ripple_amplitude: List[float] = field(default_factory=list)  # N, A_k of harmonics k = 1, 2, ..
    ripple_phase: List[float] = field(default_factory=list)  # rad, phi_k (missing ones are 0)
    pitch: float = 0.024  # m, the magnet pitch (one electrical period)
    coulomb_variation: float = 0.0  # relative amplitude of the levels' variation along the guide
    coulomb_wavelength: float = 0.1  # m
    negative_coulomb: float = 1.0  # factor on Fc for v < 0
    negative_static: float = 1.0  # factor on Fs for v < 0
    drift_rate: float = 0.0  # 1/s, relative change of the levels per second

    def validate(self, path: str = "effects", friction: "LuGre | None" = None) -> "Effects":
        amps, phases = list(self.ripple_amplitude), list(self.ripple_phase)
        require(len(amps) <= MAX_RIPPLE_HARMONICS, f"{path}.ripple_amplitude",
                f"at most {MAX_RIPPLE_HARMONICS} harmonics", amps)
        require(len(phases) <= len(amps), f"{path}.ripple_phase", f"at most one phase per amplitude ({len(amps)})",
                phases)
        for a in amps:
            require(isinstance(a, (int, float)) and math.isfinite(a) and a >= 0, f"{path}.ripple_amplitude",
                    "finite numbers >= 0 (N)", amps)
        for ph in phases:
            require(isinstance(ph, (int, float)) and math.isfinite(ph), f"{path}.ripple_phase", "finite numbers (rad)",
                    phases)
        _finite(path, self)
        require(self.pitch > 0, f"{path}.pitch", "> 0 (m)", self.pitch)
        require(0 <= self.coulomb_variation < 1, f"{path}.coulomb_variation", "in [0, 1)", self.coulomb_variation)
        require(self.coulomb_wavelength > 0, f"{path}.coulomb_wavelength", "> 0 (m)", self.coulomb_wavelength)
        require(self.negative_coulomb > 0, f"{path}.negative_coulomb", "> 0", self.negative_coulomb)
        require(self.negative_static > 0, f"{path}.negative_static", "> 0", self.negative_static)
        require(abs(self.drift_rate) <= 0.1, f"{path}.drift_rate", "in [-0.1, 0.1] 1/s", self.drift_rate)
        if friction is not None:
            fs, fc = friction.Fs * self.negative_static, friction.Fc * self.negative_coulomb
            require(fs >= fc, f"{path}.negative_static",
                    f">= {fc / friction.Fs:.6g} (the static level {fs:.6g} N for v < 0 must not fall below its "
                    f"Coulomb level {fc:.6g} N)", self.negative_static)
        return self

    @property
    def levels_neutral(self) -> bool:
        """True when Fs and Fc are the friction's own everywhere (no variation, drift or asymmetry)."""
        return (self.coulomb_variation == 0 and self.drift_rate == 0 and self.negative_coulomb == 1
                and self.negative_static == 1)


@dataclass
class Stage:
    """The linear-motor stage of eq 1: J dv/dt = u - B v - F_LuGre (- the ripple of ``effects``)."""

    J: float = 5.37  # kg, moving mass
    B: float = 111.65  # kg/s, viscous damping of the plant
    friction: LuGre = field(default_factory=LuGre)
    effects: Effects = field(default_factory=Effects)

    def validate(self, path: str = "stage") -> "Stage":
        _finite(path, self)
        require(self.J > 0, f"{path}.J", "> 0", self.J)
        require(self.B > 0, f"{path}.B", "> 0", self.B)
        self.friction.validate(f"{path}.friction")
        self.effects.validate(f"{path}.effects", self.friction)
        return self


@dataclass
class StribeckSwitch:
    """The paper's modification of g(v) (section 2.3).

    mode "always": g(v) always has its Stribeck term (plain LuGre).
    mode "paper": the Stribeck term is on while the stage breaks away; once
    |v| has exceeded the exit velocity vs * ln(1/exit_fraction)^(1/delta)
    (where the Stribeck term has decayed to exit_fraction of Fs - Fc) it is
    switched off, so velocity reversals see g = Fc. It is re-armed after the
    stage has stood still (|v| < standstill_velocity) for rearm_time seconds,
    so a new motion start shows Stribeck friction again. The switch is
    evaluated once per sample and held over it.
    """

    mode: str = "paper"
    exit_fraction: float = 0.01
    standstill_velocity: float = 1e-4  # m/s
    rearm_time: float = 0.5  # s

    def validate(self, path: str = "stribeck") -> "StribeckSwitch":
        _finite(path, self)
        require(self.mode in ("paper", "always"), f"{path}.mode", "one of 'paper', 'always'", self.mode)
        require(0 < self.exit_fraction < 1, f"{path}.exit_fraction", "in (0, 1)", self.exit_fraction)
        require(self.standstill_velocity > 0, f"{path}.standstill_velocity", "> 0", self.standstill_velocity)
        require(self.rearm_time > 0, f"{path}.rearm_time", "> 0", self.rearm_time)
        return self

    def exit_velocity(self, lugre: LuGre) -> float:
        """|v| above which the stage has left the Stribeck region (m/s)."""
        return lugre.vs * math.log(1.0 / self.exit_fraction) ** (1.0 / lugre.stribeck_exponent)


def drifted_table1() -> Stage:
    """The default 'true' plant: Table 1 after a documented drift.

    Friction changes with humidity and temperature (the paper, section 3.3):
    Fc +25 %, Fs +30 %, vs -20 %, sigma0 -40 %, sigma1 +30 %; the mass and
    damping are off by J +1 %, B +3 %. The values are written out as decimals
    (``DRIFT`` times Table 1, rounded to the last digit the product has), so the
    plant is the same number whether it is built here or read from a config.
    """
    return Stage(J=5.4237, B=114.9995,
                 friction=LuGre(Fs=27.937, Fc=16.275, vs=0.004008, sigma0=1.566e6, sigma1=1.664e4, sigma2=0.0,
                                stribeck_exponent=1.0))


# the drift of ``drifted_table1`` as factors on Table 1
DRIFT = {"J": 1.01, "B": 1.03, "Fs": 1.30, "Fc": 1.25, "vs": 0.80, "sigma0": 0.60, "sigma1": 1.30}
