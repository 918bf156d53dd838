"""The Newton Jacobian's linear algebra: factorisations with the sign of the determinant, kept for reuse.

`factor(J, kind)` factors J once (dense LU with partial pivoting, or, for a chain Jacobian, substructuring:
`chain_factor`); `solve(factors, rhs)` solves with the factors, as often as needed and for any right-hand
side: the Newton increment, and after convergence the implicit-differentiation solves (`implicit.root`,
forward and, transposed, reverse). The kind is static, decided by the caller from the topology (a clamped
chain of beam elements without hinges: node-major dofs, each node coupled to its neighbours only, is a
chain), never per iteration. The factors are pytrees of arrays (`LU`, `Chain`), so jit, vmap and while-loop
carries hold them; everything about their layout follows from their shapes.
"""

from typing import NamedTuple, Union

import jax
import jax.numpy as jnp
import numpy as np

__all__ = [
    "Chain", "Factors", "KINDS", "LU", "chain_factor", "chain_group_size", "chain_solve", "factor", "lu_sign", "solve",
]

KINDS = ("lu", "chain")


class LU(NamedTuple):
    """Dense LU factors with partial pivoting (`jax.scipy.linalg.lu_factor`)."""

    lu: jnp.ndarray  # (n, n)
    piv: jnp.ndarray  # (n,)


class Chain(NamedTuple):
    """Substructured factors of a chain Jacobian (`chain_factor`), m groups of k nodes, ni = 6 (k - 1)."""

    lu: jnp.ndarray  # (m, ni, ni) LU of the interior blocks A_ii
    piv: jnp.ndarray  # (m, ni)
    coupling: jnp.ndarray  # (m, ni, 12) A_ii^-1 [A_is_prev, A_is_own] (columns: separators j - 1, j)
    rows_prev: jnp.ndarray  # (m, 6, ni) A_si_prev: the rows of separator j - 1 in the interior of group j
    rows_own: jnp.ndarray  # (m, 6, ni) A_si_own: the rows of separator j
    separators: Union[LU, "Chain"]  # factors of the Schur system on the 6 m separator dofs


Factors = Union[LU, Chain]


def lu_sign(lu, piv):
    """Sign of det of LU factors (batched): from the pivots and the diagonal of U."""
    swaps = jnp.sum(piv != np.arange(piv.shape[-1]), axis=-1)
    return jnp.prod(jnp.sign(jnp.diagonal(lu, axis1=-2, axis2=-1)), axis=-1) * (1 - 2 * (swaps % 2))


def chain_group_size(n):
    """Nodes per substructure for a chain of an n x n system (5: interior blocks of 24 dofs, the fastest on a
    2-core x86 CPU for chains of 40 and 200 nodes), or None when n is not 6 dofs per node or the chain is too
    short (under 8 nodes) for substructuring to pay."""
    if n % 6 or n // 6 < 8:
        return None
    return 5


def chain_factor(J, k):
    """Factors of a chain Jacobian (6 dofs per node, node-major, each node coupled to its neighbours only) by
    substructuring. The nodes are cut into m groups of k, the last node of each a separator; the interior
    dofs of group j couple only to separators j - 1 and j, so they are condensed out by one batched LU of the
    m interior blocks (6 (k - 1) square, partial pivoting), which leaves a dense Schur system on the 6 m
    separator dofs (a chain again: substructured in turn when long, else dense LU).

    det J = prod_j det(interior block j) det(Schur system) (a symmetric permutation keeps the determinant).
    Padding nodes (to whole groups) are identity rows. There is no pivoting across groups, so a (nearly)
    singular interior block, a substructure clamped at its separators, spoils the factors: `ok` is False
    then (a pivot below 1e-13 of the largest in its block, or a non-finite factor).
    Returns (`Chain`, sign of det J, ok)."""
    n = J.shape[0]
    nodes = -(-(n // 6) // k) * k
    m, ni = nodes // k, 6 * (k - 1)
    pad = 6 * nodes - n
    if pad:
        J = jnp.pad(J, ((0, pad), (0, pad))).at[n + np.arange(pad), n + np.arange(pad)].set(1.0)
    J4 = J.reshape(m, k, 6, m, k, 6)
    g, h = np.arange(m), np.arange(1, m)  # groups; groups with a separator before them
    A_ii = J4[g, :-1, :, g, :-1, :].reshape(m, ni, ni)
    zero_is, zero_si = jnp.zeros((1, ni, 6), J.dtype), jnp.zeros((1, 6, ni), J.dtype)
    A_is_prev = jnp.concatenate([zero_is, J4[h, :-1, :, h - 1, -1, :].reshape(m - 1, ni, 6)])
    A_is_own = J4[g, :-1, :, g, -1, :].reshape(m, ni, 6)
    A_si_prev = jnp.concatenate([zero_si, J4[h - 1, -1, :, h, :-1, :].reshape(m - 1, 6, ni)])
    A_si_own = J4[g, -1, :, g, :-1, :].reshape(m, 6, ni)
    lu, piv = jax.scipy.linalg.lu_factor(A_ii)
    X = jax.scipy.linalg.lu_solve((lu, piv), jnp.concatenate([A_is_prev, A_is_own], axis=2))  # (m, ni, 12)
    C_prev = jnp.einsum("gai,gic->gac", A_si_prev, X)  # Schur terms of group j in the rows of separator j - 1
    C_own = jnp.einsum("gai,gic->gac", A_si_own, X)  # ... and of separator j; columns (j - 1, j)
    # separator system, block columns shifted by one (column 0: the missing separator before group 0)
    S = jnp.zeros((m, 6, m + 1, 6), J.dtype).at[g, :, g + 1].add(J4[g, -1, :, g, -1, :])
    S = S.at[g, :, g].add(-C_own[:, :, :6]).at[g, :, g + 1].add(-C_own[:, :, 6:])
    S = S.at[h - 1, :, h].add(-C_prev[1:, :, :6]).at[h - 1, :, h + 1].add(-C_prev[1:, :, 6:])
    S = S[:, :, 1:].reshape(6 * m, 6 * m)
    separators, s_sign, s_ok = factor(S, "chain" if m >= 40 else "lu")  # a long separator chain: recursively
    u = jnp.diagonal(lu, axis1=-2, axis2=-1)
    sign = jnp.prod(lu_sign(lu, piv)) * s_sign
    pivots_ok = jnp.all(jnp.min(jnp.abs(u), axis=1) >= 1e-13 * jnp.max(jnp.abs(u), axis=1))
    ok = s_ok & pivots_ok & jnp.all(jnp.isfinite(X))
    return Chain(lu, piv, X, A_si_prev, A_si_own, separators), sign, ok


def _chain_solve(f, rhs):
    """x = J^-1 rhs from `Chain` factors: condense the interior right-hand sides onto the separators, solve
    the Schur system, recover the interiors."""
    n = rhs.shape[0]
    m, ni = f.lu.shape[:2]
    k = ni // 6 + 1
    rb = jnp.pad(rhs, (0, 6 * m * k - n)).reshape(m, k, 6)
    y = jax.scipy.linalg.lu_solve((f.lu, f.piv), rb[:, :-1].reshape(m, ni, 1))[..., 0]  # A_ii^-1 r_i
    r_s = rb[:, -1] - jnp.einsum("gai,gi->ga", f.rows_own, y)
    r_s = r_s.at[:-1].add(-jnp.einsum("gai,gi->ga", f.rows_prev[1:], y[1:]))
    x_s = solve(f.separators, r_s.reshape(-1)).reshape(m, 6)
    x_prev = jnp.concatenate([jnp.zeros((1, 6), rhs.dtype), x_s[:-1]])
    x_i = y - jnp.einsum("gic,gc->gi", f.coupling, jnp.concatenate([x_prev, x_s], axis=1))
    return jnp.concatenate([x_i.reshape(m, k - 1, 6), x_s[:, None]], axis=1).reshape(-1)[:n]


def factor(J, kind="lu"):
    """Factors of J, the sign of det J (0 for a singular J) and whether they are usable: (`Factors`, sign,
    ok). kind: "lu" (dense, partial pivoting; ok is True: a singular J shows as a non-finite solution) or
    "chain" (J a chain; substructured when it has at least 8 nodes, `chain_group_size`, else dense; ok:
    `chain_factor`'s)."""
    k = chain_group_size(J.shape[0]) if kind == "chain" else None
    if k is not None:
        return chain_factor(J, k)
    lu, piv = jax.scipy.linalg.lu_factor(J)
    return LU(lu, piv), lu_sign(lu, piv), jnp.array(True)


def solve(factors, rhs):
    """x = J^-1 rhs (n,) from `factor`'s factors of J; linear in rhs (so jvp, transpose and vmap apply)."""
    if isinstance(factors, Chain):
        return _chain_solve(factors, rhs)
    return jax.scipy.linalg.lu_solve(tuple(factors), rhs)


def chain_solve(J, rhs, k):
    """Solve J x = rhs for a chain Jacobian by substructuring (`chain_factor`); returns (x, sign of det J, ok),
    ok False for a (nearly) singular substructure or a non-finite x."""
    factors, sign, ok = chain_factor(J, k)
    x = _chain_solve(factors, rhs)
    return x, sign, ok & jnp.all(jnp.isfinite(x))

