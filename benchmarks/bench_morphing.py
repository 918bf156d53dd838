"""Morphing benchmark (issues 5 and 13): two trimmed morphed HALE wings, the morphing benchmark's (16 elements,
trimmed to 200 N, one fold, one sheared and one twisted segment) and issue 13's folded wing (20 elements,
trimmed to 250 N, one fold of -30 deg at node 15), with the case file's default solver settings. Per wing:
the compiled trimmed solve (`equilibrium.solve`, from the undeformed state, morphing stage included) and
`solve_case` (compiled, without the energy path), timed in alternating rounds (`harness`); and a 20-point
actuation-energy path of the morphing benchmark's wing. Writes benchmarks/results/morphing.json and .md.
Run: .venv/bin/python benchmarks/bench_morphing.py [--quick] [--out DIR]
"""

import numpy as np

import cases
import harness
from morphjax import actuation_energy, solve_case

WINGS = {"morphing": (cases.MORPHING, cases.MORPHING_TITLE), "folded": (cases.FOLDED, cases.FOLDED_TITLE)}
MAX_ITERATIONS = 15  # issue 13: in all, the morphing stage included
MAX_SOLVE_S = 0.020  # issue 13: the morphing benchmark's trimmed morphed solve
MAX_SOLVE_CASE_RATIO = 2.0  # issue 13: solve_case (compiled, no energy path) / compiled solve


def programs():
    run, rows = {}, {}
    for key, (case, title) in WINGS.items():
        run[f"{key} solve"], compile_s, sol = cases.compiled_solve(case)
        rows[f"{key} solve"] = {"wing": title, "what": "compiled trimmed solve", "compile_s": compile_s,
                                **cases.status_row(sol.status), "alpha_deg": float(np.degrees(sol.state.alpha)),
                                "lift_N": float(sol.aero.lift)}
        run[f"{key} solve_case"] = lambda case=case: solve_case(case)
        rows[f"{key} solve_case"] = {"wing": title, "what": "`solve_case` (no energy path)"}
    run["energy path"] = lambda: actuation_energy(cases.MORPHING, points=20)
    rows["energy path"] = {"wing": cases.MORPHING_TITLE, "what": "20-point actuation-energy path"}
    return run, rows


def targets(rows, loaded):
    out = []
    for key, (_, title) in WINGS.items():
        r = rows[f"{key} solve"]
        out.append(harness.target(f"{title}: Newton iterations in all", f"<= {MAX_ITERATIONS}",
                                  f"{r['newton_iterations']} ({r['continuation_steps']} step(s))",
                                  r["converged"] and r["newton_iterations"] <= MAX_ITERATIONS))
    r = rows["morphing solve"]["best_s"]
    out.append(harness.target("the morphing benchmark's trimmed morphed solve", f"<= {harness.ms(MAX_SOLVE_S)} ms",
                              f"{harness.ms(r)} ms", r <= MAX_SOLVE_S, loaded))
    for key, (_, title) in WINGS.items():
        r = rows[f"{key} solve_case"]["best_s"] / rows[f"{key} solve"]["best_s"]
        out.append(harness.target(f"{title}: `solve_case` (compiled, no energy path) / compiled solve",
                                  f"<= {MAX_SOLVE_CASE_RATIO:g}", f"{r:.2f}", r <= MAX_SOLVE_CASE_RATIO, loaded))
    return out


def markdown(report):
    lines = harness.header("Morphing benchmark", report)
    lines += [f"Every program compiled (run) once, then timed in alternating rounds ({report['rounds']} rounds); "
              "default solver settings.\n",
              "| wing | what | compile (s) | best (ms) | median (ms) | Newton its | steps | alpha (deg) |",
              "|---|---|---|---|---|---|---|---|"]
    for r in report["rows"]:
        alpha = r.get("alpha_deg")
        lines.append(f"| {r['wing']} | {r['what']} | {r['compile_s']:.1f} | {harness.ms(r['best_s'])} | "
                     f"{harness.ms(r['median_s'])} | {r.get('newton_iterations', '-')} | "
                     f"{r.get('continuation_steps', '-')} | {'-' if alpha is None else f'{alpha:.3f}'} |")
    lines += harness.targets_section(report["targets"])
    return lines


def main():
    args = harness.options(__doc__)
    rounds = 2 if args.quick else 10
    with harness.Load() as load:
        run, rows = programs()
        first = {}
        timings = harness.time_rounds(run, rounds, outputs=first)
    harness.add_timings(rows, timings)
    rows["energy path"]["path"] = first["energy path"]
    report = {"machine": harness.machine(), "load": load.record(), "rounds": rounds, "quick": args.quick,
              "rows": list(rows.values())}
    report["targets"] = targets(rows, load.loaded)
    harness.write("morphing", report, markdown(report), args.out)


if __name__ == "__main__":
    main()
