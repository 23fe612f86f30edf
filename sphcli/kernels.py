"""Smoothing kernels W(r) = sigma_d / H^d f(q), q = r/H, registered by name (spec section 1).

Each kernel supplies three small numba functions of q in [0, 1):
  f(q)    the shape,
  df(q)   its derivative f'(q),
  dfq(q)  f'(q) / q, so that grad_i W_ij = sigma_d / H^(d+2) * dfq(q) * x_ij needs no
          division by r in the pair loop (finite at q = 0 for every kernel but spiky,
          whose cusp is guarded).
and the normalisation sigma_d for d = 1, 2, 3 (derived from the unity condition; the
tests integrate every kernel numerically).
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numba as nb

_jit = nb.njit(cache=True, inline="always", fastmath=False)


@dataclass(frozen=True)
class Kernel:
    name: str
    f: Callable
    df: Callable
    dfq: Callable
    sigma: dict  # dimension -> sigma_d
    source: str
    # Kernels whose gradient vanishes at r -> 0 allow particle pairing under pressure.
    pairing_prone: bool

    def norm(self, dim: int, H: float) -> float:
        """sigma_d / H^d, the factor in front of f(q)."""
        return self.sigma[dim] / H**dim


# ---- gaussian, truncated at q = 1 (sigma = H / 3) -------------------------------------------
@_jit
def gaussian_f(q):
    return math.exp(-9.0 * q * q) if q < 1.0 else 0.0


@_jit
def gaussian_df(q):
    return -18.0 * q * math.exp(-9.0 * q * q) if q < 1.0 else 0.0


@_jit
def gaussian_dfq(q):
    return -18.0 * math.exp(-9.0 * q * q) if q < 1.0 else 0.0


# ---- Lucy (1977) -----------------------------------------------------------------------------
@_jit
def lucy_f(q):
    if q >= 1.0:
        return 0.0
    u = 1.0 - q
    return (1.0 + 3.0 * q) * u * u * u


@_jit
def lucy_df(q):
    if q >= 1.0:
        return 0.0
    u = 1.0 - q
    return -12.0 * q * u * u


@_jit
def lucy_dfq(q):
    if q >= 1.0:
        return 0.0
    u = 1.0 - q
    return -12.0 * u * u


# ---- spiky (Desbrun & Gascuel 1996) -----------------------------------------------------------
@_jit
def spiky_f(q):
    if q >= 1.0:
        return 0.0
    u = 1.0 - q
    return u * u * u


@_jit
def spiky_df(q):
    if q >= 1.0:
        return 0.0
    u = 1.0 - q
    return -3.0 * u * u


@_jit
def spiky_dfq(q):
    # The gradient does not vanish at q -> 0 (that is the point of spiky); coincident
    # particles (x_ij = 0) get zero force instead of 0 * inf.
    if q >= 1.0 or q <= 0.0:
        return 0.0
    u = 1.0 - q
    return -3.0 * u * u / q


# ---- poly6 (Mueller, Charypar & Gross 2003) ---------------------------------------------------
@_jit
def poly6_f(q):
    if q >= 1.0:
        return 0.0
    u = 1.0 - q * q
    return u * u * u


@_jit
def poly6_df(q):
    if q >= 1.0:
        return 0.0
    u = 1.0 - q * q
    return -6.0 * q * u * u


@_jit
def poly6_dfq(q):
    if q >= 1.0:
        return 0.0
    u = 1.0 - q * q
    return -6.0 * u * u


# ---- cubic spline (Monaghan 1992), s = 2q ----------------------------------------------------
@_jit
def cubic_spline_f(q):
    s = 2.0 * q
    if s >= 2.0:
        return 0.0
    a = 2.0 - s
    w = 0.25 * a * a * a
    if s < 1.0:
        b = 1.0 - s
        w -= b * b * b
    return w


@_jit
def cubic_spline_df(q):
    s = 2.0 * q
    if s >= 2.0:
        return 0.0
    a = 2.0 - s
    d = -0.75 * a * a
    if s < 1.0:
        b = 1.0 - s
        d += 3.0 * b * b
    return 2.0 * d


@_jit
def cubic_spline_dfq(q):
    # f'(q)/q = 2 d/ds / q = 4 (d/ds) / s; for s < 1, d/ds = -3 s + 9/4 s^2.
    s = 2.0 * q
    if s >= 2.0:
        return 0.0
    if s < 1.0:
        return 4.0 * (-3.0 + 2.25 * s)
    a = 2.0 - s
    return 4.0 * (-0.75 * a * a) / s


# ---- Wendland C2 (Wendland 1995; Dehnen & Aly 2012), 2D/3D form -------------------------------
@_jit
def wendland_c2_f(q):
    if q >= 1.0:
        return 0.0
    u = 1.0 - q
    u2 = u * u
    return u2 * u2 * (1.0 + 4.0 * q)


@_jit
def wendland_c2_df(q):
    if q >= 1.0:
        return 0.0
    u = 1.0 - q
    return -20.0 * q * u * u * u


@_jit
def wendland_c2_dfq(q):
    if q >= 1.0:
        return 0.0
    u = 1.0 - q
    return -20.0 * u * u * u


# ---- Wendland C4 (Dehnen & Aly 2012) ----------------------------------------------------------
@_jit
def wendland_c4_f(q):
    if q >= 1.0:
        return 0.0
    u = 1.0 - q
    u2 = u * u
    return u2 * u2 * u2 * (1.0 + 6.0 * q + 35.0 / 3.0 * q * q)


@_jit
def wendland_c4_df(q):
    # d/dq [(1-q)^6 (1 + 6q + 35/3 q^2)] = -56/3 q (1 + 5q) (1-q)^5
    if q >= 1.0:
        return 0.0
    u = 1.0 - q
    u2 = u * u
    return -56.0 / 3.0 * q * (1.0 + 5.0 * q) * u2 * u2 * u


@_jit
def wendland_c4_dfq(q):
    if q >= 1.0:
        return 0.0
    u = 1.0 - q
    u2 = u * u
    return -56.0 / 3.0 * (1.0 + 5.0 * q) * u2 * u2 * u


_E9 = math.exp(9.0)
_PI = math.pi

KERNELS: dict[str, Kernel] = {
    k.name: k
    for k in (
        Kernel("gaussian", gaussian_f, gaussian_df, gaussian_dfq,
               {1: 3.0 / (math.sqrt(_PI) * math.erf(3.0)),
                2: 9.0 * _E9 / (_PI * (_E9 - 1.0)),
                3: 27.0 * _E9 / (_PI * (math.sqrt(_PI) * _E9 * math.erf(3.0) - 6.0))},
               "Gingold & Monaghan 1977", True),
        Kernel("lucy", lucy_f, lucy_df, lucy_dfq,
               {1: 5.0 / 4.0, 2: 5.0 / _PI, 3: 105.0 / (16.0 * _PI)}, "Lucy 1977", True),
        Kernel("spiky", spiky_f, spiky_df, spiky_dfq,
               {1: 2.0, 2: 10.0 / _PI, 3: 15.0 / _PI}, "Desbrun & Gascuel 1996", False),
        Kernel("poly6", poly6_f, poly6_df, poly6_dfq,
               {1: 35.0 / 32.0, 2: 4.0 / _PI, 3: 315.0 / (64.0 * _PI)},
               "Mueller, Charypar & Gross 2003", True),
        Kernel("cubic_spline", cubic_spline_f, cubic_spline_df, cubic_spline_dfq,
               {1: 4.0 / 3.0, 2: 40.0 / (7.0 * _PI), 3: 8.0 / _PI}, "Monaghan 1992", False),
        # In 1D the Wendland C2 shape is (1-q)^3 (1+3q), identical to Lucy's; this registry
        # serves 2D and 3D (the simulator's dimensions) and the 1D entry is Lucy's constant
        # for that 1D shape, so 1D use must go through the lucy kernel.
        Kernel("wendland_c2", wendland_c2_f, wendland_c2_df, wendland_c2_dfq,
               {2: 7.0 / _PI, 3: 21.0 / (2.0 * _PI)}, "Wendland 1995; Dehnen & Aly 2012",
               False),
        Kernel("wendland_c4", wendland_c4_f, wendland_c4_df, wendland_c4_dfq,
               {1: 27.0 / 16.0, 2: 9.0 / _PI, 3: 495.0 / (32.0 * _PI)},
               "Dehnen & Aly 2012", False),
    )
}


def get_kernel(name: str) -> Kernel:
    try:
        return KERNELS[name]
    except KeyError:
        raise KeyError(f"unknown kernel {name!r} (allowed: {', '.join(sorted(KERNELS))})") from None
