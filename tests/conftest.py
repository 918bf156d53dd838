import gc
import os
from pathlib import Path

import jax
import pytest

import morphjax  # noqa: F401  (float64)
from morphjax import cache, compiler

# XLA:CPU's faster-compiling emitters and one thread for XLA:CPU's pool and OpenBLAS, as the `morphjax` command
# has them, in this process and the commands and notebook kernels it starts (XLA_FLAGS, NPROC and
# OPENBLAS_NUM_THREADS, read when JAX's backend starts: no test has made an array yet)
compiler.fast_compile()
compiler.one_thread()

# This process's own programs compile with LLVM at -O0 (XLA's xla_backend_optimization_level=0): a test runs a
# program a few times, and LLVM's optimisations are about half the CPU time of compiling one (measured,
# 2026-12-21: the trimmed 16-element HALE wing's value-and-Jacobian program 8.5 s of CPU against 16.9 s; it
# then runs in 13.6 ms instead of 5.2). Results differ in the last bits only (LLVM fuses multiply-adds at the
# default level).
# XLA reads XLA_FLAGS once, when JAX's backend starts, here; then XLA_FLAGS is put back, so that the commands
# and notebook kernels that tests start compile exactly as a user's do.
_flags = os.environ.get("XLA_FLAGS", "")
os.environ["XLA_FLAGS"] = f"{_flags} --xla_backend_optimization_level=0".strip()
jax.devices()
os.environ["XLA_FLAGS"] = _flags

# The persistent compilation cache of this test run only: scripts/test.sh makes a new, empty one for each run
# and exports it in MORPHJAX_CACHE, so the files (and the commands they start) share their compilations and
# the run starts from a cold cache. Without it (a bare pytest), no cache: the user's own is never touched.
if os.environ.get("MORPHJAX_CACHE", "").strip().lower() in ("",) + cache.OFF:
    os.environ["MORPHJAX_CACHE"] = "off"
cache.enable()


def _map_limit():
    try:
        return int(Path("/proc/sys/vm/max_map_count").read_text())
    except (OSError, ValueError):
        return None


MAP_LIMIT = _map_limit()


@pytest.fixture(autouse=True)
def _release_compiled_programs():
    """XLA:CPU maps about three memory regions per compiled kernel (some 2,300 for one solver program) and
    frees them only with the executable: a process that compiles many programs reaches the kernel's
    vm.max_map_count (65,530 here; measured: test_morphing.py alone got to 63,729) and the next compilation
    aborts it. After a test that leaves the process above half the limit, JAX's caches are cleared (the maps
    drop to about a hundred; later tests compile again what they need)."""
    yield
    if MAP_LIMIT is not None and sum(1 for _ in open("/proc/self/maps")) > MAP_LIMIT // 2:
        jax.clear_caches()
        gc.collect()
