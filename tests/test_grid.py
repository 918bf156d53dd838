"""Issue 17: `morphjax sweep CASE --vary PATH=... --outputs ... -o FILE.csv`, one row per grid point."""

import csv

import pytest

from morphjax import cli
from morphjax.api import solve_case
from morphjax.case import to_toml
from morphjax.studies import beams

BEAM = beams.tip_load_case(1.0, elements=4)


def rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def case_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("grid") / "beam.toml"
    path.write_text(to_toml(BEAM))
    return path


def test_a_grid_of_two_inputs_gives_the_single_solves(case_file, tmp_path, capsys):
    """3 x 2 points, the first --vary slowest; each row's output is the point's own solve_case (1e-10); a
    rerun from the checkpoint writes the same file."""
    out, check = tmp_path / "sweep.csv", tmp_path / "sweep.npz"
    args = ["sweep", str(case_file), "--vary", "load.0.force.2=0.5:2:3", "--vary", "segment.0.EI_flap=1,2",
            "--outputs", "tip.displacement.2", "tip.displacement.1", "-o", str(out), "--checkpoint", str(check),
            "--chunk", "4"]
    assert cli.main(args) == 0
    table = rows(out)
    assert [(float(r["load.0.force.2"]), float(r["segment.0.EI_flap"])) for r in table] == [
        (0.5, 1.0), (0.5, 2.0), (1.25, 1.0), (1.25, 2.0), (2.0, 1.0), (2.0, 2.0)]
    assert all(r["converged"] == "true" and r["message"] == "converged" for r in table)
    for k in (1, 4):
        case = BEAM | {"load": [BEAM["load"][0] | {"force": [0.0, 0.0, float(table[k]["load.0.force.2"])]}],
                       "segment": [BEAM["segment"][0] | {"EI_flap": float(table[k]["segment.0.EI_flap"])}]}
        tip = solve_case(case)["tip"]["displacement"]
        assert float(table[k]["tip.displacement.2"]) == pytest.approx(tip[2], rel=1e-10)
        assert float(table[k]["tip.displacement.1"]) == pytest.approx(tip[1], rel=1e-10)
    first = out.read_text()
    assert cli.main(args) == 0 and out.read_text() == first
    assert "6 points, 6 converged" in capsys.readouterr().out


@pytest.mark.parametrize("vary, outputs, message", [
    ("load.0.force.2=0:1:0", "tip.displacement.2", "empty range"),
    ("load.0.force.2=0:1", "tip.displacement.2", "START:STOP:N"),
    ("load.0.force.2=a,1", "tip.displacement.2", "not a number"),
    ("load.0.force.2=nan", "tip.displacement.2", "not a finite number"),
    ("load.7.force.2=0,1", "tip.displacement.2", "load.7"),
    ("flight.speed=10,20", "tip.displacement.2", "flight"),
    ("load.0.force.2=0,1", "tip.nothing", "tip.nothing"),
])
def test_bad_grids_are_refused_before_solving(case_file, tmp_path, capsys, vary, outputs, message):
    out = tmp_path / "sweep.csv"
    assert cli.main(["sweep", str(case_file), "--vary", vary, "--outputs", outputs, "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and not out.exists()
