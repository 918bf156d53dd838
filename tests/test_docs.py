"""Issue 16: docs/results.md names every key of a real result (it cannot silently fall behind result.py), and
the docs' relative links point at files that exist."""

import re
from pathlib import Path

import morphjax
from morphjax.studies import hale

DOCS = Path(__file__).parent.parent / "docs"


def _documented_paths(tree, prefix=""):
    """Every dotted key of a result: nested dicts joined by dots, lists of entries (the morphing
    mechanisms) as `morphing.fold[i].angle`; lists of numbers are leaves."""
    for key, value in tree.items():
        path = f"{prefix}{key}"
        if isinstance(value, dict):
            yield from _documented_paths(value, path + ".")
        elif isinstance(value, list) and value and isinstance(value[0], dict):
            yield from _documented_paths(value[0], path + "[i].")
        else:
            yield path


def test_results_page_names_every_key():
    """A trimmed wing with a fold, a shear and a twist, solved with its morphing energy: every key of its
    result, down to the morphing entries' keys, appears on docs/results.md as `key`."""
    case = hale.case(2.0, speed=12.0, elements=4, weight=60.0) | {
        "fold": [{"node": 3, "angle": 10.0}], "shear": [{"elements": [3, 3], "angle": 5.0}],
        "twist": [{"elements": [3, 3], "angle": -2.0}]}
    result = morphjax.solve_case(case, energy=True)
    assert result["converged"] and result["trimmed"]
    paths = list(_documented_paths(result))
    assert {"aero.panels.cl", "morphing.fold[i].reaction", "morphing.twist[i].energy", "tip.twist"} <= set(paths)
    named = set(re.findall(r"`([A-Za-z_][\w.\[\]]*)`", (DOCS / "results.md").read_text()))
    missing = [p for p in paths if p not in named]
    assert not missing, f"docs/results.md does not name {missing}"


def test_docs_links_resolve():
    """Every relative Markdown link of docs/*.md and of the README's docs section names an existing file."""
    for page in [*DOCS.glob("*.md"), DOCS.parent / "README.md"]:
        for target in re.findall(r"\]\(([^)#\s]+)\)", page.read_text()):
            if "://" in target:
                continue
            assert (page.parent / target).exists(), f"{page.name}: broken link {target}"
