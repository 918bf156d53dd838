"""morphjax: geometrically nonlinear static aeroelasticity of morphing wings, in JAX.

Importing morphjax switches JAX to float64 (``jax_enable_x64``): the Newton solves and the
finite-difference checks of the gradients need it. It also defaults OpenBLAS to one thread
(``OPENBLAS_NUM_THREADS=1`` unless set, effective when morphjax is imported before numpy): the dense systems
here are small, and threading them costs up to 40x on a 2-core machine under load. With several forced host
devices (``--xla_force_host_platform_device_count``) it gives XLA's CPU thread pool room (``NPROC``, see
`morphjax.sweep`), so that sharded sweeps cannot deadlock in batched LAPACK calls.
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

# first: sets NPROC for forced host devices before JAX creates its CPU client (morphjax.sweep)
from morphjax.sweep import sharded, sweep  # noqa: E402

from morphjax.api import actuation_energy, solve_case  # noqa: E402
from morphjax.case import CaseError, load_case, to_toml  # noqa: E402
from morphjax.sensitivity import case_function, jacobian_table, value_and_jacobian  # noqa: E402
from morphjax.solver import ConvergenceError  # noqa: E402

__all__ = ["CaseError", "ConvergenceError", "actuation_energy", "case_function", "jacobian_table", "load_case",
           "sharded", "solve_case", "sweep", "to_toml", "value_and_jacobian"]
