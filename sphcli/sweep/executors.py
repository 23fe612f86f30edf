"""Where members run. Each executor takes Tasks and reports, in the sweep's main thread,
when a member starts and when it ends (with its result row):

- ``local``: a pool of member subprocesses on this machine, started and polled by the main
  thread (no worker processes of its own; each member already is one).
- ``dask``: Dask distributed. ``scheduler`` given: an existing cluster (`dask scheduler`
  and `dask worker` processes, or dask-jobqueue's); else ``slurm``: a dask-jobqueue
  SLURMCluster from the study's [cluster] table; else a LocalCluster of ``workers``
  single-threaded worker processes. Each Dask task runs one member subprocess on a worker,
  so the study file, the case and the output folder must be on a file system every worker
  sees, at the same paths.

An interrupt (Ctrl-C, SIGTERM) stops the local members (SIGTERM, run.json "interrupted") and
cancels the Dask futures; LocalCluster and SLURM workers are shut down with the sweep.
Members already running on an external cluster run to their end.
"""
from __future__ import annotations

import os
import queue
import signal
import subprocess
import time
import uuid
from collections import deque
from collections.abc import Callable
from typing import Protocol

from sphcli.sweep.runner import Task, finish, run_member, start

POLL_S = 0.05
GRACE_S = 1.0  # after Ctrl-C, how long members get to see the terminal's SIGINT themselves
STOP_S = 60.0  # then how long they get after SIGTERM before SIGKILL


class SweepError(Exception):
    """Bad sweep input other than the study file: options, an unreachable scheduler, an
    earlier sweep in the folder."""


class Events(Protocol):
    def started(self, task: Task) -> None: ...
    def finished(self, task: Task, row: dict) -> None: ...
    def tick(self) -> None: ...  # called while waiting (redraws the progress line)


def available_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


class LocalExecutor:
    name = "local"

    def __init__(self, workers: int, **_):  # the options of a remote cluster do not apply
        self.workers = workers

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def describe(self) -> dict:
        return {"executor": self.name, "workers": self.workers}

    def run(self, tasks: list[Task], events: Events) -> None:
        pending = deque(tasks)
        running: dict[subprocess.Popen, tuple[Task, float]] = {}
        try:
            while pending or running:
                while pending and len(running) < self.workers:
                    task = pending.popleft()
                    events.started(task)
                    try:
                        running[start(task)] = (task, time.perf_counter())
                    except OSError as e:  # its directory, say: this member fails alone
                        events.finished(task, failed_row(f"cannot start: {e}"))
                for proc in [p for p in running if p.poll() is not None]:
                    task, t0 = running.pop(proc)
                    events.finished(task, finish(task, proc.returncode, time.perf_counter() - t0))
                events.tick()
                time.sleep(POLL_S)
        except KeyboardInterrupt:
            self._stop(running, events)
            raise

    @staticmethod
    def _stop(running, events: Events) -> None:
        """Let the members stop cleanly (they write run.json "interrupted"), then record them."""
        deadline = time.perf_counter() + GRACE_S
        while any(p.poll() is None for p in running) and time.perf_counter() < deadline:
            time.sleep(POLL_S)
        for proc in running:
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        for proc, (task, t0) in running.items():
            try:
                proc.wait(timeout=STOP_S)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
            events.finished(task, finish(task, proc.returncode, time.perf_counter() - t0))


def _dask_member(task: Task, topic: str) -> dict:
    """The Dask task: tell the client the member starts, then run it."""
    from distributed import get_worker

    try:
        get_worker().log_event(topic, {"name": task.name})
    except Exception:  # noqa: BLE001 - progress only; the member runs regardless
        pass
    return run_member(task)


def failed_row(error: str) -> dict:
    """The row of a member that did not get to run (no exit code of its own)."""
    return {"status": "failed", "exit_code": None, "wall_time_s": 0.0, "error": error}


class DaskExecutor:
    name = "dask"

    def __init__(self, workers: int, scheduler: str | None = None, slurm=None,
                 warn: Callable[[str], None] = print, threads: int = 1):
        self.workers = workers
        self.scheduler = scheduler
        self.slurm = slurm  # a callable returning a started dask-jobqueue cluster, or None
        self.warn = warn
        self.threads = threads
        self.cluster = None
        self.client = None

    def __enter__(self):
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise SweepError("--executor dask: needs Dask distributed: "
                             "pip install 'sphcli[sweep]'") from None
        if self.scheduler:
            try:
                self.client = Client(self.scheduler, timeout="20s")
            except (OSError, ValueError) as e:  # TimeoutError is an OSError
                raise SweepError(f"--scheduler {self.scheduler}: cannot connect: {e}") from None
            self._check_budget()
        else:
            if self.slurm is not None:
                self.cluster = self.slurm()
            else:
                self.cluster = LocalCluster(n_workers=self.workers, threads_per_worker=1,
                                            processes=True, dashboard_address=None)
            self.client = Client(self.cluster)
        return self

    def __exit__(self, *exc):
        if self.client is not None:
            self.client.close()
        if self.cluster is not None:
            self.cluster.close()
        return False

    def describe(self) -> dict:
        where = (self.scheduler or ("slurm" if self.slurm is not None else "LocalCluster"))
        out = {"executor": self.name, "scheduler": where}
        if self.client is not None:
            out["workers"] = len(self.client.scheduler_info().get("workers", {}))
        return out

    def _check_budget(self) -> None:
        """Warn where a host's worker threads times the member threads exceed its cores."""
        try:
            info = self.client.scheduler_info()["workers"]
            cores = self.client.run(available_cores)
        except Exception:  # noqa: BLE001 - advice only
            return
        hosts: dict[str, list] = {}
        for addr, w in info.items():
            h = hosts.setdefault(w.get("host", addr), [0, 0])
            h[0] += w.get("nthreads", 1)
            h[1] = max(h[1], cores.get(addr, 0))
        for host, (nthreads, ncores) in hosts.items():
            if ncores and nthreads * self.threads > ncores:
                self.warn(f"{host}: {nthreads} worker threads, each running a member of "
                          f"{self.threads} thread(s), need {nthreads * self.threads} cores and "
                          f"it has {ncores}: runs will slow each other down (start workers "
                          f"with --nthreads 1 --nworkers {max(1, ncores // self.threads)})")

    def run(self, tasks: list[Task], events: Events) -> None:
        from distributed import as_completed

        topic = f"sphcli-sweep-{uuid.uuid4().hex[:12]}"
        starts: queue.Queue = queue.Queue()
        self.client.subscribe_topic(topic, lambda event: starts.put(event[1]["name"]))
        by_name = {t.name: t for t in tasks}
        futures = {self.client.submit(_dask_member, t, topic, pure=False,
                                      key=f"sphcli-{t.name}-{uuid.uuid4().hex[:8]}"): t
                   for t in tasks}
        seen: set[str] = set()

        def drain():
            while not starts.empty():
                name = starts.get()
                if name in by_name and name not in seen:
                    seen.add(name)
                    events.started(by_name[name])

        try:
            done = as_completed(futures)
            while not done.is_empty():
                batch = done.next_batch(block=False)
                drain()
                for fut in batch:
                    task = futures[fut]
                    if task.name not in seen:
                        seen.add(task.name)
                        events.started(task)
                    try:
                        row = fut.result()
                    except Exception as e:  # noqa: BLE001 - the worker, not the run, failed
                        row = failed_row(f"dask: {type(e).__name__}: {e}")
                    events.finished(task, row)
                if not batch:
                    events.tick()
                    time.sleep(POLL_S * 2)
        except KeyboardInterrupt:
            self.client.cancel(list(futures))
            raise
        finally:
            self.client.unsubscribe_topic(topic)


EXECUTORS = {"local": LocalExecutor, "dask": DaskExecutor}
