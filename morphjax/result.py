"""Problem -> result: the one traced evaluation of a case (DESIGN.md section 5). `evaluate` maps the case's
numbers to the whole result tree as arrays; `solve_case` runs it once, compiled per case family (`compiled`),
and `case_function` runs it with chosen inputs and picks chosen outputs."""

import jax
import jax.numpy as jnp
import numpy as np

from morphjax import equilibrium
from morphjax.model import build_model
from morphjax.morphing import MechanismAngles
from morphjax.problem import (case_angles, case_numbers, mechanism_moments, morphing, morphing_path, pitch,
                              problem_config, problem_params, problem_topology, solver_options, with_values)
from morphjax.rotations import log_so3

__all__ = ["KINDS", "Result", "aero_result", "compiled", "evaluate", "morphing_result", "status_result",
           "structure_result"]

KINDS = ("fold", "shear", "twist")


class Result(dict):
    """The result of a solve: the DESIGN.md section 5 dictionary itself (Python numbers and lists, as JSON
    writes them), with attribute access besides: `r.tip.twist` (deg), `r.aero.CL`, `r.morphing.fold[0].moment`
    (N m). An attribute holding numbers is a NumPy array (`r.nodes.position`, (n_nodes, 3) m), one holding a
    table a list of `Result`s, one holding text (`r.warnings`) the list itself."""

    __slots__ = ()

    def __getattr__(self, name):
        try:
            return _attribute(self[name])
        except KeyError:
            raise AttributeError(f"the result has no key {name!r} (its keys: {', '.join(self)})") from None

    def __dir__(self):
        return [*super().__dir__(), *(k for k in self if k.isidentifier())]


def _attribute(value):
    if isinstance(value, dict):
        return Result(value)
    if not isinstance(value, list) or not value:
        return value
    if all(isinstance(v, dict) for v in value):
        return [Result(v) for v in value]
    if any(isinstance(v, str) for v in value):
        return value
    return np.asarray(value, dtype=float)


def status_result(status):
    """The solver-status part of the result tree (arrays: bool, int and float)."""
    return {k: getattr(status, k) for k in ("converged", "load_level", "iterations", "steps", "residual_norm",
                                            "singular", "fallback")}


def structure_result(model, state, reaction):
    """The structural part of the result tree (DESIGN.md section 5), as arrays (traceable)."""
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
    """The `aero` part of the result tree, as arrays (traceable)."""
    scalars = ("CL", "CDi", "CDv", "CD", "lift", "drag", "induced_drag", "viscous_drag", "side_force", "area",
               "dynamic_pressure")
    out = {k: getattr(result, k) for k in scalars}
    out["panels"] = {"gamma": result.gamma, "cl": result.panel_cl, "lift": result.panel_lift,
                     "center": result.panel_center, "induced_drag": result.panel_induced_drag,
                     "viscous_drag": result.panel_viscous_drag}
    return out


def morphing_result(case, model, solve, state, energy):
    """The `morphing` part of the result tree: every mechanism's angle (deg), its actuation moment at the
    prescribed angle (N m; folds also the hinge reaction on the outboard part, force N and moment N m) and,
    with energy, its work and actuator energy (J) from the unmorphed wing at the case's flight condition
    (`morphing_path`, the Gauss points solved at once from the undeformed wing; NaN where a solve along the
    path did not converge). A warm start of those solves from `state` was measured: no faster per call, and
    it doubles the compilation (the cold fallback is compiled too)."""
    angles = case_angles(case)
    moments, reaction = mechanism_moments(model, model.beam, state, angles)
    path = {}
    if energy:
        def solve_at(beam, _):
            sol = solve(beam)
            return jax.tree_util.tree_map(lambda a: jnp.where(sol.status.converged, a, jnp.nan), sol.state)

        zero = MechanismAngles(*(jnp.zeros_like(a) for a in angles))
        path = morphing_path(model, solve_at, zero, angles, case.solver.energy_points, vectorize=True)
    out = {kind: [{"angle": jnp.asarray(m.angle, dtype=float), "moment": moments[i][k],
                   **({"work": path[kind][0][k], "energy": path[kind][1][k]} if path else {})}
                  for k, m in enumerate(getattr(case, kind))] for i, kind in enumerate(KINDS)}
    for entry, r in zip(out["fold"], reaction):
        entry["reaction"] = r
    return out


def evaluate(case, values, start=None, energy=False):
    """The result tree of `case` with the numbers at the dotted input paths of `values` (possibly tracers)
    put in: (result, solver status, solver state, beam). Everything but the topology, the solver settings
    and the trim flag (taken from `case`) traces; start: a solver state of the same mesh (warm start);
    energy: add the morphing work and energy (`morphing_result`)."""
    traced = with_values(case, values)
    model = build_model(traced)
    options = solver_options(case)
    topology, config, params = problem_topology(case, model), problem_config(case), problem_params(traced, model)

    def solve(beam, start=None):
        return equilibrium.solve(topology, config, params._replace(beam=beam), options, start)

    sol = solve(model.beam, start)
    result = {**status_result(sol.status), **structure_result(model, sol.state, sol.reaction)}
    if case.flight is not None:
        result |= {"alpha": jnp.degrees(sol.state.alpha), "trimmed": jnp.asarray(config.trim),
                   "max_alpha": jnp.asarray(case.solver.max_alpha, dtype=float), "aero": aero_result(sol.aero)}
    if morphing(case):
        result["morphing"] = morphing_result(traced, model, solve, sol.state, energy)
    return result, sol.status, sol.state, model.beam


_COMPILED = {}  # (case family, energy) -> (jitted evaluation, input paths, topology)
_CACHE_SIZE = 32


def compiled(case, energy=False):
    """The jitted `run(x, start) -> (result, state, beam)` of the case family of `case` (same static rest,
    any numbers: `problem.case_numbers`), compiled once per family and kept (the last 32 families), the
    case's number vector x and its topology."""
    numbers, key = case_numbers(case)
    key = (key, case.flight is not None and case.flight.weight > 0.0, energy)
    if key not in _COMPILED:
        paths = tuple(numbers)

        def run(x, start):
            result, _, state, beam = evaluate(case, dict(zip(paths, x)), start, energy)
            return result, state, beam

        if len(_COMPILED) >= _CACHE_SIZE:
            _COMPILED.pop(next(iter(_COMPILED)))
        _COMPILED[key] = jax.jit(run), paths, build_model(case).topology
    run, paths, topology = _COMPILED[key]
    return run, jnp.asarray([numbers[p] for p in paths], dtype=float), topology
