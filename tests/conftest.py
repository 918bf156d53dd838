import gc
import os
from pathlib import Path

import jax
import pytest

import morphjax  # noqa: F401  (float64)

# No persistent compilation cache: on jaxlib 0.10 (CPU) serialising some of the solver's executables into it
# aborted the test process. Compiled functions are still shared between the tests of the one process.
os.environ.pop("MORPHJAX_CACHE", None)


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
