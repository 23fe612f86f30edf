"""Dask workers on a SLURM cluster with dask-jobqueue, from the study's [cluster] table.

    [cluster]
    queue = "normal"          # -> #SBATCH -p
    cores = 16                # -> #SBATCH --cpus-per-task (cores of one job)
    memory = "32GB"           # -> #SBATCH --mem
    walltime = "02:00:00"     # -> #SBATCH -t
    jobs = 4                  # how many such jobs the sweep asks for (sphcli's own key)
    account = "proj123"       # any other SLURMCluster option, passed as it is

Each job runs cores // threads single-threaded worker processes, so that a job never runs
more member threads than it has cores (unless the table says `processes` itself).
"""
from __future__ import annotations

import inspect
import sys

from sphcli.sweep.members import plain
from sphcli.sweep.study import Study, StudyError

OWN_KEYS = ("jobs",)
NOT_OPTIONS = ("self", "scheduler", "name", "config_name", "job_cls", "loop", "asynchronous",
               "scheduler_cls", "base_class_kwargs", "job_kwargs")


def _allowed() -> list[str]:
    from dask_jobqueue.core import Job, JobQueueCluster
    from dask_jobqueue.slurm import SLURMJob

    names = []
    for f in (SLURMJob.__init__, Job.__init__, JobQueueCluster.__init__):
        names += [p for p in inspect.signature(f).parameters if p not in NOT_OPTIONS]
    return sorted(set(names) | set(OWN_KEYS))


def _error(study: Study, key: str, message: str, allowed: str | None = None) -> StudyError:
    return StudyError(study.file, None, f"cluster.{key}" if key else "cluster", message,
                      allowed)


def cluster_options(study: Study) -> tuple[dict, int]:
    """SLURMCluster keyword arguments and the number of jobs, from [cluster]."""
    try:
        allowed = _allowed()
    except ImportError:
        raise _error(study, "", "SLURM workers need dask-jobqueue: "
                     "pip install 'sphcli[sweep]'") from None
    opts = {k: plain(v) for k, v in study.cluster}
    if not opts:
        raise _error(study, "", "the study has no [cluster] table (queue, cores, memory, "
                     "walltime, ...)")
    for key in opts:
        if key not in allowed:
            raise _error(study, key, "unknown SLURMCluster option", ", ".join(allowed))
    for key, kind in (("cores", int), ("memory", str)):
        if key not in opts:
            raise _error(study, key, "missing required key")
        if not isinstance(opts[key], kind) or isinstance(opts[key], bool):
            raise _error(study, key, f"expected {'an integer' if kind is int else 'a string'}, "
                         f"got {opts[key]!r}")
    jobs = opts.pop("jobs", 1)
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise _error(study, "jobs", f"expected an integer >= 1, got {jobs!r}", ">= 1")
    cores = opts["cores"]
    if study.threads > cores:
        raise _error(study, "cores", f"{cores} cores per job cannot run a member of "
                     f"threads = {study.threads}", f">= {study.threads}")
    opts.setdefault("processes", max(1, cores // study.threads))
    if cores // opts["processes"] != 1:  # one member (one Dask thread) per worker process
        opts["worker_extra_args"] = [*opts.get("worker_extra_args", []), "--nthreads", "1"]
    opts.setdefault("job_name", f"sphcli-{study.name}")
    opts.setdefault("python", sys.executable)
    return opts, jobs


def slurm_cluster(study: Study):
    """A SLURMCluster for the study (its scheduler runs in this process); not yet scaled."""
    from dask_jobqueue import SLURMCluster

    opts, _ = cluster_options(study)
    try:
        return SLURMCluster(**opts)
    except (TypeError, ValueError) as e:
        raise _error(study, "", str(e)) from None


def start_slurm(study: Study):
    """Start the SLURM jobs: needs sbatch (what `--slurm` runs)."""
    cluster = slurm_cluster(study)
    cluster.scale(jobs=cluster_options(study)[1])
    return cluster


def job_script(study: Study) -> str:
    """The job script each SLURM job would run (no SLURM needed: nothing is submitted)."""
    cluster = slurm_cluster(study)
    try:
        return cluster.job_script()
    finally:
        cluster.close()
