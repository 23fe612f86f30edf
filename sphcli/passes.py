"""The compiled SPH passes of one model combination, bound to a search mode, with the
per-particle work arrays they fill (pressure and factors, accelerations, corrections).

Each method is one pass over the neighbour lists (see sphcli/physics/terms/ for what
they compute); the solver decides when each runs.
"""
from __future__ import annotations

import numpy as np

from sphcli import compile as compiler
from sphcli.model import Model
from sphcli.neighbours import Neighbours
from sphcli.particles import ParticleState
from sphcli.physics import layout
from sphcli.physics.capillary import SURFACE_TENSION_MODELS

# The passes a solver may call, by the name they carry in the generated module
# (<name>_<search mode>; eos_pass has no mode).
PAIR_PASSES = ("density", "forces", "radial", "walls", "shift", "transport", "divergence",
               "curvature")


class Passes:
    def __init__(self, model: Model, n: int, *, walls: bool):
        self.model = model
        self.mod = compiler.load(model.combination)
        mode = model.search
        for name in PAIR_PASSES:
            setattr(self, f"_{name}", getattr(self.mod, f"{name}_{mode}"))
        self.params = model.params
        self.walls = walls
        dim = model.dim
        self.acc = np.zeros((dim, n))
        self.dvel = np.zeros((dim, n))  # radial averaging's velocity change, shift's grad C
        self.near = np.zeros((2, n))
        self.aux = np.zeros((layout.N_AUX, n))
        # The background push of the transport velocity (not state: recomputed each step).
        self.accb = np.zeros((dim, n)) if model.transport else None
        # Surface tension: the colour gradient n = sum_j V_j grad W_ij (its own array: dvel
        # serves radial averaging and shifting within the step).
        self.normal = None
        if model.surface_tension > 0.0:
            self.normal = np.zeros((dim, n))
            self.kap = np.zeros(n)  # csf's curvature sums
            self.shep = np.zeros(n)
            self.fst = np.zeros((dim, n))  # its acceleration, before the net is removed
            self._capillary = {"csf": self._csf}[model.surface_tension_model]
        # Walls of boundary particles: the velocities the viscous terms see (ghost
        # velocities of no slip or free slip at the walls).
        if walls:
            self.vv = np.zeros((dim, n))
            self.vsum = np.zeros((dim, n))
            self.psum = np.zeros(n)
            self.wsum = np.zeros(n)
            # Free slip: each wall particle's unit normal into the fluid (zero: no slip),
            # set by the solver after every sort (sphcli.bodies.place_normals).
            self.normals = np.zeros((dim, n))

    def used(self) -> list[str]:
        """The names of the generated functions this combination calls (what a run
        compiles)."""
        m = self.model
        mode = m.search
        used = [f"density_{mode}", "eos_pass", f"forces_{mode}"]
        if m.surface_tension > 0.0:
            used.append("remove_net")
        for on, name in ((self.walls, "walls"), (m.transport, "transport"),
                         (m.radial_gain > 0.0, "radial"),
                         (m.shifting > 0.0 or m.surface_tension > 0.0, "shift"),
                         (m.combination.continuity, "divergence"),
                         (m.surface_tension > 0.0, SURFACE_TENSION_MODELS[
                             m.surface_tension_model].pass_name)):
            if on:
                used.append(f"{name}_{mode}")
        return used

    # -- the passes -------------------------------------------------------------------------
    def density_eos(self, s: ParticleState, nb: Neighbours) -> None:
        """Density (or, with continuity, only the lists and near sums), then pressure."""
        while True:
            longest = self._density(s.pos, nb.cell_start, nb.dims, nb.per, nb.box, nb.groups,
                                    self.params, s.rho, self.near, nb.nl, nb.cnt)
            if nb.fits(longest):
                break
        self.mod.eos_pass(s.rho, self.near, self.model.eos_params, self.params, self.aux)

    def accelerations(self, s: ParticleState, nb: Neighbours) -> None:
        """acc: the wall state first (if any), then the pair forces and the body force,
        then surface tension (if on), then the transport velocity's correction and
        background push."""
        m = self.model
        vel = s.vel
        if self.walls:
            self._walls(s.pos, s.vel, s.kind, self.aux, s.rho, m.gravity, m.eos_params,
                        nb.cell_start, nb.dims, nb.per, nb.box, nb.groups, self.params, nb.nl,
                        nb.cnt, self.vsum, self.psum, self.wsum, self.normals, self.vv)
            vel = self.vv
        self._forces(s.pos, vel, self.aux, nb.cell_start, nb.dims, nb.per, nb.box, nb.groups,
                     self.params, m.gravity, nb.nl, nb.cnt, self.acc)
        if self.normal is not None:
            self._shift(s.pos, self.aux, nb.cell_start, nb.dims, nb.per, nb.box, nb.groups,
                        self.params, nb.nl, nb.cnt, self.normal)
            self._capillary(s, nb)
        if m.transport:
            self._transport(s.pos, s.vel, s.dvt, self.aux, nb.cell_start, nb.dims, nb.per,
                            nb.box, nb.groups, self.params, nb.nl, nb.cnt, self.acc,
                            self.accb)

    def _csf(self, s: ParticleState, nb: Neighbours) -> None:
        """Surface tension, csf: the curvature of the reliable normals, sigma kappa n / rho
        per particle, less its net force, into acc.

        The per-particle force is not pairwise equal and opposite: its sum, zero for a
        closed surface in the continuum, is not zero in the sums (the oscillating drop of
        tests/test_surface_tension.py drifted by 8 % of its radius in 0.5 s). The net force
        is taken off the particles that carry the force, in proportion to |n|, so that the
        total momentum is conserved (the other pair terms conserve it)."""
        m = self.model
        fst = self.fst
        self._curvature(s.pos, self.normal, s.kind, self.aux, nb.cell_start, nb.dims, nb.per,
                        nb.box, nb.groups, self.params, nb.nl, nb.cnt, m.surface_tension_eps,
                        self.kap, self.shep, m.surface_tension_coeff, fst)
        self.mod.remove_net(fst, self.normal, self.acc)

    def divergence(self, s: ParticleState, nb: Neighbours) -> np.ndarray:
        """d rho/dt at the current positions and velocities, with density diffusion if the
        combination has it (into an aux row)."""
        drho = self.aux[layout.AUX_DRHO]
        m = self.model
        self._divergence(s.pos, s.vel, s.rho, s.kind, m.gravity, m.eos_params, nb.cell_start,
                         nb.dims, nb.per, nb.box, nb.groups, self.params, nb.nl, nb.cnt, drho)
        return drho

    def radial(self, s: ParticleState, nb: Neighbours) -> np.ndarray:
        """Radial averaging's velocity changes (into dvel)."""
        self._radial(s.pos, s.vel, nb.cell_start, nb.dims, nb.per, nb.box, nb.groups,
                     self.params, nb.nl, nb.cnt, self.dvel)
        return self.dvel

    def concentration_gradient(self, s: ParticleState, nb: Neighbours) -> np.ndarray:
        """grad C for particle shifting (into dvel)."""
        self._shift(s.pos, self.aux, nb.cell_start, nb.dims, nb.per, nb.box, nb.groups,
                    self.params, nb.nl, nb.cnt, self.dvel)
        return self.dvel
