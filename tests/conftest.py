import fcntl
import gc
import os
import subprocess
import sys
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
# that tests start compile exactly as a user's do (the notebook kernels at -O0: `children_compile_as_tests`).
TEST_COMPILATION = "--xla_backend_optimization_level=0"
_flags = os.environ.get("XLA_FLAGS", "")
os.environ["XLA_FLAGS"] = f"{_flags} {TEST_COMPILATION}".strip()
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


@pytest.fixture
def children_compile_as_tests(monkeypatch):
    """The processes a test starts compile at -O0 too (XLA_FLAGS), where nothing compares their bits with a
    user's compilation: the notebook kernels (their first runs take 18-27 % less time, measured 2026-12-21:
    03_morphing 47 s against 64 s, 04 44 against 55, 02 28 against 34)."""
    monkeypatch.setenv("XLA_FLAGS", f"{os.environ.get('XLA_FLAGS', '')} {TEST_COMPILATION}".strip())


def command(*args, timeout=1200):
    """Run `python -m morphjax.cli ARGS` as a user does (a process of its own, compiling as a user's: XLA_FLAGS
    as the suite began) from the checkout; fail with its stderr if it does not exit 0."""
    run = subprocess.run([sys.executable, "-m", "morphjax.cli", *map(str, args)], cwd=Path(__file__).parent.parent,
                         env={**os.environ, "XLA_FLAGS": _flags}, capture_output=True, text=True, timeout=timeout)
    what = " ".join(map(str, args))
    assert run.returncode == 0, f"morphjax {what} exited with {run.returncode}:\n{run.stderr[-4000:]}"
    return run


@pytest.fixture(scope="session")
def user_command():
    """`command`: a morphjax command run as a user runs it."""
    return command


@pytest.fixture(scope="session")
def quick_winglet_run(tmp_path_factory):
    """The folder of a finished `morphjax winglet --quick` run (results.json, checkpoint.json, report.md, the
    CSV files, figures/), to be read only. Made once per suite: scripts/test.sh runs each test file in a
    process of its own and exports MORPHJAX_TEST_SHARED, a folder of the run that those processes share; the
    first that asks runs the command there (`command`, about two minutes), the others wait for it behind a
    lock. Without it (a bare pytest), in this session's temporary folder."""
    shared = os.environ.get("MORPHJAX_TEST_SHARED")
    base = Path(shared) if shared else tmp_path_factory.getbasetemp()
    out = base / "winglet-quick"
    with open(base / "winglet-quick.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not (out / "results.json").is_file():
            command("winglet", "--quick", "-o", out)
    return out
