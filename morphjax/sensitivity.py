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

from morphjax.case import CaseError, load_case
from morphjax.model import build_model
from morphjax.problem import case_value, check_flight, flight_condition, with_values
from morphjax.result import evaluate
from morphjax.structure import kinematics

__all__ = ["case_function", "case_value", "jacobian_table", "pick", "value_and_jacobian", "with_values"]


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
    pytree of arrays: `model.State`), which is a valid `start` for f or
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
    if case.flight is not None:
        check_flight(flight_condition(case))
    energy = _wants_path(outputs)

    def results(x, start=None):
        result, status, state, _ = evaluate(case, dict(zip(inputs, x)), start, energy)
        return result, status, state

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
    # the model is built inside the trace (its topology is static): nothing is computed eagerly at creation
    f.extrapolate = jax.jit(lambda states, weights: kinematics.extrapolate(build_model(case).topology, states,
                                                                           weights))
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
