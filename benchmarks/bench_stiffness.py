"""Newton iterations against the axial and shear stiffness (issue 13's table): the HALE wing, 20 elements /
20 panels, 25 m/s, with EA = GA_chord = GA_normal = 1e6 ... 1e12 N (nothing else changed), at alpha 2 and 4
deg untrimmed, and trimmed to the untrimmed lift of the same cell (from alpha = that angle); the case file's
default solver settings. Per cell: Newton iterations, continuation steps and the solve time through
`case_function` (from the undeformed state; every cell compiled first, then all timed in alternating rounds).
Writes benchmarks/results/stiffness.json and .md.
Run: .venv/bin/python benchmarks/bench_stiffness.py [--quick] [--out DIR]
"""

import numpy as np

import cases
import harness
from morphjax.sensitivity import case_function

ANGLES = (2.0, 4.0)
STIFFNESS = ["segment.0.EA", "segment.0.GA_chord", "segment.0.GA_normal"]
OUTPUTS = ["aero.lift", "tip.position.2", "alpha"]
MAX_ITERATIONS = 8  # issue 13: one continuation step and at most 8 Newton iterations in every cell


def programs():
    """{(trim, angle, EA): zero-argument solve} of every cell, and the compile times (s) of the two case
    functions (their first calls)."""
    untrimmed = case_function(cases.hale(), STIFFNESS + ["flight.alpha"], OUTPUTS, with_status=True)
    trimmed = case_function(cases.hale(weight=250.0), STIFFNESS + ["flight.alpha", "flight.weight"], OUTPUTS,
                            with_status=True)
    run, compile_s = {}, {}
    for angle in ANGLES:
        for EA in cases.EA_VALUES:
            x = np.array([EA, EA, EA, angle])
            (y, _), first_s = harness.first_call(lambda x=x: untrimmed(x))
            compile_s.setdefault("untrimmed", first_s)
            run["untrimmed", angle, EA] = lambda x=x: untrimmed(x)
            xt = np.append(x, float(y[0]))
            _, first_s = harness.first_call(lambda xt=xt: trimmed(xt))
            compile_s.setdefault("trimmed", first_s)
            run["trimmed", angle, EA] = lambda xt=xt: trimmed(xt)
    return run, compile_s


def markdown(report):
    lines = harness.header("Newton iterations against the axial and shear stiffness (issue 13)", report)
    lines += ["HALE wing, 20 elements / 20 panels, 25 m/s; EA = GA_chord = GA_normal varied, nothing else; "
              "trimmed: to the untrimmed lift of the same cell, from alpha = that angle. Default solver settings. "
              f"Times: best of {report['rounds']} alternating rounds, through `case_function`, from the "
              f"undeformed state (compile: untrimmed {report['compile_s']['untrimmed']:.1f} s, trimmed "
              f"{report['compile_s']['trimmed']:.1f} s).\n",
              "| EA = GA (N) | " + " | ".join(f"{EA:g}" for EA in cases.EA_VALUES) + " |",
              "|---|" + "---|" * len(cases.EA_VALUES)]
    cells = {(c["trim"], c["alpha_deg"], c["EA_N"]): c for c in report["cells"]}
    for trim in ("untrimmed", "trimmed"):
        for angle in ANGLES:
            row = [cells[trim, angle, EA] for EA in cases.EA_VALUES]
            lines.append(f"| Newton iterations / steps, {angle:g} deg {trim} | "
                         + " | ".join(f"{c['newton_iterations']} / {c['continuation_steps']}" for c in row) + " |")
            lines.append(f"| best (ms), {angle:g} deg {trim} | "
                         + " | ".join(harness.ms(c["best_s"]) for c in row) + " |")
    lines += harness.targets_section(report["targets"])
    return lines


def main():
    args = harness.options(__doc__)
    rounds = 2 if args.quick else 20
    with harness.Load() as load:
        run, compile_s = programs()
        first = {}
        timings = harness.time_rounds(run, rounds, outputs=first)
    cells = []
    for key, (y, status) in first.items():
        trim, angle, EA = key
        cells.append({"trim": trim, "alpha_deg": angle, "EA_N": EA, **cases.status_row(status),
                      "lift_N": float(y[0]), "tip_z_m": float(y[1]), "alpha_solved_deg": float(y[2]),
                      **harness.strip_times(timings[key])})
    worst = max(c["newton_iterations"] for c in cells)
    steps = max(c["continuation_steps"] for c in cells)
    ok = all(c["converged"] for c in cells) and steps == 1 and worst <= MAX_ITERATIONS
    report = {"benchmark": "HALE wing, 20 elements / panels, EA = GA varied", "machine": harness.machine(),
              "load": load.record(), "rounds": rounds, "quick": args.quick, "compile_s": compile_s, "cells": cells,
              "targets": [harness.target("every cell (2 and 4 deg, untrimmed and trimmed)",
                                         f"1 continuation step, <= {MAX_ITERATIONS} Newton iterations",
                                         f"at most {worst} iterations, {steps} step(s)", ok)]}
    harness.write("stiffness", report, markdown(report), args.out)


if __name__ == "__main__":
    main()
