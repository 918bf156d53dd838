"""Issue 13: Newton iterations independent of the axial and shear stiffness with the case file's default solver
settings, the closed-form morphed start, and warm starts (`start=`) that give the cold answers."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from morphjax.api import aeroelastic_problem, solve_case, solver_options
from morphjax.case import load_case
from morphjax.equilibrium import initial_state, solve_aeroelastic, structural_residual, StructureParams
from morphjax.model import build_model
from morphjax.sensitivity import case_function, value_and_jacobian
from morphjax.structure.assembly import element_stiffness
from morphjax.studies import hale
from morphjax.sweep import sweep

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
    return (*aeroelastic_problem(case, build_model(case)), solver_options(case))


def solve(c, start=None):
    topology, config, params, options = problem(c)
    sol = solve_aeroelastic(topology, config, params, options, start)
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
    params = StructureParams(model.beam, element_stiffness(model.beam), model.loads)
    state = initial_state(model.topology, model.beam, True)
    r, _, _ = jax.jit(structural_residual, static_argnums=(0, 1))(model.topology, True, state, params, 0.0)
    assert float(jnp.max(jnp.abs(r))) <= 1e-9 * float(jnp.max(model.beam.C))
    assert float(jnp.max(jnp.abs(state.x - model.beam.x0))) > 0.5


def close(a, b, rtol=1e-8):
    b = np.asarray(b)
    np.testing.assert_allclose(np.asarray(a), b, rtol=rtol, atol=rtol * np.abs(b).max(initial=0.0))


def test_warm_start_of_a_structural_case_through_solve_case():
    """solve_case(case, start=result): the cold answer to 1e-8 in fewer iterations, from a nearby load."""
    beam = {"start": [0, 0, 0], "end": [0, 1.0, 0], "elements": 20, "EA": 1e8, "GA_chord": 1e8, "GA_normal": 1e8,
            "GJ": 1.0, "EI_flap": 1.0, "EI_edge": 10.0}
    near = solve_case({"segment": [beam], "load": [{"node": -1, "force": [0.0, 0.0, 2.9]}]})
    case = {"segment": [beam], "load": [{"node": -1, "force": [0.0, 0.0, 3.0]}]}
    cold, warm = solve_case(case), solve_case(case, start=near)
    close(warm["nodes"]["position"], cold["nodes"]["position"])
    assert not warm["fallback"] and warm["iterations"] < cold["iterations"]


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


def test_ordered_sweep_equals_the_unordered_one_in_fewer_iterations():
    """32 speeds from 15 to 30 m/s: an ordered sweep (each point warm-started from the one before) gives the
    unordered sweep's outputs to 1e-8 in fewer Newton iterations in all; the case function's warm Jacobian
    equals the cold one."""
    f = case_function(default_case(), ["flight.speed"], ["tip.displacement.2", "aero.CL", "tip.twist"],
                      with_status=True)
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
