"""Case -> problem: the static settings of a case (topology, `Config`, solver options) and its numbers
(the real numbers of the case file, traced), and the morphing-path quadrature on a problem (DESIGN.md
sections 4-5). Nothing here solves on the host: every function traces."""

import warnings
from dataclasses import replace
from typing import NamedTuple

import jax
import jax.numpy as jnp
from pydantic import BaseModel

from morphjax import aero, solver
from morphjax.atmosphere import isa
from morphjax.case import CaseError
from morphjax.equilibrium import Config, Params, structural_params
from morphjax.morphing import (MechanismAngles, actuation_moments, beam_with, fold_moments, gauss_levels,
                               path_integrals)
from morphjax.structure.assembly import element_stiffness
from morphjax.validity import mach_warning

__all__ = [
    "PathModel", "aero_surface", "case_angles", "case_numbers", "case_value", "check_flight", "equilibrium_problem",
    "flight_condition", "mechanism_moments", "morphing", "morphing_path", "pitch", "problem_config", "problem_params",
    "problem_topology", "solver_options", "staged", "with_values",
]

# numbers that set the mesh or the solver (static), not real inputs
_STATIC = {"elements", "node", "segment", "steps", "max_iterations", "energy_points", "wake_length"}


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


def problem_config(case):
    """The static `Config` of a case (with [flight]: its aerodynamic settings, trimmed when it has a weight)."""
    if case.flight is None:
        return Config(staged=staged(case))
    return Config(case.aero.symmetric, case.aero.wake_length, case.flight.weight > 0.0, staged=staged(case),
                  induced_drag_load=case.aero.induced_drag_load)


def problem_topology(case, model):
    """The mesh topology to solve: a rigid case clamps every node, so that only alpha (when trimmed) is
    solved for."""
    if case.rigid:
        return replace(model.topology, clamped=tuple(range(model.topology.n_nodes)))
    return model.topology


def problem_params(case, model):
    """`Params` of a case (traceable: the case's numbers may be tracers); with [flight] its lifting surface
    and flight condition."""
    if case.flight is None:
        return structural_params(model.beam, model.loads)
    return Params(model.beam, element_stiffness(model.beam), model.loads, aero_surface(case, model),
                  flight_condition(case), jnp.asarray(case.flight.load_factor * case.flight.weight),
                  jnp.radians(case.solver.max_alpha))


def equilibrium_problem(case, model):
    """(topology, Config, Params) of a case, its flight condition checked (`check_flight`) when it has one."""
    params = problem_params(case, model)
    if case.flight is not None:
        check_flight(params.flight)
    return problem_topology(case, model), problem_config(case), params


def morphing(case):
    """Whether a case has morphing mechanisms."""
    return bool(case.fold or case.shear or case.twist)


def staged(case):
    """Whether the continuation morphs the unloaded wing first and loads it after ([solver] morphing)."""
    return morphing(case) and case.solver.morphing == "first"


def case_angles(case):
    """`MechanismAngles` (rad) of a case."""
    return MechanismAngles(*(jnp.radians(jnp.asarray([m.angle for m in ms], dtype=float))
                             for ms in (case.fold, case.shear, case.twist)))


def mechanism_moments(model, beam, state, angles):
    """(fold, shear, twist) actuation moments (N m) and the fold hinge reactions at a state (traceable)."""
    shear, twist = actuation_moments(model.topology, beam, state, model.mechanisms, angles)
    fold, reaction = fold_moments(model.topology, beam, state)
    return (fold, shear, twist), reaction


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


class PathModel(NamedTuple):
    """What `morphing_path` needs of a `Model`, as traced arrays."""

    topology: object
    beam: object
    mechanisms: object


def case_value(case, path):
    """The real number at a dotted input path of a case, or a CaseError naming the path."""
    obj = case
    for i, part in enumerate(path.split(".")):
        where = ".".join(path.split(".")[:i])
        if isinstance(obj, BaseModel):
            if part not in type(obj).model_fields:
                raise CaseError(f"{path}: unknown key {part!r}" + (f" in {where}" if where else ""))
            if (i > 0 and part in _STATIC) or part == "solver":
                raise CaseError(f"{path}: sets the mesh or the solver, not a real input that can be differentiated")
            obj = getattr(obj, part)
        elif isinstance(obj, list):
            if not (part.lstrip("-").isdigit() and -len(obj) <= int(part) < len(obj)):
                raise CaseError(f"{path}: {where} has {len(obj)} entries, no index {part!r}")
            obj = obj[int(part)]
        else:
            raise CaseError(f"{path}: {where} is a single number, it has no part {part!r}")
    if obj is None:
        raise CaseError(f"{path}: not set in this case (set it in the case file to make it an input)")
    if isinstance(obj, list):
        raise CaseError(f"{path}: is a list of {len(obj)} numbers; name one of them ({path}.0, ...)")
    if isinstance(obj, bool) or not isinstance(obj, float):
        raise CaseError(f"{path}: is not a real number ({type(obj).__name__})")
    return obj


def case_numbers(case):
    """Every real input number of a case (`case_value` accepts its path) as {path: value}, and the case's
    static rest: a hashable key, equal for two cases that differ only in those numbers and their titles (a
    case family; the title is text for the result, not an input of the solve)."""
    numbers = {}

    def walk(obj, path, top):
        if isinstance(obj, BaseModel):
            return {k: walk(getattr(obj, k), f"{path}{k}.", False) if k != "solver" and (top or k not in _STATIC)
                    else repr(getattr(obj, k)) for k in type(obj).model_fields if not (top and k == "title")}
        if isinstance(obj, list):
            return [walk(v, f"{path}{i}.", False) for i, v in enumerate(obj)]
        if isinstance(obj, float) and not isinstance(obj, bool):
            numbers[path[:-1]] = obj
            return "#"
        return repr(obj)

    key = repr(walk(case, "", True))
    return numbers, key


def with_values(case, values):
    """A copy of a validated case with the numbers at the dotted paths of `values` replaced (they may be
    JAX tracers: the copy is not validated again, and `build_model` and `problem_params` trace)."""
    for path, value in values.items():
        case = _replace(case, path.split("."), value)
    return case


def _replace(obj, parts, value):
    if not parts:
        return value
    head, rest = parts[0], parts[1:]
    if isinstance(obj, BaseModel):
        return obj.model_copy(update={head: _replace(getattr(obj, head), rest, value)})
    items = list(obj)
    items[int(head)] = _replace(items[int(head)], rest, value)
    return items
