"""morphjax: geometrically nonlinear static aeroelasticity of morphing wings, in JAX.

Importing morphjax switches JAX to float64 (``jax_enable_x64``): the Newton solves and the
finite-difference checks of the gradients need it, and a solve started with it turned off again fails
with a message naming the setting (`solver.require_float64`). Nothing else of the host process changes
on import (environment variables, BLAS threads, the matplotlib backend), and no JAX backend starts, so
`morphjax.sweep.initialize` (`jax.distributed`) and `morphjax.sweep.host_devices(n)` can still be called
after it; the `morphjax` command runs its own process with one OpenBLAS and one XLA:CPU pool thread
(`compiler.one_thread`; README, "Threads").
"""

import jax

jax.config.update("jax_enable_x64", True)

from morphjax.api import actuation_energy, solve_case  # noqa: E402
from morphjax.case import CaseError, load_case, to_toml  # noqa: E402
from morphjax.result import Result  # noqa: E402
from morphjax.sensitivity import case_function, jacobian_table, value_and_jacobian  # noqa: E402
from morphjax.solver import ConvergenceError  # noqa: E402
from morphjax.sweep import sharded, sweep  # noqa: E402

__all__ = ["CaseError", "ConvergenceError", "Result", "actuation_energy", "case_function", "jacobian_table",
           "load_case", "sharded", "solve_case", "sweep", "to_toml", "value_and_jacobian"]
