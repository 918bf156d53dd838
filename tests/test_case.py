"""Case files: every invalid input is refused before solving, with a message naming the key."""

import copy
import json
import math
import subprocess
import sys

import pytest

from morphjax.case import CaseError, load_case, to_toml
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
                  and seg(c).update(C=[[1.0 if i == j else 0.0 for j in range(6)] for i in range(5)] + [[0.0] * 5 + [-1.0]]),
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
