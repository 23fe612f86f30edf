"""What a run will need, computed before anything is allocated: particles, memory, output.

`sphcli check`, `sphcli run` (before it writes anything) and the sweep's plan use these:

  count_particles   the blocks' lattice counts (the sites block_lattice fills) and the
                    bodies' boundary layers, from the case's numbers alone when the count is
                    too large to build, exact (by building the particles) otherwise;
  memory_estimate   peak resident memory of `sphcli run`: the process baseline plus, per
                    particle, the arrays the run allocates (named below, from the code) and
                    the grid's cells;
  output_estimate   frames x bytes per frame of each format;
  check_resources   refuses (ResourceError, exit 2) a run above the machine's available
                    memory, or whose output exceeds the free disk unless forced.
"""
from __future__ import annotations

import math
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

from sphcli.geometry import site_count
from sphcli.neighbours import list_capacity
from sphcli.physics import layout

MIB = 2**20

# The process before any particle: the interpreter with numpy, numba, llvmlite, h5py and
# sphcli imported and the compiled passes loaded from numba's cache. Measured as the
# intercept of peak RSS against particles (ru_maxrss of `sphcli run`, time.max_steps=3,
# numba 0.68, Linux x86-64): 164-168 MiB in 2D, 167-173 MiB in 3D.
BASE_BYTES = 170 * MIB
# A small run's peak is set by the start itself (imports, loading the cache): 178-192 MiB.
FLOOR_BYTES = 190 * MIB
# Compiling the passes (a model combination's first run, numba's cache cold) adds LLVM's
# memory to the peak: measured 242 MiB against 185 MiB warm for the small 2D dam break.
COMPILE_BYTES = 60 * MIB

# Frames written by a run above which check and run warn (the output size is named).
FRAMES_WARN = 10_000


class ResourceError(ValueError):
    """The run would not fit this machine (memory) or its disk (output)."""


@dataclass(frozen=True)
class ParticleCount:
    n: int  # exact, or the upper bound when too many to build
    exact: bool
    low: int  # a lower bound (== n when exact)


def _layer_box_count(spec, lower, dx: float) -> int:
    """Lattice sites in the box that sphcli.bodies.boundary_layer_sites searches (an upper
    bound of a body's boundary particles and of the fluid it removes)."""
    from sphcli.bodies import layer_box

    k0, k1 = layer_box(spec, lower, dx)
    return math.prod(int(b - a) + 1 for a, b in zip(k0, k1))


def count_particles(case, model) -> ParticleCount:
    """The run's particle count. Exact when building the particles is affordable (their
    memory within the available memory); else bounds from the numbers: the blocks' sites
    (exact) plus or minus what the bodies may add or remove."""
    dx = case.particles.dx
    blocks = sum(site_count(b, case.domain.dimension, dx) for b in case.blocks)
    lower = case.domain.lower
    layers = sum(_layer_box_count(b, lower, dx) for b in model.bodies
                 if b.layers > 0 and b.polytope is not None)
    removed = sum(_layer_box_count(b, lower, dx) for b in model.bodies
                  if not b.container and (b.planes.shape[0] or b.wall is not None)
                  and b.polytope is not None)
    high, low = blocks + layers, max(blocks - removed, 0)
    # Building them takes positions and velocities and their concatenated copies.
    build = high * (4 * model.dim * 8 + 16)
    avail = available_memory()
    if avail is not None and build > avail / 2:
        return ParticleCount(high, False, low)
    from sphcli.state import initial_state

    n = int(initial_state(case, model.bodies, model.hydrostatics).kind.size)
    return ParticleCount(n, True, n)


def per_particle_bytes(model, walls: bool, formats: tuple[str, ...],
                       probes: bool, scheme: str = "wcsph") -> dict[str, int]:
    """Bytes per particle of what a run allocates, by owner (read off the code):
      initial   sphcli.state.InitialState: pos, vel (dim doubles each, shared with the
                solver's state), kind, body_of (kept for the run);
      state     sphcli.particles.ParticleState: rho, ids; the sort's swap buffers of pos,
                vel, kind, ids, rho; with the transport velocity dvt and its swap;
      neighbours sphcli.neighbours.Neighbours: the grid's cells and order, the counts and
                the neighbour lists (uint32, list_capacity columns);
      passes    sphcli.passes.Passes: acc, dvel, near (2), aux (N_AUX); accb (transport);
                with boundary particles vv, vsum, psum, wsum, normals; with free-slip
                bodies the solver's reference normals (dim doubles);
      guard     sphcli.guards.Guard: the copy of the last good state;
      writers   the VTU writer's cached vertex cells (ids, types);
      transient the larger of writing a frame (the id-ordered copies of Solver.frame: pos,
                vel, rho, p, id, kind; the writer's C-ordered (N, 3) points and velocity;
                its connectivity ids) and sampling the probes (sphcli.probes.ProbeSampler:
                (N, 3) points and velocities of the fluid and of all particles, rho, p, the
                fluid mask, and the interpolation's weighted columns).
    The passes' other scratch is per cell or per thread, not per particle.
    With scheme = "dfsph" (sphcli.schemes.dfsph) neighbours and passes are DFSPH's own: its
    grid's cells and order, the pair table (int32 index, float32 W, float32 gradient and,
    with a viscosity, a float32 viscous scalar per column, list_capacity columns), counts,
    cells, the fluid prefix and the sparse flags;
    13 scalars and 2 vectors per particle for the solves."""
    d = model.dim
    tv = model.transport
    frame = (2 * 8 * d + 8 + 8 + 8 + 1) + 2 * 24 + 8
    sample = (3 * 24 + 2 * 8 + 1 + 8 * 8) if probes else 0
    cap = list_capacity(model.lattice_neighbours)
    if scheme == "dfsph":
        # (the viscous scalar per pair: with a viscosity on)
        neighbours = 8 + 8 + 8 + 8 + 8 + 1 + (4 + 4 + 4 * d + (4 if model.nu_eff > 0 else 0)) * cap
        passes = 13 * 8 + 2 * 8 * d
    else:
        neighbours = 8 + 8 + 8 + 4 * cap
        passes = (8 * (2 * d + 2 + layout.N_AUX) + (8 * d if tv else 0)
                  + ((3 * d + 2) * 8 if walls else 0)
                  + (8 * d if any(b.slip == "free" and b.layers > 0 for b in model.bodies)
                     else 0))
    return {
        "initial": 2 * 8 * d + 1 + 8,
        "state": 8 + 8 + (2 * 8 * d + 1 + 8 + 8) + (2 * 8 * d if tv else 0),
        "neighbours": neighbours,
        "passes": passes,
        "guard": 2 * 8 * d + 8 + 1 + 8 + (8 * d if tv else 0),
        "writers": 9 if "vtu" in formats else 0,
        "transient": max(frame, sample),
    }


@dataclass(frozen=True)
class MemoryEstimate:
    total: int
    base: int  # the process baseline (with the compilation, if the cache is cold)
    per_particle: int
    grid: int  # the cell grid's cell_start
    parts: dict
    cold: bool  # the passes are not in numba's cache: compiling them counts

    def describe(self, n: int) -> str:
        from sphcli.report import format_si

        return (f"{format_si(self.total, 'B')} (baseline {format_si(self.base, 'B')}"
                f"{' with compiling the passes' if self.cold else ''} + {n} particles x "
                f"{self.per_particle} B + cell grid {format_si(self.grid, 'B')})")


def _cold(model) -> bool:
    """Whether the run will compile its passes (numba's cache does not hold them)."""
    try:
        from sphcli import compile as compiler

        mod = compiler.load(model.combination)
        return not all(compiler.is_cached(getattr(mod, f"{name}_{model.search}"))
                       for name in ("density", "forces"))
    except Exception:  # noqa: BLE001 - an estimate: assume the worse case
        return True


def memory_estimate(model, n: int, *, walls: bool, formats: tuple[str, ...],
                    probes: bool = False, cold: bool | None = None,
                    scheme: str = "wcsph") -> MemoryEstimate:
    """Peak resident memory of `sphcli run` for n particles (see the module docstring)."""
    parts = per_particle_bytes(model, walls, formats, probes, scheme)
    per = sum(parts.values())
    grid = 8 * (model.grid.ncells + 1)
    cold = _cold(model) if cold is None else cold
    base = BASE_BYTES + (COMPILE_BYTES if cold else 0)
    total = max(base + n * per + grid, FLOOR_BYTES + (COMPILE_BYTES if cold else 0))
    return MemoryEstimate(total, base, per, grid, parts, cold)


def available_memory() -> int | None:
    """Bytes this process can still get: MemAvailable of /proc/meminfo, within a cgroup's
    memory.max (a container or a batch job's limit); None where neither is known."""
    avail = None
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                avail = int(line.split()[1]) * 1024
                break
    except (OSError, ValueError):
        pass
    if avail is None:
        try:
            avail = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (OSError, ValueError, AttributeError):
            return None
    try:
        cg = Path("/sys/fs/cgroup")
        limit = (cg / "memory.max").read_text().strip()
        if limit != "max":
            used = int((cg / "memory.current").read_text().strip())
            avail = min(avail, int(limit) - used)
    except (OSError, ValueError):
        pass
    return avail


# Bytes per particle of a frame, uncompressed, per format (what the writers store): points
# (3 doubles), velocity (3), density, pressure, id, kind (1 byte), connectivity and offsets
# (int64 each); VTU adds a cell type byte. Plus a fixed part per frame (headers, indexes).
FRAME_BYTES = {"vtkhdf": (8 * (3 + 3 + 1 + 1 + 1 + 2) + 1, 512),
               "vtu": (8 * (3 + 3 + 1 + 1 + 1 + 2) + 2, 4096),
               "xdmf": (8 * (3 + 3 + 1 + 1 + 1) + 1, 1024)}
DIAGNOSTICS_ROW = 300  # bytes of a diagnostics.csv row (one per frame)


def frame_count(case) -> int:
    return int(math.floor(case.time.end / case.output.every + 1e-9)) + 1


def output_estimate(case, n: int) -> tuple[int, int]:
    """(frames, bytes of all of them, uncompressed, with the diagnostics rows)."""
    frames = frame_count(case)
    per = sum(FRAME_BYTES[f][0] * n + FRAME_BYTES[f][1] for f in case.output.formats)
    return frames, frames * (per + DIAGNOSTICS_ROW)


def free_disk(path: Path) -> int | None:
    """Free bytes on the file system that holds path (its nearest existing parent)."""
    p = Path(path).absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    try:
        return shutil.disk_usage(p).free
    except OSError:
        return None


def memory_error(n: ParticleCount, est: MemoryEstimate, avail: int | None) -> str | None:
    """The refusal of a run above the available memory, or None."""
    from sphcli.report import format_si

    if avail is None or est.total <= avail:
        return None
    count = f"{n.n}" if n.low == n.n else f"{n.low} to {n.n}"
    return (f"particles.dx: {count} particles need about {est.describe(n.n)} of memory, "
            f"more than the {format_si(avail, 'B')} available on this machine (allowed: a "
            f"larger particles.dx, or a machine with more memory)")


def output_warning(case, n: int, run_dir: Path | None) -> tuple[str | None, bool]:
    """(a warning naming the output size, whether it exceeds the free disk)."""
    from sphcli.report import format_si

    frames, size = output_estimate(case, n)
    free = free_disk(run_dir) if run_dir is not None else None
    over = free is not None and size > free
    if frames <= FRAMES_WARN and not over:
        return None, False
    where = f" on {run_dir}'s file system" if run_dir is not None else ""
    msg = (f"output.every = {case.output.every:g} s writes {frames} frames of {n} particles: "
           f"about {format_si(size, 'B')} uncompressed"
           + (f", more than the {format_si(free, 'B')} free{where}" if over else
              f" ({format_si(free, 'B')} free{where})" if free is not None else ""))
    return msg, over


def check_resources(case, model, run_dir: Path, *, force: bool = False,
                    warn=None) -> ParticleCount:
    """Before a run touches anything: refuse it above the available memory, or with an
    output larger than the free disk (unless force); warn of a large output."""
    n = count_particles(case, model)
    est = case_memory(case, model, n.low)
    msg = memory_error(n, est, available_memory())
    if msg:
        raise ResourceError(msg)
    note, over = output_warning(case, n.n, run_dir)
    if over and not force:
        raise ResourceError(f"{note} (allowed: a larger output.every, or --force to run "
                            f"anyway)")
    if note and warn is not None:
        warn(note)
    return n


def case_memory(case, model, n: int) -> MemoryEstimate:
    """memory_estimate with the case's walls, formats and probes."""
    return memory_estimate(model, n, walls=_has_boundary_particles(case, model),
                           formats=tuple(case.output.formats), probes=bool(case.probes),
                           scheme=case.solver.scheme)


def _has_boundary_particles(case, model) -> bool:
    return (any(b.kind == "boundary" for b in case.blocks)
            or any(b.layers > 0 for b in model.bodies))
