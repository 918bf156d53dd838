"""Design optimisation on cases: the bridge from case files to `morphjax.optimize.minimize`.

A design problem (DESIGN.md section 2, `design.py`) has
- design variables: dotted case-input paths with bounds, in case units (`Variable("fold.0.angle", -90, 90)`);
- analyses: cases of one family (the same mesh, mechanisms and settings, differing only in real numbers
  such as the flight condition), each with a weight w_a of the objective and its own constraints;
- an objective sum_a w_a y_a(x), y_a the objective's result path (such as ``"aero.drag"``) of analysis a;
- constraints lower <= y <= upper on result paths of an analysis (`Bound`); a vector path such as
  ``"aero.panels.cl"`` bounds every entry.
One design over many analyses is a multi-point problem (`DesignProblem`); many problems of one family (one
design per flight point) are independent problems (`solve_independent`), run one after another or batched
(`jax.vmap` of `optimize.minimize_jax`).

The optimiser sees the design scaled to u in [-1, 1] (x = mid + half u), the objective divided by its
magnitude at the start, each constraint (y - upper) / scale or (lower - y) / scale <= 0. The gradients are the
implicit derivatives of the converged solves (`morphjax.case_function`, forward mode over the design only).
A solve that fails at a trial point gives NaN, on which the optimiser shortens its step (`optimize.driver`)
instead of ending the run.
"""

from typing import NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np
from tqdm.auto import tqdm

from morphjax.case import CaseError, load_case
from morphjax.equilibrium import initial_state
from morphjax.model import build_model
from morphjax.optimize import MMAOptions, minimize, minimize_jax, to_result
from morphjax.problem import problem_config, problem_params, problem_topology
from morphjax.sensitivity import case_function, case_value, with_values
from morphjax.sweep import sharded

__all__ = ["Analysis", "Bound", "DesignProblem", "DesignResult", "Variable", "SVANBERG", "solve_independent"]

# GCMMA as Svanberg publishes it: his default asymptote and move settings, no extra curvature term
SVANBERG = MMAOptions(spectral=False)


class Variable(NamedTuple):
    """A design variable: a dotted case-input path and its bounds (case units, degrees for angles)."""

    path: str
    lower: float
    upper: float


class Bound(NamedTuple):
    """A constraint lower <= y <= upper on a dotted result path (a vector path bounds each entry); the
    optimiser sees it divided by `scale` (in the output's units)."""

    path: str
    lower: Optional[float] = None
    upper: Optional[float] = None
    scale: float = 1.0


class Analysis(NamedTuple):
    """One solve of a design problem: a case (dict, TOML path or `Case`), the weight of its objective output
    in the objective, and its constraints (`Bound`s)."""

    case: object
    weight: float = 0.0
    constraints: tuple = ()


class DesignResult(NamedTuple):
    """The optimum of a design problem: x (case units), the objective (unscaled), the constraints g <= 0
    (scaled, as the optimiser sees them) and their largest violation, the KKT residual of the scaled problem,
    success and message of the optimiser, outer iterations, function evaluations, the history
    (`optimize.History`, design in scaled units u), and `outputs[a][path]`: every output of analysis a at x."""

    x: np.ndarray
    fun: float
    constraints: np.ndarray
    max_violation: float
    kkt: float
    success: bool
    message: str
    nit: int
    nfev: int
    history: object
    outputs: list


def _leaves(tree, prefix=""):
    """{dotted path: value} of every leaf of a nested dict/list (a case's `model_dump`)."""
    if isinstance(tree, dict):
        items = tree.items()
    elif isinstance(tree, list):
        items = enumerate(tree)
    else:
        return {prefix: tree}
    out = {}
    for k, v in items:
        out |= _leaves(v, f"{prefix}.{k}" if prefix else str(k))
    return out


def differing_inputs(cases):
    """The dotted real-number paths whose values differ between cases of one family; CaseError naming the
    first path where they differ otherwise (mesh, mechanisms, settings, or a key only one of them sets).
    Titles are ignored."""
    leaves = [_leaves(c.model_dump(exclude={"title"})) for c in cases]
    paths = []
    for path in leaves[0]:
        values = [leaf.get(path, "<not set>") for leaf in leaves]
        if all(v == values[0] for v in values):
            continue
        if not all(isinstance(v, float) for v in values):
            raise CaseError(f"{path}: differs between the analyses ({values[0]!r}, ...) and is not a real input: "
                            "a design problem's analyses must share mesh, mechanisms and settings")
        paths.append(path)
    for leaf in leaves[1:]:
        extra = sorted(set(leaf) - set(leaves[0]))
        if extra:
            raise CaseError(f"{extra[0]}: set in one analysis but not in the first")
    return paths


def expand(shapes, path):
    """The scalar output paths of a (possibly vector) result path: ``aero.panels.cl`` -> ``aero.panels.cl.0``,
    ... (shapes: the result tree of `jax.eval_shape`); CaseError naming the path if it is not an output."""
    obj = shapes
    for part in path.split("."):
        if isinstance(obj, dict) and part in obj:
            obj = obj[part]
        elif isinstance(obj, list) and part.lstrip("-").isdigit() and -len(obj) <= int(part) < len(obj):
            obj = obj[int(part)]
        elif (hasattr(obj, "shape") and obj.shape and part.lstrip("-").isdigit()
              and -obj.shape[0] <= int(part) < obj.shape[0]):
            obj = jax.ShapeDtypeStruct(obj.shape[1:], obj.dtype)
        else:
            raise CaseError(f"{path}: not an output of this case")
    if isinstance(obj, (dict, list)):
        raise CaseError(f"{path}: names a group of outputs; name a number or an array")
    return [path] if not obj.shape else [f"{path}.{'.'.join(map(str, i))}" for i in np.ndindex(obj.shape)]


def _cached(function):
    """Memoise function(key, case, ...) on its key alone (a case family without its numbers): every case of
    the family then shares one result (one compilation)."""
    cache = {}

    def cached(key, case, *args):
        if key not in cache:
            cache[key] = function(case, *args)
        return cache[key]

    return cached


@_cached
def _shapes(case):
    """The result tree's shapes of a case family (`jax.eval_shape`)."""
    return case_function(case, [], []).shapes


def unloaded_state(source):
    """The solver state where a case's solve starts (the unloaded, morphed wing; alpha the case's), a valid
    warm start (`case_function`'s f.solve) for every case of its family: from it, the warm start's single
    step to the full load is the default cold solve."""
    case = load_case(source)

    def initial():  # one small compiled program (op by op, building the model compiles hundreds of operations)
        model = build_model(case)
        return initial_state(problem_topology(case, model), problem_config(case), problem_params(case, model))

    return jax.jit(initial)()


@_cached
def _family(case, inputs, outputs):
    """The evaluation of one analysis of a case family, (x (n_design,), p (n_p,), start) -> (y (n_out,),
    dy/dx (n_out, n_design), converged, state): one solve, warm-started from `start` (a converged state of
    a nearby design, or `unloaded_state`), and one forward implicit-differentiation pass; compiled once per
    family. Returns (the jitted evaluation, the family's unloaded state)."""
    f = case_function(case, list(inputs), list(outputs), with_status=True)

    def one(x, p, start):
        def g(x):
            y, status, state = f.solve(jnp.concatenate([x, p]), start)
            return y, (y, status.converged, jax.lax.stop_gradient(state))

        dy, (y, converged, state) = jax.jacfwd(g, has_aux=True)(x)
        return y, dy, converged, state

    return jax.jit(one), unloaded_state(case)


def _evaluate(one, x, P, starts):
    """(Y (n_a, n_out), dY/dx (n_a, n_out, n_design), converged (n_a,)) of every analysis (rows of P).
    On the host: one compiled call per analysis (on a CPU the solver takes a batch's points one after another
    anyway, and any number of analyses shares one compilation), each warm-started from its analysis's last
    converged state, which `starts` (a list, one per analysis) then holds. Traced: `jax.vmap`, started from
    starts[0] (the unloaded state)."""
    if isinstance(x, jax.core.Tracer) or isinstance(P, jax.core.Tracer):
        return jax.vmap(one, in_axes=(None, 0, None))(x, P, starts[0])[:3]
    rows = []
    for a, p in enumerate(np.asarray(P)):
        y, dy, converged, state = one(x, p, starts[a])
        if bool(converged):
            starts[a] = state
        rows.append((y, dy, converged))
    return tuple(jnp.stack(parts) for parts in zip(*rows))


class DesignProblem:
    """A design over one or more analyses of one case family (module docstring): `solve` optimises it,
    `values(u)` gives what the optimiser sees, `outputs(x)` every output of every analysis.

    parameters: the case-input paths that differ between the analyses (default: found by comparing them);
    a superset lets problems of one family with other parameter values share the compiled functions.
    report: more result paths (vector paths allowed) that `outputs` gives beside the objective and the
    constrained ones."""

    def __init__(self, variables, analyses, objective, parameters=None, report=()):
        self.variables = tuple(Variable(*v) for v in variables)
        self.analyses = tuple(Analysis(*a) for a in analyses)
        if not self.variables or not self.analyses:
            raise CaseError("a design problem needs at least one variable and one analysis")
        cases = [load_case(a.case) for a in self.analyses]
        design = [v.path for v in self.variables]
        for v in self.variables:
            case_value(cases[0], v.path)  # a real input (CaseError names the path otherwise)
            if not v.lower < v.upper:
                raise CaseError(f"{v.path}: the lower bound {v.lower} must lie below the upper bound {v.upper}")
        parameters = [p for p in (differing_inputs(cases) if parameters is None else parameters) if p not in design]
        self.parameters = tuple(parameters)
        self.P = np.array([[case_value(c, p) for p in parameters] for c in cases], dtype=float).reshape(len(cases), -1)
        def family(case):  # the case without its title and its inputs' values
            return with_values(case, {p: 0.0 for p in design + parameters}).model_copy(update={"title": ""})

        base = family(cases[0])
        for a, c in enumerate(cases[1:], 1):
            if family(c) != base:
                differing_inputs([cases[0], c])  # names the path
                raise CaseError(f"analysis {a}: not of the same case family as analysis 0")
        self.x0 = np.array([case_value(cases[0], p) for p in design])
        shapes = _shapes(base.model_dump_json(), cases[0])
        expand(shapes, objective)  # the objective is an output (CaseError names it otherwise)
        self.objective = objective
        rows, outputs = [], [objective]
        for a, analysis in enumerate(self.analyses):
            for b in analysis.constraints:
                b = Bound(*b)
                if b.lower is None and b.upper is None:
                    raise CaseError(f"{b.path}: a constraint needs a lower or an upper bound")
                for path in expand(shapes, b.path):
                    if path not in outputs:
                        outputs.append(path)
                    for sign, limit in ((1.0, b.upper), (-1.0, b.lower)):
                        if limit is not None:
                            rows.append((a, outputs.index(path), sign, float(limit), float(b.scale)))
        outputs += [p for r in report for p in expand(shapes, r) if p not in outputs]
        self.outputs_paths = tuple(outputs)
        self.rows = rows
        key = (base.model_dump_json(), tuple(design + parameters), self.outputs_paths)
        self._one, unloaded = _family(key, cases[0], key[1], key[2])
        self._starts = [unloaded] * len(cases)  # the last converged state of every analysis (warm starts)
        self.lower = np.array([v.lower for v in self.variables])
        self.upper = np.array([v.upper for v in self.variables])
        self.weights = np.array([a.weight for a in self.analyses], dtype=float)

    # scaling between case units x and the optimiser's u in [-1, 1]
    def to_x(self, u):
        return 0.5 * (self.upper + self.lower) + 0.5 * (self.upper - self.lower) * u

    def to_u(self, x):
        return (2.0 * np.asarray(x) - self.upper - self.lower) / (self.upper - self.lower)

    def values(self, u, P=None):
        """(f, g, df/du, dg/du) of the scaled problem at u (traceable; P: the analyses' parameters, default
        the problem's own): f = sum_a w_a y_a (unscaled objective), g the constraint rows."""
        P = self.P if P is None else P
        half = 0.5 * (self.upper - self.lower)
        x = jnp.asarray(0.5 * (self.upper + self.lower)) + jnp.asarray(half) * u
        Y, dY, converged = _evaluate(self._one, x, P, self._starts)
        fail = jnp.where(jnp.all(converged), 0.0, jnp.nan)
        f = self.weights @ Y[:, 0] + fail
        df = (self.weights @ dY[:, 0]) * half + fail
        a, k, sign, limit, scale = (np.array(c) for c in zip(*self.rows)) if self.rows else [np.zeros(0, int)] * 5
        g = sign * (Y[a, k] - limit) / scale + fail
        dg = (sign / scale)[:, None] * dY[a, k] * half + fail
        return f, g, df, dg

    def outputs(self, x, P=None):
        """Every output of every analysis at the design x (case units): a list of {path: value}."""
        Y, _, converged = _evaluate(self._one, jnp.asarray(x, dtype=float), self.P if P is None else P,
                                   self._starts)
        return [dict(zip(self.outputs_paths, map(float, y))) | {"converged": bool(c)} for y, c in zip(Y, converged)]

    def solve(self, x0=None, method="gcmma", tol=1e-6, maxiter=100, options=SVANBERG, verbose=False, progress=False):
        """Optimise from x0 (case units; default the first analysis's values): a `DesignResult`. progress: a
        tqdm bar over the optimiser's evaluations (objective shown), or a description string for it."""
        u0 = self.to_u(self.x0 if x0 is None else x0)
        f0 = float(self.values(u0)[0])
        if not np.isfinite(f0):
            raise CaseError("a solve failed at the starting design; no optimisation (solve the cases to see why)")
        values = self.values
        if progress:
            bar = tqdm(desc=progress if isinstance(progress, str) else "GCMMA", unit="eval", leave=False)

            def values(u):
                out = self.values(u)
                bar.update(1)
                bar.set_postfix(objective=f"{float(out[0]):.6g}")
                return out
        try:
            res = minimize(values, u0, (-1.0, 1.0), method=method, tol=tol, maxiter=maxiter,
                           f_scale=1.0 / max(abs(f0), 1e-300), options=options, verbose=verbose)
        finally:
            if progress:
                bar.close()
        return self._result(res)

    def _result(self, res):
        x = self.to_x(np.asarray(res.x))
        g = np.asarray(res.constraints)
        return DesignResult(x, float(res.fun), g, float(np.max(np.maximum(g, 0.0), initial=0.0)), float(res.kkt),
                            bool(res.success), res.message, int(res.nit), int(res.nfev), res.history, self.outputs(x))


def solve_independent(problems, starts=None, batched=False, tol=1e-6, maxiter=100, options=SVANBERG):
    """Optimise many independent problems of one family (the same variables, objective, constraint rows and
    weights; other parameter values), e.g. one design per flight point. starts: x0 per problem (case units).
    batched: all at once as one `jax.vmap` of `optimize.minimize_jax`, sharded over the devices (every problem
    of a device's share iterates until the last one stops; on a CPU slower than the loop, see
    benchmarks/results/winglet.md); otherwise one host-loop `minimize` after another. Returns a list of
    `DesignResult`s."""
    first = problems[0]
    for p in problems[1:]:
        if (p._one is not first._one or p.rows != first.rows or not np.array_equal(p.weights, first.weights)
                or not (np.array_equal(p.lower, first.lower) and np.array_equal(p.upper, first.upper))):
            raise CaseError("solve_independent: the problems must share variables, objective, constraints and weights")
    starts = [p.x0 for p in problems] if starts is None else starts
    if not batched:
        return [p.solve(x0, tol=tol, maxiter=maxiter, options=options) for p, x0 in zip(problems, starts)]
    U0 = jnp.asarray(np.stack([p.to_u(x0) for p, x0 in zip(problems, starts)]))
    P = jnp.asarray(np.stack([p.P for p in problems]))
    f0 = jax.vmap(lambda u, p: first.values(u, p)[0])(U0, P)
    if not bool(jnp.all(jnp.isfinite(f0))):
        raise CaseError("a solve failed at a starting design; no optimisation")
    out = _batched_minimize(first, U0, P, 1.0 / jnp.abs(f0), tol, maxiter, options)
    return [p._result(to_result(jax.tree.map(lambda a: a[i], out), "gcmma", tol, maxiter))
            for i, p in enumerate(problems)]


def _batched_minimize(problem, U0, P, f_scale, tol, maxiter, options):
    """`minimize_jax` of every problem at once: vmapped, and sharded over all devices (`sweep.sharded`; the
    batch padded with copies of its last problem to a multiple of the device count)."""
    n, devices = U0.shape[0], jax.devices()
    pad = -n % len(devices)
    args = jax.tree_util.tree_map(lambda a: jnp.concatenate([a, jnp.repeat(a[-1:], pad, axis=0)]), (U0, P, f_scale))
    out = sharded(_batched_one(problem, tol, maxiter, options), devices)(args)
    return jax.tree_util.tree_map(lambda a: a[:n], out)


_BATCHED = {}


def _batched_one(problem, tol, maxiter, options):
    """The one-problem optimisation that `_batched_minimize` maps, one function object per problem family
    and settings (what the optimiser sees: family, constraint rows, weights, bounds), so that `sharded`
    compiles it once per family, not once per call."""
    key = (problem._one, tuple(problem.rows), problem.weights.tobytes(), problem.lower.tobytes(),
           problem.upper.tobytes(), tol, maxiter, options)
    if key not in _BATCHED:
        def one(args):
            u0, p, fs = args
            return minimize_jax(lambda u, p: problem.values(u, p), u0, (-1.0, 1.0), args=(p,), tol=tol,
                                maxiter=maxiter, f_scale=fs, options=options)

        _BATCHED[key] = one
    return _BATCHED[key]
