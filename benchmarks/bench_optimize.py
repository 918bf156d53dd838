"""Benchmark of morphjax.optimize beside scipy's SLSQP: iterations, function evaluations and time.

Problems: REFERENCES.md O1 (Svanberg's toy problem, n = 3, m = 2) and O2 (cantilever beam2, n = 5, m = 1),
and two 100-variable problems: ``beam100`` (beam2 with 100 segments, separable, m = 1) and ``qcqp100``
(a random strictly convex quadratic objective with 5 ball and 5 linear constraints, dense, m = 10).
Every method starts from the same point; the error is the max-norm distance to a reference optimum
(exact for the beams, from a 1-D root; SLSQP at ftol 1e-11 for O1, which agrees with REFERENCES.md O1
to its 4 decimals, and for qcqp100).  Times: ``first`` includes JAX
compilation (our methods), ``warm`` is the best of three alternating rounds (`harness.time_rounds`); for
``gcmma-jit`` (the whole loop in one ``lax.while_loop``) compilation is timed apart.  Writes
benchmarks/results/optimize.json and .md.

    .venv/bin/python benchmarks/bench_optimize.py [--quick] [--out DIR]
"""

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from scipy.optimize import minimize as scipy_minimize

import harness
import morphjax  # noqa: F401  (float64)
from morphjax.optimize import minimize, minimize_jax

TOL = 1e-6  # KKT tolerance of our methods (default of minimize)
RUNS = [  # label, method, KKT tolerance
    ("gcmma", "gcmma", TOL),
    ("mma", "mma", TOL),
    ("optax (L-BFGS)", "optax", TOL),
    ("gcmma tol=1e-9", "gcmma", 1e-9),
]


def _xp(x):
    return jnp if isinstance(x, jax.Array) else np


C1, C2 = np.array([5.0, 2.0, 1.0]), np.array([3.0, 4.0, 3.0])


def toy(x):
    xp = _xp(x)
    g = xp.stack([xp.sum((x - C1) ** 2) - 9.0, xp.sum((x - C2) ** 2) - 9.0])
    return x @ x, g, 2.0 * x, xp.stack([2.0 * (x - C1), 2.0 * (x - C2)])


def _beam_data(nseg):
    k = np.arange(nseg, 0, -1.0)
    return (k**3 - (k - 1.0) ** 3) * 125.0 / nseg**3, 0.0624 * 5.0 / nseg


def beam(nseg):
    """Cantilever of nseg segments (beam2 for nseg = 5): min 0.0624 (5/nseg) sum x s.t. tip deflection
    (125/nseg^3) sum_k (k^3 - (k-1)^3) / x_k^3 <= 1 (segment k counted from the tip), 1 <= x <= 10."""
    w, c = _beam_data(nseg)

    def fun(x):
        xp = _xp(x)
        g = xp.reshape(xp.sum(w / x**3) - 1.0, (1,))
        return c * xp.sum(x), g, c * xp.ones_like(x), (-3.0 * w / x**4)[None, :]

    return fun


def beam_optimum(nseg):
    """Exact optimum of ``beam``: stationarity c = 3 lam w_k / x_k^4 gives x_k = clip((3 lam w_k/c)^(1/4),
    1, 10), and lam solves the active deflection constraint (bisection on log lam to round-off)."""
    w, c = _beam_data(nseg)

    def x_of(log_lam):
        return np.clip((3.0 * np.exp(log_lam) * w / c) ** 0.25, 1.0, 10.0)

    lo, hi = -40.0, 40.0  # deflection(x_of(lam)) decreases with lam
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if np.sum(w / x_of(mid) ** 3) > 1.0 else (lo, mid)
    return x_of(0.5 * (lo + hi))


def qcqp(n=100, m=10, seed=0):
    """Random strictly convex problem with Slater point (as in tests/test_optimize.py, larger)."""
    rng = np.random.default_rng(seed)
    M = rng.normal(size=(n, n))
    A = M @ M.T / n + 0.5 * np.eye(n)
    b = 3.0 * rng.normal(size=n)
    xf = rng.uniform(-1.0, 1.0, n)
    mq = m // 2
    C = rng.uniform(-1.0, 1.0, (mq, n))
    r2 = (np.linalg.norm(xf - C, axis=1) + rng.uniform(0.1, 1.0, mq)) ** 2
    L = rng.normal(size=(m - mq, n))
    e = L @ xf + rng.uniform(0.1, 1.0, m - mq)

    def fun(x):
        xp = _xp(x)
        g = xp.concatenate([((x - C) ** 2).sum(1) - r2, L @ x - e])
        return 0.5 * x @ A @ x + b @ x, g, A @ x + b, xp.concatenate([2.0 * (x - C), L])

    return fun


def slsqp(fun, x0, lower, upper, ftol):
    nfev = 0

    def counted(x):
        nonlocal nfev
        nfev += 1
        return fun(x)

    # SLSQP asks for value and gradient separately; cache so that one evaluation serves both.
    cache = {}

    def get(x):
        key = x.tobytes()
        if key not in cache:
            cache.clear()
            cache[key] = counted(x)
        return cache[key]

    res = scipy_minimize(
        lambda x: get(x)[0], x0, jac=lambda x: get(x)[2], method="SLSQP",
        bounds=list(zip(lower, upper)),
        constraints=[{"type": "ineq", "fun": lambda x: -get(x)[1], "jac": lambda x: -get(x)[3]}],
        options={"ftol": ftol, "maxiter": 1000},
    )
    return res.x, res.nit, nfev, bool(res.success)


PROBLEMS = {
    # name: (fun, x0, lower, upper, reference x or None)
    "O1 toy (n=3, m=2)": (toy, np.array([4.0, 3.0, 2.0]), np.zeros(3), np.full(3, 5.0), None),
    "O2 beam2 (n=5, m=1)": (beam(5), np.full(5, 5.0), np.ones(5), np.full(5, 10.0), beam_optimum(5)),
    "beam100 (n=100, m=1)": (beam(100), np.full(100, 5.0), np.ones(100), np.full(100, 10.0),
                             beam_optimum(100)),
    "qcqp100 (n=100, m=10)": (qcqp(), np.zeros(100), np.full(100, -1.2), np.full(100, 1.2), None),
}


def bench(rounds):
    """Every method on every problem: each problem's programs run once first (our methods: compilation), then
    timed in alternating rounds (`harness.time_rounds`): first = the first call, warm = the best round."""
    rows = []
    for name, (fun, x0, lower, upper, xref) in PROBLEMS.items():
        if xref is None:
            xref = slsqp(fun, x0, lower, upper, 1e-11)[0]
        run, compile_s = {}, {}
        for label, method, tol in RUNS:
            run[label] = partial(minimize, fun, x0, (lower, upper), method=method, tol=tol, maxiter=500,
                                 verbose=False)
        # the whole loop jitted (JAX version of the same function), compiled apart
        args = (jnp.asarray(x0), (jnp.asarray(lower), jnp.asarray(upper)))
        compiled, compile_s["gcmma-jit"] = harness.aot(jax.jit(partial(minimize_jax, fun, method="gcmma",
                                                                       maxiter=500, tol=TOL)), *args)
        run["gcmma-jit"] = partial(compiled, *args)
        for ftol in (1e-6, 1e-10):
            run[f"scipy SLSQP ftol={ftol:g}"] = partial(slsqp, fun, x0, lower, upper, ftol)
        out = {}
        timings = harness.time_rounds(run, rounds, outputs=out)
        for label, res in out.items():
            if label.startswith("scipy"):
                x, nit, nfev, ok = res
                value = float(fun(x)[0])
            else:
                x, nit, nfev, ok, value = (np.asarray(res.x), int(res.nit), int(res.nfev), bool(res.success),
                                           float(res.fun))
            t = timings[label]
            rows.append(dict(problem=name, method=label, nit=nit, nfev=nfev, success=ok,
                             error=float(np.max(np.abs(x - xref))), fun=value,
                             time_first_s=t["first_s"] + compile_s.get(label, 0.0), time_warm_s=t["best_s"],
                             compile_s=compile_s.get(label)))
        print(f"done: {name}", flush=True)
    return rows


def markdown(report):
    lines = harness.header("morphjax.optimize beside scipy SLSQP", report) + [
        f"Our methods stop at KKT residual {TOL:g} (unless shown); SLSQP at the ftol shown.",
        "`nfev`: calls of fun (value and gradients together; SLSQP's value/gradient calls at one point "
        "counted once).  `error`: max |x - x_ref| (exact optimum for the beams, SLSQP at ftol 1e-11 for "
        "O1 and qcqp100).  "
        "`first`: first call, including the JAX compilation that earlier rows of the same problem size have "
        f"not done; `warm`: best of {report['rounds']} alternating rounds; `compile`: jit of the whole loop "
        "(gcmma-jit).",
        "",
        "| problem | method | success | nit | nfev | error | first (s) | warm (s) | compile (s) |",
        "|---|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    for r in report["rows"]:
        comp = "" if r["compile_s"] is None else f"{r['compile_s']:.2f}"
        lines.append(
            f"| {r['problem']} | {r['method']} | {r['success']} | {r['nit']} | {r['nfev']} | "
            f"{r['error']:.1e} | {r['time_first_s']:.3f} | {r['time_warm_s']:.4f} | {comp} |"
        )
    return lines


def main():
    args = harness.options(__doc__)
    rounds = 1 if args.quick else 3
    with harness.Load() as load:
        rows = bench(rounds)
    report = {"machine": harness.machine(), "load": load.record(), "rounds": rounds, "quick": args.quick,
              "kkt_tol": TOL, "rows": rows}
    harness.write("optimize", report, markdown(report), args.out)


if __name__ == "__main__":
    main()
