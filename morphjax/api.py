"""The user-facing entry points: solve a case (file, dict or `Case`) and get the result dictionary
(`morphjax.result.evaluate`, compiled once per case family), and the actuation energy between two cases."""

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from morphjax import equilibrium, solver
from morphjax.case import CaseError, load_case
from morphjax.model import State, build_model
from morphjax.morphing import MechanismAngles, gauss_levels, path_integrals
from morphjax.problem import (PathModel, case_angles, check_flight, equilibrium_problem, flight_condition,
                              morphing_path, pitch, solver_options)
from morphjax.result import KINDS, Result, compiled, mechanism_angles
from morphjax.rotations import exp_so3
from morphjax.validity import model_warnings

__all__ = ["actuation_energy", "case_angles", "energy_path", "equilibrium_problem", "failure_message",
           "flight_condition", "pitch", "solve_case", "solver_options", "start_state"]


def python(tree):
    """Arrays of a (nested) result dictionary as Python bools, ints, floats and lists, for JSON."""
    return jax.tree_util.tree_map(lambda a: np.asarray(a).tolist(), jax.device_get(tree))


def start_state(case, model, start):
    """The solver state to start a solve of `case` from: `start` is an earlier result dictionary of the same
    mesh (nodes.position, nodes.rotation, alpha; fold slaves placed on their masters, turned by this case's
    fold, multipliers zero), a `Solution` or a solver state. None: None (a cold start)."""
    if start is None or isinstance(start, State):
        return start
    if hasattr(start, "state"):
        return start.state
    n = model.topology.n_chain
    try:
        x, rotation = (np.asarray(start["nodes"][k], dtype=float) for k in ("position", "rotation"))
    except (KeyError, TypeError, ValueError):
        raise CaseError("start: not a result (no nodes.position and nodes.rotation)") from None
    if x.shape != (n, 3) or rotation.shape != (n, 3):
        raise CaseError(f"start: a result of {len(x)} nodes, not of this mesh's {n}")
    R = exp_so3(jnp.asarray(rotation))
    x = jnp.asarray(x)
    beam = model.beam
    for k, (m, _) in enumerate(model.topology.hinges):
        slave = R[m] @ exp_so3(beam.fold[k] * beam.fold_axis[k])
        x, R = jnp.concatenate([x, x[m][None]]), jnp.concatenate([R, slave[None]])
    mu = jnp.zeros((len(model.topology.hinges), 6))
    if case.flight is None:
        return State(x, R, mu)
    return State(x, R, mu, jnp.radians(jnp.asarray(start.get("alpha", case.flight.alpha), dtype=float)))


def actuation_energy(source, start=None, points=None):
    """Work and actuator energy (J) of each mechanism on the path from `start` (a case with the same mesh
    and mechanisms at other angles, and possibly another flight point; default: the unmorphed case) to the
    case `source`: angles and flight condition (speed, density, Mach, alpha, polar, trimmed lift) vary
    linearly along the path. Returns {kind: [{"work": J, "energy": J}, ...]}."""
    case = load_case(source)
    model = build_model(case)
    end = case_angles(case)
    begin = MechanismAngles(*(np.zeros_like(a) for a in end)) if start is None else case_angles(load_case(start))
    topology, config, params1 = equilibrium_problem(case, model)
    points = points or case.solver.energy_points
    if case.flight is not None:
        params0 = params1
        if start is not None:
            other = load_case(start)
            _, config0, params0 = equilibrium_problem(other, build_model(other))
            if config0 != config:
                raise CaseError("start: the path's end points need the same aerodynamic settings (trim, symmetry)")
        path = _aeroelastic_path(topology, config, solver_options(case), points, model.beam, model.mechanisms,
                                 params0, params1, begin, end)
        if not all(np.all(np.isfinite(np.asarray(v))) for v in jax.tree_util.tree_leaves(path)):
            raise solver.ConvergenceError("a solve along the morphing path did not converge")
    else:
        def solve_at(beam, _):
            return _converged(equilibrium.solve(topology, config, params1._replace(beam=beam),
                                                solver_options(case))).state

        path = morphing_path(model, solve_at, begin, end, points)
    return {kind: [{"work": float(w), "energy": float(e)} for w, e in zip(*path[kind])] for kind in path}


@partial(jax.jit, static_argnames=("topology", "config", "options", "points"))
def _aeroelastic_path(topology, config, options, points, beam, mechanisms, params0, params1, begin, end):
    """`morphing_path` of an aeroelastic case, compiled once per mesh and settings: the Gauss points solved at
    once (`jax.vmap`), the flight condition and the trimmed lift linear from params0 to params1 along the
    path; NaN where a solve did not converge."""
    def solve_at(b, l):
        flight, lift = jax.tree_util.tree_map(lambda a, c: a + l * (c - a), (params0.flight, params0.target_lift),
                                              (params1.flight, params1.target_lift))
        sol = equilibrium.solve(topology, config, params1._replace(beam=b, flight=flight, target_lift=lift), options)
        return jax.tree_util.tree_map(lambda a: jnp.where(sol.status.converged, a, jnp.nan), sol.state)

    return morphing_path(PathModel(topology, beam, mechanisms), solve_at, begin, end, points, vectorize=True)


def failure_message(result):
    rn = result["residual_norm"]
    msg = (f"solve did not converge: reached load level {result['load_level']:.4g} of 1 after "
           f"{result['steps']} continuation steps and {result['iterations']} Newton iterations; "
           f"last residual norm {'not finite' if rn is None else f'{rn:.3e}'}")
    if "alpha" in result:
        msg += f"; last alpha {result['alpha']:.4g} deg"
    if result.get("trimmed") and rn is None:
        msg += (f"; the trim needs |alpha| beyond max_alpha = {result['max_alpha']:.4g} deg (the attached-flow "
                "range): the wing cannot make the requested lift there")
    if result["singular"]:
        msg += ("; the tangent became singular (its determinant changes sign): no equilibrium on this path "
                "beyond that load level (static divergence, or more trimmed lift than the wing can make)")
    return msg


def energy_path(case, run, x, paths):
    """(work, energy) (J, each (n_mechanisms,), fold, shear, twist in order) of every mechanism from the
    unmorphed wing to `case` at its flight condition (paper eqs. 22, 28, 32): `result.path_moments` at the
    `energy_points` Gauss points of the path, here on the host with the case's own compiled evaluation `run`
    (`result.compiled`, x its numbers at `paths`) rerun cold with every mechanism angle times the point's
    level, which compiles nothing more (the points solved at once, `jax.vmap`, made a second program that
    took longer to compile than the case's; on a CPU they are solved one after another anyway). None if a
    solve along the path did not converge."""
    levels = gauss_levels(case.solver.energy_points)
    angles = mechanism_angles(case)
    angle = np.isin(np.asarray(paths), list(angles))
    moments = []
    for level in levels[0]:
        tree = jax.device_get(run(jnp.where(angle, level * x, x))[0])
        if not tree["converged"]:
            return None
        moments.append([m["moment"] for kind in KINDS for m in tree["morphing"][kind]])
    return path_integrals(levels, np.asarray(moments), np.radians(list(angles.values())))


def _converged(solution):
    if not bool(solution.status.converged):
        raise solver.ConvergenceError(f"a solve along the morphing path did not converge (load level "
                                      f"{float(solution.status.load_level):.4g})")
    return solution


def solve_case(source, raise_on_failure=True, start=None, energy=False):
    """Solve a case and return its result dictionary (DESIGN.md section 5; a `Result`, which also gives attribute
    access: `r.tip.twist`, `r.nodes.position` as a NumPy array): `result.evaluate` compiled once
    per case family (a second case of the same mesh and settings with other numbers does not compile
    again), run once and converted to Python numbers; title and warnings are added on the host.

    raise_on_failure: raise `solver.ConvergenceError` (with `.result`, converged = False) if the solve does
    not reach the full load; otherwise return the partial result (without `morphing`). start: an earlier
    result (or `Solution`) of the same mesh to start Newton from (`start_state`); a warm start that fails,
    or lands on another branch, is redone cold (`fallback` in the result). energy: also give each
    mechanism's `work` and `energy` (J, from the unmorphed wing: `energy_path`, the same compiled evaluation
    at `energy_points` Gauss points of the path); without it the morphing entries have no `work` and `energy`
    keys (the CLI always asks). If a solve along that path fails, they are None and a warning says so.
    """
    case = load_case(source)
    mach = None
    if case.flight is not None:
        flight = flight_condition(case)
        check_flight(flight)
        mach = float(flight.mach)
    run, x, paths = compiled(case)
    tree, strains = jax.device_get(run(x, None if start is None else start_state(case, build_model(case), start)))
    tree = python(tree)
    panel_cl = tree["aero"]["panels"]["cl"] if "aero" in tree else None
    result = Result({"title": case.title, **{k: tree.pop(k) for k in ("converged", "load_level", "iterations",
                                                                       "steps", "residual_norm", "singular",
                                                                       "fallback")},
                     **{k: tree.pop(k) for k in ("nodes", "tip", "root")},
                     "warnings": model_warnings(strains, panel_cl, mach), **tree})
    if not np.isfinite(result["residual_norm"]):
        result["residual_norm"] = None
    if not result["converged"]:
        result.pop("morphing", None)
    elif energy and "morphing" in result:
        entries = [e for kind in KINDS for e in result["morphing"][kind]]
        path = energy_path(case, run, x, paths)
        if path is None:
            result["warnings"].append("morphing: no work or energy (a solve along the morphing path did not "
                                      "converge)")
        for k, e in enumerate(entries):
            e["work"], e["energy"] = (None, None) if path is None else (float(path[0][k]), float(path[1][k]))
    if raise_on_failure and not result["converged"]:
        raise solver.ConvergenceError(failure_message(result), result)
    return result
