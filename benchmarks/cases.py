"""The benchmark cases (the HALE wing of `morphjax.studies.hale`, REFERENCES.md E1) and the morphjax programs
the benchmarks time. Every case uses the case file's default solver settings (no [solver] table): the
defaults are what users get (issue 13)."""

import jax
import numpy as np

import harness

from morphjax import equilibrium
from morphjax.case import load_case
from morphjax.model import build_model
from morphjax.problem import equilibrium_problem, solver_options
from morphjax.studies import hale as study

ELEMENTS = 20  # elements = panels on the half span (issue 13's HALE case)
EA_VALUES = (1e6, 1e7, 1e8, 1e9, 1e10, 1e12)  # EA = GA_chord = GA_normal (N), issue 13's table


def hale(alpha=2.0, EA=1e9, elements=ELEMENTS, weight=0.0, **extra):
    """The HALE wing case dict at 25 m/s: alpha (deg; the initial guess when trimmed), EA = GA_chord =
    GA_normal (N), weight (N, trimmed when > 0), extra top-level tables (fold, shear, twist, ...); the
    study's [solver] table dropped."""
    case = study.case(alpha=alpha, elements=elements, weight=weight)
    case.pop("solver")
    case["segment"][0].update(EA=EA, GA_chord=EA, GA_normal=EA)
    return case | extra


# the morphing benchmark (issue 5): 16 elements, trimmed to 200 N, fold 20 deg at 12 m, shear 10 deg on
# 8-11 m and twist -3 deg on 4-7 m
MORPHING = hale(2.0, elements=16, weight=200.0, fold=[{"node": 12, "angle": 20.0}],
                shear=[{"elements": [8, 11], "angle": 10.0}], twist=[{"elements": [4, 7], "angle": -3.0}])
MORPHING_TITLE = ("HALE wing, 16 elements, trimmed to 200 N at 25 m/s; fold 20 deg at 12 m, shear 10 deg on "
                  "8-12 m, twist -3 deg on 4-8 m")
# issue 13's folded trimmed wing: 20 elements, trimmed to 250 N, one fold of -30 deg at node 15 (12 m)
FOLDED = hale(2.0, weight=250.0, fold=[{"node": 15, "angle": -30.0}])
FOLDED_TITLE = "HALE wing, 20 elements, trimmed to 250 N at 25 m/s, one fold of -30 deg at node 15 (12 m)"


def compiled_solve(source):
    """The compiled aeroelastic solve of a case (`equilibrium.solve` of its problem, from the
    undeformed state), as a zero-argument callable, with its compile time (s) and its solution."""
    case = load_case(source)
    topology, config, params = equilibrium_problem(case, build_model(case))
    run, compile_s = harness.aot(equilibrium.solve, topology, config, params, solver_options(case))
    solution = jax.block_until_ready(run(params))
    return (lambda: run(params)), compile_s, solution


def status_row(status):
    """Newton iterations, continuation steps, converged and fallback of a (scalar) `solver.Status`."""
    return {"newton_iterations": int(status.iterations), "continuation_steps": int(status.steps),
            "converged": bool(status.converged), "fallback": bool(np.asarray(status.fallback))}
