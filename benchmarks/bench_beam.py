"""Beam benchmark (issue 2): cantilever under a dead tip load at P L^2/EI = 10, 40 and 200 elements
(`morphjax.studies.beams`, its [solver] table dropped: the defaults). The compiled `equilibrium.solve`, timed in
alternating rounds (`harness`): compile time apart from run time, Newton iterations and continuation steps.
Target (issue 2): the 40-element solve under 10 ms. Writes benchmarks/results/beam.json and beam.md.
Run: .venv/bin/python benchmarks/bench_beam.py [--quick] [--out DIR]
"""

import jax

import harness
from morphjax import equilibrium
from morphjax.case import load_case
from morphjax.model import build_model
from morphjax.problem import equilibrium_problem, solver_options
from morphjax.studies import beams

ELEMENTS = (40, 200)
MAX_SOLVE_S = 0.010  # issue 2: 40 elements


def program(elements):
    """(zero-argument compiled solve, compile time s, solution) of the tip-load cantilever."""
    source = beams.tip_load_case(10.0, elements=elements)
    source.pop("solver")
    case = load_case(source)
    topology, config, params = equilibrium_problem(case, build_model(case))
    run, compile_s = harness.aot(equilibrium.solve, topology, config, params, solver_options(case))
    return (lambda: run(params)), compile_s, jax.block_until_ready(run(params))


def main():
    args = harness.options(__doc__)
    rounds = 3 if args.quick else 30
    run, rows = {}, {}
    with harness.Load() as load:
        for n in ELEMENTS:
            run[n], compile_s, sol = program(n)
            rows[n] = {"elements": n, "compile_s": compile_s, "newton_iterations": int(sol.status.iterations),
                       "continuation_steps": int(sol.status.steps), "converged": bool(sol.status.converged),
                       "tip_w_over_L": float(sol.state.x[-1, 2])}
        timings = harness.time_rounds(run, rounds)
    harness.add_timings(rows, timings)
    report = {"benchmark": "cantilever, dead tip load P L^2/EI = 10", "machine": harness.machine(),
              "load": load.record(), "rounds": rounds, "quick": args.quick, "rows": list(rows.values())}
    best = rows[40]["best_s"]
    report["targets"] = [harness.target("40 elements, compiled solve", f"< {harness.ms(MAX_SOLVE_S)} ms",
                                        f"{harness.ms(best)} ms", best < MAX_SOLVE_S, load.loaded)]
    lines = harness.header("Beam benchmark", report)
    lines += ["| elements | compile (s) | best (ms) | median (ms) | Newton iterations | steps | w/L |",
              "|---|---|---|---|---|---|---|"]
    lines += [f"| {r['elements']} | {r['compile_s']:.1f} | {1e3 * r['best_s']:.2f} | {1e3 * r['median_s']:.2f} | "
              f"{r['newton_iterations']} | {r['continuation_steps']} | {r['tip_w_over_L']:.5f} |"
              for r in report["rows"]]
    lines += harness.targets_section(report["targets"], issue=2)
    harness.write("beam", report, lines, args.out)


if __name__ == "__main__":
    main()
