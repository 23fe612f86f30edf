"""Per-frame global quantities (spec section 9): energies, momentum, extremes."""
from __future__ import annotations

import math

import numba as nb
import numpy as np

# Particles per piece of the sums: the pieces are fixed by n alone, summed one after
# another, so that the sums are bit-identical whatever the threads and threading layer (a
# prange reduction adds up each thread's share, which depends on both).
_CHUNK = 2048


@nb.njit(cache=True, parallel=True)
def _sums(pos, vel, rho, kind, gravity, rho0):
    dim = pos.shape[0]
    n = pos.shape[1]
    pieces = (n + _CHUNK - 1) // _CHUNK
    part = np.zeros((pieces, 9))
    for c in nb.prange(pieces):
        ke = 0.0
        pe = 0.0
        px = 0.0
        py = 0.0
        pz = 0.0
        v2max = 0.0
        drho = 0.0
        comp = -1.0
        bad = 0
        for i in range(c * _CHUNK, min(n, (c + 1) * _CHUNK)):
            if kind[i] != 0:
                continue
            v2 = 0.0
            gx = 0.0
            for k in range(dim):
                v2 += vel[k, i] * vel[k, i]
                gx += gravity[k] * pos[k, i]
            ke += 0.5 * v2
            pe -= gx
            px += vel[0, i]
            py += vel[1, i]
            pz += vel[dim - 1, i] if dim == 3 else 0.0
            v2max = max(v2max, v2)
            drho = max(drho, abs(rho[i] / rho0 - 1.0))
            comp = max(comp, rho[i] / rho0 - 1.0)
            bad += 0 if (math.isfinite(v2) and math.isfinite(rho[i])) else 1
        part[c, 0] = ke
        part[c, 1] = pe
        part[c, 2] = px
        part[c, 3] = py
        part[c, 4] = pz
        part[c, 5] = v2max
        part[c, 6] = drho
        part[c, 7] = comp
        part[c, 8] = bad
    ke = 0.0
    pe = 0.0
    px = 0.0
    py = 0.0
    pz = 0.0
    v2max = 0.0
    drho = 0.0
    comp = -1.0
    nonfinite = 0.0
    for c in range(pieces):  # in order: the same sums on any number of threads
        ke += part[c, 0]
        pe += part[c, 1]
        px += part[c, 2]
        py += part[c, 3]
        pz += part[c, 4]
        v2max = max(v2max, part[c, 5])
        drho = max(drho, part[c, 6])
        comp = max(comp, part[c, 7])
        nonfinite += part[c, 8]
    if nonfinite:  # max() drops NaN: counted apart, so that a NaN state shows as NaN
        v2max = math.nan
        drho = math.nan
        comp = math.nan
    return ke, pe, px, py, pz, v2max, drho, comp


def diagnostics_columns(dim: int) -> list[str]:
    """The columns of a run's diagnostics.csv, in order (momentum_z in 3D only)."""
    return (["time", "step", "dt", "kinetic_energy", "potential_energy", "momentum_x",
             "momentum_y"] + (["momentum_z"] if dim == 3 else [])
            + ["max_speed", "max_density_error", "max_compression", "penetrations", "wall_time"])


def frame_diagnostics(pos, vel, rho, kind, mass: float, gravity: np.ndarray,
                      rho0: float) -> dict:
    """Kinetic and potential energy (relative to the origin), total momentum, max speed,
    max |rho/rho0 - 1| and the max compression max(rho/rho0 - 1). The density error is
    dominated by the summation deficit at free surfaces (rho < rho0 there, from t = 0); the
    compression is what weak compressibility bounds (about 1 % at Mach 0.1).
    Over the fluid particles only (boundary particles move as prescribed). Masses are
    equal, so sums are scaled once. A non-finite velocity or density makes the extremes
    NaN (a max() reduction alone would drop it and show a blown-up state as at rest)."""
    ke, pe, px, py, pz, v2max, drho, comp = _sums(pos, vel, rho, kind, gravity, rho0)
    dim = pos.shape[0]
    out = {"kinetic_energy": mass * ke, "potential_energy": mass * pe,
           "momentum_x": mass * px, "momentum_y": mass * py}
    if dim == 3:
        out["momentum_z"] = mass * pz
    out["max_speed"] = math.sqrt(v2max)
    out["max_density_error"] = drho
    out["max_compression"] = comp
    return out
