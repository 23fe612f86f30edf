"""Initial velocity fields a block can start with (``blocks.velocity_field``): the registry
the case schema names its allowed values from. Kept apart from sphcli.state, which imports
the schema, so the schema can import this without an import cycle."""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # for the annotations only: importing the schema at run time is the cycle
    from sphcli.case.schema import Block


def _none(x: np.ndarray, b: Block) -> np.ndarray:
    return np.zeros_like(x)


def _taylor_green(x: np.ndarray, b: Block) -> np.ndarray:
    """u = -U cos(k x) sin(k y), v = U sin(k x) cos(k y), k = 2 pi / L (2D; in 3D the same
    in every x-y plane, w = 0)."""
    k = 2.0 * math.pi / b.wavelength
    v = np.zeros_like(x)
    v[0] = -b.amplitude * np.cos(k * x[0]) * np.sin(k * x[1])
    v[1] = b.amplitude * np.sin(k * x[0]) * np.cos(k * x[1])
    return v


def _standing_wave(x: np.ndarray, b: Block) -> np.ndarray:
    """The first-mode standing wave of linear theory in the block's tank (x from the block's
    lower corner, the floor at its lower y, the free surface at its upper y, depth h), at the
    phase where the surface is flat and rising at the wall x = lower: eta = (U / omega)
    cos(k x) sin(omega t), k = 2 pi / L (L = the wavelength, twice the tank's length),
    u = -U sin(k x) cosh(k z) / sinh(k h), v = U cos(k x) sinh(k z) / sinh(k h), z the height
    above the floor. U = a omega for a wave of amplitude a (omega^2 = g k tanh(k h))."""
    k = 2.0 * math.pi / b.wavelength
    kh = k * (b.upper[-1] - b.lower[-1])
    s = b.amplitude / math.sinh(kh)
    xs, z = x[0] - b.lower[0], x[-1] - b.lower[-1]
    v = np.zeros_like(x)
    v[0] = -s * np.sin(k * xs) * np.cosh(k * z)
    v[-1] = s * np.cos(k * xs) * np.sinh(k * z)
    return v


def _standing_wave_peak(b: Block) -> float:
    """|v| is largest at the free surface: U coth(k h) (u at the middle of the tank)."""
    kh = 2.0 * math.pi / b.wavelength * (b.upper[-1] - b.lower[-1])
    return abs(b.amplitude) / math.tanh(kh)


def _amplitude(b: Block) -> float:
    return abs(b.amplitude)


def _zero(b: Block) -> float:
    return 0.0


@dataclass(frozen=True)
class VelocityField:
    name: str
    doc: str
    func: Callable[[np.ndarray, Block], np.ndarray]
    peak: Callable[[Block], float] = _amplitude  # an upper bound of |v| over the block


VELOCITY_FIELDS = {
    f.name: f
    for f in (
        VelocityField("none", "no field (only `velocity`)", _none, _zero),
        VelocityField("taylor_green", "2D Taylor-Green vortex of amplitude U, wavelength L",
                      _taylor_green),
        VelocityField("standing_wave", "first-mode standing wave of linear theory, velocity "
                      "amplitude U at the surface, wavelength L = twice the tank's length",
                      _standing_wave, _standing_wave_peak),
    )
}
