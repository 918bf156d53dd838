"""Beam benchmark (issue 2): cantilever at P L^2/EI = 10, 40 and 200 elements.

Reports compile time apart from warm solve time (median and best of the repeats: other processes may share
the CPU), Newton iterations and continuation steps; writes benchmarks/results/beam.json and beam.md.
Target (issue 2): the 40-element solve under 10 ms warm. Run: .venv/bin/python benchmarks/bench_beam.py
"""

import json
import platform
import time
from pathlib import Path

import jax
import numpy as np

import morphjax  # noqa: F401
from morphjax import solver
from morphjax.case import load_case
from morphjax.equilibrium import solve_structure
from morphjax.model import build_model
from morphjax.studies import beams

OUT = Path(__file__).parent / "results"


def machine():
    return f"{platform.processor() or platform.machine()}, {jax.local_device_count()} x {jax.devices()[0].platform}, " \
           f"{__import__('os').cpu_count()} cores, jax {jax.__version__}"


def bench(elements, repeats=50):
    model = build_model(load_case(beams.tip_load_case(10.0, elements=elements)))
    options = solver.Options(steps=1)
    args = (model.topology, model.beam, model.loads, options)
    t0 = time.perf_counter()
    compiled = solve_structure.lower(*args).compile()
    compile_s = time.perf_counter() - t0
    sol = compiled(model.beam, model.loads)
    jax.block_until_ready(sol)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(model.beam, model.loads))
        times.append(time.perf_counter() - t0)
    return {"elements": elements, "compile_s": compile_s, "warm_solve_ms": 1e3 * float(np.median(times)),
            "best_ms": 1e3 * float(np.min(times)), "newton_iterations": int(sol.status.iterations),
            "continuation_steps": int(sol.status.steps),
            "converged": bool(sol.status.converged), "tip_w_over_L": float(sol.state.x[-1, 2])}


def main():
    rows = [bench(40), bench(200, repeats=10)]
    OUT.mkdir(exist_ok=True)
    report = {"benchmark": "cantilever, dead tip load P L^2/EI = 10", "machine": machine(), "rows": rows}
    (OUT / "beam.json").write_text(json.dumps(report, indent=1))
    lines = [f"# Beam benchmark\n\nMachine: {report['machine']}\n", "| elements | compile (s) | warm median (ms) | "
             "best (ms) | Newton iterations | steps | w/L |", "|---|---|---|---|---|---|---|"]
    lines += [f"| {r['elements']} | {r['compile_s']:.1f} | {r['warm_solve_ms']:.2f} | {r['best_ms']:.2f} | "
              f"{r['newton_iterations']} | {r['continuation_steps']} | {r['tip_w_over_L']:.5f} |" for r in rows]
    lines.append(f"\nTarget (issue 2): 40 elements under 10 ms warm: "
                 f"{'met' if rows[0]['warm_solve_ms'] < 10.0 else 'not met'} "
                 f"(median {rows[0]['warm_solve_ms']:.2f} ms)")
    (OUT / "beam.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
