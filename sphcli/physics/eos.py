"""Equations of state (spec section 4), registered by name.

Each model is a numba function ``p = f(rho, params)`` with params an
sphcli.physics.layout.EOSParams (rho0, stiffness, gamma, clamp, background): stiffness is
B = rho0 c0^2 / gamma for Tait and k = c0^2 for the linear pseudo-pressure; clamp 1 zeroes
negative pressure (tensile instability at free surfaces); background is added last (a
uniform pressure changes nothing in the symmetric gradient's continuum limit but keeps the
pressure positive, which suppresses the tensile instability in confined flows; Adami et
al. 2012).
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numba as nb

from sphcli.physics.layout import EOSParams

_inline = nb.njit(cache=True, inline="always", fastmath=True)


@_inline
def tait(rho, params):
    """Tait: p = B ((rho / rho0)^gamma - 1)."""
    p = params.stiffness * ((rho / params.rho0) ** params.gamma - 1.0)
    if params.clamp != 0.0 and p < 0.0:
        p = 0.0
    return p + params.background


@_inline
def tait7(rho, params):
    """Tait with gamma = 7 by repeated squaring (pow is slow in the hot path)."""
    x = rho / params.rho0
    x2 = x * x
    x3 = x2 * x
    p = params.stiffness * (x3 * x3 * x - 1.0)
    if params.clamp != 0.0 and p < 0.0:
        p = 0.0
    return p + params.background


@_inline
def linear(rho, params):
    """Linear pseudo-pressure (the article's): p = k (rho - rho0)."""
    p = params.stiffness * (rho - params.rho0)
    if params.clamp != 0.0 and p < 0.0:
        p = 0.0
    return p + params.background


@_inline
def tait_inv(p, params):
    """The density of pressure p under tait (for wall pressures set from the fluid)."""
    x = 1.0 + (p - params.background) / params.stiffness
    return params.rho0 * (x if x > 0.0 else 0.0) ** (1.0 / params.gamma)


@_inline
def tait7_inv(p, params):
    return tait_inv(p, params)


@_inline
def linear_inv(p, params):
    return params.rho0 + (p - params.background) / params.stiffness


# The odd part (rho(p_b + dp) - rho(p_b - dp)) / 2 of each inverse, p_b the background: the
# pair's hydrostatic density difference of density diffusion (sphcli.physics.diffusion),
# evaluated for every pair, so without pow. Tait: rho0 ((1 + x)^a - (1 - x)^a) / 2 with
# x = dp / B, a = 1 / gamma, is rho0 (a x + a (a - 1) (a - 2) x^3 / 6 + c5 x^5 + ...); the
# series stops at x^3, which leaves a relative error of about x^4 / 7: below 2e-9 for the
# x <= gamma |g| H / c0^2 ~ 0.01 of a column at c0 = 10 sqrt(g H) (1e-6 at x = 0.05).
@_inline
def tait_inv_odd(dp, params):
    x = dp / params.stiffness
    a = 1.0 / params.gamma
    return params.rho0 * x * (a + a * (a - 1.0) * (a - 2.0) / 6.0 * x * x)


@_inline
def tait7_inv_odd(dp, params):
    return tait_inv_odd(dp, params)


@_inline
def linear_inv_odd(dp, params):
    return dp / params.stiffness  # exact: the inverse is linear


@dataclass(frozen=True)
class EOSModel:
    name: str
    doc: str
    func: Callable
    # stiffness(rho0, c0, gamma) -> the params.stiffness this model expects
    stiffness: Callable[[float, float, float], float]


EOS_MODELS = {
    m.name: m
    for m in (
        EOSModel("tait", "p = B ((rho/rho0)^gamma - 1), B = rho0 c0^2 / gamma", tait,
                 lambda rho0, c0, gamma: rho0 * c0 * c0 / gamma),
        EOSModel("linear", "p = c0^2 (rho - rho0), the article's pseudo-pressure", linear,
                 lambda rho0, c0, gamma: c0 * c0),
    )
}


def eos_function(name: str, gamma: float):
    """The numba function for a model (Tait with gamma = 7 gets the fast power)."""
    model = EOS_MODELS[name]
    if model.func is tait and gamma == 7.0:
        return tait7
    return model.func


def eos_inverse(func_name: str):
    """The inverse (p -> rho) of the numba function named func_name (eos_function's
    __name__): the `<name>_inv` beside it, as the compiled passes bind it."""
    return globals()[f"{func_name}_inv"]


def eos_params(name: str, rho0: float, c0: float, gamma: float, clamp: bool,
               background: float = 0.0) -> EOSParams:
    k = EOS_MODELS[name].stiffness(rho0, c0, gamma)
    return EOSParams(float(rho0), float(k), float(gamma), 1.0 if clamp else 0.0,
                     float(background))
