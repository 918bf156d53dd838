"""Case files: every invalid input is refused before solving, with a message naming the key."""

import copy
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from morphjax.api import solve_case
from morphjax import case_reference
from morphjax.case import Case, CaseError, load_case, to_toml
from morphjax.cli import main
from morphjax.model import build_model
from morphjax.studies import beams

GOOD = beams.tip_load_case(2.0, elements=20)


def broken(edit):
    case = copy.deepcopy(GOOD)
    edit(case)
    return case


def seg(case):
    return case["segment"][0]


BAD = {
    "unknown top-level key": (lambda c: c.update(colour="red"), "colour: unknown key"),
    "unknown segment key": (lambda c: seg(c).update(EIflap=1.0), "segment.0.EIflap: unknown key"),
    "missing end": (lambda c: seg(c).pop("end"), "segment.0"),
    "missing stiffness": (lambda c: seg(c).pop("GJ"), "GJ"),
    "zero stiffness": (lambda c: seg(c).update(EI_flap=0.0), "segment.0.EI_flap"),
    "negative taper stiffness": (lambda c: seg(c).update(GJ=[1.0, -1.0]), "segment.0.GJ"),
    "negative chord": (lambda c: seg(c).update(chord=-1.0), "segment.0.chord"),
    "non-finite stiffness": (lambda c: seg(c).update(EA=math.inf), "segment.0.EA"),
    "nan coordinate": (lambda c: seg(c).update(end=[0.0, math.nan, 0.0]), "segment.0.end"),
    "zero-length segment": (lambda c: seg(c).update(end=[0.0, 0.0, 0.0]), "segment.0: zero-length"),
    "non-SPD C": (lambda c: [seg(c).pop(k) for k in ("EA", "GA_chord", "GA_normal", "GJ", "EI_flap", "EI_edge")]
                  and seg(c).update(C=[[1.0 if i == j else 0.0 for j in range(6)] for i in range(5)]
                                    + [[0.0] * 5 + [-1.0]]),
                  "segment.0.C"),
    "C and named stiffness": (lambda c: seg(c).update(C=[[float(i == j) for j in range(6)] for i in range(6)]),
                              "segment.0"),
    "node out of range": (lambda c: c["load"][0].update(node=21), "load.0.node: node 21 out of range"),
    "negative node out of range": (lambda c: c["load"][0].update(node=-22), "load.0.node"),
    "load on the clamped root": (lambda c: c["load"][0].update(node=0), "load.0.node: the root"),
    "bad force length": (lambda c: c["load"][0].update(force=[0.0, 1.0]), "load.0.force"),
    "mach above 1": (lambda c: c.update(flight={"speed": 10.0, "density": 1.0, "mach": 1.2}), "flight.mach"),
    "speed zero": (lambda c: c.update(flight={"speed": 0.0, "density": 1.0}), "flight.speed"),
    "fold angle out of range": (lambda c: c.update(fold=[{"node": 10, "angle": 200.0}]), "fold.0.angle"),
    "bad solver steps": (lambda c: c.update(solver={"steps": 0}), "solver.steps"),
    "elements not a multiple of pieces": (lambda c: seg(c).pop("end") and seg(c).pop("start") and
                                          seg(c).update(points=[[0, 0, 0], [0, 1, 0], [0, 2, 0]], elements=3),
                                          "segment.0.elements"),
    "density and altitude": (lambda c: c.update(flight={"speed": 10.0, "density": 1.0, "altitude": 100.0}),
                             "flight: give either density or altitude, not both"),
    "neither density nor altitude": (lambda c: c.update(flight={"speed": 10.0}), "flight: missing density"),
    "altitude beyond the ISA table": (lambda c: c.update(flight={"speed": 10.0, "altitude": 40000.0}),
                                      "flight.altitude"),
    "rigid and morphing": (lambda c: c.update(rigid=True, fold=[{"node": 10, "angle": 5.0}]),
                           "rigid: morphing mechanisms need a deformable structure"),
    "zero load factor": (lambda c: c.update(flight={"speed": 10.0, "density": 1.0, "load_factor": 0.0}),
                         "flight.load_factor"),
    "negative wake length": (lambda c: c.update(aero={"wake_length": -1.0}), "aero.wake_length"),
    "zero reference area": (lambda c: c.update(aero={"reference_area": 0.0}), "aero.reference_area"),
    "symmetric not a boolean": (lambda c: c.update(aero={"symmetric": "no"}), "aero.symmetric"),
    "axis beyond the chord": (lambda c: seg(c).update(axis=1.5), "segment.0.axis"),
    "discontinuous chain": (lambda c: c["segment"].append({**copy.deepcopy(seg(c)), "start": [0.0, 2.0, 0.0],
                                                            "end": [0.0, 3.0, 0.0]}), "segment.1.start"),
}


@pytest.mark.parametrize("name", sorted(BAD))
def test_invalid_case_names_the_key(name):
    edit, expected = BAD[name]
    with pytest.raises(CaseError) as exc:
        build_model(load_case(broken(edit)))
    assert expected in str(exc.value), str(exc.value)


def test_toml_file_with_nan_is_refused(tmp_path):
    path = tmp_path / "case.toml"
    path.write_text("[[segment]]\nstart = [0.0, 0.0, 0.0]\nend = [0.0, 1.0, 0.0]\nEA = nan\nGA_chord = 1.0\n"
                    "GA_normal = 1.0\nGJ = 1.0\nEI_flap = 1.0\nEI_edge = 1.0\n")
    with pytest.raises(CaseError, match="segment.0.EA"):
        load_case(path)


def test_valid_case_with_polyline_and_taper():
    case = load_case({"segment": [
        {"points": [[0, 0, 0], [0, 1, 0], [0.5, 2, 0]], "elements": 4, "EA": [1e6, 2e6], "GA_chord": 1e6,
         "GA_normal": 1e6, "GJ": 1.0, "EI_flap": [2.0, 1.0], "EI_edge": 5.0, "chord": [2.0, 1.0], "twist": [2.0, 0.0]},
        {"end": [0.5, 3, 0], "elements": 2, "EA": 1e6, "GA_chord": 1e6, "GA_normal": 1e6, "GJ": 1.0,
         "EI_flap": 1.0, "EI_edge": 1.0}]})
    model = build_model(case)
    assert model.topology.n_nodes == 7 and model.topology.n_elements == 6
    # stiffness interpolated linearly along the arc length of segment 0 (piece lengths 1 and sqrt(1.25))
    arc = 1.0 + math.sqrt(1.25)
    assert model.beam.C[1, 1, 4, 4] == pytest.approx(2.0 - 1.0 / arc)
    # chord streamwise, twisted nose-up by 2 deg at the root, chord 2 m
    c = model.sections.chord0[0, 0]
    assert float(c[0]) == pytest.approx(2 * math.cos(math.radians(2)))
    assert float(c[2]) == pytest.approx(-2 * math.sin(math.radians(2)))


def write_case(path, case):
    path.write_text(to_toml(case))
    return path


def test_cli_solve_writes_result(tmp_path, capsys):
    case = write_case(tmp_path / "case.toml", GOOD)
    out = tmp_path / "result.json"
    assert main(["solve", str(case), "-o", str(out)]) == 0
    result = json.loads(out.read_text())
    assert result["converged"] and result["load_level"] == 1.0
    w = beams.MATTIASSON[2][1]
    assert abs(result["tip"]["displacement"][2] - w) < 5e-3 * w
    for key in ("nodes", "tip", "root", "iterations", "residual_norm"):
        assert key in result
    assert result["root"]["bending_moment"] == pytest.approx(2.0 * result["tip"]["position"][1], rel=1e-9)
    printed = capsys.readouterr().out
    assert "tip displacement" in printed and "root moment" in printed


def test_cli_refuses_bad_case(tmp_path, capsys):
    case = write_case(tmp_path / "case.toml", broken(lambda c: seg(c).update(GJ=-1.0)))
    assert main(["solve", str(case)]) == 2
    assert "segment.0.GJ" in capsys.readouterr().err


def test_cli_failed_solve_exits_nonzero_and_writes_partial_result(tmp_path, capsys):
    """A load far too large for 2 Newton iterations per step and few steps: the solve stops partway."""
    case = broken(lambda c: c.update(solver={"steps": 1, "max_iterations": 2}))
    case["load"][0]["force"] = [0.0, 0.0, 50.0]
    path = write_case(tmp_path / "case.toml", case)
    out = tmp_path / "result.json"
    assert main(["solve", str(path), "-o", str(out)]) == 1
    result = json.loads(out.read_text())
    assert result["converged"] is False and result["load_level"] < 1.0
    assert "reached load level" in capsys.readouterr().err


def test_console_script_is_installed():
    done = subprocess.run([sys.executable, "-m", "morphjax.cli", "--help"], capture_output=True, text=True)
    assert done.returncode == 0 and "validate" in done.stdout


# --- the rules of DESIGN.md sections 3-4 through the case file -------------------------------------------

SMALL = beams.cantilever(4, EI=1.0, GJ=1.0, stiff=1e4, force=[0.0, 0.0, 1e-4], moment=[0.0, 0.0, 0.0])


def test_up_turns_the_section():
    """`up` is the section normal e3 (the flap direction): with up = +x, a vertical tip load bends the edge
    stiffness, w = P L^3 / (3 EI_edge) (linear limit, B4); with the default +z it bends EI_flap. Ignoring
    `up` gives 1/3 instead of 1/300 here."""
    P = SMALL["load"][0]["force"][2]
    for up, EI in (([1.0, 0.0, 0.0], 100.0), ([0.0, 0.0, 1.0], 1.0)):
        case = copy.deepcopy(SMALL)
        seg(case).update(up=up, EI_edge=100.0)
        np.testing.assert_allclose(build_model(load_case(case)).beam.T0[:, :, 2], [up] * 4, atol=1e-15)
        w = solve_case(case)["tip"]["displacement"][2]
        assert w == pytest.approx(P / (3 * EI) + P / 1e4, rel=1e-4)


def test_follower_load_through_the_case_file():
    """`follower = true` turns the tip force with the node: the root reaction is minus the turned force
    -R_tip F (a dead load gives -F), and the beam bends further than under the dead load."""
    case = beams.cantilever(4, EI=1.0, GJ=1.0, stiff=1e4, force=[0.0, 0.0, 2.0], moment=[0.0, 0.0, 0.0])
    dead = solve_case(case)
    case["load"][0]["follower"] = True
    follower = solve_case(case)
    R = Rotation.from_rotvec(follower["nodes"]["rotation"][-1]).as_matrix()
    np.testing.assert_allclose(follower["root"]["force"], -R @ [0.0, 0.0, 2.0], atol=1e-9)
    np.testing.assert_allclose(dead["root"]["force"], [0.0, 0.0, -2.0], atol=1e-9)
    assert abs(follower["tip"]["displacement"][1]) > 1.2 * abs(dead["tip"]["displacement"][1])


def test_full_C_matrix_through_the_case_file():
    """A full coupled 6x6 `C` in the case file: its linear tip compliance is the flexibility integral
    (REFERENCES.md B4) in the section frame; C = diag of the six named stiffnesses is the named case."""
    from test_beam import linear_tip_compliance

    rng = np.random.default_rng(4)
    A = rng.normal(size=(6, 6))
    C = A @ A.T + 6 * np.eye(6)
    case = copy.deepcopy(SMALL)
    for key in ("EA", "GA_chord", "GA_normal", "GJ", "EI_flap", "EI_edge"):
        seg(case).pop(key)
    seg(case)["C"] = C.tolist()
    model = build_model(load_case(case))
    T0 = np.asarray(model.beam.T0[0])  # section frame -> body
    load = 1e-7 * rng.normal(size=6)
    case["load"][0].update(force=(T0 @ load[:3]).tolist(), moment=(T0 @ load[3:]).tolist())
    r = solve_case(case)
    d = np.concatenate([T0.T @ np.asarray(r["tip"]["displacement"]), T0.T @ np.asarray(r["nodes"]["rotation"][-1])])
    expected = linear_tip_compliance(C, C, 1.0) @ load
    np.testing.assert_allclose(d, expected, rtol=0, atol=1e-6 * np.abs(expected).max())
    named = load_case(SMALL)
    diagonal = copy.deepcopy(SMALL)
    seg(diagonal)["C"] = np.diag([seg(SMALL)[k] for k in ("EA", "GA_chord", "GA_normal", "GJ", "EI_flap",
                                                            "EI_edge")]).tolist()
    for key in ("EA", "GA_chord", "GA_normal", "GJ", "EI_flap", "EI_edge"):
        seg(diagonal).pop(key)
    np.testing.assert_array_equal(build_model(load_case(diagonal)).beam.C, build_model(named).beam.C)


AERO = {"segment": [{"start": [0.0, 0.0, 0.0], "end": [0.0, 4.0, 0.0], "elements": 4, "chord": 1.0,
                     "axis": 0.4, "EA": 1e9, "GA_chord": 1e9, "GA_normal": 1e9, "GJ": 1e4, "EI_flap": 2e4,
                     "EI_edge": 5e6}],
        "flight": {"speed": 30.0, "density": 1.0, "alpha": 3.0, "weight": 200.0, "load_factor": 2.5},
        "aero": {"symmetric": False, "wake_length": 50.0, "reference_area": 3.0}}


def test_flight_and_aero_keys_reach_the_problem():
    """`symmetric = false`, `wake_length`, `reference_area`, `load_factor` (trimmed lift = load_factor x
    weight) and `axis` are what the solver gets; the defaults (mirror image, semi-infinite wake, developed
    area of both wings) where they are not given."""
    from morphjax.api import equilibrium_problem

    case = load_case(AERO)
    topology, config, params = equilibrium_problem(case, build_model(case))
    assert config.symmetric is False and config.wake_length == 50.0 and config.trim
    assert float(params.surface.reference_area) == 3.0 and float(params.target_lift) == 2.5 * 200.0
    np.testing.assert_array_equal(build_model(case).sections.axis, 0.4)
    plain = load_case(AERO | {"aero": {}, "flight": AERO["flight"] | {"weight": 0.0}})
    _, config, params = equilibrium_problem(plain, build_model(plain))
    assert config.symmetric is True and config.wake_length is None and not config.trim
    assert float(params.surface.reference_area) == pytest.approx(2 * 4.0 * 1.0, rel=1e-14)


def test_altitude_gives_the_isa_density_and_mach():
    """altitude = 20000 gives the ISA table's density to its 5 digits (0.088035 kg/m^3, ISO 2533) and
    Mach = speed / 295.07 m/s: the former 2% comparison of tip heights could not tell it from the HALE
    density 0.0889 (1% away)."""
    from morphjax.api import flight_condition

    flight = flight_condition(load_case(GOOD | {"flight": {"speed": 25.0, "altitude": 20000.0}}))
    assert float(flight.density) == pytest.approx(0.088035, rel=2e-4)
    assert abs(float(flight.density) - 0.0889) > 20 * 2e-4 * 0.0889
    assert float(flight.mach) == pytest.approx(25.0 / 295.07, rel=1e-4)
    given = flight_condition(load_case(GOOD | {"flight": {"speed": 25.0, "altitude": 20000.0, "mach": 0.3}}))
    assert float(given.mach) == 0.3


def test_gradients_under_vmap():
    """jax.vmap of jax.jacfwd of a case function (implicit differentiation under the solver's vmap lane
    queue): each point's Jacobian equals central finite differences of the unbatched function (float64)."""
    import jax

    from morphjax.sensitivity import case_function

    f = case_function(SMALL | {"load": [{"node": -1, "force": [0.0, 0.0, 0.5]}]},
                      ["segment.0.EI_flap", "load.0.force.2"], ["tip.displacement.2", "tip.displacement.1"])
    points = np.array([[1.0, 0.5], [1.5, 0.8], [2.0, 1.2]])
    batched = np.asarray(jax.vmap(jax.jacfwd(f))(points))
    for x, J in zip(points, batched):
        h = 1e-6
        fd = np.stack([(np.asarray(f(x + h * e)) - np.asarray(f(x - h * e))) / (2 * h) for e in np.eye(2)], 1)
        np.testing.assert_allclose(J, fd, rtol=1e-6, atol=1e-10)


def test_the_case_file_reference_page_is_what_the_schema_generates():
    """docs/case-file.md cannot drift from the schema: it is `case_reference.markdown()`, and every key of
    every table has a description (with its unit where it has one)."""
    page = (Path(__file__).parent.parent / "docs" / "case-file.md").read_text()
    assert page == case_reference.markdown(), "regenerate: python -m morphjax.case_reference > docs/case-file.md"
    schema = Case.model_json_schema()
    tables = [schema, *schema["$defs"].values()]
    undocumented = [name for t in tables for name, p in t["properties"].items()
                    if not p.get("description") and "$ref" not in p and "$ref" not in p.get("items", {})
                    and not any("$ref" in q for q in p.get("anyOf", []))]
    assert not undocumented, undocumented
    for key in ("`speed`", "`EI_flap`", "`skin_stiffness`", "`induced_drag_load`", "`[[fold]]`", "`[solver]`"):
        assert key in page
