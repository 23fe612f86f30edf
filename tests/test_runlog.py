"""Where a run's messages go (sphcli.runlog) and the run loop's schedules (Simulation):
run.log in the run directory, progress lines when stderr is not a terminal, -v / -q, no
logging handler left behind by a run, and the hooks' order and times."""
from __future__ import annotations

import logging
import math
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

from sphcli import __version__
from sphcli.case import load_case
from sphcli.model import derive
from sphcli.runlog import PROGRESS_EVERY_ENV, progress_every_default
from sphcli.simulation import Output, Simulation, run_case
from sphcli.state import initial_state

REPO = Path(__file__).resolve().parents[1]
CASE_2D = REPO / "cases" / "dam_break_2d.toml"
# 200 particles, 255 steps to t = 0.1 (as in test_cli): under a second once compiled.
TINY = ("particles.dx=0.1", "time.end=0.1")
START_LINE = f"sphcli {__version__}: dam_break_2d: 200 particles (2D)"


def tiny_case(*more: str):
    return load_case(CASE_2D, (*TINY, *more))


def sphcli(*args, env=None, timeout=300) -> subprocess.CompletedProcess:
    import os

    return subprocess.run([sys.executable, "-m", "sphcli.cli", *map(str, args)],
                          capture_output=True, text=True, timeout=timeout,
                          env={**os.environ, **(env or {})})


def handlers() -> dict[str, list]:
    return {name: list(logging.getLogger(name).handlers) for name in ("sphcli", "", "py.warnings")}


# --- run.log -------------------------------------------------------------------------------

def test_run_log_has_start_warning_and_status(tmp_path, monkeypatch):
    # time.max_steps stops the run short of time.end: the final status is a warning.
    # A message of another sphcli module during the run (as compile.py's notice) and a
    # Python warning land too.
    real = Simulation._build_solver

    def build(self):
        logging.getLogger("sphcli.compile").info("compiling test notice")
        warnings.warn("a Python warning during the run", RuntimeWarning, stacklevel=1)
        return real(self)

    monkeypatch.setattr(Simulation, "_build_solver", build)
    shown = warnings.showwarning
    with pytest.warns(RuntimeWarning, match="during the run"):  # still shown as before
        res = run_case(tiny_case("time.max_steps=40"), tmp_path / "r", threads=1)
    assert warnings.showwarning is shown
    assert res.status == "stopped at time.max_steps"
    text = (tmp_path / "r" / "run.log").read_text()
    lines = text.splitlines()
    assert START_LINE in lines[0]
    assert any("compiling test notice" in ln for ln in lines)
    assert any("WARNING" in ln and "RuntimeWarning: a Python warning during the run" in ln
               for ln in lines)
    assert "WARNING" in lines[-1] and "stopped at time.max_steps: t = " in lines[-1]
    assert "in 40 steps" in lines[-1]
    assert "DEBUG" not in text  # INFO unless asked


def test_no_handler_leaks_and_each_run_its_own_log(tmp_path):
    before = handlers()
    level = logging.getLogger("sphcli").level
    got = []
    run_case(tiny_case(), tmp_path / "a", threads=1, log=got.append)
    run_case(tiny_case("time.end=0.05"), tmp_path / "b", threads=1)
    assert handlers() == before
    assert logging.getLogger("sphcli").level == level
    a = (tmp_path / "a" / "run.log").read_text()
    b = (tmp_path / "b" / "run.log").read_text()
    assert "completed: t = 0.1 s" in a and "completed: t = 0.05 s" not in a
    assert "completed: t = 0.05 s" in b and "completed: t = 0.1 s" not in b
    # log= got the same messages as the first run's log, the second run's none.
    assert got[0].startswith(START_LINE) and got[-1].startswith("completed: t = 0.1 s")
    assert not any("0.05 s in" in g for g in got)


def test_run_log_at_debug(tmp_path):
    run_case(tiny_case(), tmp_path / "r", threads=1, log_level=logging.DEBUG)
    text = (tmp_path / "r" / "run.log").read_text()
    frames = [ln for ln in text.splitlines() if "DEBUG" in ln and " frame " in ln]
    assert len(frames) == 3  # t = 0, 0.05, 0.1
    assert "frame 2: t = 0.1 s" in frames[-1]


def test_run_log_is_a_result_overwrite_replaces(tmp_path):
    from sphcli.simulation import OutputExists

    out = tmp_path / "r"
    out.mkdir()
    (out / "run.log").write_text("old log\n")
    # run.log alone is an earlier run's result: refused without --overwrite, untouched ...
    with pytest.raises(OutputExists):
        run_case(tiny_case(), out, threads=1)
    assert (out / "run.log").read_text() == "old log\n"
    # ... and replaced with it.
    run_case(tiny_case(), out, threads=1, overwrite=True)
    text = (out / "run.log").read_text()
    assert "old log" not in text and START_LINE in text


# --- the CLI: stderr levels and progress off a terminal -------------------------------------

def test_progress_lines_off_a_terminal(tmp_path):
    proc = sphcli("run", CASE_2D, "--set", TINY[0], "--end-time", "0.1", "--threads", "1",
                  "-o", tmp_path / "r", "--progress-every", "0.01")
    assert proc.returncode == 0, proc.stderr
    assert "\r" not in proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("progress: ")]
    assert lines, proc.stderr
    for ln in lines:  # what a person reads in a batch log
        assert "t = " in ln and "/ 0.1 s" in ln and "%" in ln and "steps/s" in ln and "ETA" in ln
    log = (tmp_path / "r" / "run.log").read_text()
    assert sum("progress: " in ln for ln in log.splitlines()) == len(lines)


def test_progress_every_from_the_environment(tmp_path):
    proc = sphcli("run", CASE_2D, "--set", TINY[0], "--end-time", "0.1", "--threads", "1",
                  "-o", tmp_path / "r", env={PROGRESS_EVERY_ENV: "0.01"})
    assert proc.returncode == 0, proc.stderr
    assert "progress: t = " in proc.stderr
    # The default (30 s) prints none in a run this short.
    proc = sphcli("run", CASE_2D, "--set", TINY[0], "--end-time", "0.1", "--threads", "1",
                  "-o", tmp_path / "s", env={PROGRESS_EVERY_ENV: ""})
    assert proc.returncode == 0, proc.stderr
    assert "progress:" not in proc.stderr


@pytest.mark.parametrize("value", ["abc", "0", "-1"])
def test_bad_progress_every(tmp_path, value):
    for args, env in ((["--progress-every", value], None), ([], {PROGRESS_EVERY_ENV: value})):
        proc = sphcli("run", CASE_2D, "-o", tmp_path / "r", *args, env=env)
        assert proc.returncode == 2, proc.stderr
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("sphcli: error: "), proc.stderr
        assert "--progress-every" in lines[0]
        assert not (tmp_path / "r").exists()


def test_progress_every_default(monkeypatch):
    monkeypatch.delenv(PROGRESS_EVERY_ENV, raising=False)
    assert progress_every_default() == 30.0
    monkeypatch.setenv(PROGRESS_EVERY_ENV, "2.5")
    assert progress_every_default() == 2.5
    for bad in ("x", "0", "nan", "-3"):
        monkeypatch.setenv(PROGRESS_EVERY_ENV, bad)
        with pytest.raises(ValueError, match=PROGRESS_EVERY_ENV):
            progress_every_default()


def test_verbose_and_quiet(tmp_path):
    base = ("run", CASE_2D, "--set", TINY[0], "--end-time", "0.1", "--threads", "1")
    v = sphcli(*base, "-o", tmp_path / "v", "-v")
    assert v.returncode == 0, v.stderr
    assert "frame 0: t = 0 s, step 0" in v.stderr and "frame 2: t = 0.1 s" in v.stderr
    assert "DEBUG" in (tmp_path / "v" / "run.log").read_text()
    d = sphcli(*base, "-o", tmp_path / "d")
    assert d.returncode == 0, d.stderr
    assert d.stderr.startswith(START_LINE) and "frame 0:" not in d.stderr
    assert "completed: t = 0.1 s" in d.stderr
    q = sphcli(*base, "-o", tmp_path / "q", "-q")
    assert q.returncode == 0, q.stderr
    assert q.stderr == ""
    log = (tmp_path / "q" / "run.log").read_text()  # -q: the log is still written
    assert START_LINE in log and "completed: t = 0.1 s" in log and "DEBUG" not in log
    # A warning shows with -q, on stderr and in run.log.
    w = sphcli(*base, "-o", tmp_path / "w", "-q", "--set", "time.max_steps=10")
    assert w.returncode == 0, w.stderr
    assert w.stderr.startswith("sphcli: warning: stopped at time.max_steps: t = ")
    assert len(w.stderr.splitlines()) == 1


def test_quiet_and_verbose_together(tmp_path):
    proc = sphcli("run", CASE_2D, "-o", tmp_path / "r", "-q", "-v")
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "-q/--quiet and -v/--verbose" in lines[0]
    assert not (tmp_path / "r").exists()


# --- Simulation: hooks and schedules -----------------------------------------------------

class Recorder(Output):
    def __init__(self):
        self.calls: list[tuple[str, float, int]] = []

    def _rec(self, what, sim):
        self.calls.append((what, sim.t, sim.steps))

    def on_start(self, sim): self._rec("start", sim)
    def on_frame(self, sim): self._rec("frame", sim)
    def on_sample(self, sim): self._rec("sample", sim)
    def on_stepping(self, sim): self._rec("stepping", sim)
    def on_step(self, sim): self._rec("step", sim)
    def on_end(self, sim): self._rec("end", sim)


def simulate(*overrides, sample_every=None) -> tuple[Simulation, Recorder]:
    case = tiny_case(*overrides)
    model = derive(case)
    rec = Recorder()
    sim = Simulation(case, model, initial_state(case, model.bodies), threads=1, outputs=[rec],
                     sample_every=sample_every)
    sim.run()
    return sim, rec


def test_schedules_hit_exactly_in_order():
    # Frames every 0.025 s, samples every 0.01 s (not a divisor): both at their exact times.
    sim, rec = simulate("output.every=0.025", sample_every=0.01)
    assert sim.status == "completed"
    kinds = [c[0] for c in rec.calls]
    assert kinds[:4] == ["start", "frame", "sample", "stepping"] and kinds[-1] == "end"
    assert kinds.count("start") == kinds.count("stepping") == kinds.count("end") == 1
    frames = [c[1] for c in rec.calls if c[0] == "frame"]
    samples = [c[1] for c in rec.calls if c[0] == "sample"]
    # Exact equality: the loop snaps the time to k * every (a float product).
    assert frames == [k * 0.025 for k in range(4)] + [0.1]
    assert samples == [k * 0.01 for k in range(11)]
    steps = [c[2] for c in rec.calls if c[0] == "step"]
    assert steps == list(range(1, sim.steps + 1))  # on_step after every step
    assert sim.frames == 5 and sim.samples == 11
    # A frame and a sample at the same time: the frame first, at the same step.
    i = [c[:2] for c in rec.calls].index(("frame", 0.05))
    assert rec.calls[i + 1][:2] == ("sample", 0.05) and rec.calls[i + 1][2] == rec.calls[i][2]


def test_no_samples_without_sample_every():
    sim, rec = simulate()
    assert not any(c[0] == "sample" for c in rec.calls)
    assert [c[1] for c in rec.calls if c[0] == "frame"] == [0.0, 0.05, 0.1]


def test_max_steps_ends_with_a_frame_where_it_stopped():
    sim, rec = simulate("time.max_steps=30")
    assert sim.status == "stopped at time.max_steps"
    assert sim.steps == 30
    frames = [c for c in rec.calls if c[0] == "frame"]
    assert frames[-1][2] == 30 and 0 < frames[-1][1] < 0.05
    assert rec.calls[-1][0] == "end"
    s = sim.stats()
    assert s["wall_time_s"] > 0 and s["ms_per_step"]["total"] > 0
    assert math.isfinite(s["setup_time_s"])


def test_on_end_runs_for_every_output_when_one_fails():
    class Boom(Output):
        def on_frame(self, sim):
            raise OSError("disk full")

    case = tiny_case()
    model = derive(case)
    rec = Recorder()
    sim = Simulation(case, model, initial_state(case, model.bodies), threads=1,
                     outputs=[Boom(), rec])
    with pytest.raises(OSError, match="disk full"):
        sim.run()
    assert sim.status == "failed: I/O error: disk full"
    assert rec.calls[-1][0] == "end"


def test_an_error_closing_an_output_fails_the_run_and_does_not_hide_the_first():
    """An I/O error in on_end makes a finished run's status "failed: I/O error: FILE: ..."
    for the outputs after it; after a failure, a second error while closing is only
    logged, and the first one goes on."""
    class BadClose(Output):
        def on_end(self, sim):
            raise OSError(28, "No space left on device", "diag.csv")

    class Boom(Output):
        def on_frame(self, sim):
            raise OSError(5, "Input/output error", "particles.vtkhdf")

    case = tiny_case()
    model = derive(case)
    seen = []

    class Status(Output):
        def on_end(self, sim):
            seen.append(sim.status)

    sim = Simulation(case, model, initial_state(case, model.bodies), threads=1,
                     outputs=[BadClose(), Status()])
    with pytest.raises(OSError, match="No space"):
        sim.run()
    assert seen == ["failed: I/O error: diag.csv: No space left on device"]
    sim = Simulation(case, model, initial_state(case, model.bodies), threads=1,
                     outputs=[Boom(), BadClose(), Status()])
    with pytest.raises(OSError, match="Input/output error"):
        sim.run()
    assert seen[-1] == "failed: I/O error: particles.vtkhdf: Input/output error"
