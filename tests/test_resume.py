"""`sphcli run --resume`: a run killed (kill -9 at random wall times, frame writes
included), crashed, interrupted or with a corrupt checkpoint, carried on from its last
checkpoint, is bit-identical in every dataset to the run that was never stopped (same
threads), for a WCSPH dam break and a case with a free rigid body; --end-time extends a
finished run; what cannot be resumed is refused (exit 2); `sphcli sweep --resume` resumes
an unfinished member from its checkpoint.

Times are binary fractions (output.every 2^-6 s, probes 2^-7 s, the end 2^-4 s) so that
a run ended at a frame time and extended is the run that went on (the frame grid
k * every hits the old end exactly)."""
from __future__ import annotations

import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from runcompare import differences
from sphcli import checkpoint as ckpt
from sphcli import simulation
from sphcli.case import load_case
from sphcli.cli import cli
from sphcli.simulation import Interrupted, run_case
from timeouts import scaled

REPO = Path(__file__).resolve().parents[1]
CASE_2D = REPO / "cases" / "dam_break_2d.toml"
CASE_BOX = REPO / "cases" / "floating_box_2d.toml"
END = 0.0625
TIMES = (f"time.end={END}", "output.every=0.015625", "output.probe_every=0.0078125",
         "output.checkpoint_every=0.01")
# ~300 particles (dam break, vtkhdf + vtu + probes), ~700 with a free box of 2 layers of
# boundary particles (vtkhdf + vtu, bodies.csv/.h5/surfaces): seconds each.
CASES = {
    "dam_break": (CASE_2D, ("particles.dx=0.1", *TIMES)),
    "floating_box": (CASE_BOX, ("particles.dx=0.04", *TIMES)),
}
# One thread: on a loaded machine a second one mostly spins (results are bit-identical
# across thread counts anyway; a resumed run takes the checkpoint's by default).
THREADS = 1


class Crash(BaseException):
    """Stands for the process dying mid-run (not an Exception: nothing catches it)."""


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """Each case run once, uninterrupted."""
    base = tmp_path_factory.mktemp("reference")
    runs = {}
    for name, (path, sets) in CASES.items():
        run_case(load_case(path, sets), base / name, threads=THREADS)
        runs[name] = base / name
    return runs


def _crash_at(monkeypatch, step: int):
    orig = simulation.ProgressOutput.on_step

    def on_step(self, sim):
        orig(self, sim)
        if sim.steps == step:
            raise Crash

    monkeypatch.setattr(simulation.ProgressOutput, "on_step", on_step)


def _crashed_run(tmp_path, monkeypatch, name, step) -> Path:
    path, sets = CASES[name]
    out = tmp_path / name
    _crash_at(monkeypatch, step)
    with pytest.raises(Crash):
        run_case(load_case(path, sets), out, threads=THREADS)
    monkeypatch.undo()
    return out


def _steps(run_dir: Path) -> int:
    return json.loads((run_dir / "run.json").read_text())["steps"]


@pytest.mark.parametrize("name", list(CASES))
def test_resume_after_a_crash_is_bit_identical(name, reference, tmp_path, monkeypatch):
    out = _crashed_run(tmp_path, monkeypatch, name, _steps(reference[name]) * 2 // 3)
    ck = ckpt.load(out)
    assert 0 < ck.t < END and ck.meta["status"] == "running"
    res = simulation.resume_run(out)
    assert res.status == "completed" and res.t == END
    assert differences(reference[name], out) == []
    info = json.loads((out / "run.json").read_text())
    assert info["status"] == "completed" and info["steps"] == _steps(reference[name])
    (r,) = info["resumes"]
    assert r["from_t"] == ck.t and r["from_step"] == ck.steps and r["status"] == "completed"
    assert "resuming" in (out / "run.log").read_text()


def _disk_full(*a, **k):
    raise OSError(28, "No space left on device", "vtu/particles_000005.vtu")


@pytest.mark.parametrize("name, where, nth, error", [
    ("dam_break", "vtkhdf._put", 7, Crash),
    ("floating_box", "bodies.write_vtu", 1, Crash),
    ("dam_break", "vtu.write_vtu", 1, OSError),
])
def test_resume_after_a_death_inside_a_frame_write(name, where, nth, error, reference,
                                                   tmp_path, monkeypatch):
    """Torn frames: the process dies half-way through writing particles.vtkhdf (datasets
    grown, NSteps not), or a body's surface file after its bodies.csv rows and bodies.h5
    entries; or a frame's VTU file fails on a full disk (the run stops, exit 1): the resume
    cuts them away and writes them again."""
    import sphcli.io.bodies as bodies_io
    import sphcli.io.vtkhdf as vtkhdf
    import sphcli.io.vtu as vtu

    module = {"vtkhdf": vtkhdf, "bodies": bodies_io, "vtu": vtu}[where.split(".")[0]]
    attr = where.split(".")[1]
    path, sets = CASES[name]
    half = _steps(reference[name]) // 2
    armed = {"on": False, "calls": 0}
    orig_step, orig = simulation.ProgressOutput.on_step, getattr(module, attr)

    def on_step(self, sim):
        orig_step(self, sim)
        armed["on"] = sim.steps >= half

    def dying(*a, **k):
        if armed["on"]:
            armed["calls"] += 1
            if armed["calls"] == nth:
                if error is OSError:
                    _disk_full()
                raise Crash
        return orig(*a, **k)

    monkeypatch.setattr(simulation.ProgressOutput, "on_step", on_step)
    monkeypatch.setattr(module, attr, dying)
    out = tmp_path / name
    with pytest.raises(error):
        run_case(load_case(path, sets), out, threads=THREADS)
    monkeypatch.undo()
    assert differences(reference[name], out) != []  # a torn frame on disk
    assert json.loads((out / "run.json").read_text())["status"].startswith("failed: ")
    simulation.resume_run(out)
    assert differences(reference[name], out) == []


def _kill_trial(src: Path, sets, out: Path, delay: float) -> bool:
    """Start `sphcli run`, SIGKILL it `delay` s after its first checkpoint; True if it was
    killed (False: it finished first)."""
    cmd = [sys.executable, "-m", "sphcli", "run", str(src), "-o", str(out), "-q",
           "--threads", str(THREADS)] + [a for s in sets for a in ("--set", s)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + scaled(120)
        while not (out / ckpt.CHECKPOINT).exists():
            assert proc.poll() is None, "the run ended before its first checkpoint"
            assert time.monotonic() < deadline, "no checkpoint"
            time.sleep(0.005)
        time.sleep(delay)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait()
    # Killed while running, or (run.json written) already done with the run.
    return json.loads((out / "run.json").read_text())["status"] == "running"


def _kill_and_resume(name, reference, tmp_path, fractions):
    """Kill trials at these fractions of the reference run's stepping wall time after the
    first checkpoint (at 16 % of the run), so that on any machine most land mid-run."""
    path, sets = CASES[name]
    info = json.loads((reference[name] / "run.json").read_text())
    stepping = info["wall_time_s"] - info["setup_time_s"]
    killed = 0
    for k, delay in enumerate(f * stepping for f in fractions):
        out = tmp_path / f"{name}_{k}"
        if _kill_trial(path, sets, out, delay):
            killed += 1
            simulation.resume_run(out)
        assert differences(reference[name], out) == [], f"trial {k}: killed at +{delay:.3f} s"
    return killed


# Frames every 2^-6 s of ~40 steps: a good part of the wall time is frame writing, and
# random kill times land in it as well as in steps and checkpoint writes.
@pytest.mark.parametrize("name", list(CASES))
def test_resume_after_kill_9(name, reference, tmp_path):
    assert _kill_and_resume(name, reference, tmp_path, [0.4]) == 1


@pytest.mark.slow
@pytest.mark.parametrize("name", list(CASES))
def test_resume_after_kill_9_at_random_times(name, reference, tmp_path):
    rng = random.Random(11)
    assert _kill_and_resume(name, reference, tmp_path,
                            [rng.uniform(0.0, 0.8) for _ in range(6)]) >= 3


def test_resume_after_interrupt_from_the_stop(reference, tmp_path, monkeypatch):
    """SIGINT stops at a step boundary and checkpoints there: nothing is redone."""
    path, sets = CASES["dam_break"]
    orig = simulation.ProgressOutput.on_step

    def on_step(self, sim):
        orig(self, sim)
        if sim.steps == 77:
            os.kill(os.getpid(), signal.SIGINT)

    monkeypatch.setattr(simulation.ProgressOutput, "on_step", on_step)
    with pytest.raises(Interrupted):
        run_case(load_case(path, sets), tmp_path / "r", threads=THREADS)
    monkeypatch.undo()
    ck = ckpt.load(tmp_path / "r")
    assert ck.steps == 77 and ck.meta["status"] == "interrupted"
    res = CliRunner().invoke(cli, ["run", "--resume", str(tmp_path / "r"), "-q"])
    assert res.exit_code == 0, res.output
    assert differences(reference["dam_break"], tmp_path / "r") == []


def test_resume_from_the_previous_checkpoint_if_the_last_is_corrupt(reference, tmp_path,
                                                                    monkeypatch):
    out = _crashed_run(tmp_path, monkeypatch, "floating_box",
                       _steps(reference["floating_box"]) * 3 // 4)
    prev_t = ckpt.read(out / ckpt.PREVIOUS).t
    data = bytearray((out / ckpt.CHECKPOINT).read_bytes())
    data[len(data) // 2] ^= 0x55
    (out / ckpt.CHECKPOINT).write_bytes(bytes(data))
    res = CliRunner().invoke(cli, ["run", "--resume", str(out)])
    assert res.exit_code == 0, res.output
    assert "checkpoint.h5: " in res.output and "using the previous checkpoint" in res.output
    assert json.loads((out / "run.json").read_text())["resumes"][0]["from_t"] == prev_t
    assert differences(reference["floating_box"], out) == []


def test_end_time_extends_a_finished_run(reference, tmp_path):
    path, sets = CASES["dam_break"]
    out = tmp_path / "short"
    run_case(load_case(path, sets + (f"time.end={END / 2}",)), out, threads=THREADS)
    assert ckpt.load(out).meta["status"] == "completed"
    res = CliRunner().invoke(cli, ["run", "--resume", str(out), "-q"])
    assert res.exit_code == 2 and "is finished" in res.output and "--end-time" in res.output
    res = CliRunner().invoke(cli, ["run", "--resume", str(out), "--end-time", str(END), "-q"])
    assert res.exit_code == 0, res.output
    assert differences(reference["dam_break"], out) == []
    assert load_case(out / "case.toml").time.end == END


def test_refusals(reference, tmp_path):
    run = CliRunner()
    # no checkpoint
    bare = tmp_path / "bare"
    bare.mkdir()
    shutil.copy(reference["dam_break"] / "case.toml", bare / "case.toml")
    res = run.invoke(cli, ["run", "--resume", str(bare)])
    assert res.exit_code == 2 and "no checkpoint" in res.output
    # not a run directory
    res = run.invoke(cli, ["run", "--resume", str(tmp_path)])
    assert res.exit_code == 2 and "no case.toml" in res.output
    # another case
    other = tmp_path / "other"
    shutil.copytree(reference["dam_break"], other)
    text = (other / "case.toml").read_text()
    (other / "case.toml").write_text(text.replace("rho0 = 1000.0", "rho0 = 999.0"))
    res = run.invoke(cli, ["run", "--resume", str(other), "--end-time", "1"])
    assert res.exit_code == 2 and "another case" in res.output
    # an end before the checkpoint
    res = run.invoke(cli, ["run", "--resume", str(reference["dam_break"]), "--end-time",
                           "0.01"])
    assert res.exit_code == 2 and "before the checkpoint" in res.output
    # options that do not go with it
    res = run.invoke(cli, ["run", str(CASE_2D), "--resume", str(other)])
    assert res.exit_code == 2 and "CASE_FILE cannot be given" in res.output
    res = run.invoke(cli, ["run", "--resume", str(other), "--set", "fluid.c0=1"])
    assert res.exit_code == 2 and "--set cannot be given" in res.output
    # a run that is still running: a live process holds the run directory's lock
    live = tmp_path / "live"
    shutil.copytree(reference["dam_break"], live)
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time\nfrom sphcli.io.lock import RunLock\n"
         "lock = RunLock(sys.argv[1])\nlock.__enter__()\nprint('held', flush=True)\n"
         "time.sleep(120)", str(live)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        res = run.invoke(cli, ["run", "--resume", str(live), "--end-time", "1"])
        assert res.exit_code == 2, res.output
        assert f"another sphcli is writing this run directory (process {holder.pid}" \
            in res.output
    finally:
        holder.kill()
        holder.wait()
    # nothing was touched by a refusal
    assert differences(reference["dam_break"], other) == []


def test_sweep_resume_resumes_an_unfinished_member(reference, tmp_path, monkeypatch):
    from sphcli.sweep import load_study
    from sphcli.sweep.driver import format_plan, is_resumable, make_plan, run_sweep

    path, sets = CASES["dam_break"]
    lines = "\n".join(f'"{s.split("=")[0]}" = {s.split("=", 1)[1]}' for s in sets
                      if not s.startswith("time.end"))
    (tmp_path / "study.toml").write_text(
        f'case = "{path}"\nthreads = {THREADS}\n[set]\n{lines}\n'
        f'[parameters]\n"time.end" = [{END}]\n')
    study = load_study(tmp_path / "study.toml")
    plan = make_plan(study, tmp_path / "out")
    (member,) = plan.members
    run_dir = plan.run_dir(member)
    _crash_at(monkeypatch, _steps(reference["dam_break"]) // 2)
    with pytest.raises(Crash):
        run_case(load_case(path, member.overrides), run_dir, threads=THREADS)
    monkeypatch.undo()
    assert is_resumable(study, member, run_dir)
    assert "resumed from its checkpoint" in format_plan(plan, resume=True)
    summary = run_sweep(plan, workers=1, resume=True, quiet=True, warn=lambda s: None)
    assert summary.all_ok()
    info = json.loads((run_dir / "run.json").read_text())
    assert info["status"] == "completed" and len(info["resumes"]) == 1
    assert differences(reference["dam_break"], run_dir) == []
    assert not is_resumable(study, member, run_dir)  # finished now: reused next time


@pytest.mark.slow  # 2 threads: on a loaded machine the second one mostly spins (minutes)
def test_results_do_not_depend_on_threads_even_across_a_resume(reference, tmp_path,
                                                              monkeypatch):
    """A 1-thread run crashed and resumed on 2 threads: the same bits as the 1-thread
    reference in the frames and probes (every pass gathers per particle in a fixed
    order). diagnostics.csv's global sums are parallel reductions, whose order follows the
    threads: equal to rounding only."""
    out = _crashed_run(tmp_path, monkeypatch, "dam_break",
                       _steps(reference["dam_break"]) // 3)
    simulation.resume_run(out, threads=2)
    assert differences(reference["dam_break"], out, skip=("diagnostics.csv",)) == []
    from sphcli.io import read_diagnostics

    a = read_diagnostics(reference["dam_break"] / "diagnostics.csv")
    b = read_diagnostics(out / "diagnostics.csv")
    for col in a:
        if col != "wall_time":
            np.testing.assert_allclose(b[col], a[col], rtol=1e-12, atol=1e-9, err_msg=col)
    assert json.loads((out / "run.json").read_text())["resumes"][0]["threads"] == 2


def test_checkpoints_change_no_result_and_max_steps_checkpoints(reference, tmp_path):
    """A checkpoint after nearly every step (checkpoint_wall tiny): the same bits as the
    reference, which wrote a few. time.max_steps stops cleanly with a checkpoint there, and
    a resume of it is refused (nothing to do)."""
    path, sets = CASES["dam_break"]
    out = tmp_path / "often"
    run_case(load_case(path, sets + ("output.checkpoint_wall=1e-9",)), out, threads=THREADS)
    info = json.loads((out / "run.json").read_text())
    assert info["checkpoints"] >= info["steps"] > 0
    assert differences(reference["dam_break"], out) == []
    stopped = tmp_path / "stopped"
    run_case(load_case(path, sets + ("time.max_steps=30",)), stopped, threads=THREADS)
    ck = ckpt.load(stopped)
    assert ck.steps == 30 and ck.meta["status"] == "stopped at time.max_steps"
    res = CliRunner().invoke(cli, ["run", "--resume", str(stopped)])
    assert res.exit_code == 2 and "time.max_steps" in res.output


def test_info_lists_checkpoints_and_another_version_is_warned(reference, tmp_path, monkeypatch,
                                                              caplog):
    """`sphcli info` shows what a resume would start from; a checkpoint of another sphcli
    version resumes with a warning that bit-identity is not guaranteed."""
    from sphcli.runinfo import format_info, run_info

    out = _crashed_run(tmp_path, monkeypatch, "dam_break", _steps(reference["dam_break"]) * 2 // 3)
    r = run_info(out)
    files = [c["file"] for c in r["checkpoints"]]
    assert files[0] == ckpt.CHECKPOINT
    newest = r["checkpoints"][0]
    assert newest["t"] == ckpt.load(out).t and newest["step"] == ckpt.load(out).steps
    assert f"checkpoint  {ckpt.CHECKPOINT}: t = {newest['t']:.6g} s" in format_info(r)
    (out / ckpt.PREVIOUS).write_bytes(b"not HDF5")
    r = run_info(out)
    assert [c["file"] for c in r["checkpoints"]] == [ckpt.CHECKPOINT]
    assert any(ckpt.PREVIOUS in p and "unreadable" in p for p in r["problems"])
    monkeypatch.setattr(simulation, "__version__", "0.0.other")
    with caplog.at_level("WARNING"):
        simulation.resume_run(out, threads=THREADS)
    said = [m.getMessage() for m in caplog.records if "resumed by sphcli 0.0.other" in
            m.getMessage()]
    assert len(said) == 1 and "not guaranteed to be bit-identical" in said[0]
