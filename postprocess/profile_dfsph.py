"""Per-kernel wall time of sphcli's DFSPH step (docs/dfsph.md, "Where the step goes"): runs a
case with solver.scheme = "dfsph" to --end, times every numba pass of
sphcli.schemes.dfsph_kernels between --start and --end, and prints their share.

    python postprocess/profile_dfsph.py cases/dam_break_3d.toml --start 0.75 --end 0.85 \\
        --threads 2 --set container.boundary_layers=2 --set particles.dx=0.04
"""
from __future__ import annotations

import argparse
import collections
import time

PASSES = ("build_pairs", "densities", "rate_update", "reduce_parts", "apply_kappa",
          "boundary_weights", "boundary_kappa", "sort_cells_by_x", "viscous_forces",
          "kick_fluid", "total_acc", "speed_max_fluid", "pressure_of")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("case")
    ap.add_argument("--start", type=float, default=0.0, help="simulated time to start timing")
    ap.add_argument("--end", type=float, default=0.1)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE")
    a = ap.parse_args(argv)
    from sphcli import parallel
    from sphcli.case.load import load_case
    from sphcli.model import derive
    from sphcli.schemes import SCHEMES
    from sphcli.schemes import dfsph_kernels as dk
    from sphcli.state import initial_state

    case = load_case(a.case, ['solver.scheme="dfsph"', *a.sets])
    parallel.configure()
    parallel.start_pool()
    model = derive(case)
    s = SCHEMES["dfsph"].build(case, model, initial_state(case, model.bodies,
                                                          model.hydrostatics), a.threads)
    spent: dict[str, float] = collections.defaultdict(float)
    calls: collections.Counter = collections.Counter()
    for name in PASSES:
        f = getattr(dk, name)

        def timed(*args, _f=f, _n=name):
            t0 = time.perf_counter()
            r = _f(*args)
            spent[_n] += time.perf_counter() - t0
            calls[_n] += 1
            return r

        setattr(dk, name, timed)
    s.step()
    s.step()  # compiled (or loaded from the cache)
    while s.t < a.start:
        s.step()
    spent.clear()
    calls.clear()
    steps0, its0 = s.steps, list(s.iterations_total)
    t0 = time.perf_counter()
    while s.t < a.end:
        s.step()
    wall = time.perf_counter() - t0
    k = s.steps - steps0
    print(f"{s.n} particles ({int((s.kind == 0).sum())} fluid), {k} steps from t = {a.start:g} "
          f"to {s.t:.3f} s on {a.threads} thread(s): {1e3 * wall / k:.1f} ms a step, "
          f"{(s.iterations_total[0] - its0[0]) / k:.2f} + "
          f"{(s.iterations_total[1] - its0[1]) / k:.2f} iterations a step")
    for name, v in sorted(spent.items(), key=lambda x: -x[1]):
        print(f"  {name:16s} {v:8.2f} s {100 * v / wall:5.1f} %  {calls[name]:6d} calls "
              f"{1e3 * v / calls[name]:8.2f} ms a call")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
