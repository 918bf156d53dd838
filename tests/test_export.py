"""Issue 16: a solved case in ParaView (VTK through meshio), in CSV tables and in a picture of the wing."""

import csv

import meshio
import numpy as np
import pytest

from morphjax import cli, export, plot
from morphjax.api import solve_case
from morphjax.case import to_toml
from morphjax.studies import beams, hale

FOLDED = hale.case(2.0, elements=10, weight=200.0) | {"fold": [{"node": 7, "angle": 20.0}],
                                                     "shear": [{"elements": [4, 5], "angle": 10.0}]}


@pytest.fixture(scope="module")
def folded():
    return FOLDED, solve_case(FOLDED)


def test_the_wing_agrees_with_the_result(folded):
    """The rebuilt wing is the solved one: its tip twist is the result's, the root section carries the root
    bending moment (the flap moment about e2 = -x, 1e-4: the root element's frame turns with it), the tip
    section no bending moment (its shear is the tip node's share of the lift), the hinge sits on its node,
    and the panels' centres are the lattice's."""
    case, r = folded
    w = export.wing(case, r)
    assert w.twist[-1] == pytest.approx(r["tip"]["twist"], rel=1e-10, abs=1e-12)
    assert -w.loads[0, 4] == pytest.approx(r["root"]["bending_moment"], rel=1e-4)
    assert abs(w.loads[-1, 4]) <= 1e-6 * abs(w.loads[0, 4]) and w.loads[-1, 2] > 0.0
    np.testing.assert_allclose(w.hinges[0], r["nodes"]["position"][7], atol=1e-12)
    quarter = 0.75 * w.panels[:, :2] + 0.25 * w.panels[:, [3, 2]]  # leading -> trailing edge at f = 1/4
    np.testing.assert_allclose(quarter.mean(axis=1), r["aero"]["panels"]["center"], atol=1e-9)
    np.testing.assert_allclose(w.panels0[:, 0, 1], np.linspace(0, hale.HALF_SPAN, 11)[:-1], atol=1e-12)


def test_vtk_reads_back_with_its_loads(folded, tmp_path):
    case, r = folded
    path = export.write_vtk(tmp_path / "wing.vtu", case, r)
    mesh = meshio.read(path)
    n, n_el = len(r["nodes"]["position"]), len(r["aero"]["panels"]["cl"])
    assert mesh.points.shape == (n + 4 * n_el, 3)
    assert [(c.type, len(c.data)) for c in mesh.cells] == [("line", n - 1), ("quad", n_el)]
    np.testing.assert_allclose(mesh.cell_data["cl"][1], r["aero"]["panels"]["cl"], rtol=1e-12)
    np.testing.assert_allclose(mesh.cell_data["lift"][1], r["aero"]["panels"]["lift"], rtol=1e-12)
    assert set(mesh.cell_data) >= {"section_loads", "gamma", "induced_drag", "viscous_drag"}
    np.testing.assert_allclose(mesh.point_data["displacement"][:n], r["nodes"]["displacement"], atol=1e-12)


def test_csv_tables_have_a_row_per_node_and_per_panel(folded, tmp_path):
    """One row per node and per panel under a header, the result's numbers in them; drag = induced + viscous."""
    case, r = folded
    with open(export.nodes_csv(tmp_path / "nodes.csv", case, r)) as f:
        rows = list(csv.reader(f))
    assert tuple(rows[0]) == export.NODE_COLUMNS and len(rows) == 1 + len(r["nodes"]["position"])
    np.testing.assert_allclose(np.array(rows[-1][1:4], float), r["tip"]["position"], rtol=1e-15)
    with open(export.panels_csv(tmp_path / "panels.csv", case, r)) as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == len(r["aero"]["panels"]["cl"])
    p = r["aero"]["panels"]
    np.testing.assert_allclose([float(row["lift"]) for row in rows], p["lift"], rtol=1e-15)
    np.testing.assert_allclose([float(row["drag"]) for row in rows],
                               np.add(p["induced_drag"], p["viscous_drag"]), rtol=1e-15)


def test_the_wing_picture_and_a_structural_case(folded, tmp_path):
    case, r = folded
    png = plot.wing(tmp_path / "wing.png", case, r)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
    beam = beams.tip_load_case(2.0, elements=4)
    result = solve_case(beam)
    mesh = meshio.read(export.write_vtk(tmp_path / "beam.vtu", beam, result))
    assert [(c.type, len(c.data)) for c in mesh.cells] == [("line", 4)]
    assert plot.wing(tmp_path / "beam.png", beam, result).stat().st_size > 10_000
    with pytest.raises(ValueError, match="no panels"):
        export.panels_csv(tmp_path / "panels.csv", beam, result)


def test_solve_writes_the_files_asked_for(tmp_path, capsys):
    """`morphjax solve CASE --plot --vtk --csv` writes them; --panels-csv on a structural case and an output in
    a missing folder are refused with exit 2 before anything is solved."""
    path = tmp_path / "beam.toml"
    path.write_text(to_toml(beams.tip_load_case(2.0, elements=4)))
    files = {"--plot": tmp_path / "w.png", "--vtk": tmp_path / "w.vtu", "--csv": tmp_path / "n.csv"}
    assert cli.main(["solve", str(path), *[a for kv in files.items() for a in map(str, kv)]]) == 0
    assert all(f.stat().st_size > 0 for f in files.values())
    assert len(meshio.read(files["--vtk"]).points) == 5 and len(files["--csv"].read_text().splitlines()) == 6
    capsys.readouterr()
    assert cli.main(["solve", str(path), "--panels-csv", str(tmp_path / "p.csv")]) == 2
    assert cli.main(["solve", str(path), "--vtk", str(tmp_path / "missing" / "w.vtu")]) == 2
    err = capsys.readouterr()
    assert "--panels-csv" in err.err and "--vtk" in err.err and "tip position" not in err.out
