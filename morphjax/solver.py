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
the unloaded problem's (another equilibrium branch). A warm step iterates as a chord (simplified Newton)
method where it can: once a Newton increment is within `CHORD_RADIUS` of the structure's size it reuses
that iteration's factors while each increment is at most `CHORD_CONTRACTION` of the one before (a residual,
a solve and an update per iteration, about a third of a Newton iteration on the HALE wing), and factors J
again where the contraction is poorer (an increment that grew is not applied, and the rest of the step is
Newton's). From a start that close (an ordered sweep's extrapolation) that is one factorisation per point.
The loop is flat (one turn, one iteration; `_iteration`), and under `jax.vmap` a queue (`lanes.queue`)
iterates a few points at a time and refills the lane of a point that is done, so points with short and long
paths share a batch at the cost of their own paths.

Each Newton iteration factors J once (`morphjax.linear`): dense LU with partial pivoting, or, for a chain Jacobian
(a clamped chain of beam elements without hinges, which the caller knows from the topology:
`Options.linear_solver`), substructuring, about O(n) instead of O(n^3); the kind is static, and the sign of
det J comes with the factorisation. The factors of the last converged step's last J are carried and returned
(`solve(..., factors=True)`): the implicit-differentiation rule (`implicit.root`) solves with them instead of
evaluating and factoring J again; where the converged step ended with chord increments those factors are
of an earlier iterate (`Status.chord`), and the rule factors J at the state again.
"""

from dataclasses import dataclass
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax.custom_batching import custom_vmap

from morphjax import lanes, linear

__all__ = ["CHORD_CONTRACTION", "CHORD_RADIUS", "ConvergenceError", "Options", "Status", "linear_kind",
           "require_float64", "solve"]

# a warm step reuses J's factors from an iterate whose Newton increment was within CHORD_RADIUS max(length, 1)
# (farther, the stiff modes' geometric stiffness changes too much for them to contract), while each increment
# is at most CHORD_CONTRACTION of the one before
CHORD_RADIUS = 1e-5
CHORD_CONTRACTION = 0.1


@dataclass(frozen=True)
class Options:
    """Solver settings (static). `tolerance`: relative residual ||r|| <= tol * scale, or increment
    ||dz||_inf <= tol 1e-2 max(length, 1); `steps`: initial continuation steps; `max_steps`: attempted steps in all;
    `stall_iterations` w: a Newton step is given up when the smallest residual of its last w iterations is not
    a tenth of the smallest before them (0: only after `max_iterations`)."""

    steps: int = 1
    tolerance: float = 1e-10
    max_iterations: int = 25
    max_steps: int = 200
    min_step: float = 1e-6
    fast_iterations: int = 5
    stall_iterations: int = 8
    # "chain": the caller knows J is a chain (`linear.chain_factor`; an iteration whose substructure is
    # singular fails like a non-finite one); "lu": dense LU; "auto": the caller decides from its topology
    # (`equilibrium.solve`), dense LU where it does not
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
    chord: jnp.ndarray  # bool: the converged step ended with chord increments (`solve`'s factors: an earlier
    # iterate's, not within one increment of the state)


def linear_kind(options):
    """The factorisation of the Newton Jacobian (`linear.factor`), static: "chain" where the caller said so
    (it knows the topology), else dense LU."""
    return "chain" if options.linear_solver == "chain" else "lu"


class _Carry(NamedTuple):
    """The solver's loop state. One turn of the loop is one Newton iteration; a continuation step ends (and
    the next begins) inside the loop, so the loop is flat: under `jax.vmap` a point that needs many steps
    does not hold the others' Newton iterations back, and `lanes.queue` can refill a finished point's lane."""

    state: object  # the Newton iterate
    base: object  # the state at the last converged load level
    lam: jnp.ndarray  # last converged load level
    dlam: jnp.ndarray  # current step size
    target: jnp.ndarray  # load level of the current step
    it: jnp.ndarray  # Newton iterations (evaluations) in the current step
    skipped: jnp.ndarray  # of which chord increments not applied (rejected)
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
    factors: object  # `linear.Factors` of the last J factored (zeros before the first); at the end of a
    # converged solve, the last step's
    sign: jnp.ndarray  # the sign of their determinant
    chord: jnp.ndarray  # the last iteration reused them (a chord iteration)
    chords: jnp.ndarray  # the current step may iterate as a chord method (a warm step until an increment grew)
    fresh: jnp.ndarray  # the next iteration evaluates and factors J


def _start(state0, options, factors):
    """The loop state of a solve from state0 (lam = 0, the first step of 1 / `steps`), carrying `factors`."""
    nan = jnp.full(options.max_iterations + 1, jnp.nan)
    zero, inf, no = jnp.array(0), jnp.array(jnp.inf), jnp.array(False)
    dlam = jnp.array(1.0 / options.steps)
    return _Carry(state0, state0, jnp.array(0.0), dlam, jnp.minimum(dlam, 1.0), zero, zero, inf, nan, inf, zero,
                  zero, jnp.array(0.0), no, nan, state0, no, no, factors, jnp.array(0.0), no, no, jnp.array(True))


def _init(options, template, state0, start=None, sign=None, warm=True):
    """The loop state of a cold solve from state0, or, where `warm` (a traced bool), of a warm one: a single
    step to lam = 1 from `start`, whose tangent must keep `sign` (the sign of det J at state0, lam = 0), else
    it starts again cold. template: the shapes of the factors (`jax.eval_shape`), carried as zeros until a
    step converges."""
    c = _start(state0, options, jax.tree_util.tree_map(lambda a: jnp.zeros(a.shape, a.dtype), template))
    if start is None:
        return c
    one = jnp.array(1.0)
    return lanes.select(warm, c._replace(state=start, base=start, dlam=one, target=one, sign0=sign,
                                         warm=jnp.array(True), chords=jnp.array(True)), c)


def _running(options, c):
    """Whether the continuation goes on: lam below 1, the step not cut below `min_step`, steps left."""
    return (c.lam < 1.0) & (c.dlam >= options.min_step) & (c.steps < options.max_steps)


def _iteration(residual, residual_only, update, options, c, params, length):
    """One Newton iteration at the current step's load level, and the step's end when it has converged or
    failed.

    Converged at a state whose residual or increment is within tolerance (that increment is not applied), or
    after applying an increment dz_k that the contraction shows to be the last one needed: |dz_k| within
    100 tol_dz (the increment test, tol_dz = tol 1e-2 max(length, 1)) and the next one, predicted from the
    contraction, within tol_dz / 100: |dz_k|^3 / |dz_(k-1)|^2 after a Newton iteration (|dz_(k+1)| ~ C
    |dz_k|^2), |dz_k|^2 / |dz_(k-1)| after a chord one (linear, |dz_(k+1)| ~ theta |dz_k|). That state is the
    one the confirming iteration would return, without evaluating it. Failed: a non-finite residual or
    increment, no convergence after `max_iterations` iterations, or a stall: the smallest residual of the
    last `stall_iterations` w iterations is not a tenth of the smallest before them (from the step's second
    iteration on: the first, the predictor's, starts from the last converged state). Far from its basin
    Newton wanders with residuals of the same size; a converging step, however zig-zagged by the stiff axial
    modes of a slender beam, gains more than a factor ten every w = 8 iterations.

    Chord iterations (warm steps, where `residual_only` is given, module docstring): where `c.fresh` is False
    the residual alone is evaluated (`residual_only`) and solved with the step's last factors. Its increment
    is applied unless it is over half the one before (theta > 1/2: those factors no longer contract; the rest
    of the step is Newton's, from the same iterate); theta above `CHORD_CONTRACTION` makes the next
    iteration a Newton one, and so does a Newton increment over `CHORD_RADIUS` max(length, 1).

    At the step's end a converged step whose tangent has another determinant sign than the first converged
    step is refused like a failed one (the path crossed a singular tangent: static divergence, or a limit
    point such as the largest lift a trimmed wing can make; the equilibrium beyond it belongs to another
    branch). A refused step is halved and retried from the last converged state; one that converged within
    `fast_iterations` increments doubles the next step.
    """
    tol_dz = options.tolerance * 1e-2 * jnp.maximum(length, 1.0)

    def newton():
        r, J, scale = residual(c.state, params, c.target)
        return (r, scale, *linear.factor(J, linear_kind(options)))

    def chord():
        r, _, scale = residual_only(c.state, params, c.target)
        return r, scale, c.factors, c.sign, jnp.array(True)

    r, scale, factors, sign, usable = newton() if residual_only is None else jax.lax.cond(c.fresh, newton, chord)
    rn = jnp.linalg.norm(r)
    dz = linear.solve(factors, -r)
    dz_inf = jnp.max(jnp.abs(dz), initial=0.0)
    finite = usable & jnp.isfinite(rn) & jnp.all(jnp.isfinite(dz))
    reused = jnp.array(False) if residual_only is None else ~c.fresh
    theta = dz_inf / c.dz_prev  # 0 at the step's first iteration (dz_prev = inf)
    rejected = finite & reused & (theta > 0.5)
    done = finite & ~rejected & ((rn <= options.tolerance * scale) | (dz_inf <= tol_dz))
    last = jnp.where(reused, dz_inf**2 <= 1e-2 * tol_dz * c.dz_prev, dz_inf**3 <= 1e-2 * tol_dz * c.dz_prev**2)
    stop = finite & ~done & ~rejected & (dz_inf <= 1e2 * tol_dz) & last
    state = lanes.select(done | rejected, c.state, update(c.state, dz, params))
    hist = c.hist.at[c.it].set(rn)
    it = c.it + 1
    skipped = c.skipped + rejected
    w, k = options.stall_iterations, jnp.arange(hist.size)
    recent = jnp.min(jnp.where((k >= it - w) & (k < it), hist, jnp.inf))
    before = jnp.min(jnp.where((k >= 1) & (k < it - w), hist, jnp.inf))
    stalled = (w > 0) & (it > 2 * w) & ~(recent <= 0.1 * before)
    chords = c.chords & ~rejected
    fresh = ~chords | jnp.where(reused, theta > CHORD_CONTRACTION, dz_inf > CHORD_RADIUS * jnp.maximum(length, 1.0))
    going = c._replace(state=state, it=it, dz_prev=jnp.where(rejected, c.dz_prev, dz_inf), hist=hist, rn=rn,
                       skipped=skipped, factors=factors, sign=sign, chord=reused, chords=chords, fresh=fresh)

    # the step's end
    converged = done | stop
    increments = it - 1 - skipped + stop
    sign0 = jnp.where(converged & (c.sign0 == 0), sign, c.sign0)
    crossed = converged & (sign != sign0)
    ok = converged & ~crossed
    grow = jnp.where(increments <= options.fast_iterations, 2.0, 1.0)
    lam = jnp.where(ok, c.target, c.lam)
    dlam = jnp.where(ok, c.dlam * grow, 0.5 * c.dlam)
    base = lanes.select(ok, state, c.base)
    ended = _start(base, options, factors)._replace(
        base=base, lam=lam, dlam=dlam, target=jnp.minimum(lam + dlam, 1.0), rn=rn, its=c.its + increments,
        steps=c.steps + 1, sign0=sign0, singular=c.singular | crossed, history=hist, cold=c.cold,
        fallback=c.fallback, sign=sign, chord=reused)
    # a warm start that fails (or crosses to another branch) is not halved: the solve starts again cold
    cold = _start(c.cold, options, factors)._replace(rn=rn, its=c.its + increments, steps=c.steps + 1, history=hist,
                                                     fallback=jnp.array(True))
    ended = lanes.select(c.warm & ~ok, cold, ended)
    return lanes.select(converged | ~finite | stalled | (it > options.max_iterations), ended, going)


def _outcome(c):
    """(state at the last converged level, Status, the last factors of J) of a finished loop state."""
    converged = c.lam >= 1.0
    status = Status(converged, c.lam, c.its, c.steps, c.rn, c.singular & ~converged, c.history, c.fallback, c.chord)
    return c.base, status, c.factors


def _loop(step, options, template, state0, params, length, *start):
    c = jax.lax.while_loop(partial(_running, options), lambda c: step(c, params, length),
                           _init(options, template, state0, *start))
    return _outcome(c)


def _batched(step, options, template, n, batched, state0, params, length, *start):
    """`solve` over n points (the `jax.vmap` rule): the loop of every point through `lanes.queue`, each
    point on its own path and with its own result."""
    b_state, b_params, b_length, *b_start = batched
    out = lanes.queue(partial(_init, options, template), step, partial(_running, options), _outcome, n,
                      (state0, *start), (b_state, *b_start), (params, length), (b_params, b_length))
    return out, jax.tree_util.tree_map(lambda _: True, out)


def require_float64():
    """Raise RuntimeError when JAX computes in float32 (``jax_enable_x64`` turned off after importing
    morphjax): Newton's tolerances (1e-10 relative) and the gradient checks need float64."""
    if jax.dtypes.canonicalize_dtype(jnp.float64) != jnp.float64:
        raise RuntimeError("morphjax solves in float64, but JAX's jax_enable_x64 is off: turn it back on with "
                           "jax.config.update('jax_enable_x64', True) before solving")


def solve(residual, update, state0, params, length, options=Options(), start=None, sign=None, factors=False,
          warm=True, residual_only=None):
    """Continuation in lam from 0 to 1 (adaptive steps, Newton at each, `_iteration`); returns (state at the
    last converged level, Status). length: a characteristic length (m) for the increment test.

    start: a state like state0 (e.g. the equilibrium of a nearby point) to start from instead, warm: one
    Newton step straight to lam = 1. It is accepted when it converges with the sign of det J that the
    tangent has at state0, lam = 0 (the branch of the cold path): `sign` where the caller knows it, else
    evaluated once, before the loop; otherwise the solve starts again cold from state0 and says so
    (`Status.fallback`). warm: whether to use `start` (a bool, possibly traced: False solves cold, so that one
    compiled program serves both). residual_only: (state, params, lam) -> (r, anything, scale), the residual
    without its Jacobian, for a warm start's chord iterations (module docstring; a cold solve's program is the
    same, so that cold and warm-capable programs give the same numbers); without it every iteration is a
    Newton one.

    factors=True: (state, Status, factors), the factors (`linear.Factors`) of the last J the converged solve
    evaluated, J(z_k, params, 1): at the returned state z itself when the last iteration's residual or
    increment was within tolerance, else (convergence predicted from the last increment, `_iteration`) at the
    iterate before it, |z - z_k|_inf <= tolerance max(length, 1); where the step ended with chord increments
    (`Status.chord`), at the iterate where J was last factored. For `implicit.root`. When the solve did not
    converge, of the last J factored (zeros if none).

    Under `jax.vmap` the points go through `lanes.queue`: each keeps its own path and its own result. The result
    carries no derivative (the inputs are `stop_gradient`ed; `implicit.root` differentiates the converged
    state). Raises RuntimeError without float64 (`require_float64`)."""
    require_float64()
    # jitted, so that the shapes of its factors, the sign at state0 and the loop's iteration trace it once
    residual = jax.jit(residual)
    zero = jnp.asarray(0.0)  # a load level typed like the loop's
    chord = None if residual_only is None else jax.jit(residual_only)
    step = partial(_iteration, residual, chord, update, options)
    args = jax.lax.stop_gradient((state0, params, length))
    kind = linear_kind(options)
    template = jax.eval_shape(lambda s, p: linear.factor(residual(s, p, zero)[1], kind)[0], *args[:2])
    run = custom_vmap(partial(_loop, step, options, template))
    run.def_vmap(partial(_batched, step, options, template))
    if start is not None:
        if sign is None:
            sign = linear.factor(residual(args[0], args[1], zero)[1], kind)[1]
        args += (jax.lax.stop_gradient(start), jnp.asarray(sign, float), jnp.asarray(warm, bool))
    out = run(*args)
    return out if factors else out[:2]


class ConvergenceError(RuntimeError):
    """A solve that did not reach its target; `.result` holds what was reached (converged = False)."""

    def __init__(self, message, result=None):
        super().__init__(message)
        self.result = result
