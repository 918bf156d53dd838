"""``minimize``: MMA/GCMMA on a host loop (any Python ``fun``), or jitted (``minimize_jax``, a JAX ``fun``);
``method="optax"`` hands over to ``minimize_optax``.  The problem and its scaling: ``optimize.problem``.
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from . import mma
from .augmented_lagrangian import minimize_optax
from .mma import MMAOptions
from .problem import check_problem, normalise, scales, unscale
from .progress import Progress
from .result import (
    MAXITER,
    NONFINITE,
    RUNNING,
    SUCCESS,
    History,
    JaxHistory,
    JaxResult,
    OptimizeResult,
    status_message,
)

__all__ = ["minimize", "minimize_jax", "to_result"]

METHODS = ("mma", "gcmma", "optax")


# Jitted steps of the host loop: one compilation per (n, m, method and the integer/bool options); the
# float options are traced, so changing a move limit or an asymptote factor does not recompile.
_prepare = jax.jit(mma.prepare, static_argnames=("gcmma",))
_solve = jax.jit(mma.solve)
_check = jax.jit(mma.check)
_accept = jax.jit(mma.accept)
_init_state = jax.jit(mma.init_state)


def _shrink(rho0, rho):
    """Curvature terms raised tenfold after a trial point where fun failed (non-finite values): the next
    subproblem's step is shorter, toward the last accepted iterate, where fun was finite."""
    return 10.0 * rho0, 10.0 * rho


def _options(options, move):
    opts = options if options is not None else MMAOptions()
    if move is not None:
        opts = dataclasses.replace(opts, move=float(move))
    return opts


def minimize(
    fun,
    x0,
    bounds,
    method="gcmma",
    *,
    args=(),
    tol=1e-6,
    maxiter=None,
    f_scale=1.0,
    g_scale=1.0,
    move=None,
    options=None,
    verbose=True,
    jit=False,
    **optax_kwargs,
):
    """Minimise f(x) subject to g(x) <= 0 and lower <= x <= upper.

    fun(x, *args) -> (f, g, df_dx, dg_dx): objective (), constraints (m,) (g <= 0 feasible; m may be 0),
    gradient (n,), Jacobian (m, n); numpy or JAX arrays.  bounds = (lower, upper), scalars or (n,), finite;
    x0 is clipped into them.
    method: "gcmma" (globally convergent MMA, Svanberg 2002/2007, default), "mma" (Svanberg 1987 with the
    2007 approximation; both add a secant curvature term, ``MMAOptions.spectral``), "optax" (augmented
    Lagrangian on an optax optimiser, ``minimize_optax``, which takes ``optax_kwargs``).  tol: KKT residual
    (``kkt_residual``) of the scaled problem at which to stop.
    maxiter: outer iterations (default 200; optax: 100 augmented-Lagrangian iterations).
    f_scale, g_scale: the optimiser sees f_scale f and g_scale g (g_scale scalar or (m,)).
    move: move limit as a fraction of upper - lower (default 0.5).  options: ``MMAOptions``.
    verbose: print one line per iteration (default; False silences, an integer k prints every k-th).
    jit: run the whole loop as one jitted ``lax.while_loop`` (``minimize_jax``; fun must be JAX-traceable).
    Returns an ``OptimizeResult``; success is False, with a message, when the iteration limit is reached or
    fun returns non-finite values (a non-finite value at x0 raises ValueError).
    """
    method = method.lower()
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if method == "optax":
        if jit:
            raise ValueError("jit=True runs 'mma' or 'gcmma'; the optax route is a host loop")
        return minimize_optax(
            fun, x0, bounds, args=args, tol=tol, maxiter=100 if maxiter is None else maxiter,
            f_scale=f_scale, g_scale=g_scale, verbose=verbose, **optax_kwargs,
        )
    if optax_kwargs:
        raise TypeError(f"unexpected arguments for method {method!r}: {sorted(optax_kwargs)}")
    maxiter = 200 if maxiter is None else int(maxiter)
    opts = _options(options, move)
    x0, lower, upper = check_problem(x0, bounds)
    if jit:
        res = _minimize_jit(fun, x0, (lower, upper), method, args=args, tol=tol, maxiter=maxiter,
                            f_scale=f_scale, g_scale=g_scale, options=opts)
        out = to_result(res, method, tol, maxiter)
        progress = Progress(verbose, method)  # the loop ran inside jit: report its history afterwards
        h = out.history
        for k in range(len(h)):
            gmax = float(np.max(h.constraints[k], initial=-np.inf))
            progress.line(k, int(h.inner[k]), int(h.nfev[k]), float(h.fun[k]), gmax, float(h.kkt[k]),
                          force=k == 0)
        progress.done(out.message)
        return out
    return _minimize_host(
        fun, x0, lower, upper, method == "gcmma", args, tol, maxiter, f_scale, g_scale, opts, verbose
    )


def _minimize_host(fun, x0, lower, upper, gcmma, args, tol, maxiter, f_scale, g_scale, opts, verbose):
    n = x0.shape[0]
    name = "gcmma" if gcmma else "mma"
    progress = Progress(verbose, name)
    nfev = 0

    def evaluate(x):
        nonlocal nfev
        nfev += 1
        return normalise(fun(np.array(x, dtype=np.float64), *args), n, f_scale, g_scale, np)

    v, m = evaluate(x0)
    if not v.finite:
        raise ValueError("fun returned non-finite values at x0")
    xmin, xmax = jnp.asarray(lower), jnp.asarray(upper)
    state = _init_state(jnp.asarray(x0), v.f, v.g, v.df, v.dg, xmin, xmax, opts)
    rows = []

    def record(state, inner):
        f, g, _ = unscale(float(state.f), np.asarray(state.g), np.asarray(state.lam), m,
                           f_scale, g_scale, np)
        f, kkt = float(f), float(state.kkt)
        rows.append((f, g, kkt, inner, nfev, np.asarray(state.x)))
        progress.line(len(rows) - 1, inner, nfev, f, float(np.max(g, initial=-np.inf)), kkt,
                      force=len(rows) == 1)

    record(state, 0)
    status = SUCCESS if float(state.kkt) <= tol else (MAXITER if maxiter == 0 else RUNNING)
    while status == RUNNING:
        low, upp, rho0, rho = _prepare(state, xmin, xmax, opts, gcmma=gcmma)
        trial = _solve(state, low, upp, rho0, rho, xmin, xmax, opts)
        v, _ = evaluate(trial.sol.x)
        inner = 0
        while (gcmma or not v.finite) and inner < opts.max_inner:
            if v.finite:
                ok, rho0, rho = _check(state, trial, v.f, v.g, xmin, xmax, opts)
                if bool(ok):
                    break
            else:  # fun failed at the trial point (e.g. a solve that did not converge): a shorter step
                rho0, rho = _shrink(rho0, rho)
            trial = _solve(state, low, upp, rho0, rho, xmin, xmax, opts)
            v, _ = evaluate(trial.sol.x)
            inner += 1
        if not v.finite:
            status = NONFINITE
            break
        state = _accept(state, trial, v.f, v.g, v.df, v.dg, inner + 1, xmin, xmax)
        record(state, inner)
        if float(state.kkt) <= tol:
            status = SUCCESS
        elif int(state.k) >= maxiter:
            status = MAXITER

    f, g, lam = unscale(float(state.f), np.asarray(state.g), np.asarray(state.lam), m,
                         f_scale, g_scale, np)
    hist = History(*(np.array([r[i] for r in rows]) for i in range(6)))
    if m == 0:
        hist.constraints = hist.constraints.reshape(len(rows), 0)
    nit = int(state.k)
    kkt = float(state.kkt)
    message = status_message(status, nit, kkt, tol, float(np.max(np.maximum(g, 0), initial=0.0)),
                             maxiter)
    progress.done(message)
    return OptimizeResult(
        x=np.asarray(state.x), fun=float(f), constraints=g, multipliers=lam, kkt=kkt,
        success=status == SUCCESS, status=status, message=message, nit=nit, nfev=nfev,
        history=hist, method=name,
    )


def minimize_jax(
    fun,
    x0,
    bounds,
    method="gcmma",
    *,
    args=(),
    tol=1e-6,
    maxiter=200,
    f_scale=1.0,
    g_scale=1.0,
    move=None,
    options=None,
):
    """MMA/GCMMA as one ``lax.while_loop``: jittable and vmappable when fun is JAX-traceable.

    Arguments as ``minimize`` (x0, bounds, args, tol, f_scale and g_scale may be traced, e.g. batched by
    ``jax.vmap``; fun, method, maxiter, move and options are static).  Inputs are not validated (use
    ``check_problem`` outside jit).  Returns a ``JaxResult``; its ``history`` has maxiter + 1 rows.
    Under vmap the batch runs until its slowest member stops; each member keeps its own status.
    """
    method = method.lower()
    if method not in ("mma", "gcmma"):
        raise ValueError(f"minimize_jax runs 'mma' or 'gcmma', got {method!r}")
    gcmma = method == "gcmma"
    opts = _options(options, move)
    lower, upper = bounds
    x0 = jnp.asarray(x0, jnp.float64)
    n = x0.shape[0]
    xmin = jnp.broadcast_to(jnp.asarray(lower, jnp.float64), (n,))
    xmax = jnp.broadcast_to(jnp.asarray(upper, jnp.float64), (n,))
    x0 = jnp.clip(x0, xmin, xmax)

    def evaluate(x):
        return normalise(fun(x, *args), n, f_scale, g_scale, jnp)[0]

    v0 = evaluate(x0)
    state = mma.init_state(x0, v0.f, v0.g, v0.df, v0.dg, xmin, xmax, opts)
    rows = maxiter + 1

    def put(hist, k, s, inner):
        return JaxHistory(
            hist.fun.at[k].set(s.f), hist.constraints.at[k].set(s.g), hist.kkt.at[k].set(s.kkt),
            hist.inner.at[k].set(inner), hist.nfev.at[k].set(s.nfev), hist.x.at[k].set(s.x),
        )

    z = jnp.zeros
    hist = JaxHistory(z(rows), z((rows,) + v0.g.shape), z(rows), z(rows, int), z(rows, int), z((rows, n)))
    hist = put(hist, 0, state, 0)
    status = jnp.where(
        ~v0.finite, NONFINITE, jnp.where(state.kkt <= tol, SUCCESS, MAXITER if maxiter == 0 else RUNNING)
    )

    # One flat loop: each pass solves one subproblem and evaluates fun once, then either accepts the
    # candidate (new outer iteration) or, for GCMMA, raises rho for an inner iteration.  The subproblem
    # solver and fun then appear once in the compiled program.
    def body(carry):
        state, status, hist, params, inner = carry
        trial = mma.solve(state, *params, xmin, xmax, opts)
        v = evaluate(trial.sol.x)
        if gcmma:
            ok, rho0, rho = mma.check(state, trial, v.f, v.g, xmin, xmax, opts)
            done = ok | (inner >= opts.max_inner)
            retry_params = (params[0], params[1], rho0, rho)
        else:
            done = jnp.asarray(True)
            retry_params = params
        # a failed trial point (non-finite fun): retry with a shorter step, as the host loop does
        retry_params = jax.tree.map(lambda a, b: jnp.where(v.finite, a, b), retry_params,
                                    (params[0], params[1], *_shrink(params[2], params[3])))
        new = mma.accept(state, trial, v.f, v.g, v.df, v.dg, inner + 1, xmin, xmax)
        take = done & v.finite
        pick = lambda a, b: jax.tree.map(lambda u, w: jnp.where(take, u, w), a, b)  # noqa: E731
        failed = state._replace(nfev=new.nfev)
        state_out = pick(new, jax.tree.map(lambda u, w: jnp.where(v.finite, u, w), state, failed))
        hist = pick(put(hist, new.k, new, inner), hist)
        params = pick(mma.prepare(new, xmin, xmax, opts, gcmma), retry_params)
        status = jnp.where(
            ~v.finite & (inner >= opts.max_inner),
            NONFINITE,
            jnp.where(
                take & (new.kkt <= tol), SUCCESS, jnp.where(take & (new.k >= maxiter), MAXITER, RUNNING)
            ),
        )
        return state_out, status, hist, params, jnp.where(take, 0, inner + 1)

    carry = (state, status, hist, mma.prepare(state, xmin, xmax, opts, gcmma), jnp.asarray(0))
    state, status, hist, _, _ = jax.lax.while_loop(lambda c: c[1] == RUNNING, body, carry)
    nit = state.k
    valid = jnp.arange(rows) <= nit
    hist = jax.tree.map(
        lambda h: jnp.where(valid.reshape((rows,) + (1,) * (h.ndim - 1)), h, h[nit]), hist
    )
    m_user = _user_m(fun, x0, args)
    f, g, lam = unscale(state.f, state.g, state.lam, m_user, f_scale, g_scale, jnp)
    fs, gs = scales(f_scale, g_scale, m_user, jnp)
    hist = hist._replace(fun=hist.fun / fs, constraints=(hist.constraints / gs)[:, :m_user])
    return JaxResult(
        x=state.x, fun=f, constraints=g, multipliers=lam, kkt=state.kkt, success=status == SUCCESS,
        status=status, nit=nit, nfev=state.nfev, history=hist,
    )


# Compiled once per (fun, method, maxiter, n, m, integer options); a fun that is a new lambda each call
# recompiles.
_minimize_jit = jax.jit(minimize_jax, static_argnames=("fun", "method", "maxiter"))


def _user_m(fun, x0, args):
    """Number of constraints fun returns (0 allowed), from its output shape (no evaluation)."""
    shapes = jax.eval_shape(lambda x: fun(x, *args), x0)
    return int(np.prod(shapes[1].shape))


def to_result(res: JaxResult, method, tol, maxiter) -> OptimizeResult:
    """Host ``OptimizeResult`` (history trimmed to nit + 1 rows, message) from an unbatched ``JaxResult``."""
    nit = int(res.nit)
    status = int(res.status)
    g = np.asarray(res.constraints)
    kkt = float(res.kkt)
    h = res.history
    hist = History(*(np.asarray(a)[: nit + 1] for a in (h.fun, h.constraints, h.kkt, h.inner, h.nfev, h.x)))
    message = status_message(status, nit, kkt, tol, float(np.max(np.maximum(g, 0), initial=0.0)), maxiter)
    return OptimizeResult(
        x=np.asarray(res.x), fun=float(res.fun), constraints=g, multipliers=np.asarray(res.multipliers),
        kkt=kkt, success=status == SUCCESS, status=status, message=message, nit=nit, nfev=int(res.nfev),
        history=hist, method=method,
    )
