"""The blow-up guard's compiled pass (sphcli.guards holds the bounds and the messages).

A module of its own: numba's cache of a cache=True function tracks its own file only, so a
jitted module imports no other jitted sphcli module (tests/test_compile.py), and the guard
needs the time-step limits of sphcli.integrate.

No fastmath here: it must see NaN and inf.
"""
from __future__ import annotations

import math

import numba as nb


@nb.njit(cache=True, parallel=True)
def scan(pos, vel, rho, acc, kind, v2max, rho_hi):
    """One pass over the state: (max |v|^2 of all particles, max |a|^2 of the fluid, the
    count of particles out of bounds). Out of bounds: a non-finite position, velocity or
    density; for the fluid also a non-finite acceleration, |v|^2 > v2max, rho > rho_hi or
    rho <= 0. The maxima are what the time-step limits need (it replaces
    the former max-speed pass of the step); they are meaningful only if the count is 0."""
    dim = pos.shape[0]
    bad = 0
    vm = 0.0
    am = 0.0
    for i in nb.prange(pos.shape[1]):
        b = 0
        v2 = 0.0
        a2 = 0.0
        x = 0.0
        for k in range(dim):
            v2 += vel[k, i] * vel[k, i]
            a2 += acc[k, i] * acc[k, i]
            x += pos[k, i] * 0.0  # nan for a non-finite coordinate (inf * 0 is nan)
        r = rho[i]
        # Written so that NaN fails: every comparison with NaN is false.
        if not (x == 0.0 and v2 < math.inf and abs(r) < math.inf):
            b = 1
        if kind[i] == 0:
            if not (a2 < math.inf and v2 <= v2max and 0.0 < r <= rho_hi):
                b = 1
            am = max(am, a2)
        vm = max(vm, v2)
        bad += b
    return vm, am, bad


def count_bad(pos, vel, rho, acc, kind, v2max, rho_hi) -> int:
    """The particles out of bounds (see scan)."""
    return scan(pos, vel, rho, acc, kind, v2max, rho_hi)[2]
