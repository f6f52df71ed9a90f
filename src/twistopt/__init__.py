"""twistopt: differentiable FE design of hydrogel/elastomer twisting actuators.

float64 is enabled here, once, for the whole package: the FE core, the Donnan
root and the implicit gradients all need it.

XLA compilation dominates short runs (each topology compiles its energy, residual and
tangent once, ~10-20 s on 2 cores), so JAX's persistent compilation cache is on by
default: compiled programs that took over 0.5 s are kept under
``~/.cache/twistopt/jax-<jax version>`` and reused by later processes (CLI runs, tests).
``TWISTOPT_COMPILATION_CACHE=off`` disables it (the benchmarks that report times
"including compilation" do); ``TWISTOPT_COMPILATION_CACHE=DIR`` moves it; a cache
directory set through JAX's own ``JAX_COMPILATION_CACHE_DIR`` is left alone.

``MKL_CBWR`` defaults to ``AUTO`` (bitwise-reproducible PARDISO) unless already set, and
OpenBLAS (numpy/scipy) runs on one thread unless ``OPENBLAS_NUM_THREADS`` is set.
"""
import os
import sys
from pathlib import Path

# MKL's conditional numerical reproducibility: two-threaded PARDISO otherwise gives round-off
# differences from run to run (a refinement-2 ramp to 309.5 K: 1.7e-7 rad apart, 570 / 568 Newton
# iterations; with it two runs are bitwise equal).  Read by MKL when it loads (pypardiso, later);
# a value the user set is kept.
os.environ.setdefault("MKL_CBWR", "AUTO")

# OpenBLAS does only small host-side work here (ARPACK's vectors, dense eigenproblems of small
# sections).  With its default of one thread per core its spinning threads take the cores from
# XLA and PARDISO, and its threaded reductions make results depend on the core count at round-off
# (a reduced ramp through six snaps: the end twist moved by 2e-16 relative; such a difference
# picks the branch at a saddle).  One thread, unless the user chose otherwise.
if "OPENBLAS_NUM_THREADS" not in os.environ:
    os.environ["OPENBLAS_NUM_THREADS"] = "1"     # read when numpy/scipy load OpenBLAS, below
    if "numpy" in sys.modules or "scipy" in sys.modules:   # loaded before us: limit it in place
        from threadpoolctl import ThreadpoolController

        ThreadpoolController().select(internal_api="openblas").limit(limits=1)

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)


def _compilation_cache() -> None:
    choice = os.environ.get("TWISTOPT_COMPILATION_CACHE", "")
    if choice.lower() in ("off", "0", "no", "false") or os.environ.get("JAX_COMPILATION_CACHE_DIR"):
        return
    path = Path(choice) if choice else Path.home() / ".cache" / "twistopt" / f"jax-{jax.__version__}"
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError:          # read-only home: run without the cache
        return
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)


_compilation_cache()

__version__ = "0.1.0"
