"""Tests of morphjax.optimize: GCMMA/MMA against Svanberg's published optima (REFERENCES.md O1, O2) and
against scipy's SLSQP (an independent reference), status reporting, the jitted/vmapped path, and the optax
route.  Problem sizes are shared between tests so that each subproblem shape compiles once.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import minimize as scipy_minimize
from scipy.optimize import nnls

import morphjax  # noqa: F401  (float64)
from morphjax.optimize import (
    MMAOptions,
    kkt_residual,
    minimize,
    minimize_jax,
    to_result,
)
from morphjax.optimize.subproblem import (
    Elastic,
    approximation,
    approximation_values,
    solve_subproblem,
)

# --- problems ------------------------------------------------------------------------------------------

C1 = np.array([5.0, 2.0, 1.0])
C2 = np.array([3.0, 4.0, 3.0])


def toy(x):
    """REFERENCES.md O1: Svanberg's toy problem, two spheres of radius 3, 0 <= x <= 5."""
    g = np.array([np.sum((x - C1) ** 2) - 9.0, np.sum((x - C2) ** 2) - 9.0])
    return x @ x, g, 2.0 * x, np.stack([2.0 * (x - C1), 2.0 * (x - C2)])


TOY_X = np.array([2.0175, 1.7800, 1.2375])  # REFERENCES.md O1 (4 decimals)
TOY_F = 8.7702

BEAM_W = np.array([61.0, 37.0, 19.0, 7.0, 1.0])


def beam2(x):
    """REFERENCES.md O2: Svanberg's cantilever beam2, 1 <= x <= 10."""
    g = np.array([np.sum(BEAM_W / x**3) - 1.0])
    return 0.0624 * np.sum(x), g, np.full(5, 0.0624), (-3.0 * BEAM_W / x**4)[None, :]


BEAM_X = np.array([6.0160, 5.3092, 4.4943, 3.5015, 2.1527])  # REFERENCES.md O2
BEAM_F = 1.33996

N_RC, M_RC, BOX_RC = 6, 4, 1.2


def convex_params(seed, n=N_RC, m=M_RC):
    """A random strictly convex problem: quadratic objective, m/2 ball and m/2 linear constraints, all
    strictly satisfied at a random interior point (Slater), so the optimum and multipliers are unique."""
    rng = np.random.default_rng(seed)
    M = rng.normal(size=(n, n))
    A = M @ M.T / n + 0.5 * np.eye(n)
    b = 3.0 * rng.normal(size=n)
    xf = rng.uniform(-1.0, 1.0, n)
    mq = m // 2
    C = rng.uniform(-1.0, 1.0, (mq, n))
    r2 = (np.linalg.norm(xf - C, axis=1) + rng.uniform(0.1, 1.0, mq)) ** 2
    L = rng.normal(size=(m - mq, n))
    e = L @ xf + rng.uniform(0.1, 1.0, m - mq)
    return A, b, C, r2, L, e


def convex_fun(x, A, b, C, r2, L, e):
    """(f, g, df, dg) of ``convex_params``; numpy or JAX (traceable, so vmappable over the parameters)."""
    xp = jnp if isinstance(x, jax.Array) else np
    f = 0.5 * x @ A @ x + b @ x
    g = xp.concatenate([((x - C) ** 2).sum(1) - r2, L @ x - e])
    return f, g, A @ x + b, xp.concatenate([2.0 * (x - C), L])


def slsqp(fun, x0, lower, upper):
    """Reference optimum from scipy's SLSQP (g <= 0 becomes -g >= 0), tight tolerance (1e-12 and below
    make SLSQP stop on 'positive directional derivative' for some of the problems here)."""
    n = len(x0)
    res = scipy_minimize(
        lambda x: fun(x)[0], x0, jac=lambda x: fun(x)[2], method="SLSQP",
        bounds=list(zip(np.broadcast_to(lower, n), np.broadcast_to(upper, n))),
        constraints=[{"type": "ineq", "fun": lambda x: -fun(x)[1], "jac": lambda x: -fun(x)[3]}],
        options={"ftol": 1e-11, "maxiter": 1000},
    )
    assert res.success, res.message
    return res


def independent_kkt(fun, x, lower, upper, active_tol=1e-6):
    """KKT check that does not use the optimiser's multipliers: non-negative least squares for the
    multipliers of the active constraints and bounds.  Returns (stationarity residual, max violation)."""
    f, g, df, dg = fun(x)
    n = len(x)
    cols = [dg[i] for i in range(len(g)) if g[i] > -active_tol]
    cols += [-np.eye(n)[j] for j in range(n) if x[j] - lower[j] < active_tol]
    cols += [np.eye(n)[j] for j in range(n) if upper[j] - x[j] < active_tol]
    if cols:
        _, resid = nnls(np.array(cols).T, -df)
    else:
        resid = np.linalg.norm(df)
    violation = max(np.max(g), np.max(lower - x), np.max(x - upper), 0.0)
    return resid, violation


# --- the subproblem ------------------------------------------------------------------------------------


def test_subproblem_matches_slsqp():
    """The interior-point solution of one MMA subproblem (toy problem, first iteration) equals SLSQP's."""
    x = jnp.array([4.0, 3.0, 2.0])
    f, g, df, dg = (jnp.asarray(v) for v in toy(np.asarray(x)))
    xmin, xmax = jnp.zeros(3), jnp.full(3, 5.0)
    ap = approximation(x, f, g, df, dg, x - 2.5, x + 2.5, xmin, xmax, 1e-3, jnp.full(2, 1e-3))
    el = Elastic(jnp.asarray(1.0), jnp.zeros(2), jnp.full(2, 1000.0), jnp.ones(2))
    sol = jax.jit(solve_subproblem)(ap, el)

    @jax.jit
    def values_and_gradients(xx):
        f0, fi = approximation_values(ap, xx)
        d0 = jax.grad(lambda v: approximation_values(ap, v)[0])(xx)
        return f0, fi, d0, jax.jacfwd(lambda v: approximation_values(ap, v)[1])(xx)

    def approx_fun(xx):
        return tuple(np.asarray(v) for v in values_and_gradients(jnp.asarray(xx)))

    ref = slsqp(approx_fun, np.asarray(x), np.asarray(ap.alpha), np.asarray(ap.beta))
    assert np.max(np.abs(np.asarray(sol.x) - ref.x)) < 1e-7
    assert float(sol.residual) < 1e-10 and int(sol.iterations) < 100
    assert np.all(np.asarray(sol.y) < 1e-8)  # no elastic slack needed: the subproblem is feasible


# --- published optima ----------------------------------------------------------------------------------


@pytest.mark.parametrize("method", ["gcmma", "mma"])
def test_toy_problem_o1(method):
    res = minimize(toy, [4.0, 3.0, 2.0], bounds=(0.0, 5.0), method=method, tol=1e-8, verbose=False)
    assert res.success, res.message
    assert np.max(np.abs(res.x - TOY_X)) < 1e-4
    assert abs(res.fun - TOY_F) < 1e-4
    assert np.all(np.abs(res.constraints) < 1e-6)  # both constraints active (REFERENCES.md)
    assert np.all(res.multipliers > 0.1)


@pytest.mark.parametrize("method", ["gcmma", "mma"])
def test_beam2_o2(method):
    res = minimize(beam2, np.full(5, 5.0), bounds=(1.0, 10.0), method=method, tol=1e-8, verbose=False)
    assert res.success, res.message
    assert np.max(np.abs(res.x - BEAM_X)) < 1e-4
    assert abs(res.fun - BEAM_F) < 1e-4


# --- against SLSQP -------------------------------------------------------------------------------------

SEEDS = range(12)


def _active_counts():
    counts = []
    for seed in SEEDS:
        p = convex_params(seed)
        ref = slsqp(lambda x: convex_fun(x, *p), np.zeros(N_RC), -BOX_RC, BOX_RC)
        g = convex_fun(ref.x, *p)[1]
        counts.append(((g > -1e-8).sum(), (g < -1e-3).sum(), (np.abs(ref.x) > BOX_RC - 1e-8).sum()))
    return np.array(counts)


def test_convex_family_has_active_and_inactive_constraints():
    """The family below exercises active and inactive constraints (and active bounds)."""
    counts = _active_counts()
    assert counts[:, 0].min() >= 1 and counts[:, 0].max() >= 2  # every problem has an active constraint
    assert counts[:, 1].min() >= 1  # and an inactive one
    assert counts[:, 2].sum() >= 1  # some bounds are active too


@pytest.mark.parametrize("method", ["gcmma", "mma"])
@pytest.mark.parametrize("seed", SEEDS)
def test_random_convex_matches_slsqp(seed, method):
    p = convex_params(seed)
    ref = slsqp(lambda x: convex_fun(x, *p), np.zeros(N_RC), -BOX_RC, BOX_RC)
    res = minimize(convex_fun, np.zeros(N_RC), (-BOX_RC, BOX_RC), method=method, args=p, tol=1e-8,
                   maxiter=500, verbose=False)
    assert res.success, res.message
    assert np.max(np.abs(res.x - ref.x)) < 1e-5
    assert abs(res.fun - ref.fun) < 1e-7 * max(1.0, abs(ref.fun))


@pytest.mark.parametrize("seed", range(4))
def test_more_constraints_than_variables_matches_slsqp(seed):
    """m >= n takes the other reduced Newton system of the subproblem solver (n + 1 unknowns)."""
    p = convex_params(seed, n=2, m=4)
    ref = slsqp(lambda x: convex_fun(x, *p), np.zeros(2), -BOX_RC, BOX_RC)
    res = minimize(convex_fun, np.zeros(2), (-BOX_RC, BOX_RC), args=p, tol=1e-8, verbose=False)
    assert res.success, res.message
    assert np.max(np.abs(res.x - ref.x)) < 1e-5


def test_vmapped_jit_path_matches_slsqp():
    """minimize_jax vmapped over a batch of problems (parameters, starts and tolerances batched).  Member 5
    asks for an impossible tolerance, member 6 has a NaN in its objective: each must fail alone, with a
    clean status, while the others converge."""
    params = [convex_params(s) for s in range(6)]
    nan_problem = (params[0][0], np.full(N_RC, np.nan)) + params[0][2:]
    batch = [jnp.asarray(np.stack(a)) for a in zip(*params, nan_problem)]
    x0 = jnp.asarray(np.random.default_rng(1).uniform(-0.5, 0.5, (7, N_RC)))
    tol = jnp.array([1e-8] * 5 + [0.0, 1e-8])

    def solve_one(x0, tol, *p):
        return minimize_jax(convex_fun, x0, (-BOX_RC, BOX_RC), args=p, tol=tol, maxiter=100)

    out = jax.jit(jax.vmap(solve_one))(x0, tol, *batch)
    assert list(np.asarray(out.status)) == [0] * 5 + [1, 2]
    assert list(np.asarray(out.nit)[5:]) == [100, 0] and bool(jnp.all(out.nit[:5] < 100))
    for i, p in enumerate(params):
        ref = slsqp(lambda x: convex_fun(x, *p), np.asarray(x0[i]), -BOX_RC, BOX_RC)
        assert np.max(np.abs(np.asarray(out.x[i]) - ref.x)) < 1e-5
    assert out.history.fun.shape == (7, 101)
    assert bool(jnp.all(jnp.isfinite(out.history.fun[:6])))  # rows after nit repeat the final values
    last = to_result(jax.tree.map(lambda a: a[5], out), "gcmma", 0.0, 100)
    assert not last.success and "iteration limit" in last.message and len(last.history) == 101
    nan = to_result(jax.tree.map(lambda a: a[6], out), "gcmma", 1e-8, 100)
    assert not nan.success and "non-finite" in nan.message and np.all(nan.x == np.asarray(x0[6]))


def test_jit_path_equals_host_loop():
    """The lax.while_loop driver and the host loop run the same algorithm: same iterates."""

    host = minimize(toy, [4.0, 3.0, 2.0], (0.0, 5.0), tol=1e-8, verbose=False)
    jitted = minimize(_toy_jax, [4.0, 3.0, 2.0], (0.0, 5.0), tol=1e-8, verbose=False, jit=True)
    assert jitted.success and jitted.nit == host.nit and jitted.nfev == host.nfev
    np.testing.assert_allclose(jitted.x, host.x, atol=1e-10)  # round-off differs between XLA programs
    np.testing.assert_allclose(jitted.history.kkt, host.history.kkt, rtol=1e-4, atol=1e-12)
    assert list(jitted.history.inner) == list(host.history.inner)


# --- harder starts, non-convexity ----------------------------------------------------------------------


@pytest.mark.parametrize("method", ["gcmma", "mma"])
def test_infeasible_start_becomes_feasible(method):
    res = minimize(toy, [0.0, 0.0, 0.0], (0.0, 5.0), method=method, tol=1e-8, verbose=False)
    assert np.all(res.history.constraints[0] > 20.0)  # g = (21, 25) at the start
    assert res.success, res.message
    assert res.max_violation < 1e-8
    assert np.max(np.abs(res.x - TOY_X)) < 1e-4
    beam = minimize(beam2, np.ones(5), (1.0, 10.0), method=method, tol=1e-8, verbose=False)
    assert beam.history.constraints[0, 0] == pytest.approx(124.0)
    assert beam.success and beam.max_violation < 1e-8
    assert np.max(np.abs(beam.x - BEAM_X)) < 1e-4


def wells(x):
    """Non-convex: a tilted double well in each variable (8 local minima in the box) outside the ball
    |x|^2 >= 3 (a non-convex feasible set) and below the plane x1 + x2 + x3 <= 0.5; both constraints cut
    through some of the wells, so several local minima have active constraints."""
    f = np.sum((x**2 - 1.0) ** 2 + 0.3 * x)
    df = 4.0 * x * (x**2 - 1.0) + 0.3
    g = np.array([3.0 - x @ x, np.sum(x) - 0.5])
    dg = np.stack([-2.0 * x, np.ones(3)])
    return f, g, df, dg


@pytest.mark.parametrize("method", ["gcmma", "mma"])
def test_nonconvex_converges_to_kkt_points(method):
    lower, upper = np.full(3, -2.0), np.full(3, 2.0)
    starts = np.random.default_rng(7).uniform(-1.8, 1.8, (6, 3))
    assert np.any([wells(x0)[1].max() > 0.0 for x0 in starts])  # some starts are infeasible
    probe = np.random.default_rng(0).normal(size=(4000, 3))
    probe *= 1e-3 * np.random.default_rng(1).uniform(size=(4000, 1)) / np.linalg.norm(probe, axis=1)[:, None]
    minima, active = set(), 0
    for x0 in starts:
        res = minimize(wells, x0, (lower, upper), method=method, tol=1e-8, maxiter=300, verbose=False)
        assert res.success, res.message
        resid, violation = independent_kkt(wells, res.x, lower, upper)
        assert resid < 1e-7 and violation < 1e-8
        # A local minimum, not only a KKT point: no feasible point within 1e-3 is lower.
        X = res.x + probe
        feasible = (3.0 - np.sum(X * X, axis=1) <= 0.0) & (X.sum(axis=1) - 0.5 <= 0.0)
        f_near = np.sum((X**2 - 1.0) ** 2 + 0.3 * X, axis=1)[feasible]
        assert feasible.sum() > 100 and f_near.min() >= res.fun - 1e-12
        minima.add(tuple(np.round(res.x, 4)))
        active += np.any(res.multipliers > 0.1)
    assert len(minima) >= 3  # several local minima are reached
    assert active >= 1  # at some of them the non-convex constraint is active


def test_kkt_residual_rejects_non_kkt_points():
    """The stopping test can fail: large away from the optimum, small at SLSQP's optimum."""
    ref = slsqp(toy, np.array([4.0, 3.0, 2.0]), 0.0, 5.0)
    f, g, df, dg = toy(ref.x)
    active = np.abs(g) < 1e-8
    lam = np.zeros(2)
    lam[active] = np.linalg.lstsq(dg[active].T, -df, rcond=None)[0]
    lower, upper = np.zeros(3), np.full(3, 5.0)
    assert float(kkt_residual(ref.x, lam, df, dg, g, lower, upper)) < 1e-6
    f, g, df, dg = toy(np.array([4.0, 3.0, 2.0]))
    assert float(kkt_residual(np.array([4.0, 3.0, 2.0]), lam, df, dg, g, lower, upper)) > 0.1


# --- interface and status ------------------------------------------------------------------------------


def test_iteration_limit_reports_failure():
    res = minimize(toy, [4.0, 3.0, 2.0], (0.0, 5.0), maxiter=3, verbose=False)
    assert not res.success and res.status == 1 and res.nit == 3
    assert "iteration limit" in res.message
    assert np.all(np.isfinite(res.x)) and np.isfinite(res.fun) and np.isfinite(res.kkt)
    assert len(res.history) == 4 and res.history.nfev[-1] == res.nfev


def test_non_finite_function_is_reported():
    def fragile(x):
        f, g, df, dg = toy(x)
        return (np.nan if x[0] < 3.0 else f), g, df, dg

    res = minimize(fragile, [4.0, 3.0, 2.0], (0.0, 5.0), verbose=False)
    assert not res.success and res.status == 2
    assert "non-finite" in res.message
    assert np.all(np.isfinite(res.x)) and res.x[0] >= 3.0


def test_scaling_leaves_the_optimum():
    ref = minimize(beam2, np.full(5, 5.0), (1.0, 10.0), tol=1e-8, verbose=False)
    scaled = minimize(beam2, np.full(5, 5.0), (1.0, 10.0), tol=1e-8, f_scale=20.0, g_scale=[5.0],
                      verbose=False)
    assert scaled.success
    np.testing.assert_allclose(scaled.x, ref.x, atol=1e-6)
    assert scaled.fun == pytest.approx(ref.fun, rel=1e-9)  # reported unscaled
    np.testing.assert_allclose(scaled.multipliers, ref.multipliers, rtol=1e-4)


def test_jax_function_with_autodiff_gradients():
    """A JAX function whose gradients come from jax.grad/jacfwd plugs in (as morphjax's implicit ones)."""

    def objective(x):
        return 0.0624 * jnp.sum(x)

    def constraints(x):
        return jnp.array([jnp.sum(jnp.asarray(BEAM_W) / x**3) - 1.0])

    @jax.jit
    def fun(x):
        return objective(x), constraints(x), jax.grad(objective)(x), jax.jacfwd(constraints)(x)

    res = minimize(fun, np.full(5, 5.0), (1.0, 10.0), tol=1e-8, verbose=False)
    assert res.success and np.max(np.abs(res.x - BEAM_X)) < 1e-4


def test_bounds_only_problem_matches_lbfgsb():
    """m = 0 (no constraint functions): bounds only, compared with scipy's L-BFGS-B."""
    A, b = convex_params(3, n=5)[:2]

    def fun(x):
        return 0.5 * x @ A @ x + b @ x, np.zeros(0), A @ x + b, np.zeros((0, 5))

    res = minimize(fun, np.zeros(5), (-0.5, 0.5), tol=1e-8, verbose=False)
    ref = scipy_minimize(lambda x: fun(x)[0], np.zeros(5), jac=lambda x: fun(x)[2], method="L-BFGS-B",
                         bounds=[(-0.5, 0.5)] * 5, options={"ftol": 1e-15, "gtol": 1e-12})
    assert res.success and res.constraints.shape == (0,) and res.history.constraints.shape[1] == 0
    assert np.max(np.abs(res.x - ref.x)) < 1e-6
    assert np.sum(np.abs(res.x) > 0.5 - 1e-9) >= 1  # some bounds are active


def test_history_and_progress(capsys):
    res = minimize(toy, [4.0, 3.0, 2.0], (0.0, 5.0), verbose=True)
    out = capsys.readouterr().out
    assert out.count("gcmma:") == res.nit + 3  # header, one line per iteration and start, the message
    h = res.history
    assert len(h) == res.nit + 1 and h.x.shape == (res.nit + 1, 3) and h.constraints.shape == (res.nit + 1, 2)
    assert np.all(np.diff(h.nfev) == h.inner[1:] + 1)  # one evaluation per inner iteration, plus the first
    assert h.kkt[-1] == res.kkt <= 1e-6
    minimize(toy, [4.0, 3.0, 2.0], (0.0, 5.0), verbose=False)
    minimize(toy, [4.0, 3.0, 2.0], (0.0, 5.0), method="optax", verbose=False)
    assert capsys.readouterr().out == ""


def test_bad_inputs_are_refused():
    with pytest.raises(ValueError, match="finite bounds"):
        minimize(toy, [4.0, 3.0, 2.0], (0.0, np.inf), verbose=False)
    with pytest.raises(ValueError, match="upper bound"):
        minimize(toy, [4.0, 3.0, 2.0], (5.0, 0.0), verbose=False)
    with pytest.raises(ValueError, match="method"):
        minimize(toy, [4.0, 3.0, 2.0], (0.0, 5.0), method="slsqp")


def test_options_are_applied():
    """A tight move limit slows the start but reaches the same optimum."""
    res = minimize(toy, [4.0, 3.0, 2.0], (0.0, 5.0), move=0.05, tol=1e-8, verbose=False)
    free = minimize(toy, [4.0, 3.0, 2.0], (0.0, 5.0), tol=1e-8, verbose=False)
    assert res.success and np.max(np.abs(res.x - TOY_X)) < 1e-4
    assert np.max(np.abs(np.diff(res.history.x[:3], axis=0))) <= 0.05 * 5.0 + 1e-12
    assert res.nit > free.nit
    with pytest.raises(TypeError):
        minimize(toy, [4.0, 3.0, 2.0], (0.0, 5.0), optimizer="adam")


def test_options_object_is_applied():
    """options=MMAOptions(move=0.05) takes the same iterates as move=0.05 (it replaced a comparison of an
    object with its own copy, which passes whatever minimize does with options: ignoring them, this fails,
    since the default move limit 0.5 takes other, larger first steps)."""
    by_object = minimize(toy, [4.0, 3.0, 2.0], (0.0, 5.0), options=MMAOptions(move=0.05), tol=1e-8, verbose=False)
    by_keyword = minimize(toy, [4.0, 3.0, 2.0], (0.0, 5.0), move=0.05, tol=1e-8, verbose=False)
    free = minimize(toy, [4.0, 3.0, 2.0], (0.0, 5.0), tol=1e-8, verbose=False)
    np.testing.assert_array_equal(by_object.history.x, by_keyword.history.x)
    assert by_object.nit == by_keyword.nit != free.nit


# --- the optax route -----------------------------------------------------------------------------------


@pytest.mark.parametrize("optimizer", ["lbfgs", "adam"])
def test_optax_route_reaches_o1(optimizer):
    """REFERENCES.md O1 to its printed 4 decimals (half a unit of the last one, plus 5e-5 for the solver):
    the former 1e-3 passed an optimum 10 units off in the 4th decimal."""
    res = minimize(toy, [4.0, 3.0, 2.0], (0.0, 5.0), method="optax", optimizer=optimizer, tol=1e-7,
                   verbose=False)
    assert res.success, res.message
    assert np.max(np.abs(res.x - TOY_X)) < 1e-4
    assert abs(res.fun - TOY_F) < 1e-4


def test_optax_route_matches_slsqp_on_convex_problem():
    p = convex_params(4)
    fun = lambda x: convex_fun(x, *p)  # noqa: E731
    ref = slsqp(fun, np.zeros(N_RC), -BOX_RC, BOX_RC)
    res = minimize(fun, np.zeros(N_RC), (-BOX_RC, BOX_RC), method="optax", tol=1e-7, verbose=False)
    assert res.success, res.message
    assert np.max(np.abs(res.x - ref.x)) < 1e-4


def test_optax_iteration_limit():
    res = minimize(toy, [4.0, 3.0, 2.0], (0.0, 5.0), method="optax", maxiter=1, inner_maxiter=3,
                   verbose=False)
    assert not res.success and res.status == 1 and np.all(np.isfinite(res.x))


def _toy_jax(x):
    g = jnp.stack([jnp.sum((x - C1) ** 2) - 9.0, jnp.sum((x - C2) ** 2) - 9.0])
    return x @ x, g, 2.0 * x, jnp.stack([2.0 * (x - C1), 2.0 * (x - C2)])
