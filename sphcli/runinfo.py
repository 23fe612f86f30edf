"""`sphcli info`: what a run directory holds, read file by file, and whether its run is alive.

Each file is read on its own: one that is missing, truncated or malformed is reported as a
problem (one line naming the file) and the rest is still described; `sphcli info` then
exits 2. Whether the run is alive comes from its lock (sphcli.io.lock): run.json says
"running" from the start of a run to its end, so after a kill -9 only the lock tells a
dead run from a live one; what is on disk (frames, diagnostics rows, the last time) says
how far it got.
"""
from __future__ import annotations

import json
import re
from pathlib import Path

from sphcli.io.lock import describe_holder, lock_state

_READ_ERRORS = (OSError, ValueError, KeyError, TypeError, IndexError, UnicodeDecodeError,
                SyntaxError)  # SyntaxError: xml.etree's ParseError


def _why(e: BaseException, path: Path | None = None) -> str:
    text = (e.strerror if isinstance(e, OSError) and e.strerror else str(e)) or type(e).__name__
    return text.removeprefix(f"{path}: ") if path is not None else text


def run_info(run_dir: Path) -> dict:
    """What `sphcli info` prints: run.json, the writer's state, and what the frame, body,
    probe and diagnostics files hold. "problems" lists each file that could not be read.
    Raises FileNotFoundError if run_dir holds none of sphcli's main files."""
    from sphcli.io.rundir import VTKHDF, Run, RunError

    run_dir = Path(run_dir)
    ls = lock_state(run_dir)
    problems: list[str] = []
    out: dict = {"run_dir": str(run_dir), "provenance": {}, "problems": problems,
                 "writer": {"state": ls.state, "holder": ls.holder}, "on_disk": {}}
    if not any((run_dir / f).is_file() for f in (VTKHDF, "run.json", "diagnostics.csv")):
        if ls.alive:  # a run starting up: nothing written yet
            out["state"] = run_state(out)
            return out
        raise FileNotFoundError(f"{run_dir}: not a sphcli run directory (no run.json, "
                                f"{VTKHDF} or diagnostics.csv)")
    rj = run_dir / "run.json"
    if rj.is_file():
        try:
            info = json.loads(rj.read_text(encoding="utf-8"))
            if not isinstance(info, dict):
                raise ValueError(f"a JSON {type(info).__name__}, not an object")
            out["provenance"] = info
        except _READ_ERRORS as e:
            problems.append(f"{rj}: unreadable ({_why(e)})")
            out["run_json_unreadable"] = True
    else:
        problems.append(f"{rj}: missing (the run did not get as far as writing it)")
    run = Run(run_dir, info=out["provenance"])
    disk: dict = {}
    if (run_dir / VTKHDF).exists():
        try:
            r = run.frames
            disk["frames"] = r.n_frames
            out["vtkhdf"] = {"frames": r.n_frames, "times": [float(x) for x in r.times],
                             "fields": list(r.field_names)}
            if r.n_frames:
                disk["t_last_frame"] = float(r.times[-1])
                pts, _ = r.frame(r.n_frames - 1)
                out["vtkhdf"]["particles_last_frame"] = int(pts.shape[0])
        except (RunError, *_READ_ERRORS) as e:
            problems.append(f"{run_dir / VTKHDF}: unreadable "
                            f"({_why(e, run_dir / VTKHDF).removeprefix('unreadable: ')})")
    if (run_dir / "particles.pvd").is_file():
        try:
            vtu = run.vtu_frames()
            out["vtu_frames"] = len(vtu)
            if vtu and "frames" not in disk:
                disk["frames"], disk["t_last_frame"] = len(vtu), vtu[-1][0]
        except _READ_ERRORS as e:
            n = _count_pvd_entries(run_dir / "particles.pvd")
            problems.append(f"{run_dir / 'particles.pvd'}: unreadable "
                            f"({_why(e, run_dir / 'particles.pvd')}); "
                            f"{n} complete entries in it")
    if (run_dir / "diagnostics.csv").is_file():
        try:
            d = run.diagnostics()
            rows = len(next(iter(d.values()))) if d else 0
            disk["diagnostics_rows"] = rows
            if rows:
                disk["t_last_row"] = float(d["time"][-1]) if "time" in d else None
                disk["step_last_row"] = int(d["step"][-1]) if "step" in d else None
                if "wall_time" in d:
                    disk["wall_time_last_row"] = float(d["wall_time"][-1])
        except (RunError, *_READ_ERRORS) as e:
            problems.append(f"{run_dir / 'diagnostics.csv'}: unreadable ({_why(e)})")
    out["on_disk"] = disk
    try:
        bodies = run.bodies()
        if bodies is not None:
            out["bodies"] = bodies
    except _READ_ERRORS as e:
        problems.append(f"{run_dir / 'bodies.h5'}: unreadable ({_why(e)})")
    try:
        probes = run.probes()
    except ValueError:  # no header yet: a run that stopped while creating it
        probes = {}
    except _READ_ERRORS as e:
        problems.append(f"{run_dir / 'probes.csv'}: unreadable ({_why(e)})")
        probes = None
    if probes is not None:
        out["probes"] = {"columns": list(probes)[2:],
                         "samples": len(next(iter(probes.values()))) if probes else 0}
    out["checkpoints"] = _checkpoints(run_dir, problems)
    out["state"] = run_state(out)
    return out


def _checkpoints(run_dir: Path, problems: list[str]) -> list[dict]:
    """The checkpoint files and what each holds (t, step, frames, writer's version): what
    `sphcli run --resume` would start from. Their checksums are verified by the resume."""
    from sphcli import checkpoint as ckpt

    found = []
    for name in (ckpt.CHECKPOINT, ckpt.PREVIOUS):
        path = run_dir / name
        if not path.exists():
            continue
        meta = ckpt.peek_file(path)
        if meta is None:
            problems.append(f"{path}: unreadable (a resume uses the other checkpoint, if any)")
            continue
        found.append({"file": name, "t": meta.get("t"), "step": meta.get("steps"),
                      "frames": meta.get("frames"), "sphcli_version": meta.get("sphcli_version"),
                      "status": meta.get("status")})
    return found


def _count_pvd_entries(path: Path) -> int:
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError:
        return 0
    return len(re.findall(r"<DataSet\b[^>]*/>", text))


def run_state(r: dict) -> str:
    """One line: how the run ended, or that it is alive, or that it died (from the lock)."""
    status = r["provenance"].get("status")
    w = r["writer"]
    if w["state"] == "alive":
        return f"running ({describe_holder(w['holder'])}; alive: it holds the lock)"
    if r.get("run_json_unreadable"):
        return (f"unknown (run.json is unreadable; no process holds the lock); on disk: "
                f"{_on_disk(r['on_disk'])}")
    if status == "running" or status is None:
        why = ("run.json says running but no process holds the lock" if status == "running"
               else "no status in run.json and no process holds the lock")
        if w["state"] == "none":
            why += " (no lock file: a run of an sphcli without locks, or its end not recorded)"
        elif w["holder"]:
            why += f"; it was {describe_holder(w['holder'])}"
        return f"killed or crashed ({why}); on disk: {_on_disk(r['on_disk'])}"
    return str(status)


def _on_disk(d: dict) -> str:
    parts = []
    if "frames" in d:
        text = f"{d['frames']} frames"
        if d.get("t_last_frame") is not None:
            text += f" to t = {d['t_last_frame']:g} s"
        parts.append(text)
    if "diagnostics_rows" in d:
        text = f"{d['diagnostics_rows']} diagnostics rows"
        if d.get("t_last_row") is not None:
            text += f" to t = {d['t_last_row']:g} s (step {d.get('step_last_row')})"
        parts.append(text)
    return ", ".join(parts) or "no frames"


def format_info(r: dict) -> str:
    p = r["provenance"]
    d = r.get("on_disk", {})
    lines = [f"run {r['run_dir']}"]
    if p.get("case"):
        lines.append(f"  case        {p.get('case')}  ({p.get('case_file', '')})")
    lines.append(f"  status      {r['state']}")
    if p.get("particles") is not None:
        lines.append(f"  particles   {p.get('particles')} ({p.get('dimension')}D), "
                     f"dx {p.get('dx')}")
    if p.get("steps") is not None:
        lines.append(f"  steps       {p.get('steps')}, simulated to t = {p.get('t_end')}")
        lines.append(f"  wall time   {p.get('wall_time_s') or 0:.1f} s, "
                     f"{(p.get('particle_steps_per_s') or 0) / 1e6:.2f} M particle-steps/s, "
                     f"{p.get('threads')} threads")
    elif d.get("step_last_row") is not None:  # not finished: what the diagnostics say
        wall = d.get("wall_time_last_row")
        lines.append(f"  steps       {d['step_last_row']} at the last diagnostics row, "
                     f"t = {d['t_last_row']:g} s (not finished)")
        if wall is not None:
            lines.append(f"  wall time   {wall:.1f} s at the last diagnostics row"
                         + (f", {p['threads']} threads" if p.get("threads") else ""))
    if p.get("versions"):
        lines.append("  versions    " + ", ".join(f"{k} {v}" for k, v in p["versions"].items()))
    v = r.get("vtkhdf")
    if v:
        t = v["times"]
        lines.append(f"  frames      {v['frames']} in particles.vtkhdf"
                     + (f", t = {t[0]:g} .. {t[-1]:g} s" if t else ""))
        lines.append(f"  fields      {', '.join(v['fields'])}")
    if "vtu_frames" in r:
        lines.append(f"  vtu         {r['vtu_frames']} frames indexed by particles.pvd")
    for name, b in r.get("bodies", {}).items():
        lines.append(f"  body        {name}: {b['role']}, {b['motion']}, {b['frames']} frames "
                     f"in bodies.h5 / bodies.csv")
    if "probes" in r:
        pr = r["probes"]
        lines.append(f"  probes      {pr['samples']} samples of {', '.join(pr['columns'])} "
                     f"in probes.csv")
    for c in r.get("checkpoints", []):
        lines.append(f"  checkpoint  {c['file']}: t = {c['t']:.6g} s, step {c['step']}, "
                     f"{c['frames']} frames (sphcli {c['sphcli_version']})")
    for problem in r.get("problems", []):
        lines.append(f"  problem     {problem}")
    return "\n".join(lines)
