"""Cases as pure functions of their numbers (DESIGN.md section 5): `case_function` and the Jacobian table.

An input is a dotted path to a real number of the case file (``"flight.speed"``, ``"twist.0.angle"``,
``"segment.0.GJ"``, ``"segment.0.chord.1"`` for the tip of a [root, tip] pair, ``"load.0.force.2"``), in the
case file's units (degrees for angles). An output is a dotted path into the result dictionary
(``"aero.CD"``, ``"root.bending_moment"``, ``"tip.displacement.2"``, ``"aero.panels.cl.3"``,
``"morphing.fold.0.moment"``, ``"morphing.twist.0.energy"``). Gradients come from implicit differentiation
of the converged equilibrium (`morphjax.implicit`), never from the Newton iterations.
"""

import jax
import jax.numpy as jnp
import numpy as np
from pydantic import BaseModel

from morphjax import api
from morphjax.case import CaseError, load_case
from morphjax.equilibrium import solve_aeroelastic, solve_structure
from morphjax.model import build_model
from morphjax.morphing import MechanismAngles

# numbers that set the mesh or the solver (static), not real inputs
_STATIC = {"elements", "node", "segment", "steps", "max_iterations", "energy_points", "wake_length"}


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


def with_values(case, values):
    """A copy of a validated case with the numbers at the dotted paths of `values` replaced (they may be
    JAX tracers: the copy is not validated again, and `build_model` and `api.aeroelastic_params` trace)."""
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


def pick(result, path):
    """The scalar at a dotted output path of a (traced) result dictionary (or of its `jax.eval_shape`), or
    a CaseError naming the path."""
    obj = result
    for part in path.split("."):
        if isinstance(obj, dict):
            if part not in obj:
                raise CaseError(f"{path}: no output {part!r} (there are {', '.join(obj)})")
            obj = obj[part]
        elif isinstance(obj, (list, tuple)) or jnp.ndim(obj) > 0:
            n = len(obj)
            if not (part.lstrip("-").isdigit() and -n <= int(part) < n):
                raise CaseError(f"{path}: {part!r} is not an index of a list of {n}")
            obj = jax.ShapeDtypeStruct(obj.shape[1:], obj.dtype) if isinstance(obj, jax.ShapeDtypeStruct) \
                else obj[int(part)]
        else:
            raise CaseError(f"{path}: {part!r} indexes a single number")
    if isinstance(obj, (dict, list, tuple)) or jnp.ndim(obj) != 0:
        raise CaseError(f"{path}: names {'a group' if isinstance(obj, dict) else 'an array'} of outputs; "
                        "name one number (add the index or key)")
    return obj


def _wants_path(outputs):
    return any(o.split(".")[0] == "morphing" and o.split(".")[-1] in ("work", "energy") for o in outputs)


def case_function(source, inputs, outputs, with_status=False):
    """A pure, jitted function `f(x, start=None) -> y` from the values x (n_in,) of the case inputs (dotted
    paths, case units) to the outputs y (n_out,) (dotted result paths), differentiable in x with
    `jax.jacfwd`, `jax.jacrev` and `jax.grad` by implicit differentiation, and batchable with `jax.vmap`.
    The topology, the solver settings and whether the case is trimmed are those of the case; the inputs'
    values may change freely.

    Warm starts: `f.solve(x, start=None) -> (y, status, state)` also returns the converged solver state (a
    pytree of arrays: `equilibrium.State` or `AeroelasticState`), which is a valid `start` for f or
    f.solve at any other x of the same case: Newton then goes straight to the full load from it, and a warm
    start that fails or lands on another branch is redone cold (`status.fallback`); the answer is the cold
    one's. The start carries no derivative (differentiate in x only, e.g. `jax.jacfwd(f)(x, state)`). An
    optimiser's loop: ``y, J, state = value_and_jacobian(f, with_state=True)(x, state)`` with state = None at
    first.

    Outputs of a solve that does not converge are NaN; with_status=True, f returns (y, solver.Status) so
    that a sweep can say why. `f.x0` holds the case's own input values, `f.inputs` and `f.outputs` the paths,
    `f.shapes` the shapes of the whole result tree (`jax.eval_shape`: every output path there is).
    """
    case = load_case(source)
    inputs, outputs = list(inputs), list(outputs)
    x0 = np.array([case_value(case, p) for p in inputs], dtype=float)
    model0 = build_model(case)
    options = api.solver_options(case)
    if case.flight is not None:
        api.check_flight(api.flight_condition(case))
        config, topology = api.aero_config(case), api.problem_topology(case, model0)
    energy = _wants_path(outputs)

    def results(x, start=None):
        traced = with_values(case, dict(zip(inputs, x)))
        model = build_model(traced)
        if case.flight is None:
            def solve(beam, start=None):
                return solve_structure(model.topology, beam, model.loads, options, api.staged(case), start)
        else:
            params = api.aeroelastic_params(traced, model)

            def solve(beam, start=None):
                return solve_aeroelastic(topology, config, params._replace(beam=beam), options, start)
        solution = solve(model.beam, start)
        result = api.structure_result(model, solution.state, solution.reaction)
        if case.flight is not None:
            result |= {"alpha": jnp.degrees(solution.state.alpha), "aero": api.aero_result(solution.aero)}
        if api.morphing(case):
            angles = api.case_angles(traced)
            moments, reaction = api.mechanism_moments(model, model.beam, solution.state, angles)
            path = {}
            if energy:
                start = MechanismAngles(*(jnp.zeros_like(a) for a in angles))
                path = api.morphing_path(model, lambda beam, l: solve(beam).state, start, angles,
                                         case.solver.energy_points, vectorize=True)
            result["morphing"] = {kind: [{"moment": moments[i][k],
                                          **({"work": path[kind][0][k], "energy": path[kind][1][k]} if path else {})}
                                         for k in range(len(moments[i]))]
                                  for i, kind in enumerate(("fold", "shear", "twist"))}
            for entry, r in zip(result["morphing"]["fold"], reaction):
                entry["reaction"] = r
        return result, solution.status, solution.state

    shapes, _, _ = jax.eval_shape(results, x0)
    for o in outputs:  # refuse an unknown output before anything is solved
        pick(shapes, o)

    def solve(x, start=None):
        result, status, state = results(jnp.asarray(x, dtype=float), start)
        y = jnp.stack([jnp.asarray(pick(result, o), dtype=float) for o in outputs])
        return jnp.where(status.converged, y, jnp.nan), status, state

    def f(x, start=None):
        y, status, _ = solve(x, start)
        return (y, status) if with_status else y

    f = jax.jit(f)
    f.solve = jax.jit(solve)
    f.x0, f.inputs, f.outputs, f.with_status, f.shapes = x0, inputs, outputs, with_status, shapes
    return f


def value_and_jacobian(f, mode="auto", with_state=False):
    """jit((x, start=None) -> (f(x), df/dx)) in one pass: one solve and one implicit-gradient solve. mode:
    "forward" (`jax.jacfwd`, one tangent per input), "reverse" (`jax.jacrev`, one adjoint per output) or
    "auto" (forward when there are no more inputs than outputs). start: a solver state to start from
    (`case_function`'s f.solve); with_state=True also returns the converged state, (y, J, state), to warm
    start the next call."""
    if mode == "auto":
        mode = "forward" if len(f.inputs) <= len(f.outputs) else "reverse"
    jac = {"forward": jax.jacfwd, "reverse": jax.jacrev}[mode]

    def both(x, start):
        y, _, state = f.solve(x, start)
        return y, (y, jax.lax.stop_gradient(state))

    jacobian = jac(both, has_aux=True)

    def value(x, start=None):
        J, (y, state) = jacobian(x, start)
        return (y, J, state) if with_state else (y, J)

    return jax.jit(value)


def jacobian_table(source, inputs, outputs):
    """The outputs, their Jacobian with respect to the inputs at the case's values, and a Markdown table
    of it: (y (n_out,), J (n_out, n_in), table)."""
    f = case_function(source, inputs, outputs)
    y, J = (np.asarray(a) for a in value_and_jacobian(f)(f.x0))
    if not np.all(np.isfinite(y)):
        raise CaseError("the case's solve did not converge; no sensitivities (run `morphjax solve` to see why)")
    lines = ["| output | value | " + " | ".join(f"d/d {p}" for p in inputs) + " |",
             "|---|---|" + "---|" * len(inputs)]
    lines += [f"| {o} | {v:.6g} | " + " | ".join(f"{d:.6g}" for d in row) + " |" for o, v, row in zip(outputs, y, J)]
    lines.append("\ninput values: " + ", ".join(f"{p} = {v:g}" for p, v in zip(inputs, f.x0)))
    return y, J, "\n".join(lines)
