"""The particle state: most of what a checkpoint saves to carry a run on (sphcli.checkpoint
also saves the work arrays a step reads before it recomputes them, and the bodies).

The arrays are kept in cell order (sorted by the neighbour grid every step, see
sphcli.neighbours); ``ids`` maps them back to particles. Everything else the solver holds
is rebuilt from these and the model: the neighbour machinery, the passes' work arrays.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sphcli.grid import permute, permute_columns


@dataclass(eq=False)
class ParticleState:
    pos: np.ndarray  # (dim, n)
    vel: np.ndarray  # (dim, n)
    rho: np.ndarray  # (n,): state with continuity density, else recomputed every step
    kind: np.ndarray  # (n,) int8: 0 fluid, else a boundary particle
    ids: np.ndarray  # (n,) int64: the particle of each slot
    # Transport velocity: v + dvt carries the particles; dvt is state (the next force
    # evaluation's correction term needs it). None without it.
    dvt: np.ndarray | None = None
    continuity: bool = False  # whether rho is state (carried through the sort)
    t: float = 0.0
    steps: int = 0
    dt: float = 0.0  # the last step's
    # Swap buffers of the sort (scratch, not state).
    _swap: dict = field(default_factory=dict, repr=False)

    @classmethod
    def initial(cls, pos, vel, kind, rho0: float, *, transport: bool,
                continuity: bool, rho: np.ndarray | None = None) -> ParticleState:
        """Particles at the densities rho (default: rest density rho0), ids 0..n-1 in the
        given order."""
        n = pos.shape[1]
        pos = np.ascontiguousarray(pos, dtype=np.float64)
        s = cls(pos=pos, vel=np.ascontiguousarray(vel, dtype=np.float64),
                rho=(np.full(n, rho0) if rho is None
                     else np.array(rho, dtype=np.float64, copy=True)),
                kind=(np.zeros(n, dtype=np.int8) if kind is None
                      else np.ascontiguousarray(kind, dtype=np.int8)),
                ids=np.arange(n, dtype=np.int64),
                dvt=np.zeros_like(pos) if transport else None, continuity=continuity)
        s._swap = {name: np.empty_like(getattr(s, name))
                   for name in ("pos", "vel", "kind", "ids", "rho")}
        if transport:
            s._swap["dvt"] = np.empty_like(pos)
        return s

    @property
    def n(self) -> int:
        return self.pos.shape[1]

    def _sorted_vectors(self) -> tuple[str, ...]:
        return ("pos", "vel", "dvt") if self.dvt is not None else ("pos", "vel")

    def _sorted_scalars(self) -> tuple[str, ...]:
        # Summation density is recomputed after every sort, continuity density is state.
        return ("kind", "ids", "rho") if self.continuity else ("kind", "ids")

    def reorder(self, order: np.ndarray) -> None:
        """Put every state array in `order` (a permutation of the slots), through the swap
        buffers: no allocation per step."""
        for names, apply in ((self._sorted_vectors(), permute_columns),
                             (self._sorted_scalars(), permute)):
            for name in names:
                a, out = getattr(self, name), self._swap[name]
                apply(a, order, out)
                setattr(self, name, out)
                self._swap[name] = a

    def by_id(self, a: np.ndarray) -> np.ndarray:
        """A copy of a per-slot array (last axis) in particle-id order."""
        out = np.empty_like(a)
        out[..., self.ids] = a
        return out
