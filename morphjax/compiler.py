"""XLA:CPU compiler and thread settings for morphjax's programs, opted into by the process that runs them.

A solve compiles one XLA program of some thousands of operations (the Newton loop with the residual, its
tangent, the LU and the continuation) and then runs it in milliseconds: on a CPU the compilation is the wait.
jaxlib 0.10's XLA:CPU emits its fusions through its new MLIR fusion emitters; its classic (LLVM IR) emitters
compile morphjax's programs about a third faster and run them as fast (measured on this project's 2-core AMD
EPYC, 2026-12-21, nothing else running: a trimmed, twisted HALE wing 27.4 s -> 18.4 s to compile, 20 ms a
solve either way; an 8-element folded wing with its energy path 32.0 s -> 21.9 s, 32 ms -> 31 ms; results
equal to round-off).

`fast_compile()` selects them through XLA_FLAGS, which XLA reads once, when JAX starts its CPU backend (the
first array): call it before. The `morphjax` command, the notebooks and the test suite do; importing morphjax changes
nothing of its host, so in your own scripts and notebooks it is one line. XLA aborts the process on a flag
it does not know, so the flag is set only on the jaxlib versions it was measured on (`TESTED`); elsewhere
`fast_compile` leaves XLA_FLAGS alone.

A compiled solve is thousands of small kernels run one after another; XLA:CPU's intra-op pool, one thread per
core, hands them between threads on different cores, which costs more than it gains. `one_thread()` gives
this process a pool of one thread (NPROC=1) and one OpenBLAS thread (JAX's CPU LAPACK, the LU of the Newton
systems), unless the environment sets them: measured on the same machine, alternating fresh processes, the
16-element HALE wing's `case_function` solves 11.0-11.6 ms best of five loops of 64 points against
15.8-21.5 ms with the default pool (three pairs; the same results). The `morphjax` command, the notebooks
and the test suite call it (the command not with forced host devices, whose sweeps need a larger pool:
`morphjax.sweep.host_threads`).
"""

import os
import warnings
from importlib.metadata import version

from jax._src import xla_bridge

__all__ = ["FLAG", "TESTED", "fast_compile", "one_thread"]

FLAG = "--xla_cpu_use_fusion_emitters=false"
TESTED = ("0.10.",)  # jaxlib versions (prefixes) that know FLAG


def fast_compile():
    """Ask XLA:CPU for its faster-compiling emitters (module docstring): append FLAG to this process's
    XLA_FLAGS (its child processes inherit it). True when XLA_FLAGS names the flag (a value the environment
    already gives it is left as it is); False where this jaxlib is not one of TESTED, and False with a warning
    when JAX's backend has already started (too late for this process)."""
    flags = os.environ.get("XLA_FLAGS", "")
    name = FLAG.split("=")[0]
    if name in flags:
        return True
    if not version("jaxlib").startswith(TESTED):
        return False
    if _too_late("fast_compile", "XLA_FLAGS"):
        return False
    os.environ["XLA_FLAGS"] = f"{flags} {FLAG}".strip()
    return True


def one_thread():
    """One thread for XLA:CPU's intra-op pool (NPROC=1) and for OpenBLAS (OPENBLAS_NUM_THREADS=1) in this
    process and the processes it starts (module docstring), each unless the environment sets it. True when
    both are set (a value the environment already gives is left as it is); False with a warning when JAX's
    backend has already started (too late for this process)."""
    if "NPROC" in os.environ and "OPENBLAS_NUM_THREADS" in os.environ:
        return True
    if _too_late("one_thread", "NPROC and OPENBLAS_NUM_THREADS"):
        return False
    os.environ.setdefault("NPROC", "1")
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    return True


def _too_late(name, what):
    """Whether JAX's backend has started (the settings are read then), with a warning that says so."""
    if not xla_bridge.backends_are_initialized():  # jaxlib 0.10 (TESTED)
        return False
    warnings.warn(f"{name}: JAX's backend has already started (call it before the first array); {what} left "
                  "alone", stacklevel=3)
    return True
