"""The 3D dam break of cases/dam_break_3d.toml run by SPlisHSPlasH's DFSPH, for the time to
solution beside sphcli's (docs/dfsph.md). SPlisHSPlasH is not a dependency of sphcli: it
runs in a separate virtual environment, given by --python:

    python3 -m venv /tmp/sps && /tmp/sps/bin/pip install pysplishsplash==2.19.0
    python postprocess/bench_splishsplash.py --python /tmp/sps/bin/python [--end 1.0]

On a headless machine its import needs the system's libGLdispatch.so.0 preloaded: the
script sets LD_PRELOAD to the one ldconfig finds (or --preload PATH). OMP_WAIT_POLICY is
passive (spinning OpenMP threads on a shared machine slow every run down several times) and
OMP_NUM_THREADS is --threads.

The scene (written to --work, default a scratch folder) is the case's: the same column
(x, z, y of sphcli's x, y, z: SPlisHSPlasH's gravity is along -y), the same tank, particle
radius dx / 2 (SPlisHSPlasH's kernel support is 4 radii = 2 dx, sphcli's H = 2 dx),
DFSPH with the density and divergence tolerances of sphcli's defaults (0.1 %), its own
defaults otherwise: volume-map walls (Bender et al. 2019), standard viscosity 0.01, CFL
factor 1 with a 5 ms cap. The tank is made one spacing dx larger on each side than the case's: with
the fluid's outer particles a radius from its walls, SPlisHSPlasH logs them as inside the
boundary, and 1 cm larger (1.7 radii) its first steps took dt ten times smaller (the
volume map pushes the fluid off the walls). Prints the particles, steps, wall time from the
first step (setup, the volume map's construction, excluded), iterations per step and ms per
step.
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

DRIVER = r'''
import sys, time
import pysplishsplash as sph
scene, end, out = sys.argv[1], float(sys.argv[2]), sys.argv[3]
base = sph.Exec.SimulatorBase()
base.init(["drive", "--no-gui", "--no-initial-pause", "--stopAt", str(end), "--output-dir",
           out, scene], "drive")
st = {"steps": 0, "it": 0, "itv": 0, "t0": None, "next": 0.1}
def cb():
    sim = sph.Simulation.getCurrent(); tm = sph.TimeManager.getCurrent(); ts = sim.getTimeStep()
    if st["t0"] is None:
        st["t0"] = time.perf_counter(); st["n"] = sim.getFluidModel(0).numActiveParticles()
        st["names"] = {ts.getName(k): k for k in range(ts.numParameters())}
    st["steps"] += 1
    st["it"] += ts.getValueInt(st["names"]["iterations"])
    st["itv"] += ts.getValueInt(st["names"]["iterationsV"])
    if tm.getTime() >= st["next"]:
        print(f"  t = {tm.getTime():.3f} s: {st['steps']} steps, "
              f"{time.perf_counter() - st['t0']:.1f} s", flush=True)
        st["next"] += 0.1
base.setTimeStepCB(cb)
base.run()
wall = time.perf_counter() - st["t0"]
k = st["steps"]
print("RESULT " + repr({"particles": st["n"], "steps": k, "wall_s": wall,
      "iterations_per_step": st["it"] / k, "iterations_v_per_step": st["itv"] / k}),
      flush=True)
'''


def scene(case_path: Path, end: float, tolerance: float, tolerance_v: float) -> dict:
    """The SPlisHSPlasH scene of a sphcli 3D case with one box of fluid in a closed box."""
    from sphcli.case.load import load_case

    case = load_case(case_path)
    if case.domain.dimension != 3 or len(case.blocks) != 1:
        raise SystemExit(f"{case_path}: a 3D case with one fluid block is needed")
    lo, hi = case.domain.lower, case.domain.upper
    b = case.blocks[0]
    r = case.particles.dx / 2.0
    swap = (0, 2, 1)  # sphcli (x, y, z up) -> SPlisHSPlasH (x, y up, z)
    tank_lo = [lo[k] - 2.0 * r for k in swap]
    tank_hi = [hi[k] + 2.0 * r for k in swap]
    g = case.forces.gravity
    return {
        "Configuration": {
            "particleRadius": r, "simulationMethod": 4,
            "gravitation": [g[0], g[2], g[1]], "timeStepSize": 0.005,
            "cflMethod": 1, "cflFactor": 1, "cflMaxTimeStepSize": 0.005, "stopAt": end,
            "enablePartioExport": False, "enableVTKExport": False,
            "boundaryHandlingMethod": 2,
            "DFSPH": {"minIterations": 2, "maxIterations": 100, "maxError": 100 * tolerance,
                      "maxIterationsV": 100, "maxErrorV": 100 * tolerance_v,
                      "enableDivergenceSolver": True}},
        "Materials": [{"id": "Fluid", "density0": case.fluid.rho0, "viscosityMethod": 1,
                       "Standard viscosity": {"viscosity": 0.01}}],
        "RigidBodies": [{
            "geometryFile": "UnitBox.obj",
            "translation": [(a + c) / 2 for a, c in zip(tank_lo, tank_hi)],
            "rotationAxis": [1, 0, 0], "rotationAngle": 0,
            "scale": [c - a for a, c in zip(tank_lo, tank_hi)],
            "isDynamic": False, "isWall": True, "mapInvert": True, "mapThickness": 0.0,
            "mapResolution": [40, 30, 10]}],
        # SPlisHSPlasH puts a block's particles from start + 2 r to at most end - r (36 x 73
        # x 36 of them for the case's block, against sphcli's 37 x 74 x 37 from lower + r):
        # the block is given half a spacing more at both ends, so that both runs start from
        # the same particles at the same positions.
        "FluidBlocks": [{"denseMode": 0, "start": [b.lower[k] - r for k in swap],
                         "end": [b.upper[k] + r for k in swap]}],
    }


UNIT_BOX = """v -0.5 -0.5 -0.5
v 0.5 -0.5 -0.5
v 0.5 0.5 -0.5
v -0.5 0.5 -0.5
v -0.5 -0.5 0.5
v 0.5 -0.5 0.5
v 0.5 0.5 0.5
v -0.5 0.5 0.5
f 1 3 2
f 1 4 3
f 5 6 7
f 5 7 8
f 1 2 6
f 1 6 5
f 4 8 7
f 4 7 3
f 1 5 8
f 1 8 4
f 2 3 7
f 2 7 6
"""


def _preload() -> str | None:
    out = subprocess.run(["ldconfig", "-p"], capture_output=True, text=True).stdout
    for line in out.splitlines():
        if "libGLdispatch.so.0" in line and "=>" in line:
            return line.split("=>")[1].strip()
    return None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("case", nargs="?", default=str(REPO / "cases" / "dam_break_3d.toml"))
    ap.add_argument("--python", required=True, help="the python of a virtual environment "
                    "with pysplishsplash installed")
    ap.add_argument("--end", type=float, default=1.0)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--tolerance", type=float, default=0.001, help="density solve's mean "
                    "error (fraction; SPlisHSPlasH's maxError is in percent)")
    ap.add_argument("--tolerance-v", type=float, default=0.001)
    ap.add_argument("--preload", help="libGLdispatch.so.0 to preload (default: ldconfig's)")
    ap.add_argument("--work", type=Path, help="folder for the scene and its cache")
    a = ap.parse_args(argv)
    work = a.work or Path(tempfile.mkdtemp(prefix="sphcli-splishsplash-"))
    work.mkdir(parents=True, exist_ok=True)
    (work / "UnitBox.obj").write_text(UNIT_BOX)
    sc = work / "scene.json"
    sc.write_text(json.dumps(scene(Path(a.case), a.end, a.tolerance, a.tolerance_v), indent=1))
    (work / "driver.py").write_text(DRIVER)
    (work / "out" / "log").mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, OMP_NUM_THREADS=str(a.threads), OMP_WAIT_POLICY="passive")
    pre = a.preload or _preload()
    if pre:
        env["LD_PRELOAD"] = pre
    proc = subprocess.Popen([a.python, str(work / "driver.py"), str(sc), str(a.end),
                             str(work / "out")], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, env=env)
    result = None
    for line in proc.stdout:
        if line.startswith("RESULT "):
            import ast

            result = ast.literal_eval(line[7:])
        elif line.startswith("  t = ") or "Number of fluid particles" in line:
            print(line.rstrip(), flush=True)
    if proc.wait() != 0 or result is None:
        raise SystemExit(f"SPlisHSPlasH failed (exit {proc.returncode}); its log: "
                         f"{work / 'out' / 'log'}")
    r = result
    print(f"SPlisHSPlasH DFSPH, {Path(a.case).name} to t = {a.end:g} s, {a.threads} "
          f"thread(s): {r['particles']} particles, {r['steps']} steps, {r['wall_s']:.1f} s "
          f"(from the first step), {r['iterations_per_step']:.2f} + "
          f"{r['iterations_v_per_step']:.2f} iterations / step, "
          f"{1e3 * r['wall_s'] / r['steps']:.1f} ms / step")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
