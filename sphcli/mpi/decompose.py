"""Slabs by particle count along one axis: where the cuts go, who owns a position, how
unbalanced the ranks are, and how deep the halo of ghost particles must be.

Pure functions of numpy arrays (no MPI): sphcli.mpi.solver calls them with what the ranks
exchanged, sphcli.mpi.run for the report and the refusals, the tests directly.
"""
from __future__ import annotations

import numpy as np

# Rebalance when the most loaded rank holds more than (1 + REBALANCE_IMBALANCE) times the
# mean count. 10 %: a rank 10 % over the mean makes every other rank wait 10 % of a step
# at the next collective, while a rebalance costs one gather of the cut-axis coordinates
# and a migration of up to a slab of particles (about as much as a few steps' exchanges).
REBALANCE_IMBALANCE = 0.10
# Ghost depth beyond the chained pair passes of a step, in support radii H: room for the
# neighbour lists' search radius rounding (a list holds pairs within H) and safety.
HALO_MARGIN = 0.5


def cut_axis(pos: np.ndarray, kind: np.ndarray, periodic) -> int | None:
    """The longest axis of the fluid's extent among the non-periodic axes (a slab cut
    across a periodic axis would need wrapped halos); None if every axis is periodic."""
    fluid = pos[:, kind == 0] if (kind == 0).any() else pos
    extent = fluid.max(axis=1) - fluid.min(axis=1)
    free = [a for a in range(pos.shape[0]) if not periodic[a]]
    if not free:
        return None
    return max(free, key=lambda a: (extent[a], -a))


def quantile_cuts(x: np.ndarray, ranks: int) -> np.ndarray:
    """ranks - 1 cut coordinates splitting x into ranks runs of (nearly) equal count: each
    cut halfway between the last coordinate of one run and the first of the next."""
    xs = np.sort(x)
    n = xs.size
    cuts = np.empty(ranks - 1)
    for k in range(1, ranks):
        i = min(max(round(k * n / ranks), 1), n - 1)
        cuts[k - 1] = 0.5 * (xs[i - 1] + xs[i])
    return cuts


def owner(x: np.ndarray, cuts: np.ndarray) -> np.ndarray:
    """The rank owning each coordinate: rank r holds cuts[r-1] <= x < cuts[r]."""
    return np.searchsorted(cuts, x, side="right")


def slab(rank: int, cuts: np.ndarray) -> tuple[float, float]:
    """(lower, upper) of rank's slab along the cut axis (infinite at the ends)."""
    lo = -np.inf if rank == 0 else float(cuts[rank - 1])
    hi = np.inf if rank == cuts.size else float(cuts[rank])
    return lo, hi


def ghost_mask(x: np.ndarray, rank: int, cuts: np.ndarray, width: float) -> np.ndarray:
    """Which coordinates lie within width of rank's slab (outside it: those are owned by
    others and sent to rank as ghosts)."""
    lo, hi = slab(rank, cuts)
    return (x >= lo - width) & (x < hi + width)


def imbalance(counts) -> float:
    """max / mean - 1 of the ranks' particle counts (0: balanced)."""
    c = np.asarray(counts, dtype=np.float64)
    mean = c.mean()
    return float(c.max() / mean - 1.0) if mean > 0 else 0.0


def pass_chain(model, walls: bool) -> tuple[str, ...]:
    """The pair passes of one step that read what an earlier pass of the same step wrote
    on a neighbour, in order. An owned particle's result is exact when every particle
    within len(chain) support radii of it is on its rank: the halo depth."""
    chain = ["density"]
    if walls:
        chain.append("walls")  # the wall state from the fluid's pressures
    chain.append("forces")
    if model.surface_tension > 0.0:
        chain += ["normals", "curvature"]
    if model.transport:
        chain.append("transport")
    if model.radial_gain > 0.0:
        chain.append("radial")  # after the kick: the neighbours' new velocities
    if model.combination.continuity:
        chain.append("divergence")  # likewise
    if model.shifting > 0.0:
        chain.append("shift")  # the neighbours' drifted positions
    return tuple(chain)


def halo_width(model, walls: bool) -> float:
    """The ghost depth (m): the chained passes' reach plus HALO_MARGIN, in support radii
    (walls: whether the case has boundary particles)."""
    return (len(pass_chain(model, walls)) + HALO_MARGIN) * model.H
