"""Time integration and the time-step limits (spec section 6)."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb


@nb.njit(cache=True, parallel=True, fastmath=True)
def kick_drift(pos, vel, acc, dt):
    """Symplectic Euler: v <- v + dt a, then x <- x + dt v (with the new v)."""
    dim = pos.shape[0]
    for i in nb.prange(pos.shape[1]):
        for k in range(dim):
            v = vel[k, i] + dt * acc[k, i]
            vel[k, i] = v
            pos[k, i] += dt * v


@nb.njit(cache=True, parallel=True, fastmath=True)
def max_speeds(vel, acc):
    """(max |v|, max |a|) over particles."""
    dim = vel.shape[0]
    v2 = 0.0
    a2 = 0.0
    for i in nb.prange(vel.shape[1]):
        sv = 0.0
        sa = 0.0
        for k in range(dim):
            sv += vel[k, i] * vel[k, i]
            sa += acc[k, i] * acc[k, i]
        v2 = max(v2, sv)
        a2 = max(a2, sa)
    return math.sqrt(v2), math.sqrt(a2)


@dataclass(frozen=True)
class Integrator:
    name: str
    doc: str
    step: object  # numba function (pos, vel, acc, dt)


INTEGRATORS = {
    i.name: i
    for i in (Integrator("symplectic_euler", "kick-drift symplectic Euler", kick_drift),)
}


def dt_limits(h: float, c0: float, vmax: float, amax: float, nu: float,
              cfl: float, force: float, viscous: float) -> dict[str, float]:
    """The three stability limits (Monaghan 1992; Morris et al. 1997), h = H / 2."""
    lim = {"cfl": cfl * h / (c0 + vmax)}
    lim["force"] = force * math.sqrt(h / amax) if amax > 0.0 else math.inf
    lim["viscous"] = viscous * h * h / nu if nu > 0.0 else math.inf
    return lim
