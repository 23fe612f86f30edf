"""Initial pressure fields of a fluid block (`[[blocks]] pressure`), registered by name.

  none         the lattice as placed, density rho0, p = 0 (under gravity the column falls,
               compresses by about rho0 |g| H / (rho0 c0^2) and oscillates about its rest
               state: a start-up transient that a run must damp);
  hydrostatic  the fluid at rest under gravity from the start (Fourtakas et al. 2019,
               DualSPHysics' initial state): p = rho0 |g| d at the depth d below the block's
               top face along gravity, the density from the inverse equation of state,
               rho = rho(p), and the lattice compressed along gravity so that every particle's
               volume m / rho is the space it fills;
  an expression in x, y(, z) (sphcli.expressions, docs/expressions.md): p as given at
               each particle, the density from the inverse equation of state, the lattice
               as placed (pressure_field; not in the registry: any text that is not a name).

Why the positions move too: sphcli's particles all have one mass m (rho0 dx^d, calibrated
to the lattice). A denser density on the undisturbed lattice would give each particle a
volume m / rho smaller than its spacing, and the pressure gradient of the symmetric form,
sum_j m (p_i / rho_i^2 + p_j / rho_j^2) grad W_ij, then reads a field that is not the
hydrostatic one: an excess of about 3 p / (rho0 c0^2) in the gradient, +1.5 % of rho0 g H
at the floor of a tank with c0 = 10 sqrt(g H) (measured: +2.7 %, docs/physics.md). So each
site moves towards the block's bottom face along gravity: the material between a site at
depth d0 (on the lattice) and the bottom, at depth D, fills

    D - d = int_{d0}^{D} rho0 / rho(p(s)) ds,   p(s) = rho0 |g| s,

with p taken at the undisturbed depth (the weight of the column above it, which
compression does not change): the column keeps its mass and its floor pressure
rho0 |g| D, and its top sinks by about |g| D^2 / (2 c0^2) (half a percent of D at
c0 = 10 sqrt(g D)).

The block is its own column: the top face of the box its lattice fills (a whole number of
spacings dx from its lower corner, which may differ from `upper`: `sphcli check` reports
it) is the free surface; a block resting on another fluid block does not load it.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

# Quadrature of the compression integral: the trapezoidal rule on this many intervals over
# the block's depth (the integrand rho0 / rho(p) is smooth and within 1 % of 1: relative
# error ~1e-10).
_INTERVALS = 4096


@dataclass(frozen=True)
class Hydrostatics:
    """What a hydrostatic initial state needs from the model (sphcli.model.Model.hydrostatics)."""

    gravity: np.ndarray  # (dim,), m/s^2
    rho0: float
    density_of: Callable[[np.ndarray], np.ndarray]  # p (Pa, gauge) -> rho, the inverse EOS


@dataclass(frozen=True)
class PressureField:
    name: str
    doc: str
    # (sites (dim, n), lower, upper, Hydrostatics) -> (sites (dim, n), density (n,)), with
    # [lower, upper] the box the block's lattice fills; None: the lattice as placed at rho0
    func: Callable | None


def hydrostatic(x: np.ndarray, lower, upper, hs: Hydrostatics) -> tuple[np.ndarray, np.ndarray]:
    """Sites x (dim, n) of one block, whose lattice fills the box [lower, upper] (a whole
    number of spacings: sphcli.state.block_lattice), moved to the compressed column at
    rest, and their densities rho(rho0 |g| d0), d0 each site's depth below the box's top
    face on the undisturbed lattice (see the module's doc)."""
    g = np.asarray(hs.gravity, dtype=np.float64)
    gnorm = float(np.linalg.norm(g))
    if gnorm == 0.0 or x.shape[1] == 0:
        return x, np.full(x.shape[1], hs.rho0)
    e = g / gnorm  # downwards
    lo, hi = np.asarray(lower, dtype=np.float64), np.asarray(upper, dtype=np.float64)
    # the block's top and bottom along gravity: the corners' extremes of e . x
    top = float(np.minimum(lo * e, hi * e).sum())
    bottom = float(np.maximum(lo * e, hi * e).sum())
    depth = np.clip(x.T @ e - top, 0.0, bottom - top)  # jittered sites stay in the column
    rho = np.asarray(hs.density_of(hs.rho0 * gnorm * depth), dtype=np.float64)
    # cumulative int_0^s rho0 / rho ds on a fine table; the compressed distance of a site
    # from the bottom is F(D) - F(d0)
    s = np.linspace(0.0, bottom - top, _INTERVALS + 1)
    f = hs.rho0 / np.asarray(hs.density_of(hs.rho0 * gnorm * s), dtype=np.float64)
    F = np.concatenate([[0.0], np.cumsum(0.5 * (f[1:] + f[:-1]) * np.diff(s))])
    below = F[-1] - np.interp(depth, s, F)  # compressed distance to the bottom
    shift = (bottom - top - depth) - below  # >= 0: towards the bottom, along e
    return np.ascontiguousarray(x + shift[None, :] * e[:, None]), rho


def _expression_field(text: str, key: str) -> PressureField:
    """p given by an expression in x, y(, z) (sphcli.expressions), the density from the
    inverse equation of state, the lattice as placed. Unlike hydrostatic, the sites do not
    move: a general field has no column to compress along, and its particles' volumes
    m / rho then differ from the space they fill by p / (rho0 c0^2) (under 1 % at the Mach
    numbers sphcli runs), the error the hydrostatic start's compression removes."""
    from sphcli.expressions import field_at, finite_at

    def func(x, lower, upper, hs):
        p = field_at(text, x)
        rho = np.asarray(hs.density_of(p), dtype=np.float64)
        finite_at(p, x, key)
        return x, finite_at(np.where(rho > 0.0, rho, np.nan), x, f"{key} (its density)")

    return PressureField(text, "an expression in x, y(, z)", func)


def pressure_field(value: str, key: str) -> PressureField:
    """The named field (PRESSURE_FIELDS), or an expression's (the loader checked it; key
    names it in errors)."""
    return PRESSURE_FIELDS[value] if value in PRESSURE_FIELDS else _expression_field(value, key)


PRESSURE_FIELDS = {
    p.name: p
    for p in (
        PressureField("none", "the lattice as placed, density rho0, p = 0", None),
        PressureField("hydrostatic", "at rest under gravity: p = rho0 |g| depth below the "
                      "block's top face, rho from the inverse equation of state, the lattice "
                      "compressed along gravity so that m / rho is each particle's volume",
                      hydrostatic),
    )
}
