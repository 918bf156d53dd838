"""Start-up benchmark (issue 16): `morphjax solve CASE` as a user runs it, each run a fresh process, wall time
from the command to its exit. For a 4-element cantilever and the HALE wing (20 elements, trimmed): with an
empty persistent compilation cache (first run: compiles and stores), the same command again (reads the
cache), and with `--no-cache`; beside them `python -c "import morphjax"` (the floor). Target (issue 16): a
repeated `morphjax solve` of the same mesh starts in about 2 s. Writes benchmarks/results/startup.json, .md.
Run: .venv/bin/python benchmarks/bench_startup.py [--quick] [--out DIR]
"""

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import harness
from morphjax.case import to_toml
from morphjax.studies import beams, hale

CASES = {"cantilever, 4 elements": beams.cantilever(4, EI=1.0, GJ=1.0, stiff=1e4, force=[0.0, 0.0, 2.0],
                                                   moment=[0.0, 0.0, 0.0]),
         "HALE wing, 20 elements, trimmed": hale.case(alpha=1.0, elements=20, weight=250.0)}
TARGET_S = 2.0  # issue 16: "about 2 s"


def wall(argv, env):
    t0 = time.perf_counter()
    subprocess.run(argv, check=True, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0


def main():
    args = harness.options(__doc__)
    repeats = 1 if args.quick else 3
    report, rows = {"machine": harness.machine(), "cases": {}}, []
    with harness.Load() as load, tempfile.TemporaryDirectory() as tmp:
        env = {**os.environ, "MORPHJAX_CACHE": "off"}
        floor = min(wall([sys.executable, "-c", "import morphjax"], env) for _ in range(repeats))
        report["import_s"] = floor
        for name, case in CASES.items():
            path = Path(tmp, "case.toml")
            path.write_text(to_toml(case))
            times = {"first": [], "repeated": [], "no_cache": []}
            for r in range(repeats):
                env = {**os.environ, "MORPHJAX_CACHE": str(Path(tmp, f"cache-{name[:4]}-{r}"))}
                command = [sys.executable, "-m", "morphjax.cli", "solve", str(path)]
                times["first"].append(wall(command, env))
                times["repeated"].append(wall(command, env))
                times["no_cache"].append(wall([sys.executable, "-m", "morphjax.cli", "--no-cache", "solve",
                                               str(path)], env))
            report["cases"][name] = {k: {"best_s": min(v), "times_s": v} for k, v in times.items()}
            best = report["cases"][name]
            rows.append(f"| {name} | {best['first']['best_s']:.1f} | {best['repeated']['best_s']:.1f} | "
                        f"{best['no_cache']['best_s']:.1f} |")
    report["load"] = load.record()
    repeated = max(c["repeated"]["best_s"] for c in report["cases"].values())
    lines = harness.header("Start-up benchmark: `morphjax solve`, a fresh process each run", report)
    lines += [f"`python -c \"import morphjax\"`: {floor:.1f} s (best of {repeats}).\n",
              "| case | first run, empty cache (s) | repeated run, cache read (s) | `--no-cache` (s) |",
              "|---|---|---|---|", *rows, "",
              f"Target (issue 16): a repeated run starts in about {TARGET_S:.0f} s; measured at most "
              f"{repeated:.1f} s (best of {repeats}, wall time of the whole command)."]
    harness.write("startup", report, lines, args.out)


if __name__ == "__main__":
    main()
