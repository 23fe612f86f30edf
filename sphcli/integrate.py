"""Time integration and the time-step limits (spec section 6).

Boundary particles (kind != 0) keep their prescribed velocity: kicks and velocity
corrections skip them, drifts move them.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numba as nb

from sphcli.physics.capillary import capillary_dt

_par = nb.njit(cache=True, parallel=True, fastmath=True)


@_par
def kick(vel, acc, kind, dt):
    """v <- v + dt a for the fluid."""
    dim = vel.shape[0]
    for i in nb.prange(vel.shape[1]):
        if kind[i] == 0:
            for k in range(dim):
                vel[k, i] += dt * acc[k, i]


@_par
def kick_density(rho, drho, dt, floor):
    """rho <- max(rho + dt d rho/dt, floor) (continuity density, every particle). With
    negative pressure clamped the floor is rho0: below it the pressure is 0 whatever the
    density, so the liquid cannot be in tension, and a fragment that stretches (a film
    falling along a wall, spray) would otherwise integrate its density down to 0 and below
    with nothing to stop it; -inf otherwise (tension is allowed)."""
    for i in nb.prange(rho.size):
        r = rho[i] + dt * drho[i]
        rho[i] = r if r > floor else floor


@_par
def drift(pos, vel, dt):
    """x <- x + dt v for every particle."""
    dim = pos.shape[0]
    for i in nb.prange(pos.shape[1]):
        for k in range(dim):
            pos[k, i] += dt * vel[k, i]


@_par
def transport_kick(dvt, accb, kind, dt):
    """dvt <- dt a_b for the fluid (the transport velocity is v + dvt), 0 elsewhere."""
    dim = dvt.shape[0]
    for i in nb.prange(dvt.shape[1]):
        f = dt if kind[i] == 0 else 0.0
        for k in range(dim):
            dvt[k, i] = f * accb[k, i]


@_par
def correct(vel, dvel, kind, factor):
    """v <- (v + dv) factor for the fluid: radial averaging (dv) and dissipation (factor)."""
    dim = vel.shape[0]
    for i in nb.prange(vel.shape[1]):
        if kind[i] == 0:
            for k in range(dim):
                vel[k, i] = (vel[k, i] + dvel[k, i]) * factor


@_par
def shift(pos, vel, grad, kind, coeff):
    """x <- x - coeff |v| grad C for the fluid (Skillen et al. 2013: D = A h |v| dt, with
    coeff = A h dt)."""
    dim = pos.shape[0]
    for i in nb.prange(pos.shape[1]):
        if kind[i] == 0:
            v2 = 0.0
            for k in range(dim):
                v2 += vel[k, i] * vel[k, i]
            f = coeff * math.sqrt(v2)
            for k in range(dim):
                pos[k, i] -= f * grad[k, i]


def symplectic_euler(s, dt: float) -> None:
    """Kick-drift (symplectic Euler): v_{n+1} = v_n + dt a_n, x_{n+1} = x_n + dt v_{n+1}."""
    s.kick(dt)
    s.velocity_corrections(dt)
    s.advance_density(dt)
    s.drift(dt, dt)
    s.shift(dt)
    s.constrain(dt)


def velocity_verlet(s, dt: float) -> None:
    """Kick-drift-kick leapfrog (velocity Verlet): half kick, drift, new accelerations at
    the new positions (with the half-step velocities), half kick."""
    s.kick(0.5 * dt)
    s.advance_density(dt)  # with the half-step velocities, like the positions
    s.drift(dt, 0.5 * dt)
    s.shift(dt)
    s.constrain(dt)
    s.compute()
    s.kick(0.5 * dt)
    s.velocity_corrections(dt)


@dataclass(frozen=True)
class Integrator:
    name: str
    doc: str
    step: Callable  # (solver, dt) -> None
    # Whether a step leaves the accelerations of the new state computed.
    leaves_forces: bool


INTEGRATORS = {
    i.name: i
    for i in (
        Integrator("symplectic_euler", "kick-drift symplectic Euler", symplectic_euler, False),
        Integrator("velocity_verlet", "kick-drift-kick leapfrog", velocity_verlet, True),
    )
}


def dt_limits(h: float, c0: float, vmax: float, amax: float, nu: float,
              cfl: float, force: float, viscous: float, *, sigma: float = 0.0,
              rho0: float = 0.0) -> dict[str, float]:
    """The three stability limits (Monaghan 1992; Morris et al. 1997), h = H / 2, and with
    surface tension (sigma > 0) a fourth, "capillary": sqrt(rho0 h^3 / (2 pi sigma))
    (Brackbill et al. 1992)."""
    lim = {"cfl": cfl * h / (c0 + vmax)}
    lim["force"] = force * math.sqrt(h / amax) if amax > 0.0 else math.inf
    lim["viscous"] = viscous * h * h / nu if nu > 0.0 else math.inf
    if sigma > 0.0:
        lim["capillary"] = capillary_dt(rho0, h, sigma)
    return lim
