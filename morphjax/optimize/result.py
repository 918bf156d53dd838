"""Result objects of the optimisers: a host-side ``OptimizeResult`` and a pytree ``JaxResult``."""

import dataclasses
from typing import NamedTuple

import jax
import numpy as np

__all__ = [
    "History", "JaxHistory", "JaxResult", "MAXITER", "NONFINITE", "OptimizeResult", "RUNNING", "STATUS_NAMES",
    "SUCCESS", "status_message",
]

SUCCESS = 0  # KKT residual below tol
MAXITER = 1  # iteration limit reached first
NONFINITE = 2  # fun returned NaN/inf; the last finite iterate is returned
RUNNING = -1  # internal: loop not finished

STATUS_NAMES = {SUCCESS: "converged", MAXITER: "maxiter", NONFINITE: "nonfinite"}


@dataclasses.dataclass
class History:
    """Per-iteration record; row 0 is the starting point, row k the iterate after outer iteration k.

    fun (nit+1,), constraints (nit+1, m): unscaled objective and constraints; kkt (nit+1,): KKT residual
    of the scaled problem (row 0 with zero multipliers); inner (nit+1,): inner iterations (GCMMA
    re-solves; optax: optimiser steps) spent on the iteration; nfev (nit+1,): cumulative evaluations of fun;
    x (nit+1, n): iterates.
    """

    fun: np.ndarray
    constraints: np.ndarray
    kkt: np.ndarray
    inner: np.ndarray
    nfev: np.ndarray
    x: np.ndarray

    def __len__(self):
        return len(self.fun)


@dataclasses.dataclass
class OptimizeResult:
    """Outcome of ``minimize``, in the habits of ``scipy.optimize.OptimizeResult``.

    x (n,): final iterate; fun: objective there; constraints (m,): g(x) (g <= 0 feasible); multipliers (m,):
    Lagrange multipliers of the constraints, in unscaled units (df + dg^T multipliers = 0 on free
    variables); kkt: final KKT residual (scaled problem, see ``kkt_residual``); success, status (0 converged,
    1 iteration limit, 2 non-finite function values), message; nit: outer iterations; nfev: calls to fun;
    history: ``History``; method: the method used.
    """

    x: np.ndarray
    fun: float
    constraints: np.ndarray
    multipliers: np.ndarray
    kkt: float
    success: bool
    status: int
    message: str
    nit: int
    nfev: int
    history: History
    method: str

    @property
    def max_violation(self) -> float:
        """Largest constraint violation max(g, 0) (0 when feasible)."""
        return float(np.max(np.maximum(self.constraints, 0.0), initial=0.0))

    def __repr__(self):
        return (
            f"OptimizeResult(method={self.method!r}, success={self.success}, message={self.message!r},\n"
            f"  fun={self.fun!r}, nit={self.nit}, nfev={self.nfev}, kkt={self.kkt:.3e},\n"
            f"  x={np.array2string(self.x, precision=6, threshold=8)},\n"
            f"  constraints={np.array2string(self.constraints, precision=3, threshold=8)})"
        )


class JaxHistory(NamedTuple):
    """History of ``minimize_jax``: fixed-length arrays of maxiter + 1 rows; rows after ``nit`` hold the
    final values repeated (so every entry is finite when the run was)."""

    fun: jax.Array
    constraints: jax.Array
    kkt: jax.Array
    inner: jax.Array
    nfev: jax.Array
    x: jax.Array


class JaxResult(NamedTuple):
    """Pytree result of ``minimize_jax`` (batched along a leading axis under vmap); fields as in
    ``OptimizeResult`` with ``status`` an integer array and no message (see ``to_result``)."""

    x: jax.Array
    fun: jax.Array
    constraints: jax.Array
    multipliers: jax.Array
    kkt: jax.Array
    success: jax.Array
    status: jax.Array
    nit: jax.Array
    nfev: jax.Array
    history: JaxHistory


def status_message(status, nit, kkt, tol, violation, maxiter):
    """Human-readable message for a status code."""
    if status == SUCCESS:
        return f"converged: KKT residual {kkt:.2e} <= tol {tol:.1e} after {nit} iterations"
    if status == MAXITER:
        return (
            f"not converged: iteration limit {maxiter} reached with KKT residual {kkt:.2e} > tol {tol:.1e}"
            f" and largest constraint violation {violation:.2e}"
        )
    if status == NONFINITE:
        return (
            f"stopped: fun returned non-finite values after {nit} iterations; the last finite iterate "
            "is returned"
        )
    return f"unknown status {status}"
