"""Newton-Raphson with load continuation, jittable, reporting status instead of raising.

The problem is given by two pure functions (paper section 6, eqs. 18-19):
  residual(state, params, lam) -> (r, J, scale): residual vector, its Jacobian with respect to the increment
      dz of the unknowns, and a force scale for the relative tolerance;
  update(state, dz, params) -> state.
The load parameter lam goes from 0 to 1 in adaptive steps. At each step the first Newton iteration from the
last converged state is the tangent predictor of eq. 18 (J dz = -R(lam + dlam)), the following ones correct at
constant lam. A step that fails (no convergence within `max_iterations`, a non-finite value, a singular
tangent, a tangent whose determinant changed sign) is halved and retried; a step that converges in few
iterations lets the next one grow. A warm start (`solve`'s start, a nearby equilibrium) takes one step to
lam = 1 from it, and starts again cold when that step fails or its tangent's determinant has another sign than
the unloaded problem's (another equilibrium branch). The loop is flat (one turn, one Newton iteration;
`_iteration`), and under `jax.vmap` a queue (`_queue`) iterates a few points at a time and refills the lane of
a point that is done, so points with short and long paths share a batch at the cost of their own paths.

The linear solve (`linear_solve`) is a dense LU with partial pivoting, or, for a chain Jacobian (a clamped
chain of beam elements without hinges: node-major dofs, each node coupled to its neighbours only, known from
the topology or detected at run time), substructuring (`chain_solve`: batched LU of groups of nodes and a
small separator system), about O(n) instead of O(n^3). Either way the sign of det J comes with the factorisation.
"""

from dataclasses import dataclass
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.custom_batching import custom_vmap


@dataclass(frozen=True)
class Options:
    """Solver settings (static). `tolerance`: relative residual ||r|| <= tol * scale, or increment
    ||dz||_inf <= tol * length; `steps`: initial continuation steps; `max_steps`: attempted steps in all;
    `stall_iterations` w: a Newton step is given up when the smallest residual of its last w iterations is not
    a tenth of the smallest before them (0: only after `max_iterations`)."""

    steps: int = 1
    tolerance: float = 1e-10
    max_iterations: int = 25
    max_steps: int = 200
    min_step: float = 1e-6
    fast_iterations: int = 5
    stall_iterations: int = 8
    # "auto": `chain_solve` for a chain Jacobian (checked at run time), else dense LU; "chain": the caller
    # knows J is a chain (`chain_solve`, dense LU where a substructure is nearly singular); "lu": dense LU
    linear_solver: str = "auto"

    def __post_init__(self):
        if self.linear_solver not in ("auto", "chain", "lu"):
            raise ValueError(f"linear_solver must be 'auto', 'chain' or 'lu', not {self.linear_solver!r}")


class Status(NamedTuple):
    """Outcome of a solve (arrays, so it can be carried by jit and vmap)."""

    converged: jnp.ndarray  # bool
    load_level: jnp.ndarray  # lam reached with a converged state
    iterations: jnp.ndarray  # Newton iterations in all
    steps: jnp.ndarray  # continuation steps attempted
    residual_norm: jnp.ndarray  # ||r|| at the end of the last Newton correction
    singular: jnp.ndarray  # bool: a step was refused because the tangent changed sign (det J crossed zero)
    history: jnp.ndarray  # (max_iterations + 1,) residual norms of the last Newton correction
    fallback: jnp.ndarray  # bool: a warm start (`solve`'s start) failed and the solve started again cold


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
    `chain_solve`, unless it reports a nearly singular substructure; "chain": the same without the check (the
    caller knows the topology); otherwise (and for "lu") dense LU with partial pivoting."""
    n = J.shape[0]
    mode = "auto" if options is None else options.linear_solver
    k = chain_group_size(n) if mode != "lu" else None
    if k is None:
        return _lu_solve(J, rhs)
    if mode == "chain":
        x, sign, ok = chain_solve(J, rhs, k)
    else:
        chain = ~jnp.any(jnp.where(_far_mask(n), J, 0.0) != 0.0)
        not_tried = (rhs, jnp.zeros((), J.dtype), False)
        x, sign, ok = jax.lax.cond(chain, lambda: chain_solve(J, rhs, k), lambda: not_tried)
    # one dense-LU branch, in a second conditional (not nested: XLA then copies J, which costs as much as the
    # chain solve)
    return jax.lax.cond(ok, lambda: (x, sign), lambda: _lu_solve(J, rhs))


class _Carry(NamedTuple):
    """The solver's loop state. One turn of the loop is one Newton iteration; a continuation step ends (and
    the next begins) inside the loop, so the loop is flat: under `jax.vmap` a point that needs many steps
    does not hold the others' Newton iterations back, and `_queue` can refill a finished point's lane."""

    state: object  # the Newton iterate
    base: object  # the state at the last converged load level
    lam: jnp.ndarray  # last converged load level
    dlam: jnp.ndarray  # current step size
    target: jnp.ndarray  # load level of the current step
    it: jnp.ndarray  # Newton iterations (evaluations) in the current step
    dz_prev: jnp.ndarray  # |dz|_inf of the previous iteration of the step
    hist: jnp.ndarray  # (max_iterations + 1,) residual norms of the current step
    rn: jnp.ndarray  # ||r|| at the last evaluated state
    its: jnp.ndarray  # Newton iterations (increments applied) in all
    steps: jnp.ndarray  # continuation steps attempted
    sign0: jnp.ndarray  # sign of det J at the first converged step (0 before it; a warm start's: given)
    singular: jnp.ndarray  # a step was refused because det J changed sign
    history: jnp.ndarray  # hist of the last finished step
    cold: object  # the cold start state (where a failed warm start starts again)
    warm: jnp.ndarray  # the current step is a warm start's (one step to lam = 1 from the start state)
    fallback: jnp.ndarray  # a warm start failed


def _start(state0, options):
    """The loop state of a solve from state0 (lam = 0, the first step of 1 / `steps`)."""
    nan = jnp.full(options.max_iterations + 1, jnp.nan)
    zero, inf, no = jnp.array(0), jnp.array(jnp.inf), jnp.array(False)
    dlam = jnp.array(1.0 / options.steps)
    return _Carry(state0, state0, jnp.array(0.0), dlam, jnp.minimum(dlam, 1.0), zero, inf, nan, inf, zero, zero,
                  jnp.array(0.0), no, nan, state0, no, no)


def _init(options, state0, start=None, sign=None):
    """The loop state of a cold solve from state0, or of a warm one: a single step to lam = 1 from `start`,
    whose tangent must keep `sign` (the sign of det J at state0, lam = 0), else it starts again cold."""
    c = _start(state0, options)
    if start is None:
        return c
    one = jnp.array(1.0)
    return c._replace(state=start, base=start, dlam=one, target=one, sign0=sign, warm=jnp.array(True))


def _running(options, c):
    """Whether the continuation goes on: lam below 1, the step not cut below `min_step`, steps left."""
    return (c.lam < 1.0) & (c.dlam >= options.min_step) & (c.steps < options.max_steps)


def _select(pred, a, b):
    return jax.tree_util.tree_map(lambda x, y: jnp.where(pred, x, y), a, b)


def _iteration(residual, update, options, c, params, length):
    """One Newton iteration at the current step's load level, and the step's end when it has converged or
    failed.

    Converged at a state whose residual or increment is within tolerance (that increment is not applied), or
    after applying an increment dz_k that quadratic convergence shows to be the last one needed: |dz_k| within
    100 tol_dz (the increment test, tol_dz = tol 1e-2 max(length, 1)) and the next one, predicted from the
    contraction, |dz_k|^3 / |dz_(k-1)|^2 (Newton: |dz_(k+1)| ~ C |dz_k|^2), within tol_dz / 100. That state
    is the one the confirming iteration would return, without evaluating and factoring its Jacobian. Failed:
    a non-finite residual or increment, no convergence after `max_iterations` increments, or a stall: the
    smallest residual of the last `stall_iterations` w iterations is not a tenth of the smallest before them
    (from the step's second iteration on: the first, the predictor's, starts from the last converged state).
    Far from its basin Newton wanders with residuals of the same size; a converging step, however zig-zagged
    by the stiff axial modes of a slender beam, gains more than a factor ten every w = 8 iterations.

    At the step's end a converged step whose tangent has another determinant sign than the first converged
    step is refused like a failed one (the path crossed a singular tangent: static divergence, or a limit
    point such as the largest lift a trimmed wing can make; the equilibrium beyond it belongs to another
    branch). A refused step is halved and retried from the last converged state; one that converged within
    `fast_iterations` doubles the next step.
    """
    tol_dz = options.tolerance * 1e-2 * jnp.maximum(length, 1.0)
    r, J, scale = residual(c.state, params, c.target)
    rn = jnp.linalg.norm(r)
    dz, sign = linear_solve(J, -r, options)
    dz_inf = jnp.max(jnp.abs(dz), initial=0.0)
    finite = jnp.isfinite(rn) & jnp.all(jnp.isfinite(dz))
    done = finite & ((rn <= options.tolerance * scale) | (dz_inf <= tol_dz))
    stop = finite & ~done & (dz_inf <= 1e2 * tol_dz) & (dz_inf**3 <= 1e-2 * tol_dz * c.dz_prev**2)
    state = _select(done, c.state, update(c.state, dz, params))
    hist = c.hist.at[c.it].set(rn)
    it = c.it + 1
    w, k = options.stall_iterations, jnp.arange(hist.size)
    recent = jnp.min(jnp.where((k >= it - w) & (k < it), hist, jnp.inf))
    before = jnp.min(jnp.where((k >= 1) & (k < it - w), hist, jnp.inf))
    stalled = (w > 0) & (it > 2 * w) & ~(recent <= 0.1 * before)
    going = c._replace(state=state, it=it, dz_prev=dz_inf, hist=hist, rn=rn)

    # the step's end
    converged = done | stop
    increments = it - 1 + stop
    sign0 = jnp.where(converged & (c.sign0 == 0), sign, c.sign0)
    crossed = converged & (sign != sign0)
    ok = converged & ~crossed
    grow = jnp.where(increments <= options.fast_iterations, 2.0, 1.0)
    lam = jnp.where(ok, c.target, c.lam)
    dlam = jnp.where(ok, c.dlam * grow, 0.5 * c.dlam)
    base = _select(ok, state, c.base)
    ended = _start(base, options)._replace(
        base=base, lam=lam, dlam=dlam, target=jnp.minimum(lam + dlam, 1.0), rn=rn, its=c.its + increments,
        steps=c.steps + 1, sign0=sign0, singular=c.singular | crossed, history=hist, cold=c.cold,
        fallback=c.fallback)
    # a warm start that fails (or crosses to another branch) is not halved: the solve starts again cold
    cold = _start(c.cold, options)._replace(rn=rn, its=c.its + increments, steps=c.steps + 1, history=hist,
                                            fallback=jnp.array(True))
    ended = _select(c.warm & ~ok, cold, ended)
    return _select(converged | ~finite | stalled | (it > options.max_iterations), ended, going)


def _outcome(c):
    """(state at the last converged level, Status) of a finished loop state."""
    converged = c.lam >= 1.0
    return c.base, Status(converged, c.lam, c.its, c.steps, c.rn, c.singular & ~converged, c.history, c.fallback)


def _loop(step, options, state0, params, length, *start):
    c = jax.lax.while_loop(partial(_running, options), lambda c: step(c, params, length),
                           _init(options, state0, *start))
    return _outcome(c)


def lanes(n):
    """Points iterated at once when `solve` runs under `jax.vmap` over n points (`_queue`): all n on an
    accelerator, where a batched iteration costs little more than a single one; one on a CPU, where a batched
    iteration costs more per point than a single one (XLA:CPU runs batched LU factorisations and products
    point after point, with less efficient loops; measured on 2 cores, 32 flight points: 19 ms per point with
    1 lane, 24 with 2, 28 with 8), so the queue solves the points one after the other inside the compiled
    program and the parallelism comes from sharding the batch across devices (`morphjax.sweep`)."""
    return n if jax.default_backend() != "cpu" else 1


def _queue(step, options, n, batched, state0, params, length, *start):
    """`solve` over n points (the `jax.vmap` rule): k = `lanes`(n) lanes iterate in lockstep; when a lane's
    point has finished (converged or given up), its outcome is stored and the lane takes the next point.

    A batched `while_loop` runs until its slowest point is done, every lane computing meanwhile, so n points
    whose Newton paths differ (1 to 3 continuation steps, 6 to 50 iterations) cost n times the longest path;
    the queue costs about the sum of the paths (divided among k lanes), with the same result for every point."""
    k = lanes(n)
    if k >= n:
        full = jax.tree_util.tree_map(lambda a, b: a if b else jnp.broadcast_to(a, (n,) + jnp.shape(a)),
                                      (state0, params, length, *start), tuple(batched))
        out = jax.vmap(partial(_loop, step, options))(*full)
        return out, jax.tree_util.tree_map(lambda _: True, out)

    def at(i, tree, flags):  # point i of the batched leaves; the others are shared
        return jax.tree_util.tree_map(lambda a, b: a[i] if b else a, tree, flags)

    b_state, b_params, b_length, *b_start = batched
    begin = jax.vmap(lambda i: _init(options, at(i, state0, b_state), *at(i, start, tuple(b_start))))
    lane_step = jax.vmap(lambda c, i: step(c, at(i, params, b_params), at(i, length, b_length)))
    running = jax.vmap(partial(_running, options))
    select = jax.vmap(_select)
    shapes = jax.eval_shape(lambda: jax.vmap(_outcome)(begin(jnp.arange(n))))
    out = jax.tree_util.tree_map(lambda a: jnp.zeros(a.shape, a.dtype), shapes)

    def body(q):
        c, point, active, next_point, out = q
        c = select(running(c), lane_step(c, point), c)  # (per lane: rows of c, point)
        finished = active & ~running(c)
        out = jax.tree_util.tree_map(lambda o, r: o.at[jnp.where(finished, point, n)].set(r, mode="drop"),
                                     out, jax.vmap(_outcome)(c))
        new = next_point + jnp.cumsum(finished) - 1
        take = finished & (new < n)
        point = jnp.where(take, new, point)
        c = select(take, begin(point), c)
        return c, point, (active & ~finished) | take, next_point + jnp.sum(take), out

    point = jnp.arange(k)
    init = (begin(point), point, jnp.ones(k, bool), jnp.array(k), out)
    out = jax.lax.while_loop(lambda q: jnp.any(q[2]), body, init)[-1]
    return out, jax.tree_util.tree_map(lambda _: True, out)


def solve(residual, update, state0, params, length, options=Options(), start=None, sign=None):
    """Continuation in lam from 0 to 1 (adaptive steps, Newton at each, `_iteration`); returns (state at the
    last converged level, Status). length: a characteristic length (m) for the increment test.

    start: a state like state0 (e.g. the equilibrium of a nearby point) to start from instead, warm: one
    Newton step straight to lam = 1. It is accepted when it converges with the sign of det J that the
    tangent has at state0, lam = 0 (the branch of the cold path): `sign` where the caller knows it, else
    evaluated once, before the loop; otherwise the solve starts again cold from state0 and says so
    (`Status.fallback`).

    Under `jax.vmap` the points go through `_queue`: each keeps its own path and its own result. The result
    carries no derivative (the inputs are `stop_gradient`ed; `implicit.root` differentiates the converged
    state)."""
    step = partial(_iteration, residual, update, options)
    run = custom_vmap(partial(_loop, step, options))
    run.def_vmap(partial(_queue, step, options))
    args = jax.lax.stop_gradient((state0, params, length))
    if start is None:
        return run(*args)
    if sign is None:
        _, J, _ = residual(args[0], args[1], 0.0)
        sign = linear_solve(J, jnp.zeros(J.shape[0], J.dtype), options)[1]
    return run(*args, jax.lax.stop_gradient(start), jnp.asarray(sign, float))


class ConvergenceError(RuntimeError):
    """A solve that did not reach its target; `.result` holds what was reached (converged = False)."""

    def __init__(self, message, result=None):
        super().__init__(message)
        self.result = result
