"""MMA and GCMMA outer iterations (Svanberg 1987, 2002, 2007) as pure JAX functions.

One outer iteration k of either method:

1. asymptotes (Svanberg's 2007 notes, with their default constants): for k <= 2,
   l = x - s0 (xmax - xmin), u = x + s0 (xmax - xmin) with s0 = ``asyinit``; afterwards each variable's
   gap x - l, u - x is multiplied by ``asydecr`` if it oscillates, (x^k - x^{k-1})(x^{k-1} - x^{k-2}) < 0,
   by ``asyincr`` if it moves monotonically, and kept within [asymin, asymax] (xmax - xmin) of x;
2. the convex approximation and its subproblem (``subproblem.py``), solved for the candidate x^;
3. MMA accepts x^.  GCMMA first checks that the approximation was conservative at x^,
   f~_i(x^) >= f_i(x^) for i = 0..m; if not, it raises the curvature parameters of the failing functions
   (Svanberg 2002; the update rule of the 2007 notes)

       rho_i <- min(1.1 (rho_i + delta_i), 10 rho_i),  delta_i = (f_i(x^) - f~_i(x^)) / d(x^),
       d(x) = sum_j (u_j - l_j)(x_j - x^k_j)^2 / ((u_j - x_j)(x_j - l_j)(xmax_j - xmin_j)),

   and solves again (an inner iteration), up to ``max_inner`` times.  Each outer iteration starts from
   rho_i = max(0.1/n sum_j |df_i/dx_j| (xmax_j - xmin_j), rho_min), raised (``spectral=True``, our
   addition, see ``secant_rho``) to the secant curvature of f_i along the last step.

Everything here is a pure function of arrays; ``driver.py`` strings them into a host loop (any Python ``fun``)
and into a ``lax.while_loop`` (a JAX ``fun``; jit and vmap).
"""

import dataclasses
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp

from .kkt import kkt_residual
from .subproblem import (
    Approximation,
    Elastic,
    SubSolution,
    approximation,
    approximation_values,
    solve_subproblem,
)

__all__ = [
    "MMAOptions", "State", "Trial", "accept", "asymptotes", "check", "elastic", "init_state", "initial_rho", "prepare",
    "secant_rho", "solve", "update_rho",
]


@functools.partial(
    jax.tree_util.register_dataclass,
    data_fields=[
        "asyinit", "asyincr", "asydecr", "asymin", "asymax", "albefa", "move", "c", "d", "a0",
        "epsimin", "rho_mma", "rho_min", "conservative_rtol",
    ],
    meta_fields=["max_newton", "max_inner", "spectral"],
)
@dataclasses.dataclass(frozen=True)
class MMAOptions:
    """Algorithm constants (Svanberg's defaults).  A pytree: the floats are traced through the jitted steps
    (changing them does not recompile), the integers and the flag are static.

    asyinit, asyincr, asydecr, asymin, asymax: asymptote rules (fractions of xmax - xmin and factors).
    albefa: subproblem box alpha >= l + albefa (x - l).  move: move limit |x^ - x| <= move (xmax - xmin).
    c, d, a0: elastic terms; c must exceed the optimal multipliers of the scaled problem (else y > 0 remains
    and the constraint is left violated).  epsimin, max_newton: interior-point accuracy and cap.
    rho_mma: the fixed curvature term of plain MMA; rho_min: lower bound of GCMMA's rho.
    max_inner: cap on GCMMA inner iterations per outer iteration.  conservative_rtol: a point counts as
    conservative when f_i(x^) <= f~_i(x^) + conservative_rtol (1 + |f_i(x^)|).
    spectral: raise each outer iteration's initial rho to the secant curvature of the last step
    (``secant_rho``; both methods).  False gives Svanberg's rules exactly; they stall near interior
    minima of non-convex functions, where the value test of GCMMA is at round-off level.
    """

    asyinit: float = 0.5
    asyincr: float = 1.2
    asydecr: float = 0.7
    asymin: float = 0.01
    asymax: float = 10.0
    albefa: float = 0.1
    move: float = 0.5
    c: float = 1000.0
    d: float = 1.0
    a0: float = 1.0
    epsimin: float = 1e-11
    max_newton: int = 300
    rho_mma: float = 1e-5
    rho_min: float = 1e-6
    max_inner: int = 15
    conservative_rtol: float = 1e-10
    spectral: bool = True


class State(NamedTuple):
    """Outer-iteration state: iterate, the two previous iterates, asymptotes, scaled values and gradients
    (and the gradients at the previous iterate), multipliers lam and elastic variables y of the last
    subproblem, KKT residual, evaluation count."""

    k: jax.Array
    x: jax.Array
    xold1: jax.Array
    xold2: jax.Array
    low: jax.Array
    upp: jax.Array
    f: jax.Array
    g: jax.Array
    df: jax.Array
    dg: jax.Array
    dfold: jax.Array
    dgold: jax.Array
    lam: jax.Array
    y: jax.Array
    kkt: jax.Array
    nfev: jax.Array


class Trial(NamedTuple):
    """A candidate of the current outer iteration: its rho, approximation (with asymptotes) and solution."""

    rho0: jax.Array
    rho: jax.Array
    approx: Approximation
    sol: SubSolution


def elastic(m, opts: MMAOptions, dtype=jnp.float64):
    """Elastic coefficients for a plain NLP: a0 = 1, a = 0, c = opts.c, d = opts.d (Svanberg 2007)."""
    return Elastic(
        jnp.asarray(opts.a0, dtype),
        jnp.zeros(m, dtype),
        jnp.full(m, opts.c, dtype),
        jnp.full(m, opts.d, dtype),
    )


def init_state(x, f, g, df, dg, xmin, xmax, opts: MMAOptions):
    """State at the starting point (k = 0, multipliers zero)."""
    width = xmax - xmin
    m = g.shape[0]
    lam = jnp.zeros(m, x.dtype)
    return State(
        k=jnp.asarray(0),
        x=x,
        xold1=x,
        xold2=x,
        low=x - opts.asyinit * width,
        upp=x + opts.asyinit * width,
        f=f,
        g=g,
        df=df,
        dg=dg,
        dfold=df,
        dgold=dg,
        lam=lam,
        y=jnp.maximum(g, 0.0),
        kkt=kkt_residual(x, lam, df, dg, g, xmin, xmax),
        nfev=jnp.asarray(1),
    )


def asymptotes(k, x, xold1, xold2, low, upp, xmin, xmax, opts: MMAOptions):
    """Asymptotes l, u for outer iteration k (1-based); rules in the module docstring."""
    width = jnp.maximum(xmax - xmin, 1e-5)
    trend = (x - xold1) * (xold1 - xold2)
    factor = jnp.where(trend > 0, opts.asyincr, jnp.where(trend < 0, opts.asydecr, 1.0))
    low_a = x - factor * (xold1 - low)
    upp_a = x + factor * (upp - xold1)
    low_a = jnp.clip(low_a, x - opts.asymax * width, x - opts.asymin * width)
    upp_a = jnp.clip(upp_a, x + opts.asymin * width, x + opts.asymax * width)
    first = k <= 2
    low = jnp.where(first, x - opts.asyinit * width, low_a)
    upp = jnp.where(first, x + opts.asyinit * width, upp_a)
    return low, upp


def initial_rho(df, dg, xmin, xmax, opts: MMAOptions):
    """GCMMA's rho at the start of an outer iteration:
    rho_i = max(0.1/n sum_j |df_i/dx_j| (xmax_j - xmin_j), rho_min)."""
    width = jnp.maximum(xmax - xmin, 1e-5)
    n = df.shape[0]
    rho0 = jnp.maximum(0.1 / n * jnp.abs(df) @ width, opts.rho_min)
    rho = jnp.maximum(0.1 / n * jnp.abs(dg) @ width, opts.rho_min)
    return rho0, rho


def _failing(f_new, f_app, opts):
    return f_new > f_app + opts.conservative_rtol * (1.0 + jnp.abs(f_new))


def update_rho(x, xhat, xmin, xmax, ap: Approximation, f_new, g_new, f_app, g_app, rho0, rho, opts):
    """Raise rho_i of every non-conservative function (rule in the module docstring); others are kept."""
    width = jnp.maximum(xmax - xmin, 1e-5)
    dx = xhat - x
    dist = jnp.sum((ap.upp - ap.low) * dx * dx / ((ap.upp - xhat) * (xhat - ap.low) * width))
    dist = jnp.maximum(dist, 1e-12)

    def raise_(r, fn, fa):
        bigger = jnp.minimum(1.1 * (r + (fn - fa) / dist), 10.0 * r)
        return jnp.where(_failing(fn, fa, opts), bigger, r)

    return raise_(rho0, f_new, f_app), raise_(rho, g_new, g_app)


def prepare(state: State, xmin, xmax, opts: MMAOptions, gcmma: bool):
    """Asymptotes and initial rho (rho0 (), rho (m,)) of outer iteration state.k + 1."""
    low, upp = asymptotes(
        state.k + 1, state.x, state.xold1, state.xold2, state.low, state.upp, xmin, xmax, opts
    )
    if gcmma:
        rho0, rho = initial_rho(state.df, state.dg, xmin, xmax, opts)
    else:
        rho0 = jnp.asarray(opts.rho_mma, state.x.dtype)
        rho = jnp.full(state.g.shape, opts.rho_mma, state.x.dtype)
    if opts.spectral:
        rho0_s, rho_s = secant_rho(state, low, upp, xmin, xmax)
        rho0, rho = jnp.maximum(rho0, rho0_s), jnp.maximum(rho, rho_s)
    return low, upp, rho0, rho


def secant_rho(state: State, low, upp, xmin, xmax):
    """rho that gives each approximation at least the secant curvature of its function along the last step.

    The rho part of the approximation has the diagonal Hessian 2 rho / w_j (1/(u_j - x_j) + 1/(x_j - l_j)) at
    x^k (w = xmax - xmin); equating its curvature along s = x^k - x^{k-1} to s^T (grad f_i(x^k) -
    grad f_i(x^{k-1})) gives rho_i (0 where that curvature is not positive).  This is our addition, in the
    spirit of the spectral MMA updates of Gomes-Ruggiero, Sachine & Santos (2010): near a solution the
    gradient terms of the MMA approximation lose their curvature, which otherwise the value-based
    conservativeness test (ill-conditioned at round-off level) must recover one inner iteration at a time.
    """
    width = jnp.maximum(xmax - xmin, 1e-5)
    s = state.x - state.xold1
    den = jnp.sum(2.0 * s * s / width * (1.0 / (upp - state.x) + 1.0 / (state.x - low)))
    safe = jnp.where(den > 0.0, den, 1.0)

    def rho_of(curv):
        return jnp.where((den > 0.0) & (curv > 0.0), curv / safe, 0.0)

    return rho_of((state.df - state.dfold) @ s), rho_of((state.dg - state.dgold) @ s)


def solve(state: State, low, upp, rho0, rho, xmin, xmax, opts: MMAOptions) -> Trial:
    """Approximation at state.x with these asymptotes and rho, and its subproblem solution."""
    ap = approximation(
        state.x, state.f, state.g, state.df, state.dg, low, upp, xmin, xmax, rho0, rho,
        opts.albefa, opts.move,
    )
    el = elastic(state.g.shape[0], opts, state.x.dtype)
    return Trial(rho0, rho, ap, solve_subproblem(ap, el, opts.epsimin, opts.max_newton))


def check(state: State, trial: Trial, f_new, g_new, xmin, xmax, opts: MMAOptions):
    """GCMMA's test at the candidate: (conservative, rho0, rho) with f_i(x^) <= f~_i(x^) (+ tolerance) for
    every i when conservative, and rho raised where it failed (rule in the module docstring)."""
    f_app, g_app = approximation_values(trial.approx, trial.sol.x)
    ok = ~(_failing(f_new, f_app, opts) | jnp.any(_failing(g_new, g_app, opts)))
    rho0, rho = update_rho(
        state.x, trial.sol.x, xmin, xmax, trial.approx, f_new, g_new, f_app, g_app,
        trial.rho0, trial.rho, opts,
    )
    return ok, rho0, rho


def accept(state: State, trial: Trial, f, g, df, dg, nfev, xmin, xmax) -> State:
    """Move to the candidate; the KKT residual uses the subproblem's multipliers with the new gradients."""
    x = trial.sol.x
    lam = trial.sol.lam
    return State(
        k=state.k + 1,
        x=x,
        xold1=state.x,
        xold2=state.xold1,
        low=trial.approx.low,
        upp=trial.approx.upp,
        f=f,
        g=g,
        df=df,
        dg=dg,
        dfold=state.df,
        dgold=state.dg,
        lam=lam,
        y=trial.sol.y,
        kkt=kkt_residual(x, lam, df, dg, g, xmin, xmax),
        nfev=state.nfev + nfev,
    )
