"""The optax route: an augmented-Lagrangian method whose box-constrained subproblems optax solves.

For  min f(x)  s.t.  g(x) <= 0,  lower <= x <= upper  the Powell-Hestenes-Rockafellar augmented Lagrangian
(Nocedal & Wright 2006, §17.4; Birgin & Martinez 2014) is

    L_rho(x, lam) = f(x) + 1/(2 rho) sum_i ( max(0, lam_i + rho g_i(x))^2 - lam_i^2 ),
    grad_x L_rho  = df + dg^T max(0, lam + rho g).

Each outer iteration minimises L_rho over the box in the normalised variables t = (x - lower)/(upper - lower)
in [0, 1]^n with optax steps followed by projection onto the box, until the projected gradient is below an
inner tolerance; then lam <- max(0, lam + rho g), and rho grows tenfold when the violation
max_i |max(g_i, -lam_i/rho)| has not fallen to a quarter of its previous value.  Stop when the KKT residual
(``kkt_residual``, the same test as GCMMA) is below tol.

This is the alternative to GCMMA for users who prefer optax; GCMMA usually needs far fewer evaluations.
"""

import jax
import jax.numpy as jnp
import numpy as np
import optax

from .kkt import kkt_residual
from .problem import check_problem, normalise, unscale
from .progress import Progress
from .result import MAXITER, RUNNING, SUCCESS, History, OptimizeResult, status_message

__all__ = ["minimize_optax"]


def _optimizer(optimizer, inner_maxiter):
    """(transformation, line search?) for a name or an optax GradientTransformation."""
    if isinstance(optimizer, str):
        if optimizer == "lbfgs":
            # L-BFGS direction (optax.scale_by_lbfgs), step chosen by a projected Armijo backtracking.
            return optax.chain(optax.scale_by_lbfgs(memory_size=10), optax.scale(-1.0)), True
        if optimizer == "adam":
            # Adam in unit-box variables with a step decaying from 1e-2 to 1e-5 of the box per subproblem.
            schedule = optax.cosine_decay_schedule(1e-2, inner_maxiter, alpha=1e-3)
            return optax.adam(schedule), False
        raise ValueError(
            f"optimizer must be 'lbfgs', 'adam' or an optax.GradientTransformation, got {optimizer!r}"
        )
    return optimizer, False


def minimize_optax(
    fun,
    x0,
    bounds,
    *,
    args=(),
    optimizer="lbfgs",
    linesearch=None,
    tol=1e-6,
    maxiter=100,
    inner_maxiter=500,
    penalty=10.0,
    penalty_growth=10.0,
    max_penalty=1e10,
    f_scale=1.0,
    g_scale=1.0,
    verbose=True,
):
    """Augmented-Lagrangian minimisation with optax (equations in the module docstring).

    fun, x0, bounds, args, tol, f_scale, g_scale, verbose: as ``minimize``.  optimizer: "lbfgs" (default,
    with a projected Armijo line search), "adam" (decaying step, no line search) or any
    ``optax.GradientTransformation`` applied to the normalised variables; linesearch: override the line
    search choice.  maxiter: outer (multiplier) iterations; inner_maxiter: optimiser steps per outer
    iteration; penalty, penalty_growth, max_penalty: rho0, its growth factor, its cap.
    Returns an ``OptimizeResult`` (method "optax"; history.inner counts optimiser steps).
    """
    opt, use_ls = _optimizer(optimizer, inner_maxiter)
    if linesearch is not None:
        use_ls = bool(linesearch)
    x0, lower, upper = check_problem(x0, bounds)
    n = x0.shape[0]
    width = upper - lower
    progress = Progress(verbose, "optax")
    update = jax.jit(opt.update)
    nfev = 0

    def evaluate(t):
        nonlocal nfev
        nfev += 1
        x = lower + width * t
        v, m = normalise(fun(np.array(x), *args), n, f_scale, g_scale, np)
        return v, m

    def al(v, lam, rho):
        shifted = np.maximum(0.0, lam + rho * v.g)
        phi = v.f + (shifted @ shifted - lam @ lam) / (2.0 * rho)
        return phi, width * (v.df + v.dg.T @ shifted)

    def kkt(t, v, lam):
        return float(kkt_residual(lower + width * t, lam, v.df, v.dg, v.g, lower, upper))

    t = (x0 - lower) / width
    v, m = evaluate(t)
    if not v.finite:
        raise ValueError("fun returned non-finite values at x0")
    lam = np.zeros_like(v.g)
    rho = float(penalty)
    k_res = kkt(t, v, lam)
    rows = []

    def record(inner):
        f, g, _ = unscale(v.f, v.g, lam, m, f_scale, g_scale, np)
        rows.append((f, g, k_res, inner, nfev, lower + width * t))
        progress.line(len(rows) - 1, inner, nfev, f, float(np.max(g, initial=-np.inf)), k_res,
                      force=len(rows) == 1)

    record(0)
    status = SUCCESS if k_res <= tol else (MAXITER if maxiter == 0 else RUNNING)
    violation_old = np.inf
    nit = 0
    while status == RUNNING:
        inner_tol = max(0.5 * tol, min(1e-2, 0.1 * k_res))
        state = opt.init(jnp.asarray(t))
        phi, grad = al(v, lam, rho)
        steps = 0
        for steps in range(1, inner_maxiter + 1):
            if np.max(np.abs(t - np.clip(t - grad, 0.0, 1.0))) <= inner_tol:
                steps -= 1
                break
            if use_ls:
                # Quasi-Newton step on the free variables (those at a bound that grad pushes on stay),
                # projected onto the box, then backtracking until Armijo's decrease holds.
                free = ~(((t <= 0.0) & (grad > 0.0)) | ((t >= 1.0) & (grad < 0.0)))
                upd, state = update(jnp.asarray(np.where(free, grad, 0.0)), state, jnp.asarray(t))
                d = np.clip(t + np.where(free, np.asarray(upd), 0.0), 0.0, 1.0) - t
                slope = grad @ d
                if not slope < 0.0:  # not a descent direction: projected gradient, fresh memory
                    d = np.clip(t - grad, 0.0, 1.0) - t
                    slope = grad @ d
                    state = opt.init(jnp.asarray(t))
                a = 1.0
                for _ in range(40):
                    v_new, _ = evaluate(t + a * d)
                    phi_new, grad_new = al(v_new, lam, rho) if v_new.finite else (np.inf, None)
                    if phi_new <= phi + 1e-4 * a * slope:
                        break
                    a *= 0.5
                else:
                    break  # no decrease along d: the subproblem is solved as well as it can be
                s, y = a * d, grad_new - grad
                if not s @ y > 1e-12 * np.linalg.norm(s) * np.linalg.norm(y):
                    state = opt.init(jnp.asarray(t + s))  # curvature lost: restart the memory
                t = t + s
            else:  # plain projected optimiser step
                upd, state = update(jnp.asarray(grad), state, jnp.asarray(t))
                d = np.clip(t + np.asarray(upd), 0.0, 1.0) - t
                v_new, _ = evaluate(t + d)
                if not v_new.finite:
                    break
                phi_new, grad_new = al(v_new, lam, rho)
                t = t + d
            v, phi, grad = v_new, phi_new, grad_new
        violation = float(np.max(np.abs(np.maximum(v.g, -lam / rho))))
        lam = np.maximum(0.0, lam + rho * v.g)
        if violation > 0.25 * violation_old:
            rho = min(rho * penalty_growth, max_penalty)
        violation_old = violation
        k_res = kkt(t, v, lam)
        nit += 1
        record(steps)
        if k_res <= tol:
            status = SUCCESS
        elif nit >= maxiter:
            status = MAXITER

    f, g, lam_u = unscale(v.f, v.g, lam, m, f_scale, g_scale, np)
    hist = History(*(np.array([r[i] for r in rows]) for i in range(6)))
    if m == 0:
        hist.constraints = hist.constraints.reshape(len(rows), 0)
    message = status_message(status, nit, k_res, tol, float(np.max(np.maximum(g, 0), initial=0.0)),
                             maxiter)
    progress.done(message)
    return OptimizeResult(
        x=lower + width * t, fun=float(f), constraints=g, multipliers=lam_u, kkt=k_res,
        success=status == SUCCESS, status=status, message=message, nit=nit, nfev=nfev,
        history=hist, method="optax",
    )
