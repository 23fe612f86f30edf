"""Strong scaling of an MPI run on one machine: the same case and steps in one process with
1 thread, over 2 MPI ranks with 1 thread each (mpiexec -n 2), and in one process with 2
threads, printing particle-steps/s of each (the stepping after setup, from run.json) and
the machine's load (`uptime`) before and after (docs/mpi.md).

    python postprocess/bench_mpi.py [CASE] [--steps 300] [--ranks 2] [--set KEY=VALUE ...]

CASE defaults to cases/dam_break_3d.toml at dx = 0.05 m (about 16 000 particles). mpiexec
is the one beside this Python (the mpi extra). The runs go to a scratch folder (--keep DIR
keeps them). A shared machine's figures are not facts: report them with the load printed.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent


def _uptime() -> str:
    try:
        return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    except OSError:
        return "load: " + " ".join(f"{x:.2f}" for x in os.getloadavg())


def _run(case: Path, out: Path, *, ranks: int, threads: int, steps: int,
         sets: list[str]) -> dict:
    cmd = [str(BIN / "sphcli"), "run", str(case), "-o", str(out), "--overwrite", "-q",
           "--threads", str(threads), "--set", f"time.max_steps={steps}",
           "--set", "time.end=100", "--set", "output.every=100",
           "--set", 'output.formats=["vtkhdf"]']
    for s in sets:
        cmd += ["--set", s]
    if ranks > 1:
        cmd = [str(BIN / "mpiexec"), "-n", str(ranks), *cmd]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        sys.exit(f"bench_mpi: {' '.join(cmd)} failed ({r.returncode}):\n{r.stderr}")
    return json.loads((out / "run.json").read_text())


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("case", nargs="?", default=str(REPO / "cases" / "dam_break_3d.toml"))
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--ranks", type=int, default=2)
    ap.add_argument("--set", dest="sets", action="append", default=None,
                    metavar="KEY=VALUE", help="case overrides (default particles.dx=0.05)")
    ap.add_argument("--keep", type=Path, help="keep the run directories in this folder")
    a = ap.parse_args(argv)
    sets = a.sets if a.sets is not None else ["particles.dx=0.05"]
    print(f"before: {_uptime()}")
    with tempfile.TemporaryDirectory() as tmp:
        root = a.keep or Path(tmp)
        runs = [("1 process, 1 thread", 1, 1), (f"{a.ranks} MPI ranks, 1 thread each",
                                                 a.ranks, 1),
                (f"1 process, {a.ranks} threads", 1, a.ranks)]
        rows = []
        for label, ranks, threads in runs:
            info = _run(Path(a.case), root / f"r{ranks}_t{threads}", ranks=ranks,
                        threads=threads, steps=a.steps, sets=sets)
            rows.append((label, info))
    base = rows[0][1]["particle_steps_per_s"]
    print(f"{Path(a.case).name} ({' '.join(sets)}): {rows[0][1]['particles']} particles, "
          f"{a.steps} steps")
    print(f"{'run':<28} {'particle-steps/s':>17} {'speed-up':>9} {'ms/step':>9}")
    for label, info in rows:
        psps = info["particle_steps_per_s"]
        print(f"{label:<28} {psps:>17.4g} {psps / base:>9.2f} "
              f"{info['ms_per_step']['total']:>9.2f}")
        d = info.get("decomposition")
        if d:
            print(f"{'':<28} ghosts per rank {d['ghosts_per_rank']}, exchange "
                  f"{d['exchange_s']:.2f} s, rebalances {d['rebalances']}")
    print(f"after: {_uptime()}")


if __name__ == "__main__":
    main()
