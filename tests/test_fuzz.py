"""Fuzzed case files (hypothesis): whatever a case file holds, `morphjax` ends with exit code 0, 1 or 2 and
no traceback; an invalid case gets one line naming the key, before any solve; exit 0 means a converged
result of finite numbers.

The mutations: deleted keys, values replaced by every TOML type, numbers of every magnitude and sign (NaN
and infinities included), huge element counts and indices, unknown keys, and raw bytes. They run in-process
through `morphjax.cli.main` (the CLI's own error handling): `morphjax check` for the 320 schema mutations of a
case using every key (nothing is solved), `morphjax solve` for 25 numeric mutations of a 4-element
cantilever (one compiled program, so each solve takes milliseconds). A few real runs of the installed
script are in tests/test_cli.py.
"""

import contextlib
import io
import json
import math
import re
import tempfile
from pathlib import Path

from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from morphjax.case import CaseError, load_case, to_toml
from morphjax.cli import check_case, main
from morphjax.studies import beams

SPD = [[4.0 if i == j else 0.5 if abs(i - j) == 1 else 0.0 for j in range(6)] for i in range(6)]
STIFFNESS = {"EA": 1e7, "GA_chord": 1e7, "GA_normal": 1e7, "GJ": 1e4, "EI_flap": 2e4, "EI_edge": 5e5}
RICH = {  # every key of the case file (DESIGN.md section 4), valid
    "title": "fuzz base",
    "rigid": False,
    "segment": [
        {"start": [0.0, 0.0, 0.0], "end": [0.0, 2.0, 0.0], "elements": 2, "chord": [1.0, 0.8], "axis": 0.4,
         "twist": [1.0, 0.0], "up": [0.0, 0.0, 1.0], **STIFFNESS},
        {"end": [0.2, 3.0, 0.1], "elements": 2, "chord": 0.8, "C": SPD},
        {"points": [[0.2, 3.0, 0.1], [0.3, 3.5, 0.2], [0.4, 4.0, 0.3]], "elements": 2, "chord": 0.6, **STIFFNESS},
    ],
    "load": [{"node": -1, "force": [0.0, 0.0, 10.0], "moment": [0.0, 1.0, 0.0], "follower": False}],
    "flight": {"speed": 20.0, "density": 1.0, "mach": 0.1, "alpha": 2.0, "weight": 0.0, "load_factor": 1.0},
    "aero": {"symmetric": True, "viscous": [0.01, 0.02], "wake_length": 100.0, "reference_area": 5.0},
    "fold": [{"node": 2, "angle": 10.0}],
    "shear": [{"segment": 1, "angle": 5.0, "skin_stiffness": 1.0}],
    "twist": [{"elements": [4, 5], "angle": -3.0, "warping_stiffness": 1.0}],
    "solver": {"steps": 2, "tolerance": 1e-10, "max_iterations": 25, "max_alpha": 20.0, "energy_points": 2,
               "morphing": "first"},
}
TINY = beams.cantilever(4, EI=1.0, GJ=1.0, stiff=1e4, force=[0.0, 0.0, 2.0], moment=[0.0, 0.0, 0.0])
KEYS = re.compile(r"\b(title|rigid|segment|load|flight|aero|fold|shear|twist|solver)\b")


def paths(tree, prefix=()):
    """Every key path (tuple of keys and indices) of a nested case dictionary."""
    items = tree.items() if isinstance(tree, dict) else enumerate(tree) if isinstance(tree, list) else ()
    out = []
    for k, v in items:
        out.append(prefix + (k,))
        out += paths(v, prefix + (k,))
    return out


RICH_PATHS, TINY_NUMBERS = paths(RICH), [p for p in paths(TINY) if isinstance(p[-1], int) or p[-1] in STIFFNESS]

numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),  # every magnitude and sign, subnormals, nan, inf
    st.integers(-2**63, 2**63 - 1),
    st.sampled_from([0, -1, 1, 10**9, 2**63 - 1, 1e-300, -1e300, 5e-324, math.nan, math.inf]),
)
values = st.one_of(
    numbers, st.booleans(), st.text(max_size=6),
    st.lists(numbers, max_size=7), st.lists(st.lists(numbers, max_size=7), max_size=7),
    st.dictionaries(st.text(max_size=4), numbers, max_size=2),
)
mutation = st.tuples(st.sampled_from(["delete", "replace", "number", "nan", "huge", "unknown key"]),
                     st.sampled_from(RICH_PATHS), values, st.text(min_size=1, max_size=8))


def mutate(case, kind, path, value, name):
    """Apply one mutation at `path` (skipped where an earlier one removed the path)."""
    *parents, last = path
    node = case
    for p in parents:
        try:
            node = node[p]
        except (KeyError, IndexError, TypeError):
            return
    if not isinstance(node, (dict, list)) or (isinstance(node, list) and not -len(node) <= last < len(node)) or (
            isinstance(node, dict) and last not in node):
        return
    if kind == "delete":
        del node[last]
    elif kind == "unknown key":
        target = node[last] if isinstance(node[last], dict) else node if isinstance(node, dict) else None
        if target is not None:
            target[name] = value
    else:
        node[last] = {"replace": value, "number": value if isinstance(value, (int, float)) else 1e308,
                      "nan": math.nan, "huge": 10**12}[kind]


def run(argv):
    """`morphjax ARGV` in this process: (exit code, stdout, stderr); only SystemExit is caught, so any other
    exception (a traceback) fails the test."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(argv)
        except SystemExit as exc:
            code = exc.code
    return code, out.getvalue(), err.getvalue()


def clean_refusal(code, err, where="case.toml"):
    """Exit 2 with a single line that starts with morphjax: and names a key of the case (an unknown key by its
    name; the file `where` when it cannot be read as TOML)."""
    assert code == 2 and "Traceback" not in err, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("morphjax: "), err
    assert KEYS.search(lines[0]) or f"{where}: " in lines[0] or ": unknown key" in lines[0], lines[0]


def finite(tree):
    if isinstance(tree, dict):
        return all(finite(v) for v in tree.values())
    if isinstance(tree, list):
        return all(finite(v) for v in tree)
    return not isinstance(tree, float) or math.isfinite(tree)


FUZZ = settings(max_examples=320, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


@FUZZ
@given(st.lists(mutation, min_size=1, max_size=3))
@example([("replace", ("title",), "still valid", "x")])
def test_mutated_case_files_end_cleanly(mutations):
    """`morphjax check` on a mutated case file: exit 0 (and then `load_case` reads the same case) or exit 2
    with one line naming the key; never a traceback, never exit 1 (nothing is solved)."""
    case = json.loads(json.dumps(RICH))
    for m in mutations:
        mutate(case, *m)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "case.toml"
        path.write_text(to_toml(case), encoding="utf-8")
        code, out, err = run(["check", str(path)])
        if code == 0:
            assert "valid case" in out and err == ""
            load_case(path)
        else:
            clean_refusal(code, err)
            try:
                check_case(case)
                raise AssertionError(f"the dict route accepts what the file route refused: {err}")
            except CaseError:
                pass


SOLVED = []


@settings(max_examples=25, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.sampled_from(TINY_NUMBERS), numbers), min_size=1, max_size=2))
@example([])  # the unmutated cantilever: converges
@example([(("load", 0, "force", 2), 5.0)])
@example([(("segment", 0, "EI_flap"), 3.0)])
def test_mutated_numbers_solve_cleanly(edits):
    """`morphjax solve` of a small cantilever with numbers of every magnitude and sign (stiffnesses, load
    and coordinate components): exit 0 with a converged result of finite numbers, exit 1 with a written
    partial result that says converged = false, or a clean exit 2; never a traceback."""
    case = json.loads(json.dumps(TINY))
    for path, value in edits:
        mutate(case, "number", path, value, "")
    with tempfile.TemporaryDirectory() as tmp:
        path, result = Path(tmp) / "case.toml", Path(tmp) / "result.json"
        path.write_text(to_toml(case), encoding="utf-8")
        code, out, err = run(["solve", str(path), "-o", str(result)])
        assert code in (0, 1, 2) and "Traceback" not in err, (code, err)
        if code == 2:
            clean_refusal(code, err)
            assert not result.exists()
            return
        r = json.loads(result.read_text())
        assert r["converged"] is (code == 0)
        if code == 0:
            assert finite(r) and r["load_level"] == 1.0 and r["residual_norm"] is not None, r
            SOLVED.append(edits)


def test_some_mutated_numbers_were_solved():
    """The exit-0 property above was exercised on mutated cases, not only on the unmutated one (runs after it)."""
    assert len([e for e in SOLVED if e]) >= 2, SOLVED


@settings(max_examples=30, deadline=None, derandomize=True, database=None)
@given(st.binary(max_size=200), st.integers(0, 400))
def test_garbage_and_truncated_files_are_refused(junk, cut):
    """Random bytes, and a valid case file cut short or with bytes spliced in: exit 0 or a clean exit 2."""
    text = to_toml(RICH).encode()
    with tempfile.TemporaryDirectory() as tmp:
        for data in (junk, text[:cut], text[:cut] + junk + text[cut:]):
            path = Path(tmp) / "case.toml"
            path.write_bytes(data)
            code, out, err = run(["check", str(path)])
            if code != 0:
                clean_refusal(code, err)
