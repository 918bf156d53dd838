"""The user-facing entry points: solve a case (file, dict or `Case`) and get the result dictionary."""

import warnings
from dataclasses import replace
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from morphjax import aero, solver
from morphjax.atmosphere import isa
from morphjax.case import CaseError, load_case
from morphjax.equilibrium import AeroConfig, AeroelasticParams, AeroelasticState, solve_aeroelastic, solve_structure
from morphjax.model import State, build_model
from morphjax.morphing import (MechanismAngles, actuation_moments, beam_with, fold_moments, gauss_levels,
                               path_integrals)
from morphjax.rotations import exp_so3, log_so3
from morphjax.structure.assembly import element_stiffness
from morphjax.validity import mach_warning, result_warnings


def solver_options(case):
    s = case.solver
    return solver.Options(steps=s.steps, tolerance=s.tolerance, max_iterations=s.max_iterations)


def pitch(chord):
    """Nose-up pitch (rad) of a chord vector: atan2(-c_z, c_x) (DESIGN.md section 5)."""
    return jnp.arctan2(-chord[..., 2], chord[..., 0])


def flight_condition(case):
    """`aero.Flight` of a case: density and Mach from ISA when `altitude` is given (mach defaults to
    speed / speed of sound there, else to 0); angles to radians. Traceable (see `check_flight`)."""
    f = case.flight
    if f.altitude is not None:
        atm = isa(f.altitude)
        density, mach = atm.density, f.mach if f.mach is not None else f.speed / atm.speed_of_sound
    else:
        density, mach = f.density, f.mach if f.mach is not None else 0.0
    return aero.Flight(jnp.radians(f.alpha), jnp.asarray(f.speed, dtype=float), jnp.asarray(density, dtype=float),
                       jnp.asarray(mach, dtype=float), jnp.asarray(case.aero.viscous, dtype=float))


def check_flight(flight):
    """Host-side check of a case's `aero.Flight`: refuse Mach >= 1 (with altitude it is speed / ISA speed
    of sound), warn above 0.7."""
    mach = float(flight.mach)
    if mach >= 1.0:
        raise CaseError(f"flight: Mach {mach:.3f} (speed / ISA speed of sound) is not subsonic")
    if mach_warning(mach):
        warnings.warn(mach_warning(mach), stacklevel=3)


def aero_surface(case, model):
    """`aero.Surface` of a case; reference area from [aero] or the developed area of the unloaded panels."""
    elements = jnp.asarray(model.topology.element_nodes)
    area = case.aero.reference_area
    if area is None:
        area = aero.developed_area(model.beam.x0, elements, model.sections.chord0, model.sections.axis,
                                   symmetric=case.aero.symmetric)
    return aero.Surface(elements, model.sections.chord0, model.sections.axis, jnp.asarray(area, dtype=float))


def aero_config(case):
    """The static `AeroConfig` of a case with [flight] (trimmed when it has a weight)."""
    return AeroConfig(case.aero.symmetric, case.aero.wake_length, case.flight.weight > 0.0, staged=staged(case),
                      induced_drag_load=case.aero.induced_drag_load)


def problem_topology(case, model):
    """The mesh topology to solve: a rigid case clamps every node, so that only alpha (when trimmed) is
    solved for."""
    if case.rigid:
        return replace(model.topology, clamped=tuple(range(model.topology.n_nodes)))
    return model.topology


def aeroelastic_params(case, model):
    """`AeroelasticParams` of a case with [flight] (traceable: the case's numbers may be tracers)."""
    return AeroelasticParams(model.beam, element_stiffness(model.beam), model.loads, aero_surface(case, model),
                             flight_condition(case), jnp.asarray(case.flight.load_factor * case.flight.weight),
                             jnp.radians(case.solver.max_alpha))


def aeroelastic_problem(case, model):
    """(topology, AeroConfig, AeroelasticParams) of a case with [flight], its flight condition checked."""
    params = aeroelastic_params(case, model)
    check_flight(params.flight)
    return problem_topology(case, model), aero_config(case), params


def morphing(case):
    """Whether a case has morphing mechanisms."""
    return bool(case.fold or case.shear or case.twist)


def staged(case):
    """Whether the continuation morphs the unloaded wing first and loads it after ([solver] morphing)."""
    return morphing(case) and case.solver.morphing == "first"


def python(tree):
    """Arrays of a (nested) result dictionary as Python floats and lists, for JSON."""
    return jax.tree_util.tree_map(lambda a: np.asarray(a).tolist(), tree)


def status_result(status):
    """The solver-status part of the result dictionary."""
    rn = float(status.residual_norm)
    return {"converged": bool(status.converged), "load_level": float(status.load_level),
            "iterations": int(status.iterations), "steps": int(status.steps),
            "residual_norm": rn if np.isfinite(rn) else None, "singular": bool(status.singular),
            "fallback": bool(status.fallback)}


def structure_result(model, state, reaction):
    """The structural part of the result dictionary (DESIGN.md section 5), as arrays (traceable)."""
    n = model.topology.n_chain  # the chain's nodes, root to tip (fold slaves left out)
    x, R, x0 = state.x[:n], state.R[:n], model.beam.x0[:n]
    tip_chord0 = model.sections.chord0[-1, 1]
    twist = pitch(R[-1] @ tip_chord0) - pitch(tip_chord0)
    return {
        "nodes": {"position": x, "displacement": x - x0, "rotation": log_so3(R)},
        "tip": {"position": x[-1], "displacement": x[-1] - x0[-1],
                "twist": jnp.degrees((twist + jnp.pi) % (2 * jnp.pi) - jnp.pi)},
        "root": {"force": reaction[:3], "moment": reaction[3:], "bending_moment": -reaction[3]},
    }


def aero_result(result):
    """The `aero` part of the result dictionary, as arrays (traceable)."""
    scalars = ("CL", "CDi", "CDv", "CD", "lift", "drag", "induced_drag", "viscous_drag", "side_force", "area",
               "dynamic_pressure")
    out = {k: getattr(result, k) for k in scalars}
    out["panels"] = {"gamma": result.gamma, "cl": result.panel_cl, "lift": result.panel_lift,
                     "center": result.panel_center, "induced_drag": result.panel_induced_drag,
                     "viscous_drag": result.panel_viscous_drag}
    return out


def mechanism_moments(model, beam, state, angles):
    """(fold, shear, twist) actuation moments (N m) and the fold hinge reactions at a state (traceable)."""
    shear, twist = actuation_moments(model.topology, beam, state, model.mechanisms, angles)
    fold, reaction = fold_moments(model.topology, beam, state)
    return (fold, shear, twist), reaction


def case_angles(case):
    """`MechanismAngles` (rad) of a case."""
    return MechanismAngles(*(jnp.radians(jnp.asarray([m.angle for m in ms], dtype=float))
                             for ms in (case.fold, case.shear, case.twist)))


def morphing_path(model, solve_at, start, end, points, vectorize=False):
    """Work and actuator energy (J) of every mechanism from the angles `start` to `end`, all changing
    linearly and together (paper eqs. 22, 28, 32); `solve_at(beam, l) -> state` gives the equilibrium at
    path parameter l (the flight condition may change along the path). {kind: (work, energy)}.
    vectorize: solve the Gauss points at once with `jax.vmap` (traceable) instead of one after another."""
    levels = gauss_levels(points)

    def moments_at(l):
        angles = MechanismAngles(*(a + l * (b - a) for a, b in zip(start, end)))
        beam = beam_with(model.beam, model.mechanisms, angles)
        return mechanism_moments(model, beam, solve_at(beam, l), angles)[0]

    if vectorize:
        samples = jax.vmap(moments_at)(jnp.asarray(levels[0]))
    else:
        samples = [jnp.stack(kind) for kind in zip(*map(moments_at, levels[0]))]
    return {kind: path_integrals(levels, samples[i], jnp.subtract(end[i], start[i]))
            for i, kind in enumerate(("fold", "shear", "twist"))}


def _solver_of(case, model):
    """`solve(beam, params=None, start=None) -> solution` for a case (structural or aeroelastic), and its
    problem; start: a solver state of the same mesh (`start_state`) to start Newton from."""
    options = solver_options(case)
    if case.flight is None:
        return (lambda beam, params=None, start=None: solve_structure(model.topology, beam, model.loads, options,
                                                                      staged(case), start)), None
    topology, config, params0 = aeroelastic_problem(case, model)

    def solve(beam, params=None, start=None):
        return solve_aeroelastic(topology, config, (params0 if params is None else params)._replace(beam=beam),
                                 options, start)

    return solve, (topology, config, params0)


def start_state(case, model, start):
    """The solver state to start a solve of `case` from: `start` is an earlier result dictionary of the same
    mesh (nodes.position, nodes.rotation, alpha; fold slaves placed on their masters, turned by this case's
    fold, multipliers zero), a `Solution` or a solver state. None: None (a cold start)."""
    if start is None or isinstance(start, (State, AeroelasticState)):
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
    return AeroelasticState(x, R, mu, jnp.radians(jnp.asarray(start.get("alpha", case.flight.alpha), dtype=float)))


def actuation_energy(source, start=None, points=None):
    """Work and actuator energy (J) of each mechanism on the path from `start` (a case with the same mesh
    and mechanisms at other angles, and possibly another flight point; default: the unmorphed case) to the
    case `source`: angles and flight condition (speed, density, Mach, alpha, polar, trimmed lift) vary
    linearly along the path. Returns {kind: [{"work": J, "energy": J}, ...]}."""
    case = load_case(source)
    model = build_model(case)
    end = case_angles(case)
    begin = MechanismAngles(*(np.zeros_like(a) for a in end)) if start is None else case_angles(load_case(start))
    solve, problem = _solver_of(case, model)
    points = points or case.solver.energy_points
    if case.flight is not None:
        topology, config, params1 = problem
        params0 = params1
        if start is not None:
            other = load_case(start)
            _, config0, params0 = aeroelastic_problem(other, build_model(other))
            if config0 != config:
                raise CaseError("start: the path's end points need the same aerodynamic settings (trim, symmetry)")
        path = _aeroelastic_path(topology, config, solver_options(case), points, model.beam, model.mechanisms,
                                 params0, params1, begin, end)
        if not all(np.all(np.isfinite(np.asarray(v))) for v in jax.tree_util.tree_leaves(path)):
            raise solver.ConvergenceError("a solve along the morphing path did not converge")
    else:
        path = morphing_path(model, lambda beam, l: _converged(solve(beam)).state, begin, end, points)
    return {kind: [{"work": float(w), "energy": float(e)} for w, e in zip(*path[kind])] for kind in path}


class _PathModel(NamedTuple):
    """What `morphing_path` needs of a `Model`, as traced arrays."""

    topology: object
    beam: object
    mechanisms: object


@partial(jax.jit, static_argnames=("topology", "config", "options", "points"))
def _aeroelastic_path(topology, config, options, points, beam, mechanisms, params0, params1, begin, end):
    """`morphing_path` of an aeroelastic case, compiled once per mesh and settings: the Gauss points solved at
    once (`jax.vmap`), the flight condition and the trimmed lift linear from params0 to params1 along the
    path; NaN where a solve did not converge."""
    def solve_at(b, l):
        flight, lift = jax.tree_util.tree_map(lambda a, c: a + l * (c - a), (params0.flight, params0.target_lift),
                                              (params1.flight, params1.target_lift))
        sol = solve_aeroelastic(topology, config, params1._replace(beam=b, flight=flight, target_lift=lift), options)
        return jax.tree_util.tree_map(lambda a: jnp.where(sol.status.converged, a, jnp.nan), sol.state)

    return morphing_path(_PathModel(topology, beam, mechanisms), solve_at, begin, end, points, vectorize=True)


def morphing_result(case, model, state, notes):
    """The `morphing` part of the result: moment of every mechanism at the prescribed angle (N m), its work
    and actuator energy from the unmorphed state at the case's flight condition (J); for folds also the
    hinge reaction on the outboard part (force N, moment N m). If a solve along the path fails, work and
    energy are None and the reason is appended to `notes` (the result's warnings)."""
    moments, reaction = python(mechanism_moments(model, model.beam, state, case_angles(case)))
    try:
        path = actuation_energy(case)
    except solver.ConvergenceError as exc:
        notes.append(f"morphing: no work or energy ({exc})")
        path = {kind: [{"work": None, "energy": None}] * len(ms) for kind, ms in
                (("fold", case.fold), ("shear", case.shear), ("twist", case.twist))}
    out = {}
    for i, (kind, entries) in enumerate((("fold", case.fold), ("shear", case.shear), ("twist", case.twist))):
        out[kind] = [{"angle": m.angle, "moment": moments[i][k], **path[kind][k]} for k, m in enumerate(entries)]
    for entry, r in zip(out["fold"], reaction):
        entry["reaction"] = r
    return out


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


def _converged(solution):
    if not bool(solution.status.converged):
        raise solver.ConvergenceError(f"a solve along the morphing path did not converge (load level "
                                      f"{float(solution.status.load_level):.4g})")
    return solution


def solve_case(source, raise_on_failure=True, start=None):
    """Solve a case and return its result dictionary (DESIGN.md section 5).

    raise_on_failure: raise `solver.ConvergenceError` (with `.result`, converged = False) if the solve does
    not reach the full load; otherwise return the partial result. start: an earlier result (or `Solution`)
    of the same mesh to start Newton from (`start_state`); a warm start that fails, or lands on another
    branch, is redone cold (`fallback` in the result).
    """
    case = load_case(source)
    model = build_model(case)
    solve, problem = _solver_of(case, model)
    sol = solve(model.beam, start=start_state(case, model, start))
    result = {"title": case.title, **status_result(sol.status),
              **python(structure_result(model, sol.state, sol.reaction)), "warnings": result_warnings(case, model, sol)}
    if problem is not None:
        result |= {"alpha": float(np.degrees(sol.state.alpha)), "trimmed": problem[1].trim,
                   "max_alpha": case.solver.max_alpha, "aero": python(aero_result(sol.aero))}
    if morphing(case) and result["converged"]:
        result["morphing"] = morphing_result(case, model, sol.state, result["warnings"])
    if raise_on_failure and not result["converged"]:
        raise solver.ConvergenceError(failure_message(result), result)
    return result
