"""Problem -> result: the one traced evaluation of a case (DESIGN.md section 5). `evaluate` maps the case's
numbers to the whole result tree as arrays; `solve_case` runs it, compiled per case family (`compiled`), and
`case_function` runs it with chosen inputs and picks chosen outputs."""

import jax
import jax.numpy as jnp
import numpy as np

from morphjax import cache, equilibrium
from morphjax.model import State, build_model
from morphjax.morphing import gauss_levels, path_integrals
from morphjax.problem import (case_angles, case_numbers, mechanism_moments, morphing, pitch,
                              problem_config, problem_params, problem_topology, solver_options, with_values)
from morphjax.rotations import log_so3
from morphjax.validity import section_strains

__all__ = ["KINDS", "Result", "aero_result", "compiled", "evaluate", "mechanism_angles",
           "morphing_result", "path_moments", "status_result", "structure_result"]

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


def mechanism_angles(case):
    """{input path: angle (deg)} of every mechanism of a case, fold, shear and twist in order
    ("fold.0.angle": 20.0)."""
    return {f"{kind}.{k}.angle": m.angle for kind in KINDS for k, m in enumerate(getattr(case, kind))}


def path_moments(case, level):
    """The actuation moments (N m, (n_mechanisms,), `mechanism_angles` order) at the point `level` of the energy
    path from the unmorphed wing to `case`: the case evaluated (`evaluate`, cold) with every mechanism angle
    times level; NaN if that solve did not converge. Traceable; `api.energy_path` computes the same on the host
    with the case's compiled evaluation."""
    result = evaluate(case, {p: level * angle for p, angle in mechanism_angles(case).items()})[0]
    moments = jnp.stack([m["moment"] for kind in KINDS for m in result["morphing"][kind]])
    return jnp.where(result["converged"], moments, jnp.nan)


def morphing_result(case, model, state, energy):
    """The `morphing` part of the result tree: every mechanism's angle (deg), its actuation moment at the
    prescribed angle (N m; folds also the hinge reaction on the outboard part, force N and moment N m) and,
    with energy, its work and actuator energy (J) from the unmorphed wing at the case's flight condition
    (paper eqs. 22, 28, 32; `path_moments` at the `energy_points` Gauss points, one after another,
    `jax.lax.map`; NaN where a solve along the path did not converge)."""
    angles = case_angles(case)
    moments, reaction = mechanism_moments(model, model.beam, state, angles)
    path = None
    if energy:
        levels = gauss_levels(case.solver.energy_points)
        samples = jax.lax.map(lambda level: path_moments(case, level), jnp.asarray(levels[0]))
        path = path_integrals(levels, samples, jnp.concatenate(angles))
    out, i = {kind: [] for kind in KINDS}, 0
    for n, kind in enumerate(KINDS):
        for k, m in enumerate(getattr(case, kind)):
            out[kind].append({"angle": jnp.asarray(m.angle, dtype=float), "moment": moments[n][k],
                              **({} if path is None else {"work": path[0][i], "energy": path[1][i]})})
            i += 1
    for entry, r in zip(out["fold"], reaction):
        entry["reaction"] = r
    return out


def evaluate(case, values, start=None, energy=False, warm=True):
    """The result tree of `case` with the numbers at the dotted input paths of `values` (possibly tracers)
    put in: (result, solver status, solver state, model). Everything but the topology, the solver settings
    and the trim flag (taken from `case`) traces; start: a solver state of the same mesh, a warm start where
    `warm` (a traced bool: one program for both); energy: add the morphing work and energy
    (`morphing_result`)."""
    traced = with_values(case, values)
    model = build_model(traced)
    options = solver_options(case)
    topology, config, params = problem_topology(case, model), problem_config(case), problem_params(traced, model)

    sol = equilibrium.solve(topology, config, params, options, start, warm)
    result = {**status_result(sol.status), **structure_result(model, sol.state, sol.reaction)}
    if case.flight is not None:
        result |= {"alpha": jnp.degrees(sol.state.alpha), "trimmed": jnp.asarray(config.trim),
                   "max_alpha": jnp.asarray(case.solver.max_alpha, dtype=float), "aero": aero_result(sol.aero)}
    if morphing(case):
        result["morphing"] = morphing_result(traced, model, sol.state, energy)
    return result, sol.status, sol.state, model


_COMPILED = {}  # case family -> (run, input paths)
_CACHE_SIZE = 32


def _state_shapes(case):
    """The shapes of the solver state (`equilibrium.initial_state`) of `case`, a tuple of
    `jax.ShapeDtypeStruct`s (the `model.State`'s leaves), from an abstract trace: nothing is computed."""
    def state():
        model = build_model(case)
        return equilibrium.initial_state(problem_topology(case, model), problem_config(case),
                                         problem_params(case, model))

    return tuple(jax.tree_util.tree_leaves(jax.eval_shape(state)))


def compiled(case):
    """`run(x, start=None) -> (result, strains)` of the case family of `case` (same static rest, any numbers:
    `problem.case_numbers`; without the morphing work and energy): the result tree and the element strains
    (`validity.section_strains`) at the solution, solved cold or from `start` (a `model.State` of the same
    mesh) by one program, compiled once per family and kept (the last 32 families); the case's number vector
    x and its input paths (x's entries).

    With the persistent compilation cache on (`cache.enable`), the program is the family's stored program
    (`cache.stored_program`): a later process reads it and its compilation from the cache folder instead of
    tracing the solver again (a repeated `morphjax solve` of the same mesh), the same program and the same
    numbers."""
    # the family without energy_points, which this evaluation does not use (`api.energy_path` does)
    numbers, key = case_numbers(case.model_copy(update={"solver": case.solver.model_copy(update={"energy_points": 1})}))
    key = (key, case.flight is not None and case.flight.weight > 0.0)
    paths = tuple(numbers)
    x = jnp.asarray([numbers[p] for p in paths], dtype=float)
    if key not in _COMPILED:

        def evaluation(x, start, warm):
            result, _, state, model = evaluate(case, dict(zip(paths, x)), State(*start), warm=warm)
            return result, section_strains(model.topology, model.beam, state)

        def shapes():
            return (jax.ShapeDtypeStruct(x.shape, x.dtype), _state_shapes(case), jax.ShapeDtypeStruct((), bool))

        program = cache.stored_program(f"evaluate {key!r}", evaluation, shapes)
        program, (_, cold, _) = program or (jax.jit(evaluation), shapes())
        cold = tuple(np.zeros(a.shape, a.dtype) for a in cold)  # unused: the solve starts from the model

        def run(x, start=None):
            if start is None:
                return program(x, cold, np.asarray(False))
            return program(x, tuple(jax.tree_util.tree_leaves(start)), np.asarray(True))

        if len(_COMPILED) >= _CACHE_SIZE:
            _COMPILED.pop(next(iter(_COMPILED)))
        _COMPILED[key] = run, paths
    run, paths = _COMPILED[key]
    return run, x, paths
