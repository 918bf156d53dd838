"""Morphing benchmark (issue 5): a trimmed HALE wing with one fold hinge, one sheared and one twisted segment;
warm trimmed solve and a 20-point actuation-energy path. Writes benchmarks/results/morphing.json and .md.
Run: .venv/bin/python benchmarks/bench_morphing.py
"""

import json
import sys
import time
from pathlib import Path

import numpy as np

import morphjax  # noqa: F401
from morphjax.api import actuation_energy
from morphjax.case import load_case
from morphjax.studies import hale

sys.path.insert(0, str(Path(__file__).parent))
from bench_aeroelastic import timed_solve  # noqa: E402
from bench_beam import machine  # noqa: E402

OUT = Path(__file__).parent / "results"
CASE = hale.case(2.0, weight=200.0) | {"fold": [{"node": 12, "angle": 20.0}],
                                        "shear": [{"elements": [8, 11], "angle": 10.0}],
                                        "twist": [{"elements": [4, 7], "angle": -3.0}]}


def main(repeats=10):
    sol, compile_s, times = timed_solve(load_case(CASE), repeats)
    actuation_energy(CASE, points=2)  # compiles the moment functions
    t0 = time.perf_counter()
    path = actuation_energy(CASE, points=20)
    path_s = time.perf_counter() - t0
    report = {"case": "HALE wing, 16 elements, trimmed to 200 N at 25 m/s; fold 20 deg at 12 m, shear 10 deg "
                      "on 8-12 m and twist -3 deg on 4-8 m", "machine": machine(), "compile_s": compile_s,
              "warm_trimmed_solve_ms": 1e3 * float(np.median(times)), "newton_iterations": int(sol.status.iterations),
              "continuation_steps": int(sol.status.steps), "alpha_deg": float(np.degrees(sol.state.alpha)),
              "energy_path_20_points_s": path_s, "path": path}
    OUT.mkdir(exist_ok=True)
    (OUT / "morphing.json").write_text(json.dumps(report, indent=1))
    lines = [f"# Morphing benchmark\n\n{report['case']}\n\nMachine: {report['machine']}\n",
             "| compile (s) | warm trimmed solve (ms) | Newton its | steps | 20-point energy path (s) |",
             "|---|---|---|---|---|",
             f"| {compile_s:.1f} | {report['warm_trimmed_solve_ms']:.1f} | {report['newton_iterations']} | "
             f"{report['continuation_steps']} | {path_s:.2f} |"]
    (OUT / "morphing.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
