"""Issue 13: Newton iterations independent of the axial and shear stiffness with the case file's default solver
settings, the closed-form morphed start, warm starts (`start=`) that give the cold answers, and the implicit
derivative solved with the Newton loop's last factorisation."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from morphjax import equilibrium, implicit, linear, solver
from morphjax.api import equilibrium_problem, solve_case, solver_options
from morphjax.case import load_case
from morphjax.equilibrium import Config, initial_state, residual, structural_params
from morphjax.model import build_model
from morphjax.rotations import exp_so3
from morphjax.sensitivity import case_function, value_and_jacobian

from morphjax.structure import kinematics
from morphjax.studies import hale
from morphjax.sweep import path_weights, sweep

STIFFNESS = (1e6, 1e7, 1e8, 1e9, 1e10, 1e12)  # EA = GA_chord = GA_normal (N)
# (alpha deg, EA): (untrimmed lift N, tip position m) of the 20-element HALE wing, computed with the solver as it
# was before this issue (commit 18d4cc1: steps 4, tolerance 1e-12, no stall rule, the panels' induced drag not
# yet a structural load); the trimmed wings were trimmed to that lift and reached the same tip to 2e-14 m.
BEFORE = {
    (2.0, 1e6): (244.88215918478238, [0.023223966245510524, 15.614056183070426, 3.2658611757872706]),
    (2.0, 1e7): (244.88493736861307, [0.023262029487926016, 15.614287416678936, 3.264949059728234]),
    (2.0, 1e8): (244.88521513315868, [0.023265835800693097, 15.614310539776834, 3.264857847779784]),
    (2.0, 1e9): (244.88524290907486, [0.023266216431855193, 15.614312852083996, 3.2648487265815045]),
    (2.0, 1e10): (244.88524568666094, [0.023266254494970266, 15.614313083314686, 3.2648478144616453]),
    (2.0, 1e12): (244.88524599219556, [0.02326625868191295, 15.61431310875006, 3.264847714128462]),
    (4.0, 1e6): (405.6219237205822, [0.044951597521383245, 14.919344254263022, 5.394250880813099]),
    (4.0, 1e7): (405.63923984546966, [0.04506209262231683, 14.91998479733456, 5.392802721232331]),
    (4.0, 1e8): (405.6409711957669, [0.04507314222516677, 14.920048851012385, 5.392657901798376]),
    (4.0, 1e9): (405.6411443281748, [0.0450742471863806, 14.920055256373876, 5.3926434198202005]),
    (4.0, 1e10): (405.6411616413895, [0.04507435768251119, 14.920055896909966, 5.3926419716220275]),
    (4.0, 1e12): (405.64116354584246, [0.04507436983708572, 14.920055967368931, 5.392641812320233]),
}


def default_case(alpha=2.0, ea=1e9, weight=0.0, **extra):
    """The 20-element HALE wing as a user writes it: no [solver] section (the defaults)."""
    c = hale.case(alpha=alpha, elements=20, weight=weight)
    del c["solver"]
    c["segment"][0] |= {"EA": ea, "GA_chord": ea, "GA_normal": ea}
    return c | extra


def problem(c):
    case = load_case(c)
    return (*equilibrium_problem(case, build_model(case)), solver_options(case))


def solve(c, start=None):
    topology, config, params, options = problem(c)
    sol = equilibrium.solve(topology, config, params, options, start)
    assert bool(sol.status.converged), sol.status
    return sol


@pytest.mark.parametrize("trimmed", [False, True])
@pytest.mark.parametrize("alpha", [2.0, 4.0])
def test_newton_iterations_do_not_depend_on_the_axial_and_shear_stiffness(alpha, trimmed):
    """Issue 13's table: one continuation step and at most 8 Newton iterations for EA = GA from 1e6 to 1e12 N
    (before: 9 to 50 iterations, up to 3 steps), with the default loads and with the loads of 18d4cc1 (no
    induced-drag load), where the tip is where it was (1e-6 relative). Measured: 4 to 6."""
    for ea in STIFFNESS:
        lift, tip = BEFORE[(alpha, ea)]
        case = default_case(alpha, ea, weight=lift if trimmed else 0.0)
        for induced_drag_load in (True, False):
            case["aero"] |= {"induced_drag_load": induced_drag_load}
            sol = solve(case)
            assert int(sol.status.steps) == 1 and int(sol.status.iterations) <= 8, (ea, sol.status)
        np.testing.assert_allclose(sol.state.x[20], tip, rtol=1e-6, atol=0)
        if trimmed:
            assert float(sol.state.alpha) == pytest.approx(np.radians(alpha), rel=1e-8)


FOLDED = default_case(weight=250.0, fold=[{"node": 15, "angle": -30.0}])
# benchmarks/bench_morphing.py's case, without its [solver] section
MORPHED = {k: v for k, v in hale.case(2.0, weight=200.0).items() if k != "solver"} | {
    "fold": [{"node": 12, "angle": 20.0}], "shear": [{"elements": [8, 11], "angle": 10.0}],
    "twist": [{"elements": [4, 7], "angle": -3.0}]}


@pytest.mark.parametrize("case", [FOLDED, MORPHED], ids=["folded", "folded sheared twisted"])
def test_trimmed_morphed_wings_converge_in_few_iterations(case):
    """At most 15 Newton iterations in all, the morphing included (before: 35 and 109, measured now: 4 and 4):
    the morphed unloaded wing is built in closed form, then loaded in one step."""
    sol = solve(case)
    assert int(sol.status.steps) == 1 and int(sol.status.iterations) <= 15, sol.status
    assert float(sol.aero.lift) == pytest.approx(case["flight"]["weight"], rel=1e-8)


def test_the_morphed_start_is_the_unloaded_equilibrium():
    """The closed-form stress-free shape of a folded, sheared and twisted wing is an exact root of the unloaded
    residual at the full morphing level, and not the undeformed wing."""
    case = load_case({k: v for k, v in MORPHED.items() if k != "flight"})
    model = build_model(case)
    params, config = structural_params(model.beam, model.loads), Config(staged=True)
    state = initial_state(model.topology, config, params)
    r, _, _ = jax.jit(residual, static_argnums=(0, 1))(model.topology, config, state, params, 0.0)
    assert float(jnp.max(jnp.abs(r))) <= 1e-9 * float(jnp.max(model.beam.C))
    assert float(jnp.max(jnp.abs(state.x - model.beam.x0))) > 0.5


def close(a, b, rtol=1e-8):
    b = np.asarray(b)
    np.testing.assert_allclose(np.asarray(a), b, rtol=rtol, atol=rtol * np.abs(b).max(initial=0.0))


def test_warm_start_of_a_structural_case_through_solve_case():
    """solve_case(case, start=result): the cold answer to 1e-8 in fewer iterations, from a nearby load, by the
    case family's one program (`result.compiled`): the warm start compiles no second solve."""
    beam = {"start": [0, 0, 0], "end": [0, 1.0, 0], "elements": 20, "EA": 1e8, "GA_chord": 1e8, "GA_normal": 1e8,
            "GJ": 1.0, "EI_flap": 1.0, "EI_edge": 10.0}
    near = solve_case({"segment": [beam], "load": [{"node": -1, "force": [0.0, 0.0, 2.9]}]})
    case = {"segment": [beam], "load": [{"node": -1, "force": [0.0, 0.0, 3.0]}]}
    cold = solve_case(case)
    compiles = []

    def listener(event, duration, **info):  # the family's program: jit(evaluation), or jit(call) where stored
        if event.endswith("backend_compile_duration") and info.get("fun_name") in ("jit(evaluation)", "jit(call)"):
            compiles.append((info["fun_name"], duration))

    jax.monitoring.register_event_duration_secs_listener(listener)
    try:
        warm = solve_case(case, start=near)
    finally:
        jax.monitoring.unregister_event_duration_listener(listener)
    close(warm["nodes"]["position"], cold["nodes"]["position"])
    assert not warm["fallback"] and warm["iterations"] < cold["iterations"]
    assert not compiles, compiles


@pytest.mark.parametrize("name,cold_case,near_case", [
    ("aeroelastic", default_case(), default_case() | {"flight": default_case()["flight"] | {"speed": 24.0}}),
    ("trimmed", default_case(weight=250.0), default_case(weight=240.0)),
    ("morphed", FOLDED, FOLDED | {"flight": FOLDED["flight"] | {"weight": 240.0}}),
])
def test_warm_start_equals_cold_start(name, cold_case, near_case):
    cold, warm = solve(cold_case), solve(cold_case, start=solve(near_case).state)
    for a, b in zip(warm.state, cold.state):
        close(a, b)
    assert not bool(warm.status.fallback) and int(warm.status.iterations) < int(cold.status.iterations)


def test_a_warm_start_from_far_away_gives_the_cold_answer_or_falls_back():
    """From the wing at -2 deg to +2 deg: the right equilibrium; from a state that cannot converge (NaN): the
    cold start's answer, the fallback said in the status."""
    cold = solve(default_case())
    far = solve(default_case(), start=solve(default_case(alpha=-2.0)).state)
    close(far.state.x, cold.state.x)
    broken = cold.state._replace(x=cold.state.x.at[5, 2].set(jnp.nan))
    fallen = solve(default_case(), start=broken)
    close(fallen.state.x, cold.state.x)
    assert bool(fallen.status.fallback) and not bool(cold.status.fallback)


@pytest.fixture(scope="module")
def of_speed():
    """The default HALE wing's case function of the flight speed."""
    return case_function(default_case(), ["flight.speed"], ["tip.displacement.2", "aero.CL", "tip.twist"],
                         with_status=True)


def test_ordered_sweep_equals_the_unordered_one_in_fewer_iterations(of_speed):
    """32 speeds from 15 to 30 m/s: an ordered sweep (each point warm-started from the ones before) gives the
    unordered sweep's outputs to 1e-8 in fewer Newton iterations in all; the case function's warm Jacobian
    equals the cold one, also where the warm solve ended with a chord iteration."""
    f = of_speed
    speeds = np.linspace(15.0, 30.0, 32)[:, None]
    y, status = sweep(f, speeds, progress=False)
    y_ordered, status_ordered = sweep(f, speeds, progress=False, ordered=True)
    assert status.converged.all() and status_ordered.converged.all() and not status_ordered.fallback.any()
    close(y_ordered, y)
    assert status_ordered.iterations.sum() < status.iterations.sum()
    jacobian = value_and_jacobian(f, "forward", with_state=True)
    y0, J0, state = jacobian(speeds[3])
    y1, J1, _ = jacobian(speeds[3], state)
    close(y1, y0)
    close(J1, J0)
    # from a point 2e-5 away the warm solve ends with a chord iteration (factors of an earlier iterate): the
    # implicit rule factors J at the state again, and the Jacobian is the cold one's
    near = jacobian(speeds[3] * (1.0 + 2e-5))[2]
    assert bool(f.solve(speeds[3], near)[1].chord)
    y2, J2, _ = jacobian(speeds[3], near)
    close(y2, y0)
    close(J2, J0, rtol=1e-9)


def test_an_ordered_sweep_solves_most_points_in_one_newton_iteration(of_speed):
    """64 speeds from 15 to 30 m/s (the benchmark's sweep): each start extrapolated from the converged states
    before it (the degree that predicted the last point best) is within a Newton increment of 1e-10 of the
    span of its equilibrium for most points, accepted after that one increment (measured: 68 iterations for
    64 points, 14 of them in the first 6; 189 when each point starts from the one before)."""
    _, status = sweep(of_speed, np.linspace(15.0, 30.0, 64)[:, None], progress=False, ordered=True)
    assert status.converged.all() and not status.fallback.any()
    assert int(status.iterations[8:].max()) <= 1 and int(status.iterations.sum()) <= 80, status.iterations


def test_path_weights_extrapolate_polynomials_exactly():
    """Lagrange weights of `path_weights` on uneven spacings: exact for polynomials of degree count - 1; the
    last point alone beyond `MAX_PATH_STEP` spacings, for repeated parameters, or with one known point."""
    ts = jnp.array([0.0, 0.7, 1.5, 2.0, 2.9, 3.4, 4.0, 4.3])
    for count in range(1, len(ts) + 1):
        w = path_weights(ts, count, 4.8)
        for degree in range(count):
            np.testing.assert_allclose(w @ ts**degree, 4.8**degree, rtol=1e-12)
        assert float(w.sum()) == pytest.approx(1.0, rel=1e-12) and np.all(np.asarray(w)[:len(ts) - count] == 0.0)
    last = np.eye(len(ts))[-1]
    np.testing.assert_array_equal(path_weights(ts, 8, 4.3 + 2.0 * 0.3 + 1e-9), last)
    np.testing.assert_array_equal(path_weights(ts.at[-2].set(4.3), 8, 4.5), last)
    np.testing.assert_array_equal(path_weights(ts, 1, 4.5), last)


def test_extrapolated_states_keep_rigid_motions_exact():
    """A wing turning rigidly about the root at a constant rate, states at uneven times: `kinematics.extrapolate`
    (rotations in the tangent space at the last state, chords in their node frames) gives the rigid state at
    a later time exactly, every element keeping its length; extrapolating the positions linearly would stretch
    the elements by about l (dt omega)^2 / 2."""
    model = build_model(load_case(default_case()))
    state = initial_state(model.topology, Config(), structural_params(model.beam, model.loads))
    axis = np.array([0.3, -0.2, 0.9]) / np.linalg.norm([0.3, -0.2, 0.9])

    def turned(t):
        Q = exp_so3(0.4 * t * axis)
        return state._replace(x=(state.x - state.x[0]) @ Q.T + state.x[0], R=Q @ state.R)

    ts = np.array([0.0, 0.5, 1.1, 1.4])
    states = jax.tree_util.tree_map(lambda *a: jnp.stack(a), *map(turned, ts))
    predicted = kinematics.extrapolate(model.topology, states, path_weights(jnp.asarray(ts), 4, 1.9))
    np.testing.assert_allclose(predicted.x, turned(1.9).x, atol=1e-13)
    np.testing.assert_allclose(predicted.R, turned(1.9).R, atol=1e-14)


def test_a_warm_start_iterates_as_a_chord_method_and_the_implicit_rule_refactors():
    """The cubic from 4e-6 of its root (within `CHORD_RADIUS`): one Newton iteration, then chord iterations with
    its factors, the cold root within the increment tolerance (Status.chord). The implicit rule given the
    Jacobian factors J at the root again: dx/dp = 1 / J(x) to round-off. With the stale factors (of the start,
    4e-6 away) and one refinement step the derivative is off by about eps^2 = (6 x 4e-6 / J)^2 (> 1e-10
    relative)."""
    load = jnp.asarray(0.01)
    root, _ = cubic_root(load)
    kind = solver.linear_kind(solver.Options())

    def warm(load, start, refactor=True):
        x, status, factors = solver.solve(cubic, lambda x, dz, p: x + dz, jnp.zeros(1), load, 1.0, start=start,
                                          sign=1.0, factors=True, residual_only=cubic)
        jacobian = (lambda s, p: linear.factor(cubic(s, p, 1.0)[1], kind)[0]) if refactor else None
        return implicit.root(lambda s, p: cubic(s, p, 1.0)[0], lambda s, dz: dz, x, load, factors, jacobian,
                             status.chord)[0], status

    start = jax.lax.stop_gradient(root) + 4e-6
    x, status = jax.jit(warm)(load, start)
    assert bool(status.converged) and bool(status.chord) and not bool(status.fallback)
    np.testing.assert_allclose(x, root, rtol=0, atol=1e-12)  # both within the increment tolerance
    exact = float(1.0 / (3.0 * x**2 + 0.1))
    for refactor, rtol in ((True, 1e-14), (False, None)):
        dx = jax.jit(jax.grad(lambda p: warm(p, start, refactor)[0]))(load)
        if rtol:
            np.testing.assert_allclose(dx, exact, rtol=rtol)
        else:
            assert abs(float(dx) / exact - 1.0) > 1e-10


def cubic(x, load, lam):
    """r = x^3 + 0.1 x - lam p (1 unknown): J = 3 x^2 + 0.1, dx/dp = 1 / J at the root."""
    return x**3 + 0.1 * x - lam * load, jnp.diag(3.0 * x**2 + 0.1), jnp.abs(lam * load) + 1e-300


def cubic_root(load):
    x, status, factors = solver.solve(cubic, lambda x, dz, p: x + dz, jnp.zeros(1), load, 1.0, factors=True)
    return implicit.root(lambda s, p: cubic(s, p, 1.0)[0], lambda s, dz: dz, x, load, factors)[0], status


def test_the_implicit_rule_solves_with_the_last_newton_factors():
    """`implicit.root` solves with the factors of the last J that Newton evaluated. At p = 0.01 that J is at the
    returned root (the confirming iteration's). At p = 0.0158 the loop ends by predicting convergence (the last
    increment dz_k applied: as many increments as residuals evaluated), its J at the iterate x - dz_k, off by
    6 x |dz_k| / J (the first solve's dx/dp: 4.8e-10 relative), which the refinement with J(x) removes. Both
    give dx/dp = 1 / J(x) to round-off, forward, reverse and vmapped (the queue carries the factors)."""
    loads = jnp.array([0.01, 0.0158])
    x, status = jax.jit(jax.vmap(cubic_root))(loads)
    exact = np.asarray(1.0 / (3.0 * x**2 + 0.1))
    evaluated = np.sum(np.isfinite(status.history), axis=1)
    np.testing.assert_array_equal(evaluated - status.iterations, [1, 0])  # a confirmed root; a predicted one
    for derivative in (jax.vmap(jax.grad(lambda p: cubic_root(p)[0])),
                       jax.vmap(lambda p: jax.jvp(lambda p: cubic_root(p)[0], (p,), (1.0,))[1])):
        np.testing.assert_allclose(jax.jit(derivative)(loads), exact, rtol=1e-14, atol=0)


def central(f, x, steps):
    """Central differences (n_out, n_in) of f at x, all 2 n_in points in one vmapped call."""
    points = np.concatenate([x + np.diag(steps), x - np.diag(steps)])
    y = np.asarray(jax.jit(jax.vmap(f))(points))
    return ((y[:len(x)] - y[len(x):]) / (2 * steps[:, None])).T


def test_reused_factors_give_central_difference_gradients_of_a_trimmed_wing():
    """The trimmed HALE wing (20 elements, dense LU): reverse-mode Jacobians of a vmapped pair of flight points
    (the queue carries the factors) equal central differences to 1e-6."""
    f = case_function(default_case(weight=250.0), ["flight.speed", "segment.0.GJ", "flight.weight"],
                      ["tip.displacement.2", "aero.CD", "alpha", "root.bending_moment"])
    points = np.stack([f.x0, f.x0 * [1.04, 0.9, 1.1]])
    J = np.asarray(jax.jit(jax.vmap(jax.jacrev(f)))(points))
    for x, Jx in zip(points, J):
        fd = central(f, x, 1e-4 * x)
        np.testing.assert_allclose(Jx, fd, rtol=1e-6, atol=1e-8 * np.abs(fd).max())


def test_reused_chain_factors_give_central_difference_gradients():
    """A nonlinear cantilever (20 elements, P L^2 / EI = 1, the substructured chain factors): the tip position
    and the rotated section axis e2 differentiated in the stiffness and load scales, forward (vmapped over two
    loads) and reverse, equal central differences to 1e-6 and the dense-LU solve's derivatives (to 1e-10)."""
    beam = {"start": [0, 0, 0], "end": [0, 1.0, 0], "elements": 20, "EA": 1e6, "GA_chord": 1e6, "GA_normal": 1e6,
            "GJ": 1.0, "EI_flap": 1.0, "EI_edge": 10.0}
    model = build_model(load_case({"segment": [beam], "load": [{"node": -1, "force": [0.0, 0.3, 1.0],
                                                                "moment": [0.2, 0.0, 0.0]}]}))

    def tip(x, linear_solver="auto"):  # x: (stiffness scale, force scale)
        beam = model.beam._replace(C=x[0] * model.beam.C)
        loads = model.loads._replace(force=x[1] * model.loads.force)
        sol = equilibrium.solve(model.topology, Config(), structural_params(beam, loads),
                                solver.Options(linear_solver=linear_solver))
        return jnp.concatenate([sol.state.x[-1], sol.state.R[-1, :, 1]])

    points = np.array([[1.0, 1.0], [1.0, 1.5]])
    J = np.asarray(jax.jit(jax.vmap(jax.jacfwd(tip)))(points))
    np.testing.assert_allclose(jax.jit(jax.jacrev(tip))(points[1]), J[1], rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(jax.jit(jax.jacrev(lambda x: tip(x, "lu")))(points[1]), J[1], rtol=1e-10,
                               atol=1e-14)
    for x, Jx in zip(points, J):
        fd = central(tip, x, 1e-4 * x)
        np.testing.assert_allclose(Jx, fd, rtol=1e-6, atol=1e-8 * np.abs(fd).max())
