"""Timing of the Weissinger core: rigid-wing solve and aerodynamic stiffness (compile apart from warm).

Case: the Patil–Hodges HALE wing of REFERENCES.md E1 as a rigid wing (half span 16 m, chord 1 m, beam at
half chord, symmetric half model, 25 m/s, rho 0.0889, alpha 2 deg), uniform panels per side.

- ``solve``: ``solve_aero`` (geometry, influence matrix, LU solve, loads, Trefftz drag, coefficients)
  at 20, 40 and 80 panels per side;
- ``stiffness``: ``solve_aero_with_stiffness`` (the solve plus the exact Jacobian of the nodal loads
  w.r.t. the 6 n_nodes nodal perturbations and alpha, local derivatives + one LU), against
  ``jax.jacfwd`` of the plain nodal loads (the naive global Jacobian) at 20 panels.

Compile time = lowering + XLA compilation (wall clock, `harness.aot`); run time = best (and median) of the
alternating rounds of `harness.time_rounds`. Writes ``benchmarks/results/aero.json`` and ``aero.md``.
Run: ``.venv/bin/python benchmarks/bench_aero.py [--quick] [--out DIR]``.
"""

import jax
import jax.numpy as jnp
import numpy as np

import harness
import morphjax  # noqa: F401  (float64)
from morphjax.aero import Flight, Surface, developed_area, nodal_loads, solve_aero
from morphjax.aero import solve_aero_with_stiffness
from morphjax.rotations import exp_so3
from morphjax.studies.hale import AXIS, CHORD, DENSITY, HALF_SPAN, SPEED


def hale_wing(n):
    """(node positions, rotations, `aero.Surface`) of the rigid HALE wing with n panels per side."""
    y = np.linspace(0.0, HALF_SPAN, n + 1)
    x = np.stack([0 * y, y, 0 * y], 1)
    el = np.stack([np.arange(n), np.arange(1, n + 1)], 1)
    c0 = np.broadcast_to(np.array([CHORD, 0.0, 0.0]), (n, 2, 3)).copy()
    ax = np.full((n, 2), AXIS)
    area = developed_area(x, el, c0, ax, symmetric=True)
    surface = Surface(jnp.asarray(el), jnp.asarray(c0), jnp.asarray(ax), area)
    R = jnp.broadcast_to(jnp.eye(3), (n + 1, 3, 3))
    return jnp.asarray(x), R, surface


FLIGHT = Flight(*(jnp.asarray(np.float64(v)) for v in (np.radians(2.0), SPEED, DENSITY, 0.0)),
                jnp.zeros(2))


def program(fn, *args):
    """(zero-argument compiled fn(*args), compile time s, its output)."""
    compiled, compile_s = harness.aot(jax.jit(fn), *args)
    return (lambda: compiled(*args)), compile_s, jax.block_until_ready(compiled(*args))


def programs():
    run, rows = {}, {}
    # one throwaway compilation first: JAX's one-off tracing/lowering set-up is not the solver's cost
    program(lambda x, R, s, f: solve_aero(x, R, s, f, symmetric=True), *hale_wing(10), FLIGHT)
    for n in (20, 40, 80):
        run[f"solve {n}"], compile_s, r = program(lambda x, R, s, f: solve_aero(x, R, s, f, symmetric=True),
                                                  *hale_wing(n), FLIGHT)
        rows[f"solve {n}"] = {"case": "solve", "panels_per_side": n, "CL": float(r.CL), "CDi": float(r.CDi),
                              "compile_s": compile_s}
    x, R, s = hale_wing(20)
    run["stiffness"], compile_s, _ = program(
        lambda x, R, s, f: solve_aero_with_stiffness(x, R, s, f, symmetric=True), x, R, s, FLIGHT)
    rows["stiffness"] = {"case": "stiffness (local + adjoint)", "panels_per_side": 20, "compile_s": compile_s}

    def loads(q, alpha):
        return nodal_loads(x + q[:, :3], exp_so3(q[:, 3:]) @ R, s, FLIGHT._replace(alpha=alpha), symmetric=True)

    run["naive"], compile_s, _ = program(jax.jacfwd(loads, argnums=(0, 1)), jnp.zeros((x.shape[0], 6)), FLIGHT.alpha)
    rows["naive"] = {"case": "stiffness (naive jax.jacfwd)", "panels_per_side": 20, "compile_s": compile_s}
    return run, rows


def main():
    args = harness.options(__doc__)
    rounds = 3 if args.quick else 100
    with harness.Load() as load:
        run, rows = programs()
        timings = harness.time_rounds(run, rounds)
    harness.add_timings(rows, timings)
    report = {"machine": harness.machine(), "load": load.record(), "rounds": rounds, "quick": args.quick,
              "case": "HALE rigid wing, symmetric half model, alpha 2 deg", "results": list(rows.values())}
    lines = harness.header("Weissinger core timings (`benchmarks/bench_aero.py`)", report)
    lines += [f"Case: {report['case']}. Compile = lowering + XLA compilation (after one throwaway compilation); "
              f"best and median of {rounds} alternating rounds.\n",
              "| case | panels/side | compile (s) | best (ms) | median (ms) |", "|---|---|---|---|---|"]
    lines += [f"| {r['case']} | {r['panels_per_side']} | {r['compile_s']:.2f} | {1e3 * r['best_s']:.3f} | "
              f"{1e3 * r['median_s']:.3f} |" for r in report["results"]]
    fast, naive = rows["stiffness"]["best_s"], rows["naive"]["best_s"]
    lines += ["", f"Aerodynamic stiffness at 20 panels per side: {naive / fast:.0f}x faster than jax.jacfwd "
              "(equal to it to 1e-10, tests/test_aero.py)."]
    harness.write("aero", report, lines, args.out)


if __name__ == "__main__":
    main()
