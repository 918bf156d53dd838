"""Newton-Raphson with load continuation, jittable, reporting status instead of raising.

The problem is given by two pure functions (paper section 6, eqs. 18-19):
  residual(state, params, lam) -> (r, J, scale): residual vector, its Jacobian with respect to the increment
      dz of the unknowns, and a force scale for the relative tolerance;
  update(state, dz, params) -> state.
The load parameter lam goes from 0 to 1 in adaptive steps. At each step the first Newton iteration from the
last converged state is the tangent predictor of eq. 18 (J dz = -R(lam + dlam)), the following ones correct at
constant lam. A step that fails (no convergence within `max_iterations`, a non-finite value, a singular
tangent, a tangent whose determinant changed sign) is halved and retried; a step that converges in few
iterations lets the next one grow.

The linear solve (`linear_solve`) is a dense LU with partial pivoting, or, for a chain Jacobian (a clamped
chain of beam elements without hinges: node-major dofs, each node coupled to its neighbours only, detected at
run time), substructuring (`chain_solve`: batched LU of groups of nodes and a small separator system), about
O(n) instead of O(n^3). Either way the sign of det J comes with the factorisation.
"""

from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np


@dataclass(frozen=True)
class Options:
    """Solver settings (static). `tolerance`: relative residual ||r|| <= tol * scale, or increment
    ||dz||_inf <= tol * length; `steps`: initial continuation steps; `max_steps`: attempted steps in all."""

    steps: int = 1
    tolerance: float = 1e-10
    max_iterations: int = 25
    max_steps: int = 200
    min_step: float = 1e-6
    fast_iterations: int = 5
    linear_solver: str = "auto"  # "auto": `chain_solve` for a chain Jacobian (checked), else "lu" (`linear_solve`)

    def __post_init__(self):
        if self.linear_solver not in ("auto", "lu"):
            raise ValueError(f"linear_solver must be 'auto' or 'lu', not {self.linear_solver!r}")


class Status(NamedTuple):
    """Outcome of a solve (arrays, so it can be carried by jit and vmap)."""

    converged: jnp.ndarray  # bool
    load_level: jnp.ndarray  # lam reached with a converged state
    iterations: jnp.ndarray  # Newton iterations in all
    steps: jnp.ndarray  # continuation steps attempted
    residual_norm: jnp.ndarray  # ||r|| at the end of the last Newton correction
    singular: jnp.ndarray  # bool: a step was refused because the tangent changed sign (det J crossed zero)
    history: jnp.ndarray  # (max_iterations + 1,) residual norms of the last Newton correction


def _lu_sign(lu, piv):
    """Sign of det of an LU factorisation (from the pivots and the diagonal of U)."""
    swaps = jnp.sum(piv != jnp.arange(piv.shape[-1]))
    return jnp.prod(jnp.sign(jnp.diagonal(lu))) * (1 - 2 * (swaps % 2))


def _factor(J):
    """LU factors of J and the sign of det J."""
    lu, piv = jax.scipy.linalg.lu_factor(J)
    return (lu, piv), _lu_sign(lu, piv)


def _lu_solve(J, rhs):
    lu, sign = _factor(J)
    return jax.scipy.linalg.lu_solve(lu, rhs), sign


def chain_group_size(n):
    """Nodes per substructure for `chain_solve` of an n x n system (5: interior blocks of 24 dofs, the fastest
    on a 2-core x86 CPU for chains of 40 and 200 nodes), or None when n is not 6 dofs per node or the chain
    is too short (under 8 nodes) for substructuring to pay."""
    if n % 6 or n // 6 < 8:
        return None
    return 5


def _far_mask(n):
    """Static mask (n, n) of the entries that couple nodes (6 dofs each) that are not neighbours."""
    node = np.arange(n) // 6
    return np.abs(node[:, None] - node[None, :]) > 1


def chain_solve(J, rhs, k):
    """Solve J x = rhs for a chain Jacobian (6 dofs per node, node-major, each node coupled to its neighbours
    only) by substructuring. The nodes are cut into m groups of k, the last node of each a separator; the
    interior dofs of group j couple only to separators j - 1 and j, so they are condensed out by one batched
    LU of the m interior blocks (6 (k - 1) square, partial pivoting), which leaves a dense Schur system on the
    6 m separator dofs (a chain again: substructured in turn when long, else dense LU), and then recovered.

    det J = prod_j det(interior block j) det(Schur system) (a symmetric permutation keeps the determinant).
    Padding nodes (to whole groups) are identity rows. There is no pivoting across groups, so a (nearly)
    singular interior block, a substructure clamped at its separators, would spoil the result: `ok` is False
    then (a pivot below 1e-13 of the largest in its block, or a non-finite x) and the caller falls back.
    Returns (x, sign of det J, ok)."""
    n = J.shape[0]
    nodes = -(-(n // 6) // k) * k
    m, ni = nodes // k, 6 * (k - 1)
    pad = 6 * nodes - n
    if pad:
        J = jnp.pad(J, ((0, pad), (0, pad))).at[n + np.arange(pad), n + np.arange(pad)].set(1.0)
        rhs = jnp.pad(rhs, (0, pad))
    J4 = J.reshape(m, k, 6, m, k, 6)
    g, h = np.arange(m), np.arange(1, m)  # groups; groups with a separator before them
    A_ii = J4[g, :-1, :, g, :-1, :].reshape(m, ni, ni)
    zero_is, zero_si = jnp.zeros((1, ni, 6), J.dtype), jnp.zeros((1, 6, ni), J.dtype)
    A_is_prev = jnp.concatenate([zero_is, J4[h, :-1, :, h - 1, -1, :].reshape(m - 1, ni, 6)])
    A_is_own = J4[g, :-1, :, g, -1, :].reshape(m, ni, 6)
    A_si_prev = jnp.concatenate([zero_si, J4[h - 1, -1, :, h, :-1, :].reshape(m - 1, 6, ni)])
    A_si_own = J4[g, -1, :, g, :-1, :].reshape(m, 6, ni)
    rb = rhs.reshape(m, k, 6)
    lu, piv = jax.scipy.linalg.lu_factor(A_ii)
    # X = A_ii^-1 [A_is_prev, A_is_own, r_i]: (m, ni, 13)
    rhs_i = jnp.concatenate([A_is_prev, A_is_own, rb[:, :-1].reshape(m, ni, 1)], axis=2)
    X = jax.scipy.linalg.lu_solve((lu, piv), rhs_i)
    C_prev = jnp.einsum("gai,gic->gac", A_si_prev, X)  # Schur terms of group j in the rows of separator j - 1
    C_own = jnp.einsum("gai,gic->gac", A_si_own, X)  # ... and of separator j; columns (j - 1, j, rhs)
    # separator system, block columns shifted by one (column 0: the missing separator before group 0)
    S = jnp.zeros((m, 6, m + 1, 6), J.dtype).at[g, :, g + 1].add(J4[g, -1, :, g, -1, :])
    S = S.at[g, :, g].add(-C_own[:, :, :6]).at[g, :, g + 1].add(-C_own[:, :, 6:12])
    S = S.at[h - 1, :, h].add(-C_prev[1:, :, :6]).at[h - 1, :, h + 1].add(-C_prev[1:, :, 6:12])
    S = S[:, :, 1:].reshape(6 * m, 6 * m)
    r_s = (rb[:, -1] - C_own[:, :, 12]).at[:-1].add(-C_prev[1:, :, 12]).reshape(-1)
    if m >= 40:  # the separator system is a chain itself: substructure it too
        x_s, s_sign, s_ok = chain_solve(S, r_s, chain_group_size(6 * m))
    else:
        x_s, s_sign = _lu_solve(S, r_s)
        s_ok = True
    x_s = x_s.reshape(m, 6)
    x_prev = jnp.concatenate([jnp.zeros((1, 6), J.dtype), x_s[:-1]])
    x_i = X[:, :, 12] - jnp.einsum("gic,gc->gi", X[:, :, :6], x_prev) - jnp.einsum("gic,gc->gi", X[:, :, 6:12], x_s)
    x = jnp.concatenate([x_i.reshape(m, k - 1, 6), x_s[:, None]], axis=1).reshape(-1)[:n]
    u = jnp.diagonal(lu, axis1=-2, axis2=-1)
    swaps = jnp.sum(piv != np.arange(ni), axis=-1)
    sign = jnp.prod(jnp.sign(u)) * jnp.prod(1 - 2 * (swaps % 2)) * s_sign
    pivots_ok = jnp.all(jnp.min(jnp.abs(u), axis=1) >= 1e-13 * jnp.max(jnp.abs(u), axis=1))
    ok = s_ok & pivots_ok & jnp.all(jnp.isfinite(x))
    return x, sign, ok


def linear_solve(J, rhs, options=None):
    """x = J^-1 rhs and the sign of det J (0 for a singular J).

    linear_solver "auto", J of 6 dofs per node and at least 8 nodes (`chain_group_size`): when every entry
    that couples nodes that are not neighbours is zero (checked at run time: a clamped chain without hinges),
    `chain_solve`, unless it reports a nearly singular substructure; otherwise (and for "lu") dense LU with
    partial pivoting."""
    n = J.shape[0]
    k = chain_group_size(n) if options is None or options.linear_solver == "auto" else None
    if k is None:
        return _lu_solve(J, rhs)
    chain = ~jnp.any(jnp.where(_far_mask(n), J, 0.0) != 0.0)
    not_tried = (rhs, jnp.zeros((), J.dtype), False)
    x, sign, ok = jax.lax.cond(chain, lambda: chain_solve(J, rhs, k), lambda: not_tried)
    # one dense-LU branch, in a second conditional (not nested: XLA then copies J, which costs as much as the
    # chain solve)
    return jax.lax.cond(ok, lambda: (x, sign), lambda: _lu_solve(J, rhs))


def newton(residual, update, state, params, lam, length, options):
    """Newton iterations at fixed lam.

    Converged at a state whose residual or increment is within tolerance (that increment is not applied), or
    after applying an increment dz_k that quadratic convergence shows to be the last one needed: |dz_k| within
    100 tol_dz (the increment test, tol_dz = tol 1e-2 max(length, 1)) and the next one, predicted from the
    contraction, |dz_k|^3 / |dz_(k-1)|^2 (Newton: |dz_(k+1)| ~ C |dz_k|^2), within tol_dz / 100. That state
    is the one the confirming iteration would return, without evaluating and factoring its Jacobian.

    Returns (state, converged, iterations (increments applied), residual_norm (at the last evaluated state),
    history, sign of det J at the last evaluated state)."""
    hist0 = jnp.full(options.max_iterations + 1, jnp.nan)
    tol_dz = options.tolerance * 1e-2 * jnp.maximum(length, 1.0)

    def body(carry):
        s, _, it, _, hist, _, _, dz_prev, _ = carry
        r, J, scale = residual(s, params, lam)
        rn = jnp.linalg.norm(r)
        dz, sign = linear_solve(J, -r, options)
        dz_inf = jnp.max(jnp.abs(dz), initial=0.0)
        ok_r = rn <= options.tolerance * scale
        ok_dz = dz_inf <= tol_dz
        last = (dz_inf <= 1e2 * tol_dz) & (dz_inf**3 <= 1e-2 * tol_dz * dz_prev**2)
        finite = jnp.isfinite(rn) & jnp.all(jnp.isfinite(dz))
        done = finite & (ok_r | ok_dz)
        stop = finite & ~done & last
        s_new = jax.tree_util.tree_map(lambda a, b: jnp.where(done, a, b), s, update(s, dz, params))
        return s_new, done | stop, it + 1, rn, hist.at[it].set(rn), ~finite, sign, dz_inf, stop

    def cond(carry):
        _, done, it, _, _, bad, _, _, _ = carry
        return ~done & ~bad & (it <= options.max_iterations)

    init = (state, jnp.array(False), jnp.array(0), jnp.array(jnp.inf), hist0, jnp.array(False), jnp.array(1.0),
            jnp.array(jnp.inf), jnp.array(False))
    s, done, it, rn, hist, _, sign, _, stop = jax.lax.while_loop(cond, body, init)
    return s, done, it - 1 + stop, rn, hist, sign


def solve(residual, update, state0, params, length, options=Options()):
    """Continuation in lam from 0 to 1; returns (state at the last converged level, Status).

    A converged step whose tangent has another determinant sign than the first converged step is refused
    like a failed one: the path crossed a singular tangent (static divergence, a limit point such as the
    largest lift a trimmed wing can make), and the equilibrium beyond it belongs to another branch.
    length: a characteristic length (m) for the increment test.
    """

    def body(c):
        state, lam, dlam, its, steps, rn, sign0, singular, hist = c
        target = jnp.minimum(lam + dlam, 1.0)
        s_new, ok, it, r_new, h, sign = newton(residual, update, state, params, target, length, options)
        sign0 = jnp.where(ok & (sign0 == 0), sign, sign0)
        crossed = ok & (sign != sign0)
        ok = ok & ~crossed
        state = jax.tree_util.tree_map(lambda a, b: jnp.where(ok, a, b), s_new, state)
        grow = jnp.where(it <= options.fast_iterations, 2.0, 1.0)
        return (state, jnp.where(ok, target, lam), jnp.where(ok, dlam * grow, 0.5 * dlam), its + it,
                steps + 1, r_new, sign0, singular | crossed, h)

    def cond(c):
        _, lam, dlam, _, steps, _, _, _, _ = c
        return (lam < 1.0) & (dlam >= options.min_step) & (steps < options.max_steps)

    init = (state0, jnp.array(0.0), jnp.array(1.0 / options.steps), jnp.array(0), jnp.array(0),
            jnp.array(jnp.inf), jnp.array(0.0), jnp.array(False), jnp.full(options.max_iterations + 1, jnp.nan))
    state, lam, _, its, steps, rn, _, singular, hist = jax.lax.while_loop(cond, body, init)
    converged = lam >= 1.0
    return state, Status(converged, lam, its, steps, rn, singular & ~converged, hist)


class ConvergenceError(RuntimeError):
    """A solve that did not reach its target; `.result` holds what was reached (converged = False)."""

    def __init__(self, message, result=None):
        super().__init__(message)
        self.result = result
