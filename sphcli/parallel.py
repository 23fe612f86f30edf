"""numba's threading layer and the OpenMP wait policy: chosen once per process, before the
first parallel kernel starts numba's thread pool, and recorded in run.json.

numba runs ``prange`` loops on one of three thread pools, its *threading layers*: OpenMP
(GNU libgomp), Intel TBB (when the ``tbb`` package is installed and its library can be
loaded) or its own ``workqueue``. OpenMP's worker threads spin while they wait for the next
parallel region (``OMP_WAIT_POLICY=active``, and for a while under libgomp's default): on a
machine where other processes compete for the cores the spinning threads take the cores
from the thread that has work, and a 2-thread run becomes many times slower than a 1-thread
one. docs/performance.md has the measurements behind the default chosen here.

What the choice changes is only which threads run the loops: every loop's work is split
into the same fixed pieces whatever the pool (sphcli's passes hand out their own groups of
cells), so the results are bit-identical across layers and thread counts.

The layer is set through ``numba.config.THREADING_LAYER`` and the wait policy through
``OMP_WAIT_POLICY`` in the environment, which libgomp reads once, when it is loaded: both
only take effect before numba first launches its pool (``configure`` checks that).
"""
from __future__ import annotations

import os
from dataclasses import dataclass

ENV_LAYER = "SPHCLI_THREADING_LAYER"
# libgomp's spins before a waiting thread sleeps (GOMP_SPINCOUNT; passive alone means none):
# 1000 (some 50 us here) bridge the gaps between a step's parallel loops, so the thread is
# not woken for each of them, yet are too few to take a shared core from a thread with work
# (docs/performance.md: 3000 already lost under load, 1000 did not).
SPIN_COUNT = "1000"


@dataclass(frozen=True)
class Layer:
    name: str
    doc: str
    numba_name: str  # the value of numba.config.THREADING_LAYER
    wait_policy: str | None = None  # OMP_WAIT_POLICY to export, unless the user set one
    spin_count: str | None = None  # GOMP_SPINCOUNT to export, unless the user set either


LAYERS = {
    layer.name: layer
    for layer in (
        Layer("omp", "OpenMP (libgomp); waiting threads spin briefly, then sleep "
              "(OMP_WAIT_POLICY=passive, GOMP_SPINCOUNT=1000) unless OMP_WAIT_POLICY or "
              "GOMP_SPINCOUNT says otherwise", "omp", "PASSIVE", SPIN_COUNT),
        Layer("workqueue", "numba's own pool; waiting threads sleep; always available",
              "workqueue"),
        Layer("tbb", "Intel TBB; needs the tbb package, its libtbb on the loader path",
              "tbb"),
        Layer("default", "numba's own choice: tbb, omp, workqueue, the first that loads "
              "(omp as for omp)", "default", "PASSIVE", SPIN_COUNT),
    )
}

# OpenMP with passive waiting held up best both alone and shared (docs/performance.md);
# where libgomp cannot be loaded (macOS without intel-openmp), the default falls back to
# workqueue, which always loads.
DEFAULT = "omp"
FALLBACK = "workqueue"


_implicit = True  # the layer in force is the default, not asked for


class ThreadingError(ValueError):
    """A threading layer that is unknown, cannot be loaded, or comes too late."""


def layer_names() -> list[str]:
    return list(LAYERS)


def chosen(name: str | None = None) -> str:
    """The layer to use: ``name`` (an option), else $SPHCLI_THREADING_LAYER, else DEFAULT."""
    source = "--threading-layer"
    if not name:
        name, source = os.environ.get(ENV_LAYER) or DEFAULT, ENV_LAYER
    if name not in LAYERS:
        raise ThreadingError(f"{source}: unknown threading layer {name!r} (allowed: "
                             f"{', '.join(LAYERS)})")
    return name


def _pool_started() -> bool:
    from numba.np.ufunc import parallel

    return bool(getattr(parallel, "_is_initialized", False))


def configure(name: str | None = None) -> str:
    """Select the threading layer (and the OpenMP wait policy it implies) for this process
    (``name``, else $SPHCLI_THREADING_LAYER, else DEFAULT); returns its name. Call before
    the first parallel kernel runs. Once numba's pool runs, the choice is made: with no
    choice asked for this returns the running layer, with another one it is an error."""
    import numba

    explicit = bool(name or os.environ.get(ENV_LAYER))
    name = chosen(name)
    layer = LAYERS[name]
    if _pool_started():
        # Too late to choose: fine when nothing was asked for (a library user's process
        # that ran parallel code already), an error when a choice would be ignored.
        running = numba.threading_layer()
        if explicit and layer.numba_name not in ("default", running):
            raise ThreadingError(f"threading layer {name!r} chosen after numba started its "
                                 f"{running!r} pool")
        return running
    global _implicit
    _implicit = not explicit
    numba.config.THREADING_LAYER = layer.numba_name
    if layer.wait_policy is not None:
        # libgomp reads it when it is loaded, at numba's first parallel launch; a user's
        # own OMP_WAIT_POLICY (active, say, on cores of one's own) wins.
        user_set = "OMP_WAIT_POLICY" in os.environ or "GOMP_SPINCOUNT" in os.environ
        os.environ.setdefault("OMP_WAIT_POLICY", layer.wait_policy)
        if layer.spin_count is not None and not user_set:
            # With a user's policy a spin count of ours would override it (libgomp lets
            # GOMP_SPINCOUNT win over OMP_WAIT_POLICY): only with neither set.
            os.environ["GOMP_SPINCOUNT"] = layer.spin_count
    return name


def start_pool() -> None:
    """Start numba's thread pool now (numba.get_num_threads launches it), so that a layer
    that cannot be loaded is reported before a run writes anything."""
    import numba

    try:
        numba.get_num_threads()
    except ValueError as e:  # numba: "No threading layer could be loaded" and a hint
        if _implicit and numba.config.THREADING_LAYER == LAYERS[DEFAULT].numba_name:
            numba.config.THREADING_LAYER = LAYERS[FALLBACK].numba_name  # nothing asked for
            numba.get_num_threads()
            return
        hint = " ".join(str(e).split())
        if numba.config.THREADING_LAYER == "tbb":
            hint += ("; the tbb package puts libtbb in the environment's lib folder, which "
                     "the loader may need on LD_LIBRARY_PATH")
        raise ThreadingError(f"threading layer {numba.config.THREADING_LAYER!r} cannot be "
                             f"loaded ({hint})") from None


def in_use() -> dict[str, str | None]:
    """What run.json records: the layer numba actually runs (after its first parallel
    launch) and the OpenMP wait policy in force (None when OpenMP is not the layer)."""
    import numba

    try:
        layer = numba.threading_layer()
    except ValueError:  # no parallel launch yet
        layer = None
    policy = os.environ.get("OMP_WAIT_POLICY") if layer == "omp" else None
    spins = os.environ.get("GOMP_SPINCOUNT") if layer == "omp" else None
    return {"threading_layer": layer, "omp_wait_policy": policy.lower() if policy else
            ("libgomp default" if layer == "omp" else None),
            "omp_spin_count": spins if spins else ("libgomp default" if layer == "omp"
                                                   else None)}
