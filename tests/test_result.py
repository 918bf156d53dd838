"""One evaluation for `solve_case` and `case_function` (DESIGN.md section 5, `morphjax/result.py`): every number
of the result is a `case_function` output with the same value, the actuation energy only when asked for, and
one compilation per case family."""

import json
import pickle

import jax
import numpy as np
import pytest

from morphjax.api import actuation_energy, solve_case
from morphjax.result import KINDS
from morphjax.sensitivity import case_function
from morphjax.studies import hale

# a trimmed HALE wing of 10 elements with a fold, a shear and a twist
MORPHED = {k: v for k, v in hale.case(2.0, weight=150.0, elements=10).items() if k != "solver"} | {
    "fold": [{"node": 7, "angle": 20.0}], "shear": [{"elements": [4, 6], "angle": 10.0}],
    "twist": [{"elements": [2, 3], "angle": -3.0}], "solver": {"energy_points": 3}}


def leaves(tree, path=""):
    """(dotted path, value) of every number (bool, int, float) of a result dictionary."""
    if isinstance(tree, dict):
        return [leaf for k, v in tree.items() for leaf in leaves(v, f"{path}{k}.")]
    if isinstance(tree, list):
        return [leaf for i, v in enumerate(tree) for leaf in leaves(v, f"{path}{i}.")]
    return [(path[:-1], tree)] if isinstance(tree, (bool, int, float)) else []


@pytest.fixture(scope="module")
def results():
    return solve_case(MORPHED), solve_case(MORPHED, energy=True)


def test_every_number_of_the_result_is_a_case_function_output(results):
    """A walk over every numeric leaf of solve_case's result (status fields, nodes, aero panels, morphing
    moments, reactions, work and energy): `case_function` with that output path gives the same value to
    1e-10 relative (one case_function of all the paths, compiled once)."""
    r = results[1]
    paths, expected = zip(*leaves(r))
    assert {"converged", "iterations", "steps", "residual_norm", "singular", "fallback", "load_level", "trimmed",
            "alpha", "max_alpha", "aero.panels.cl.0", "morphing.fold.0.reaction.5", "morphing.shear.0.work",
            "morphing.twist.0.energy", "morphing.fold.0.angle"} <= set(paths)
    assert len(paths) > 200 and r["converged"] and r["trimmed"]
    f = case_function(MORPHED, ["flight.speed"], paths)
    y = np.asarray(f(f.x0))
    expected = np.asarray(expected, dtype=float)
    scale = np.abs(expected)
    bad = [(p, a, b) for p, a, b, s in zip(paths, y, expected, scale) if not abs(a - b) <= 1e-10 * s + 1e-13]
    assert not bad, bad[:10]


def test_the_result_is_the_dictionary_with_attribute_access(results):
    """`solve_case` returns the DESIGN.md section 5 dictionary itself (JSON writes and reads it back equal, it
    pickles), and attribute access besides: numbers as they are, lists of numbers as NumPy arrays, tables as
    lists of results, text as text; a missing key is an AttributeError naming it."""
    r = results[1]
    assert isinstance(r, dict) and json.loads(json.dumps(r)) == r and pickle.loads(pickle.dumps(r)) == r
    assert r.tip.twist == r["tip"]["twist"] and r.aero.CL == r["aero"]["CL"] and r.converged is True
    position = r.nodes.position
    assert isinstance(position, np.ndarray) and position.shape == (len(r["nodes"]["position"]), 3)
    np.testing.assert_array_equal(position, r["nodes"]["position"])
    np.testing.assert_array_equal(r.aero.panels.cl, r["aero"]["panels"]["cl"])
    fold = r.morphing.fold[0]
    assert fold.moment == r["morphing"]["fold"][0]["moment"] and fold.work == r["morphing"]["fold"][0]["work"]
    np.testing.assert_array_equal(fold.reaction, r["morphing"]["fold"][0]["reaction"])
    assert r.warnings == r["warnings"] and r.title == r["title"]
    assert {"tip", "aero", "morphing"} <= set(dir(r))
    with pytest.raises(AttributeError, match="no key 'lift'"):
        r.lift


def test_energy_only_when_asked(results):
    """Without energy=True the morphing entries have no work and energy (and nothing else differs); with it
    they equal the separately compiled actuation path (`actuation_energy`, the numbers of the result before
    the energy path became optional)."""
    plain, full = results
    for kind in KINDS:
        for p, e in zip(plain["morphing"][kind], full["morphing"][kind]):
            assert "work" not in p and "energy" not in p
            assert {k: v for k, v in e.items() if k not in ("work", "energy")} == p
    assert {k: v for k, v in full.items() if k != "morphing"} == {k: v for k, v in plain.items() if k != "morphing"}
    path = actuation_energy(MORPHED)
    for kind in KINDS:
        for e, ref in zip(full["morphing"][kind], path[kind]):
            assert e["work"] == pytest.approx(ref["work"], rel=1e-8)
            assert e["energy"] == pytest.approx(ref["energy"], rel=1e-8, abs=1e-12)


def test_another_flight_speed_does_not_compile_again(results):
    """solve_case of the same mesh at another speed, another fold angle and under another title reuses the
    compiled evaluation: no XLA compilation at all during the second call, and a different answer."""
    compiles = []

    def listen(event, duration, **kwargs):
        if event == "/jax/core/compile/backend_compile_duration":
            compiles.append(duration)

    other = MORPHED | {"title": "another wing", "flight": MORPHED["flight"] | {"speed": 28.0},
                       "fold": [{"node": 7, "angle": 15.0}]}
    jax.monitoring.register_event_duration_secs_listener(listen)
    try:
        r = solve_case(other)
        assert compiles == []
        jax.jit(lambda v: 3.0 * v + 1.0)(1.0)  # the listener does see a compilation
        assert len(compiles) == 1
    finally:
        jax.monitoring.unregister_event_duration_listener(listen)
    assert r["converged"] and r["alpha"] < results[0]["alpha"]
    assert r["morphing"]["fold"][0]["angle"] == 15.0 and r["title"] == "another wing"
