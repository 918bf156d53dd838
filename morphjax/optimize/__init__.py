"""Gradient-based optimisation with bounds and inequality constraints: GCMMA, MMA and an optax route.

``minimize(fun, x0, bounds=(lower, upper), method="gcmma")`` with ``fun(x) -> (f, g, df_dx, dg_dx)`` and
g(x) <= 0 feasible.  GCMMA/MMA (Svanberg 1987, 2002, 2007) are written in JAX: the subproblem and its
interior-point solve are pure jitted functions, ``minimize`` drives them from a host loop (any Python
``fun``), ``minimize_jax`` runs the whole optimisation in one ``lax.while_loop`` (jit, vmap).
``method="optax"`` is an augmented-Lagrangian alternative on an optax optimiser (``minimize_optax``).

Example (REFERENCES.md O2, Svanberg's beam2)::

    w = np.array([61.0, 37.0, 19.0, 7.0, 1.0])

    def beam2(x):
        return 0.0624 * x.sum(), [np.sum(w / x**3) - 1.0], np.full(5, 0.0624), [-3.0 * w / x**4]

    res = minimize(beam2, np.full(5, 5.0), bounds=(1.0, 10.0), verbose=False)
    res.x, res.fun, res.success, res.nit, res.nfev, res.history.kkt

For a JAX ``fun``, ``minimize(..., jit=True)`` or ``jax.vmap(lambda p: minimize_jax(fun, x0, bounds,
args=(p,)))`` run many optimisations at once; ``OptimizeResult.status`` / ``JaxResult.status`` is 0 on
convergence (KKT residual below tol), 1 at the iteration limit, 2 on non-finite function values.
"""

from .augmented_lagrangian import minimize_optax
from .driver import minimize, minimize_jax, to_result
from .kkt import kkt_residual
from .mma import MMAOptions
from .problem import check_problem
from .result import History, JaxHistory, JaxResult, OptimizeResult

__all__ = [
    "History",
    "JaxHistory",
    "JaxResult",
    "MMAOptions",
    "OptimizeResult",
    "check_problem",
    "kkt_residual",
    "minimize",
    "minimize_jax",
    "minimize_optax",
    "to_result",
]
