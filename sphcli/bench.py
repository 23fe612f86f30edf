"""`sphcli bench`: wall time per phase of the SPH step for several thread counts, laid out
like Table 3 of the article (rows: threads; columns: phases), and particle-steps/s."""
from __future__ import annotations

import dataclasses
import tempfile
import time
from pathlib import Path

import numba
import numpy as np

from sphcli import parallel
from sphcli.case import Case
from sphcli.grid import count_neighbours
from sphcli.io import WRITERS
from sphcli.model import derive
from sphcli.schemes import SCHEMES
from sphcli.solver import PHASES, Solver
from sphcli.state import initial_state

WARMUP_STEPS = 3


def _output_ms(case: Case, solver: Solver) -> float:
    """Wall time of writing one frame in the case's formats (to a scratch folder)."""
    points, fields = solver.frame()
    with tempfile.TemporaryDirectory(prefix="sphcli-bench-") as tmp:
        writers = [WRITERS[f](Path(tmp), solver.model.dim, {}, compression=case.output.compression)
                   for f in case.output.formats]
        t0 = time.perf_counter()
        for k in range(3):
            for w in writers:
                w.write(float(k), k, points, fields)
        ms = (time.perf_counter() - t0) / 3 * 1e3
        for w in writers:
            w.close()
    return ms


def run_bench(case: Case, thread_counts: list[int], steps: int) -> dict:
    parallel.configure()  # the default layer, unless the caller chose one or the pool runs
    parallel.start_pool()
    model = derive(case)
    init = initial_state(case, model.bodies, model.hydrostatics)
    pos0, vel0 = init.pos, init.vel
    n = pos0.shape[1]
    maxt = numba.config.NUMBA_NUM_THREADS
    results = []
    nb_per_particle = None
    for threads in thread_counts:
        if threads > maxt:
            raise ValueError(f"--threads {threads}: more than the {maxt} this machine offers")
        # The case's scheme (sphcli.schemes), on copies of the initial arrays.
        fresh = dataclasses.replace(init, pos=pos0.copy(), vel=vel0.copy())
        s = SCHEMES[case.solver.scheme].build(case, model, fresh, threads)
        for _ in range(WARMUP_STEPS):  # compile / load from cache, settle the caches
            s.step()
        s.timers = dict.fromkeys(PHASES, 0.0)
        its0 = sum(getattr(s, "iterations_total", (0, 0)))
        t0 = time.perf_counter()
        dts = []
        for _ in range(steps):
            dts.append(s.step())
        wall = time.perf_counter() - t0
        # DFSPH: the Jacobi iterations of both solves per step (its "forces" phase is
        # the solves, the viscous forces and the factors' use: ms per iteration from it)
        its = (sum(s.iterations_total) - its0) / steps if hasattr(s, "iterations_total") \
            else None
        if nb_per_particle is None:
            s.compute()
            nb_per_particle = count_neighbours(s.pos, s.grid.cell_start, model.grid.dims,
                                               model.grid.periodic, model.grid.box,
                                               model.H) / n
        ms = {p: 1e3 * s.timers[p] / steps for p in PHASES}
        out_frame_ms = _output_ms(case, s)
        # Frames per step at the case's output interval and the measured mean dt.
        steps_per_frame = max(case.output.every / float(np.mean(dts)), 1.0)
        ms["output"] = out_frame_ms / steps_per_frame
        ms["total"] = 1e3 * wall / steps + ms["output"]
        psps = n * steps / wall
        results.append({
            "threads": threads,
            "particle_steps_per_s": psps,
            "pair_interactions_per_s": psps * nb_per_particle,
            "ms_per_step": ms,
            "output_ms_per_frame": out_frame_ms,
            "steps_per_frame": steps_per_frame,
            "iterations_per_step": its,
            "ms_per_iteration": (ms["forces"] / its if its else None),
        })
    return {
        "case": case.meta.name, "particles": n, "dimension": model.dim,
        "h_over_dx": case.particles.h_over_dx, "kernel": case.particles.kernel,
        "search": case.particles.search, "scheme": case.solver.scheme,
        "precision": "float64", **parallel.in_use(),
        "neighbours_per_particle": nb_per_particle, "steps": steps, "results": results,
    }


def format_bench(res: dict) -> str:
    cols = list(PHASES) + ["output", "total"]
    lines = [
        f"sphcli bench: {res['case']}: {res['particles']} particles ({res['dimension']}D), "
        f"{res['scheme']}, "
        f"{res['kernel']}, H = {res['h_over_dx']:g} dx, {res['neighbours_per_particle']:.1f} "
        f"neighbours/particle, {res['search']} stencil, {res['precision']}, "
        f"{res['steps']} steps, threading layer {res['threading_layer']}"
        + (f" (OMP_WAIT_POLICY {res['omp_wait_policy']}, GOMP_SPINCOUNT "
           f"{res['omp_spin_count']})" if res["omp_wait_policy"] else ""),
        "wall time per step (ms)",
        f"{'threads':>8} " + " ".join(f"{c:>11}" for c in cols) + f" {'M part-steps/s':>15}"
        f" {'M pairs/s':>10}",
    ]
    for r in res["results"]:
        ms = r["ms_per_step"]
        lines.append(f"{r['threads']:>8} " + " ".join(f"{ms[c]:>11.3f}" for c in cols)
                     + f" {r['particle_steps_per_s'] / 1e6:>15.2f}"
                     f" {r['pair_interactions_per_s'] / 1e6:>10.1f}")
    for r in res["results"]:
        if r.get("iterations_per_step") is not None:
            lines.append(f"{r['threads']:>8} threads: {r['iterations_per_step']:.2f} solver "
                         f"iterations per step (density + divergence), "
                         f"{r['ms_per_iteration']:.3f} ms per iteration (the forces phase "
                         "over them)")
    lines.append("(output: one frame's write time spread over the steps between frames at "
                 "output.every; part-steps/s excludes it)")
    return "\n".join(lines)
