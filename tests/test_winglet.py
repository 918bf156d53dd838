"""The ATR 42-300 winglet study on its --quick mission (5 points, coarse mesh): every optimum feasible, small
KKT residuals, morphing at least as good as both fixed winglets, reported numbers re-solvable with
`atr42.case` and `solve_case`, energy measures that add up, and a resumed run equal to an uninterrupted one."""

import json

import numpy as np
import pytest

from morphjax.api import actuation_energy, solve_case
from morphjax.studies import atr42

WINGLETS = ("morphing", "fixed_flight", "fixed_cruise")


@pytest.fixture(scope="module")
def study(quick_winglet_run):
    """The suite's quick run through the command line (`quick_winglet_run`: results.json, report, figures,
    CSV) and its results."""
    return quick_winglet_run, json.loads((quick_winglet_run / "results.json").read_text())


def test_outputs_written(study):
    out, results = study
    for name in ("report.md", "mission.csv", "drag.csv", "angles.csv", "actuation.csv", "loads.csv"):
        assert (out / name).stat().st_size > 0
    assert len(list((out / "figures").glob("*.png"))) == 15
    assert len(results["mission"]) == len(atr42.QUICK_POINTS)


def test_mission_by_isa(study):
    """TAS = EAS sqrt(rho0 / rho) and Mach = TAS / a at the ISA altitude; the 1 g cruise at FL170 flies
    265 kt TAS (ATR42.md section 3) within the table's rounding."""
    cruise = study[1]["mission"][1]
    assert cruise["phase"] == "cruise"
    assert abs(cruise["tas"] / 0.514444 - 265.0) < 1.0
    assert 0.40 < cruise["mach"] < 0.45 and abs(cruise["dive_mach"] - 0.62) < 0.005  # V_D = min(300 KEAS, M 0.62)


def test_every_optimum_is_feasible(study):
    """|cl| <= 1 on every panel at 1 g and RBM <= RBM_allow at dive speed, at every point for every winglet;
    KKT residuals small."""
    results = study[1]
    allow = results["rbm_allow"]
    assert allow == pytest.approx(1.025 * max(results["cases"]["original"]["rbm"]), rel=1e-12)
    for name in WINGLETS:
        c = results["cases"][name]
        assert min(c["cl_min"]) >= -1.0 - 1e-6 and max(c["cl_max"]) <= 1.0 + 1e-6, name
        assert max(c["rbm"]) <= allow * (1 + 1e-6), name
    assert max(results["cases"]["morphing"]["kkt"]) <= 1e-3
    assert results["cases"]["fixed_flight"]["kkt"] <= 1e-3 and results["cases"]["fixed_cruise"]["kkt"] <= 1e-3


def test_morphing_beats_both_fixed_winglets(study):
    cases = study[1]["cases"]
    morph = np.array(cases["morphing"]["drag"])
    for name in ("fixed_flight", "fixed_cruise"):
        assert np.all(morph <= np.array(cases[name]["drag"]) * (1 + 1e-9)), name
    assert cases["morphing"]["energy"] <= min(cases["fixed_flight"]["energy"], cases["fixed_cruise"]["energy"])
    assert cases["morphing"]["relative_energy"] < 0.0


def test_reported_points_resolve(study):
    """A reported number is what `solve_case` gives for `atr42.case(point, angles, dive)`: drag, RBM, the
    actuation moments and the tip forces."""
    cases, loads = study[1]["cases"], study[1]["loads"]
    k = 1
    angles = cases["morphing"]["angles"][k]
    one_g = solve_case(atr42.case(k, angles, quick=True))
    dive = solve_case(atr42.case(k, angles, dive=True, quick=True))
    assert one_g["aero"]["drag"] == pytest.approx(cases["morphing"]["drag"][k], rel=1e-8)
    m = one_g["morphing"]
    for kind in ("fold", "shear", "twist"):
        assert m[kind][0]["moment"] == pytest.approx(loads[f"{kind}_moment"][k], rel=1e-8)
    force, a = np.array(m["fold"][0]["reaction"][:3]), np.radians(one_g["alpha"])
    assert force[0] == pytest.approx(loads["tip_force_chord"][k], rel=1e-8)
    assert force @ [-np.sin(a), 0.0, np.cos(a)] == pytest.approx(loads["tip_force_lift"][k], rel=1e-8)
    assert dive["root"]["bending_moment"] == pytest.approx(cases["morphing"]["rbm"][k], rel=1e-8)
    original = solve_case(atr42.case(k, winglet=False, dive=True, quick=True))
    assert original["root"]["bending_moment"] == pytest.approx(cases["original"]["rbm"][k], rel=1e-8)


def test_energy_measures_add_up(study):
    """Per-transition sums equal the totals; max(work, 0) is the clipped work; the non-regenerative energy
    is at least the clipped work and the net work; the skin adds k (psi_1^2 - psi_0^2) / 2 to the shear work
    of every transition (the restraint is conservative)."""
    results = study[1]
    act, schedule = results["actuation"], results["cases"]["morphing"]["angles"]
    n = len(schedule)
    for kind in ("fold", "shear", "twist", "shear_with_skin", "shear_with_skin_paper"):
        a = act[kind]
        assert len(a["work"]) == n + 1
        for m in ("work", "clipped", "energy"):
            assert a[f"total_{m}"] == pytest.approx(sum(a[m]), rel=1e-12, abs=1e-12)
        assert a["clipped"] == [max(w, 0.0) for w in a["work"]]
        assert all(e >= c - 1e-9 * (1 + abs(c)) for e, c in zip(a["energy"], a["clipped"]))
    psi = np.radians([0.0] + [s[1] for s in schedule] + [0.0])
    skin = act["shear_with_skin"]["skin_stiffness"]
    added = np.array(act["shear_with_skin"]["work"]) - np.array(act["shear"]["work"])
    assert np.allclose(added, 0.5 * skin * np.diff(psi**2), rtol=1e-6, atol=1e-6 * skin)


def test_actuation_equals_actuation_energy(study):
    """The study's work and energy of the transition from point 1 to point 2 (taken from the design family's
    outputs along the path) equal `api.actuation_energy` between the two cases (its own cold solves at the
    Gauss levels), for every mechanism, and for the shear with the skin restraint."""
    results = study[1]
    act, schedule = results["actuation"], results["cases"]["morphing"]["angles"]
    skin = act["shear_with_skin"]["skin_stiffness"]
    path = actuation_energy(atr42.case(1, schedule[1], quick=True), start=atr42.case(0, schedule[0], quick=True))
    with_skin = actuation_energy(atr42.case(1, schedule[1], quick=True, skin_stiffness=skin),
                                 start=atr42.case(0, schedule[0], quick=True, skin_stiffness=skin))
    scale = max(abs(act[name]["energy"][1]) for name in ("fold", "shear", "twist"))  # J
    for name, ours in (("fold", path["fold"]), ("shear", path["shear"]), ("twist", path["twist"]),
                       ("shear_with_skin", with_skin["shear"])):
        for m in ("work", "energy"):
            assert act[name][m][1] == pytest.approx(ours[0][m], rel=1e-7, abs=1e-9 * scale), (name, m)


def test_work_equals_potential_energy_change_on_a_conservative_path():
    """Without aerodynamics and with a dead tip force the path is conservative: the actuators' work from the
    straight to the folded, sheared, twisted winglet equals the change of the total potential energy
    U - F . u, U the strain energy (independent solves at both ends)."""
    def case(angles):
        c = atr42.case(1, angles, quick=True)
        del c["flight"]
        return c | {"load": [{"node": -1, "force": [0.0, 0.0, 2000.0]}]}

    angles = (-30.0, 20.0, -8.0)
    path = actuation_energy(case(angles), start=case((0.0, 0.0, 0.0)), points=16)
    work = sum(path[k][0]["work"] for k in ("fold", "shear", "twist"))
    potential = [winglet_potential(case(a)) for a in ((0.0, 0.0, 0.0), angles)]
    assert work == pytest.approx(potential[1] - potential[0], rel=1e-6, abs=1e-6 * abs(potential[0]))


def winglet_potential(case):
    """U - F . u at the equilibrium of a structural case with dead loads."""
    from morphjax.case import load_case
    from morphjax import equilibrium
    from morphjax.model import build_model
    from morphjax.morphing import beam_with
    from morphjax.api import case_angles, solver_options
    from morphjax.structure.assembly import total_strain_energy

    c = load_case(case)
    model = build_model(c)
    sol = equilibrium.solve(model.topology, equilibrium.Config(staged=True),
                            equilibrium.structural_params(model.beam, model.loads), solver_options(c))
    beam = beam_with(model.beam, model.mechanisms, case_angles(c))
    u = float(total_strain_energy(model.topology, beam, sol.state))
    return u - float(np.sum(np.asarray(model.loads.force) * np.asarray(sol.state.x - model.beam.x0)))


def test_resumed_run_equals_uninterrupted(study, tmp_path, user_command):
    """A run interrupted after the fixed winglets (its checkpoint holds only the pieces done by then) and
    resumed (`morphjax winglet --quick --resume`, compiled as the uninterrupted run was) ends with the same
    results as the uninterrupted run."""
    out, results = study
    data = json.loads((out / "checkpoint.json").read_text())
    keep = ["original wing", "fixed_flight", "fixed_cruise", "morphing point 1"]
    data["pieces"] = {k: v for k, v in data["pieces"].items() if k in keep}
    (tmp_path / "checkpoint.json").write_text(json.dumps(data))
    user_command("winglet", "--quick", "--resume", "-o", tmp_path)
    resumed = json.loads((tmp_path / "results.json").read_text())
    for key in ("cases", "actuation", "loads", "rbm_allow", "mission", "shapes"):
        assert resumed[key] == results[key], key


def test_wing_data_reproduce_the_paper_and_atr42_md():
    """Planform S = 54.70 m^2 and MAC = 2.286 m (ATR42.md section 2), stiffness at the stations, the
    trapezoid weights integrate the distance exactly, the skin stiffness of decision 6."""
    assert atr42.wing_area() == pytest.approx(54.70, abs=5e-3)
    y = np.linspace(0.0, atr42.HALF_SPAN, 200001)
    c = atr42.chord(y)
    mac = np.trapezoid(c**2, y) / np.trapezoid(c, y)
    assert mac == pytest.approx(2.286, abs=1e-3)
    assert np.allclose(atr42.log_linear(atr42.EI_FLAP, atr42.STATIONS), atr42.EI_FLAP)
    assert atr42.log_linear(atr42.GJ, 2.415) == pytest.approx(np.sqrt(3.3e7 * 2.5e7), rel=1e-12)
    s = [p.distance for p in atr42.MISSION]
    assert np.sum(atr42.trapezoid_weights(s)) == pytest.approx(906e3)
    assert atr42.skin_stiffness() == pytest.approx(3.2625e6)
    assert atr42.skin_stiffness(paper=True) == pytest.approx(4.35e6)
    segments = atr42.segments()
    assert len(segments) == sum(atr42.ELEMENTS) + 1 and segments[-1]["chord"] == [1.45, 0.725]
    with pytest.raises(ValueError, match="winglet"):
        atr42.case(0, (10.0, 0.0, 0.0), winglet=False)
