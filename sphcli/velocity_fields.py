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


@dataclass(frozen=True)
class VelocityField:
    name: str
    doc: str
    func: Callable[[np.ndarray, Block], np.ndarray]


VELOCITY_FIELDS = {
    f.name: f
    for f in (
        VelocityField("none", "no field (only `velocity`)", _none),
        VelocityField("taylor_green", "2D Taylor-Green vortex of amplitude U, wavelength L",
                      _taylor_green),
    )
}
