"""One run on several MPI processes: ``mpiexec -n N sphcli run case.toml`` (docs/mpi.md).

This module only reads the environment that an MPI launcher sets (it never imports
mpi4py): a plain ``sphcli run`` starts no MPI at all and behaves exactly as before. Under
a launcher with more than one rank, sphcli.simulation.run_case hands the run to
sphcli.mpi.run (which imports mpi4py). ``mpiexec -n 1`` is an ordinary one-process run.
"""
from __future__ import annotations

import os

# (size, rank) variables of the launchers: MPICH / Intel MPI (Hydra's PMI), Open MPI,
# MVAPICH, PMIx (Open MPI 5, Slurm's srun --mpi=pmix).
_SIZE_RANK = (("PMI_SIZE", "PMI_RANK"), ("OMPI_COMM_WORLD_SIZE", "OMPI_COMM_WORLD_RANK"),
              ("MV2_COMM_WORLD_SIZE", "MV2_COMM_WORLD_RANK"), ("PMIX_SIZE", "PMIX_RANK"))


def _env_int(name: str) -> int | None:
    try:
        return int(os.environ[name])
    except (KeyError, ValueError):
        return None


def ranks_from_env() -> tuple[int, int]:
    """(ranks, this rank) as the MPI launcher set them; (1, 0) outside one."""
    for size, rank in _SIZE_RANK:
        n = _env_int(size)
        if n is not None and n >= 1:
            return n, _env_int(rank) or 0
    return 1, 0


def under_mpi() -> bool:
    """Whether this process is one of several MPI ranks (no mpi4py import)."""
    return ranks_from_env()[0] > 1
