"""Notebook benchmark (issue 16: each notebook under about 90 s here): every notebook in notebooks/ run top to
bottom as a user's first run, in a fresh kernel with an empty compilation cache of its own (nbclient), wall
time from the kernel's start to the last cell. The design notebook reads a finished `morphjax winglet --quick`
run (MORPHJAX_WINGLET_DIR), which this benchmark makes first and times apart. Writes
benchmarks/results/notebooks.json and .md.
Run: .venv/bin/python benchmarks/bench_notebooks.py [--quick] [--out DIR]
"""

import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import harness
import nbformat
from nbclient import NotebookClient

ROOT = Path(__file__).parent.parent
TARGET_S = 90.0  # issue 16: "under about 90 seconds here"


def run_notebook(path, tmp, env):
    """Wall time (s) of one notebook run top to bottom in a copy in `tmp`, with the environment `env`."""
    copy = Path(shutil.copy(path, tmp))
    nb = nbformat.read(copy, as_version=4)
    saved = dict(os.environ)
    os.environ.update(env)  # the kernel inherits this process's environment
    try:
        t0 = time.perf_counter()
        NotebookClient(nb, timeout=900, kernel_name="python3", resources={"metadata": {"path": str(tmp)}}).execute()
        return time.perf_counter() - t0
    finally:
        os.environ.clear()
        os.environ.update(saved)


def main():
    args = harness.options(__doc__)
    notebooks = sorted((ROOT / "notebooks").glob("*.ipynb"))[:1 if args.quick else None]
    report = {"machine": harness.machine(), "notebooks": {}}
    with harness.Load() as load, tempfile.TemporaryDirectory() as tmp:
        study = Path(tmp, "winglet")
        if not args.quick:  # (--quick runs the first notebook only)
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "morphjax.cli", "winglet", "--quick", "-o", str(study)], check=True,
                           cwd=ROOT, env={**os.environ, "MORPHJAX_CACHE": "off"}, stdout=subprocess.DEVNULL,
                           stderr=subprocess.DEVNULL)
            report["winglet_quick_s"] = time.perf_counter() - t0
        for path in notebooks:
            folder = Path(tmp, path.stem)
            folder.mkdir()
            env = {"MORPHJAX_CACHE": str(folder / "cache"), "MORPHJAX_WINGLET_DIR": str(study),
                   "PYTHONPATH": os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH")) if p)}
            with harness.Load() as own:
                wall = run_notebook(path, folder, env)
            report["notebooks"][path.stem] = {"wall_s": wall, "load": own.record()}
    report["load"] = load.record()
    lines = harness.header("Notebook benchmark: each notebook top to bottom, a fresh kernel, an empty cache", report)
    lines += ["| notebook | wall (s), compilation included | load before / after (1 min) |", "|---|---|---|"]
    for name, r in report["notebooks"].items():
        lines.append(f"| {name} | {r['wall_s']:.0f} | {r['load']['before'][0]:.2f} / {r['load']['after'][0]:.2f} |")
    slowest = max(r["wall_s"] for r in report["notebooks"].values())
    lines += ["", f"Target (issue 16): each under about {TARGET_S:.0f} s; the slowest took {slowest:.0f} s."]
    if not args.quick:
        lines[-1] += (f" The design notebook read a `morphjax winglet --quick` run made first "
                      f"({report['winglet_quick_s']:.0f} s); without MORPHJAX_WINGLET_DIR it runs that study itself.")
    harness.write("notebooks", report, lines, args.out)


if __name__ == "__main__":
    main()
