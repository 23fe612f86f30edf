"""A whole sweep: plan the members, reuse the finished ones (--resume), run the rest on an
executor, keep the summary current, report progress; or only list the plan (--dry-run)."""
from __future__ import annotations

import shutil
import signal
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from sphcli.case import CaseError, case_to_toml, load_case
from sphcli.case.load import CASE_HEADER
from sphcli.sweep.executors import EXECUTORS, SweepError, available_cores
from sphcli.sweep.members import Member, expand
from sphcli.sweep.metrics import collect, read_run_json
from sphcli.sweep.progress import Progress
from sphcli.sweep.runner import Task, read_record, status_of
from sphcli.sweep.study import Study
from sphcli.sweep.summary import JSON, Summary

FINISHED_RUNS = ("completed", "stopped at time.max_steps")  # run.json statuses kept by resume


class SweepInterrupted(Exception):
    """Ctrl-C or SIGTERM stopped the sweep; the summary says which members finished."""


@dataclass
class Plan:
    study: Study
    members: list[Member]
    out: Path
    estimates: dict[str, dict]  # name -> particles, steps, ... or {"error": message}

    def run_dir(self, member: Member) -> Path:
        return self.out / member.name


def default_out(study: Study) -> Path:
    return Path("runs") / study.name


def estimate(study: Study, member: Member) -> dict:
    """What `sphcli check` estimates of a member, or the reason its case is invalid."""
    from sphcli.report import check_report

    try:
        rep = check_report(load_case(study.case, member.overrides))
    except (CaseError, ValueError) as e:  # a bad case, or too big (ResourceError)
        return {"error": str(e)}
    except MemoryError:  # the estimate itself must never take the sweep down
        return {"error": "not enough memory to estimate this member"}
    return {k: rep[k] for k in ("particles", "estimated_steps", "estimated_particle_steps",
                                "memory_bytes", "output_bytes_uncompressed")}


def make_plan(study: Study, out: Path | None = None) -> Plan:
    members = expand(study)
    return Plan(study, members, Path(out) if out else default_out(study),
                {m.name: estimate(study, m) for m in members})


def is_finished(study: Study, member: Member, run_dir: Path) -> bool:
    """The member's run completed, and with this very case (base case, [set] and parameters
    resolved now, compared with the case.toml the run recorded)."""
    info = read_run_json(run_dir)
    if not info or info.get("status") not in FINISHED_RUNS:
        return False
    try:
        recorded = (run_dir / "case.toml").read_text().removeprefix(CASE_HEADER)
        return recorded == case_to_toml(load_case(study.case, member.overrides))
    except (OSError, CaseError, ValueError):
        return False


def is_resumable(study: Study, member: Member, run_dir: Path) -> bool:
    """The member's run did not finish but left a checkpoint, with this very case: `sphcli
    run --resume` carries it on (sphcli.simulation.resume_run checks the checkpoint)."""
    from sphcli.checkpoint import peek

    meta = peek(run_dir)
    if meta is None:
        return False
    try:
        recorded = (run_dir / "case.toml").read_text().removeprefix(CASE_HEADER)
        case = load_case(study.case, member.overrides)
    except (OSError, CaseError, ValueError):
        return False
    return recorded == case_to_toml(case) and meta["t"] < case.time.end * (1 - 1e-12)


def reused_row(study: Study, run_dir: Path) -> dict:
    metrics = collect(run_dir, study.metrics)
    record = (read_record(run_dir) or {}).get("result", {})
    return {"status": status_of(0, metrics["run_status"]), "exit_code": 0,
            "wall_time_s": record.get("wall_time_s", metrics["run_wall_time_s"]),
            **metrics, "error": None, "reused": True}


def budget(workers: int | None, threads: int, remote: bool,
           warn: Callable[[str], None]) -> int | None:
    """Members at once on this machine: workers x threads within its cores (capped, with a
    warning: spinning numba threads of oversubscribed runs slow every run down badly).
    None for a remote cluster, whose workers decide."""
    if remote:
        return None
    cores = available_cores()
    fit = max(1, cores // threads)
    if threads > cores:
        warn(f"threads = {threads} per member is more than this machine's {cores} cores: "
             f"running one member at a time")
    if workers is None:
        return fit
    if workers > fit:
        warn(f"{workers} workers x {threads} threads per member exceeds this machine's "
             f"{cores} cores: using {fit} workers (oversubscribed runs slow each other down)")
        return fit
    return workers


def format_plan(plan: Plan, resume: bool = False) -> str:
    """The --dry-run listing: members, parameters, run directories and estimated cost."""
    from sphcli.report import format_si

    study, keys = plan.study, list(plan.study.parameter_keys)
    rows = [["member", *keys, "particles", "est. steps", "particle-steps", "memory", "note"]]
    total = 0
    for m in plan.members:
        e, p = plan.estimates[m.name], m.param_dict
        params = [str(p.get(k, "")) for k in keys]
        if "error" in e:
            rows.append([m.name, *params, "-", "-", "-", "-", f"invalid: {e['error']}"])
            continue
        total += e["estimated_particle_steps"]
        note = ""
        if resume and is_finished(study, m, plan.run_dir(m)):
            note = "finished: reused"
        elif resume and is_resumable(study, m, plan.run_dir(m)):
            note = "resumed from its checkpoint"
        rows.append([m.name, *params, str(e["particles"]), str(e["estimated_steps"]),
                     format_si(e["estimated_particle_steps"], ""),
                     format_si(e["memory_bytes"], "B"), note])
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]) - 1)]
    lines = [f"study {study.name}: {len(plan.members)} members of {study.case} "
             f"({study.threads} thread{'s' if study.threads > 1 else ''} each)"]
    lines += ["  " + "  ".join(c.ljust(w) for c, w in zip(r, widths)) + "  " + r[-1]
              for r in rows]
    invalid = sum("error" in e for e in plan.estimates.values())
    lines.append(f"run directories: {plan.out}/<member>/; estimated total "
                 f"{format_si(total, '')} particle-steps (sphcli check)"
                 + (f"; {invalid} invalid member(s) would fail" if invalid else ""))
    return "\n".join(line.rstrip() for line in lines)


class _Events:
    def __init__(self, summary: Summary, progress: Progress):
        self.summary = summary
        self.progress = progress

    def started(self, task: Task) -> None:
        self.summary.update(task.name, status="running")
        self.progress.started(task.name)

    def finished(self, task: Task, row: dict) -> None:
        self.summary.update(task.name, **row, reused=False)
        self.progress.finished(task.name, row["status"], row.get("wall_time_s") or 0.0,
                               row.get("error"))

    def tick(self) -> None:
        self.progress.tick()


class _SigtermAsInterrupt:
    """SIGTERM stops a sweep like Ctrl-C does (main thread only, where Python allows it)."""

    def __enter__(self):
        self.old = None
        if threading.current_thread() is threading.main_thread():
            self.old = signal.signal(signal.SIGTERM, self._raise)
        return self

    @staticmethod
    def _raise(signum, frame):
        raise KeyboardInterrupt

    def __exit__(self, *exc):
        if self.old is not None:
            signal.signal(signal.SIGTERM, self.old)


def run_sweep(plan: Plan, *, executor: str = "local", workers: int | None = None,
              scheduler: str | None = None, slurm: bool = False, resume: bool = False,
              overwrite: bool = False, quiet: bool = False,
              threading_layer: str | None = None,
              warn: Callable[[str], None] = print) -> Summary:
    """Run the plan; return the final summary. Raises SweepError on bad options or an
    earlier sweep in the folder (without resume/overwrite), SweepInterrupted after Ctrl-C.
    threading_layer: each member's --threading-layer (None: the members' default)."""
    study, out = plan.study, plan.out
    if executor not in EXECUTORS:
        raise SweepError(f"--executor: unknown executor {executor!r} "
                         f"(allowed: {', '.join(EXECUTORS)})")
    if (out / JSON).exists() and not (resume or overwrite):
        raise SweepError(f"{out}: holds an earlier sweep (use --resume to finish it, or "
                         f"--overwrite to run every member again)")
    slots = budget(workers, study.threads, bool(scheduler or slurm), warn)
    slurm_factory = None
    if slurm:
        if shutil.which("sbatch") is None:
            raise SweepError("--slurm: sbatch not found: run the sweep where SLURM jobs can "
                             "be submitted (--slurm-script prints the job script)")
        from sphcli.sweep.slurm import start_slurm

        slurm_factory = lambda: start_slurm(study)  # noqa: E731

    tasks, reused = [], {}
    for m in plan.members:
        run_dir = plan.run_dir(m)
        if resume and is_finished(study, m, run_dir):
            reused[m.name] = reused_row(study, run_dir)
            continue
        resumable = resume and is_resumable(study, m, run_dir)
        tasks.append(Task(m.name, str(study.case), str(run_dir.resolve()), m.overrides,
                          study.threads, overwrite=(resume or overwrite) and not resumable,
                          metrics=study.metrics, resume=resumable,
                          threading_layer=threading_layer))
    costs = {n: e.get("estimated_particle_steps", 0) for n, e in plan.estimates.items()}
    progress = Progress(costs, enabled=not quiet)
    summary = Summary(study, plan.members, out, {"executor": executor})
    for name, row in reused.items():
        summary.set(name, **row)
        progress.reuse(name)
    runner = EXECUTORS[executor](workers=slots, scheduler=scheduler, slurm=slurm_factory,
                                 warn=warn, threads=study.threads)
    try:
        with _SigtermAsInterrupt(), runner:  # connected (or the cluster up): now write
            out.mkdir(parents=True, exist_ok=True)
            summary.info.update(runner.describe())
            summary.write()
            if reused:
                progress.message(f"{len(reused)} finished member(s) reused, {len(tasks)} to run")
            runner.run(tasks, _Events(summary, progress))
    except KeyboardInterrupt:
        for name, row in summary.rows.items():
            if row["status"] == "running":
                summary.set(name, **collect(out / name, study.metrics), status="interrupted")
        if out.is_dir():
            summary.write(finished=False)
        progress.close()
        raise SweepInterrupted(str(out)) from None
    progress.close()
    summary.write(finished=True)
    return summary

