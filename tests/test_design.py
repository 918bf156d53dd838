"""The optimisation bridge (morphjax.design): case families, scaled values and their implicit gradients against
central differences, a known constrained optimum, failed solves at trial points, independent problems."""

import jax.numpy as jnp
import numpy as np
import pytest

from morphjax import design
from morphjax.case import CaseError
from morphjax.optimize import minimize, minimize_jax
from morphjax.studies import hale

TWIST = design.Variable("twist.0.angle", -8.0, 8.0)
SHEAR = design.Variable("shear.0.angle", -20.0, 20.0)


def wing(speed, weight=180.0):
    """A small trimmed HALE wing (8 elements) with a twisted and a sheared outer part."""
    return hale.case(2.0, speed=speed, elements=8, weight=weight) | {
        "twist": [{"elements": [6, 7], "angle": 0.0}], "shear": [{"elements": [6, 7], "angle": 0.0}]}


def problem(rbm_allow, speeds=(22.0, 28.0)):
    """Flight drag of two speeds (weights 1/2 each), the RBM at the faster one bounded."""
    analyses = [design.Analysis(wing(speeds[0]), 0.5, ()),
                design.Analysis(wing(speeds[1]), 0.5, (design.Bound("root.bending_moment", None, rbm_allow, 100.0),
                                                       design.Bound("aero.panels.cl", -1.0, 1.0)))]
    return design.DesignProblem([TWIST, SHEAR], analyses, "aero.drag", report=("aero.CL",))


@pytest.fixture(scope="module")
def free():
    return problem(1e6)


def test_family_parameters_and_paths(free):
    """The speed is found as the one input that differs; vector constraint paths expand to every panel."""
    assert free.parameters == ("flight.speed",)
    assert np.allclose(free.P, [[22.0], [28.0]])
    cl_rows = [r for r in free.rows if free.outputs_paths[r[1]].startswith("aero.panels.cl.")]
    assert len(cl_rows) == 2 * 8  # lower and upper bound of each of the 8 panels
    assert len(free.rows) == 17


def test_refuses_what_is_not_a_family():
    other = wing(22.0) | {"segment": [hale.case(elements=9)["segment"][0]]}
    with pytest.raises(CaseError, match="segment.0.elements"):
        design.DesignProblem([TWIST], [design.Analysis(wing(22.0), 1.0), design.Analysis(other, 1.0)], "aero.drag")
    with pytest.raises(CaseError, match="twist.3.angle"):
        design.DesignProblem([design.Variable("twist.3.angle", -1, 1)], [design.Analysis(wing(22.0), 1.0)], "aero.drag")
    with pytest.raises(CaseError, match="aero.nothing"):
        design.DesignProblem([TWIST], [design.Analysis(wing(22.0), 1.0)], "aero.nothing")
    with pytest.raises(CaseError, match="lower bound"):
        design.DesignProblem([design.Variable("twist.0.angle", 1, -1)], [design.Analysis(wing(22.0), 1.0)], "aero.drag")


def test_scaled_gradients_match_central_differences(free):
    """df/du and dg/du (implicit differentiation through two trimmed solves) against central differences
    in float64, each row at its own scale."""
    u = np.array([0.3, -0.4])
    f, g, df, dg = (np.asarray(a) for a in free.values(u))
    h = 1e-5
    for i in range(2):
        e = np.zeros(2)
        e[i] = h
        fp, gp, _, _ = free.values(u + e)
        fm, gm, _, _ = free.values(u - e)
        assert abs((fp - fm) / (2 * h) - df[i]) <= 1e-6 * np.max(np.abs(df))
        fd = (np.asarray(gp) - np.asarray(gm)) / (2 * h)
        scale = np.maximum(np.max(np.abs(dg), axis=1), 1e-12)
        assert np.all(np.abs(fd - dg[:, i]) <= 1e-5 * scale)


def test_known_constrained_optimum(free):
    """With the RBM bound active, GCMMA finds the constrained minimum that a fine scan of the twist (shear
    held at each trial's optimum) brackets; the bound holds and the KKT residual is small."""
    unconstrained = free.solve([0.0, 0.0], tol=1e-7)
    rbm = unconstrained.outputs[1]["root.bending_moment"]
    bounded = problem(0.97 * rbm)
    res = bounded.solve([0.0, 0.0], tol=1e-7)
    assert res.success and res.kkt <= 1e-7 and res.max_violation <= 1e-8
    assert res.outputs[1]["root.bending_moment"] <= 0.97 * rbm * (1 + 1e-9)
    assert res.fun >= unconstrained.fun
    # no feasible point of a 7 x 7 grid around the optimum is better
    for dt in np.linspace(-0.3, 0.3, 7):
        for ds in np.linspace(-1.0, 1.0, 7):
            u = bounded.to_u(res.x + [dt, ds])
            f, g, _, _ = bounded.values(u)
            if np.all(np.asarray(g) <= 0):
                assert float(f) >= res.fun * (1 - 1e-9)


def test_failed_trial_points_shorten_the_step():
    """fun fails (NaN) on a band that the unrestricted first step lands in; the optimiser shortens its step
    and still reaches the minimum at x = 2.6 (host loop and jitted loop alike), instead of stopping."""
    def fun(x):
        bad = (x[0] > 0.5) & (x[0] < 1.5)
        f = jnp.where(bad, jnp.nan, (x[0] - 2.6) ** 2)
        return f, jnp.zeros(0), jnp.where(bad, jnp.nan, 2 * (x[0] - 2.6))[None], jnp.zeros((0, 1))

    host = minimize(fun, [0.2], (0.0, 3.0), tol=1e-8, verbose=False)
    assert host.success and abs(host.x[0] - 2.6) < 1e-4
    jitted = minimize_jax(fun, jnp.array([0.2]), (0.0, 3.0), tol=1e-8)
    assert int(jitted.status) == 0 and abs(float(jitted.x[0]) - 2.6) < 1e-4


def test_independent_problems_batched_equal_the_loop():
    """Two independent problems (other speeds) solved by one vmapped minimize_jax and by host loops: the same
    algorithm, so the same iterates (to round-off), and less drag than at the start."""
    problems = [design.DesignProblem([TWIST], [design.Analysis(wing(s), 1.0)], "aero.drag",
                                     parameters=["flight.speed"]) for s in (22.0, 26.0)]
    loop = design.solve_independent(problems, tol=1e-6, maxiter=12)
    batch = design.solve_independent(problems, tol=1e-6, maxiter=12, batched=True)
    for p, a, b in zip(problems, loop, batch):
        assert a.nit == b.nit and np.allclose(a.x, b.x, rtol=0, atol=1e-7)
        assert abs(a.fun - b.fun) <= 1e-10 * abs(a.fun)
        assert a.fun < float(p.values(p.to_u(p.x0))[0])
