"""Morphing mechanisms: fold (Lagrange multipliers), shear and twist; actuation moments (REFERENCES.md E2)."""

import math

import numpy as np
import pytest

from morphjax.api import actuation_energy, solve_case
from morphjax.case import CaseError, load_case
from morphjax.model import build_model


def segment(start, end, n, **stiffness):
    s = {"start": start, "end": end, "elements": n, "EA": 1e8, "GA_chord": 1e8, "GA_normal": 1e8, "GJ": 1e3,
         "EI_flap": 2e3, "EI_edge": 5e4, "chord": 1.0}
    return s | stiffness


def wing(*extra_segments, **stiffness):
    """Inner segment 0 (4 elements, 4 m) and tip segment 1 (4 elements, 2 m) along +y; hinge node 4."""
    return {"segment": [segment([0, 0, 0], [0, 4, 0], 4, **stiffness), segment([0, 4, 0], [0, 6, 0], 4, **stiffness),
                        *extra_segments], "solver": {"steps": 1}}


def positions(r):
    return np.array(r["nodes"]["position"])


@pytest.mark.parametrize("mechanism", [{"fold": [{"node": 4, "angle": 50.0}]},
                                       {"shear": [{"segment": 1, "angle": 25.0}]},
                                       {"twist": [{"segment": 1, "angle": -8.0}]},
                                       {"fold": [{"node": 4, "angle": -30.0}], "shear": [{"segment": 1, "angle": 10.0}],
                                        "twist": [{"segment": 0, "angle": 4.0}]}])
def test_unloaded_morphing_is_force_free(mechanism):
    """Without loads every mechanism moves the wing with zero actuation moment and no strain: no root force
    and no root moment, each checked on its own (the sum of the two vectors would pass opposite ones)."""
    r = solve_case(wing() | mechanism)
    for kind in ("fold", "shear", "twist"):
        for m in r["morphing"][kind]:
            assert abs(m["moment"]) < 1e-8
    assert np.abs(r["root"]["force"]).max() < 1e-8 and np.abs(r["root"]["moment"]).max() < 1e-8


@pytest.mark.parametrize("mechanism", [{"fold": [{"node": 4, "angle": 0.0}]}, {"twist": [{"segment": 1, "angle": 0.0}]},
                                       {"shear": [{"segment": 1, "angle": 0.0}]}])
def test_zero_angle_equals_the_plain_wing(mechanism):
    load = {"load": [{"node": -1, "force": [20.0, 10.0, 300.0], "moment": [5.0, 30.0, 0.0]}]}
    plain, morphed = solve_case(wing() | load), solve_case(wing() | load | mechanism)
    np.testing.assert_allclose(positions(morphed), positions(plain), atol=1e-12)
    np.testing.assert_allclose(morphed["nodes"]["rotation"], plain["nodes"]["rotation"], atol=1e-12)


def test_fold_of_90_degrees_makes_a_vertical_winglet():
    x = positions(solve_case(wing() | {"fold": [{"node": 4, "angle": 90.0}]}))
    np.testing.assert_allclose(x[4:, 1], 4.0, atol=1e-12)
    np.testing.assert_allclose(x[4:, 2], np.linspace(0, 2, 5), atol=1e-12)


def test_shear_moves_the_tip_downstream_with_ribs_parallel_to_the_flow():
    psi = math.radians(25.0)
    r = solve_case(wing() | {"shear": [{"segment": 1, "angle": 25.0}]})
    x = positions(r)
    np.testing.assert_allclose(x[-1], [2 * math.sin(psi), 4 + 2 * math.cos(psi), 0.0], atol=1e-12)
    np.testing.assert_allclose(r["nodes"]["rotation"], 0.0, atol=1e-12)  # ribs did not turn
    assert r["tip"]["twist"] == pytest.approx(0.0, abs=1e-10)


def test_twist_turns_the_tip_nose_up_without_bending():
    r = solve_case(wing() | {"twist": [{"segment": 1, "angle": 6.0}]})
    assert r["tip"]["twist"] == pytest.approx(6.0, abs=1e-10)
    np.testing.assert_allclose(positions(r)[:, [0, 2]], 0.0, atol=1e-12)


@pytest.mark.parametrize("force", [50.0, 400.0, 2000.0])
def test_E2_fold_moment(force):
    """Paper eq. 33: M_f = F_z (L - dy), up to the large-deflection end (tip deflection ~ 3/4 semi-span)."""
    r = solve_case(wing(EI_flap=200.0) | {"fold": [{"node": 4, "angle": 20.0}],
                                          "load": [{"node": -1, "force": [0.0, 0.0, force]}], "solver": {"steps": 4}})
    x = positions(r)
    arm = x[-1, 1] - x[4, 1]  # L - dy of the tip segment
    assert r["morphing"]["fold"][0]["moment"] == pytest.approx(-force * arm, rel=1e-6)
    if force == 2000.0:
        assert x[-1, 2] > 0.7 * 6.0  # the large-deflection end of paper Fig. 9


@pytest.mark.parametrize("force", [50.0, 200.0, 600.0])
def test_E2_shear_moment(force):
    """Paper eq. 34: M_s = F_x (L - dy) for a chordwise tip force on the sheared tip segment (the aft force
    helps the sweep, so the actuator holds back: the moment is negative)."""
    r = solve_case(wing(EI_edge=1000.0) | {"shear": [{"segment": 1, "angle": 15.0}],
                                          "load": [{"node": -1, "force": [force, 0.0, 0.0]}], "solver": {"steps": 4}})
    x = positions(r)
    arm = x[-1, 1] - x[4, 1]
    assert r["morphing"]["shear"][0]["moment"] == pytest.approx(-force * arm, rel=1e-2)
    if force == 600.0:
        assert 2.0 - arm > 0.3  # large in-plane deflection: the tip segment shortens spanwise by > 15%


@pytest.mark.parametrize("force", [2.0, 10.0, 30.0])
def test_E2_twist_moment(force):
    """Paper eq. 35: M_t = F_z cos(phi) 0.25 c for a force at the quarter chord of the tip (a stiff arm to
    the quarter chord carries it), phi the tip twist, up to 0.75 rad. Signed (DESIGN.md section 5: the moment
    on the outboard part, positive nose up): the upward force ahead of the axis pitches the tip nose up, so the
    actuator holds it nose down, M_t < 0; the former abs() passed a moment of the wrong sign."""
    arm = {"start": [0, 6, 0], "end": [-0.25, 6, 0], "elements": 1, "EA": 1e9, "GA_chord": 1e9, "GA_normal": 1e9,
           "GJ": 1e7, "EI_flap": 1e7, "EI_edge": 1e7}
    case = wing(arm, GJ=5.0, EI_flap=1e6, EI_edge=1e6) | {
        "twist": [{"segment": 1, "angle": 5.0}], "load": [{"node": -1, "force": [0.0, 0.0, force]}],
        "solver": {"steps": 4}}
    r = solve_case(case)
    phi = math.radians(r["tip"]["twist"])
    assert r["morphing"]["twist"][0]["moment"] == pytest.approx(-force * math.cos(phi) * 0.25, rel=1e-2)
    if force == 30.0:
        assert phi > 0.7


@pytest.mark.parametrize("bad,key", [({"fold": [{"node": 0, "angle": 10.0}]}, "fold.0.node"),
                                     ({"fold": [{"node": -1, "angle": 10.0}]}, "fold.0.node"),
                                     ({"fold": [{"node": 40, "angle": 10.0}]}, "fold.0.node"),
                                     ({"fold": [{"node": 4, "angle": 181.0}]}, "fold.0.angle"),
                                     ({"shear": [{"segment": 2, "angle": 10.0}]}, "shear.0.segment"),
                                     ({"twist": [{"elements": [3, 9], "angle": 10.0}]}, "twist.0.elements"),
                                     ({"twist": [{"segment": 1, "angle": -190.0}]}, "twist.0.angle")])
def test_invalid_mechanisms_are_refused(bad, key):
    with pytest.raises(CaseError, match=key.replace(".", r"\.")):
        build_model(load_case(wing() | bad))


def total_potential(case):
    """Strain energy minus the work of the dead tip load at the equilibrium of `case` (J)."""
    from morphjax import equilibrium
    from morphjax.structure.assembly import total_strain_energy

    model = build_model(load_case(case))
    sol = equilibrium.solve(model.topology, equilibrium.Config(staged=True),
                            equilibrium.structural_params(model.beam, model.loads))
    assert bool(sol.status.converged)
    U = float(total_strain_energy(model.topology, model.beam, sol.state))
    return U - float(np.sum(np.asarray(model.loads.force) * np.asarray(sol.state.x)))


@pytest.mark.parametrize("mechanism", [{"fold": [{"node": 4, "angle": 40.0}]},
                                       {"twist": [{"segment": 1, "angle": 12.0}]},
                                       {"shear": [{"segment": 1, "angle": 20.0}]}])
def test_actuation_work_is_the_change_of_potential_energy(mechanism):
    """Energy conservation along the path: with conservative (dead) loads, the actuator's work from the
    unmorphed to the morphed equilibrium equals the change of the total potential energy; the quadrature
    converges with the number of Gauss points (2 against 8, through `actuation_energy`, whose structural path
    solves the points one after another with the solve `total_potential` compiled; its 8-point work is
    `solve_case`'s)."""
    load = {"load": [{"node": -1, "force": [40.0, 0.0, 150.0]}]}
    base = wing() | load
    expected = total_potential(base | mechanism) - total_potential(base)
    kind = next(iter(mechanism))
    r = solve_case(base | mechanism | {"solver": {"steps": 1, "energy_points": 8}}, energy=True)
    works = [actuation_energy(base | mechanism, points=points)[kind][0]["work"] for points in (2, 8)]
    assert works[-1] == pytest.approx(r["morphing"][kind][0]["work"], rel=1e-9)
    assert abs(works[-1] - expected) <= 1e-4 * abs(expected), (works, expected)
    assert abs(works[-1] - expected) < abs(works[0] - expected)
    work, energy = quadrature(lambda l: base | scaled(mechanism, l), kind, 8)
    assert r["morphing"][kind][0]["work"] == pytest.approx(work, rel=1e-8)
    assert r["morphing"][kind][0]["energy"] == pytest.approx(energy, rel=1e-8, abs=1e-12)


def scaled(mechanism, l):
    """The mechanisms of `mechanism` at the fraction l of their angles."""
    return {kind: [m | {"angle": l * m["angle"]} for m in ms] for kind, ms in mechanism.items()}


def quadrature(case_at, kind, points):
    """Work and non-regenerative energy (J) of the first mechanism of `kind` on the path case_at(l), l from 0
    to 1, computed here: the moments M_i of separately solved cases at the Gauss-Legendre points, work =
    sum w_i M_i da, energy = sum w_i max(M_i da, 0) (paper eqs. 22, 28, 32), da the angle change (rad)."""
    x, w = np.polynomial.legendre.leggauss(points)
    levels, weights = 0.5 * (x + 1.0), 0.5 * w
    da = math.radians(case_at(1.0)[kind][0]["angle"] - case_at(0.0)[kind][0]["angle"])
    power = np.array([solve_case(case_at(float(l)) | {"solver": case_at(float(l)).get("solver", {}) |
                                                      {"energy_points": 1}})["morphing"][kind][0]["moment"] * da
                      for l in levels])
    return float(weights @ power), float(weights @ np.maximum(power, 0.0))


def test_energy_counts_only_the_delivered_work():
    """A fold up to 150 deg under a downward tip load, a path on which the moment changes sign: up to the
    vertical the load opposes the fold (the actuator delivers work), past it the load helps (the actuator
    brakes and recovers nothing). The energy equals the independent quadrature of max(M da, 0),
    strictly above max(work, 0) (the former check was only energy >= max(work, 0))."""
    case = wing() | {"load": [{"node": -1, "force": [0.0, 0.0, -100.0]}], "fold": [{"node": 4, "angle": 150.0}],
                     "solver": {"steps": 1, "energy_points": 6}}
    r = solve_case(case, energy=True)["morphing"]["fold"][0]
    work, energy = quadrature(lambda l: case | scaled({"fold": case["fold"]}, l), "fold", 6)
    assert r["work"] == pytest.approx(work, rel=1e-8) and r["energy"] == pytest.approx(energy, rel=1e-8)
    assert r["energy"] > max(r["work"], 0.0) + 0.1 * abs(r["energy"])


def test_springs_only_work_equals_stored_spring_energy():
    """No loads, a skin restraint k on the shear and a warping restraint on the twist: the work is 1/2 k a^2."""
    r = solve_case(wing() | {"shear": [{"segment": 1, "angle": 20.0, "skin_stiffness": 300.0}],
                             "twist": [{"segment": 0, "angle": -6.0, "warping_stiffness": 50.0}]}, energy=True)
    shear, twist = r["morphing"]["shear"][0], r["morphing"]["twist"][0]
    assert shear["moment"] == pytest.approx(300.0 * math.radians(20.0), rel=1e-9)
    assert shear["work"] == pytest.approx(0.5 * 300.0 * math.radians(20.0) ** 2, rel=1e-9)
    assert twist["work"] == pytest.approx(0.5 * 50.0 * math.radians(6.0) ** 2, rel=1e-9)
    assert shear["energy"] == pytest.approx(shear["work"], rel=1e-12)


def test_aerodynamics_follow_the_folded_winglet():
    """The lattice sees the morphed geometry: with the outer 4 m of the HALE wing folded up 90 deg (10 m/s)
    the winglet panels carry side force but no lift (their force is horizontal), and the wing lifts less."""
    from morphjax.api import equilibrium_problem, solver_options
    from morphjax import equilibrium
    from morphjax.studies import hale

    case = load_case(hale.case(2.0, speed=10.0) | {"fold": [{"node": 12, "angle": 90.0}]})
    topology, config, params = equilibrium_problem(case, build_model(case))
    sol = equilibrium.solve(topology, config, params, solver_options(case))
    assert bool(sol.status.converged)
    force = np.asarray(sol.aero.panel_force)
    d = np.asarray(sol.state.x[16] - sol.state.x[12])
    assert d[2] > 0.95 * np.linalg.norm(d)  # a vertical winglet, up to the wing's elastic slope
    winglet, inboard = force[12:], force[:12]
    assert np.all(np.abs(winglet[:, 2]) < 0.15 * np.abs(winglet[:, 1]))  # no lift (up to that slope), side force
    assert np.all(np.abs(winglet[:, 1]) > 0.05 * np.abs(inboard[:, 2]).mean())
    plain = solve_case(hale.case(2.0, speed=10.0))
    assert float(sol.aero.lift) < 0.9 * plain["aero"]["lift"]


def test_path_between_two_morph_states_and_flight_points():
    """From one morph state to another: with dead loads the work is the change of potential energy between
    them; an aeroelastic path may also change the flight point (speed), and with equal end flight points it
    equals the path at that fixed flight point."""
    from morphjax.studies import hale

    load = {"load": [{"node": -1, "force": [40.0, 0.0, 150.0]}]}
    a, b = (wing() | load | {"fold": [{"node": 4, "angle": angle}]} for angle in (15.0, 40.0))
    work = actuation_energy(b, start=a, points=8)["fold"][0]["work"]
    assert work == pytest.approx(total_potential(b) - total_potential(a), rel=1e-4)

    fold = {"fold": [{"node": 12, "angle": 20.0}], "solver": {"steps": 2, "energy_points": 3}}
    slow, fast = hale.case(2.0, speed=10.0) | fold, hale.case(2.0, speed=14.0) | fold
    start = slow | {"fold": [{"node": 12, "angle": 0.0}]}
    fixed = actuation_energy(slow)["fold"][0]
    assert actuation_energy(slow, start=start)["fold"][0]["work"] == pytest.approx(fixed["work"], rel=1e-10)
    changing = actuation_energy(fast, start=start)["fold"][0]
    # the flight point changes linearly with the angles: the same quadrature computed here from separately
    # solved cases (fold 20 l deg at 10 + 4 l m/s) (it replaced a check that the work differs from `fixed`,
    # which any change of the path, right or wrong, passes)
    work, energy = quadrature(lambda l: fast | {"flight": fast["flight"] | {"speed": 10.0 + 4.0 * l},
                                                "fold": [{"node": 12, "angle": 20.0 * l}]}, "fold", 3)
    assert changing["work"] == pytest.approx(work, rel=1e-8) and changing["energy"] == pytest.approx(energy, rel=1e-8)
    assert abs(changing["work"] - fixed["work"]) > 0.1 * abs(fixed["work"])


@pytest.mark.parametrize("name", ["folded 30 deg", "sheared 20 deg + twisted -5 deg"])
def test_morphed_hale_wing_tends_to_its_linear_limit(name):
    """Paper section 8 (Fig. 6): the morphed HALE wings; at 1/100 of the dynamic pressure the deflection from
    the unloaded morphed shape equals the linearised response within 2e-4 (measured: 2e-5 and 2e-6; the
    aerodynamic stiffness alone is 0.4% of the response, so a tangent without it fails here)."""
    from morphjax.api import equilibrium_problem, solver_options
    from morphjax import equilibrium
    from morphjax.analysis import linear_response
    from morphjax.studies import hale
    from morphjax.validate import MORPHED_HALE

    mechanism, speed = MORPHED_HALE[name]
    case = load_case(hale.case(2.0, speed=speed) | mechanism)
    topology, config, params = equilibrium_problem(case, build_model(case))
    small = params._replace(flight=params.flight._replace(density=params.flight.density / 100))
    base, linear = linear_response(topology, config, small, solver_options(case))
    nonlinear = equilibrium.solve(topology, config, small, solver_options(case))
    assert bool(nonlinear.status.converged)
    tip = topology.tip
    dz_nonlinear, dz_linear = (float(s.x[tip, 2] - base.x[tip, 2]) for s in (nonlinear.state, linear))
    assert dz_nonlinear == pytest.approx(dz_linear, rel=2e-4)
    assert abs(dz_linear) > 1e-3  # a real deflection, not round-off


@pytest.mark.slow
def test_E2_moments_on_the_hale_wing_across_the_load_range(tmp_path):
    """REFERENCES.md E2 on the paper's setups (section 8): the HALE wing's tip element held by a fold, shear or
    twist mechanism against a tip load up to 500 N (tip deflection 75% of the semi-span; paper 76%), 1e5 N
    chordwise (72%; paper 72%) and 2500 N at the quarter chord (tip twist 0.74 rad; paper 0.75): the moment
    equals eqs. 33-35 within 1% at every load (measured: to round-off)."""
    from morphjax.validate import moment_cases

    rows = moment_cases(tmp_path)
    assert len(rows) == 3 and all(r["ok"] for r in rows), rows
    extents = " ".join(r["case"] for r in rows)
    assert "tip z / semi-span 0.75" in extents and "tip x / semi-span 0.72" in extents
    assert "tip twist 0.74 rad" in extents
    assert all((tmp_path / f"E2_{kind}_moment.png").exists() for kind in ("fold", "shear", "twist"))


def test_morphing_together_with_the_load_reaches_the_same_equilibrium():
    """[solver] morphing = "together" (angles and loads on one parameter, paper eq. 21) and the default
    "first" (morph the unloaded wing, then load it) reach the same equilibrium."""
    case = wing() | {"load": [{"node": -1, "force": [10.0, 0.0, 100.0]}], "fold": [{"node": 4, "angle": 25.0}],
                     "twist": [{"segment": 1, "angle": 4.0}]}
    first = solve_case(case | {"solver": {"steps": 1, "energy_points": 1}})
    together = solve_case(case | {"solver": {"steps": 4, "energy_points": 1, "morphing": "together"}})
    np.testing.assert_allclose(positions(together), positions(first), atol=1e-9)
    assert together["morphing"]["fold"][0]["moment"] == pytest.approx(first["morphing"]["fold"][0]["moment"],
                                                                       rel=1e-8)


def test_failed_path_solve_is_reported_not_raised():
    """The HALE wing twisted 12 deg (wash-in) and trimmed to 467 N within max_alpha = 3.5 deg converges, but
    the less twisted wing at the first Gauss point of the energy path needs 3.89 deg for that lift:
    `solve_case(..., raise_on_failure=False, energy=True)` used to raise ConvergenceError; now work and energy are
    None and a warning says why (`actuation_energy`, which is asked for the path itself, still raises). The same
    wing reports section cl beyond the polar's range, and Mach above 0.7 when flown at 0.75 (only then)."""
    from morphjax import solver
    from morphjax.studies import hale

    case = hale.case(2.0, weight=467.0) | {"twist": [{"elements": [0, 15], "angle": 12.0}]}
    case["solver"] |= {"max_alpha": 3.5, "energy_points": 2}
    r = solve_case(case, raise_on_failure=False, energy=True)
    assert r["converged"] and abs(r["alpha"]) < 3.5
    twist = r["morphing"]["twist"][0]
    assert twist["work"] is None and twist["energy"] is None and math.isfinite(twist["moment"])
    assert any(w.startswith("morphing: no work or energy (a solve along the morphing path did not converge")
               for w in r["warnings"]), r["warnings"]
    assert any(w.startswith("section |cl| up to 1.1") for w in r["warnings"]), r["warnings"]
    assert not any("mach" in w for w in r["warnings"])
    with pytest.raises(solver.ConvergenceError):
        actuation_energy(case)
    with pytest.warns(UserWarning, match="Prandtl-Glauert"):
        fast = solve_case(case | {"flight": case["flight"] | {"mach": 0.75}}, raise_on_failure=False)
    assert "flight.mach = 0.750 > 0.7: Prandtl-Glauert loses accuracy (no transonic effects)" in fast["warnings"]
