"""``sphcli check --ranks N``: the decomposition an MPI run of N ranks would start with,
its halo and the memory per rank, from the case alone (no MPI is started)."""
from __future__ import annotations

import numpy as np

from sphcli.mpi import decompose


def decomposition_report(case, ranks: int) -> dict:
    """The slabs of the initial state over `ranks` ranks: axis, cuts, owned and ghost
    particles and the estimated peak memory of each rank (sphcli.resources' model for the
    owned + ghost particles; rank 0 also holds the gathered frames). Raises MPIRefused for
    a case an MPI run refuses."""
    from sphcli.model import derive
    from sphcli.mpi.run import refuse, refuse_count
    from sphcli.resources import case_memory
    from sphcli.state import initial_state

    model = derive(case)
    refuse(case, model, ranks)
    init = initial_state(case, model.bodies, model.hydrostatics)
    kind = np.asarray(init.kind)
    walls = bool((kind != 0).any())
    axis = decompose.cut_axis(init.pos, kind, model.grid.periodic[:model.dim])
    x = init.pos[axis]
    n = x.size
    refuse_count(n, ranks)
    cuts = decompose.quantile_cuts(x, ranks)
    width = decompose.halo_width(model, walls)
    own = np.bincount(decompose.owner(x, cuts), minlength=ranks)
    ghosts = [int(decompose.ghost_mask(x, r, cuts, width).sum() - own[r])
              for r in range(ranks)]
    # Rank 0's gathered frame: positions, velocities, density, pressure, kind, ids.
    gathered = n * (8 * (2 * model.dim + 3) + 1)
    memory = []
    for r in range(ranks):
        est = case_memory(case, model, int(own[r]) + ghosts[r])
        memory.append(int(est.total + (gathered if r == 0 else 0)))
    return {"ranks": ranks, "particles": int(n), "axis": "xyz"[axis],
            "cuts": cuts.tolist(), "halo_width": width,
            "halo_passes": list(decompose.pass_chain(model, walls)),
            "particles_per_rank": own.tolist(), "ghosts_per_rank": ghosts,
            "ghost_fraction": float(sum(ghosts) / n),
            "imbalance_threshold": decompose.REBALANCE_IMBALANCE,
            "memory_per_rank_bytes": memory}


def format_decomposition(rep: dict) -> str:
    """The report as text (sphcli check's section)."""
    lines = [f"MPI decomposition over {rep['ranks']} ranks (slabs along {rep['axis']}, "
             f"rebalanced past {rep['imbalance_threshold']:.0%} imbalance):",
             f"  halo {rep['halo_width']:.4g} m deep ({' -> '.join(rep['halo_passes'])} "
             f"+ margin); ghosts {rep['ghost_fraction']:.1%} of the particles in all"]
    lo = None
    for r in range(rep["ranks"]):
        hi = rep["cuts"][r] if r < len(rep["cuts"]) else None
        span = (f"{'-inf' if lo is None else f'{lo:.4g}'} .. "
                f"{'inf' if hi is None else f'{hi:.4g}'} m")
        lines.append(f"  rank {r}: {span}: {rep['particles_per_rank'][r]} particles + "
                     f"{rep['ghosts_per_rank'][r]} ghosts, ~"
                     f"{rep['memory_per_rank_bytes'][r] / 2**20:.0f} MiB")
        lo = hi
    return "\n".join(lines)
