"""The one benchmark harness of `benchmarks/bench_*.py`: the machine and load record, a timer that runs every
callable once first (compilation) and then times them in alternating rounds, the `loaded` verdict, the
targets table, and the JSON + Markdown writers (atomic, `morphjax.io`).

Timing: `time_rounds` calls each callable once (its first call: tracing and compilation for a JAX program),
then `rounds` times in turn, A B C, C B A, A B C, ..., so that every callable sees the same machine state;
each call ends with `jax.block_until_ready`. Reported: best (the minimum, the cleanest figure when other
processes share the CPU) and median wall time, process CPU time, and compile = first call - best.

Loaded: the 1-minute load average is read before and after a benchmark; the run is *loaded* when the load
of other work exceeds `LOADED_PER_CORE` (0.5) per core, i.e. more than half the cores were busy on average
with something else: before, the load average itself; after, the load average less the benchmark's own
share of it (its CPU time over its wall time u, children included, which adds u (1 - exp(-t / 60 s)) to the
1-minute average after t seconds). A loaded run's ratios against another code are not published (its
Markdown says "loaded machine: ratio not published"): two codes slow down unequally under load
(OpenAeroStruct's thread hand-offs more than a jitted solve), as issue 13 measured.

Every benchmark takes `--quick` (few repeats, small sizes: a check that it runs, whose numbers are not
results) and `--out DIR` (default `benchmarks/results`; with --quick a temporary folder, so that a check
never overwrites the published tables).
"""

import argparse
import ctypes
import math
import os
import platform
import statistics
import tempfile
import time
from pathlib import Path

import jax

from morphjax.io import write_json, write_text

RESULTS = Path(__file__).parent / "results"
LOADED_PER_CORE = 0.5


def options(description, argv=None, **extra):
    """Parsed command line of a benchmark: quick (bool), out (Path); extra: {flag: help} of more boolean
    flags (e.g. {"--skip-full": "..."})."""
    parser = argparse.ArgumentParser(description=description.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="few repeats and sizes: check that it runs "
                        "(writes to a temporary folder unless --out is given)")
    parser.add_argument("--out", type=Path, default=None, help=f"results folder (default {RESULTS})")
    for flag, text in extra.items():
        parser.add_argument(flag, action="store_true", help=text)
    args = parser.parse_args(argv)
    if args.out is None:
        args.out = Path(tempfile.gettempdir()) / "morphjax-bench-quick" if args.quick else RESULTS
    return args


def machine():
    """CPU model, cores, platform, Python, jax and its devices."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next((ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")), cpu)
    except OSError:
        pass
    devices = jax.devices()
    return {"cpu": cpu, "cores": os.cpu_count(), "platform": platform.platform(),
            "python": platform.python_version(), "jax": jax.__version__, "backend": jax.default_backend(),
            "devices": len(devices)}


def describe(m):
    return (f"{m['cpu']}, {m['cores']} cores, {m['platform']}; Python {m['python']}, jax {m['jax']} "
            f"({m['devices']} x {m['backend']})")


def _cpu_s():
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


class Load:
    """The load record of a benchmark: `with Load() as load: ...`; then load.record() is {"before": [1, 5,
    15-minute load averages], "after": [...], "own": this run's share of the 1-minute average after it,
    "threshold": LOADED_PER_CORE x cores, "loaded": bool} (see the module docstring)."""

    def __enter__(self):
        self.before, self.after, self.own = list(os.getloadavg()), None, 0.0
        self._t, self._cpu = time.perf_counter(), _cpu_s()
        return self

    def __exit__(self, *exc):
        self.after = list(os.getloadavg())
        wall = time.perf_counter() - self._t
        self.own = (_cpu_s() - self._cpu) / wall * (1.0 - math.exp(-wall / 60.0)) if wall > 0 else 0.0
        return False

    @property
    def threshold(self):
        return LOADED_PER_CORE * (os.cpu_count() or 1)

    @property
    def loaded(self):
        return self.before[0] > self.threshold or (self.after is not None and
                                                   self.after[0] - self.own > self.threshold)

    def record(self):
        return {"before": self.before, "after": self.after, "own": self.own, "threshold": self.threshold,
                "loaded": self.loaded}


def load_line(record):
    """One Markdown line: the 1-minute load before and after (and this run's share of it), and the verdict."""
    verdict = "**loaded machine**" if record["loaded"] else "quiet"
    return (f"Load average (1 min) before / after: {record['before'][0]:.2f} / {record['after'][0]:.2f}, of "
            f"which this run {record['own']:.2f} (other work above {record['threshold']:.2f}: loaded): {verdict}")


def time_rounds(callables, rounds, setup=None, outputs=None):
    """Time the zero-argument `callables` ({name: fn}) in alternating rounds after one first call each.
    setup: {name: fn} run untimed before each call of that name (e.g. resetting a solver's state);
    outputs: a dict that receives {name: what the first call returned}.
    Returns {name: {"first_s", "compile_s", "best_s", "median_s", "cpu_best_s", "cpu_median_s", "rounds",
    "times_s"}} (seconds; compile_s = first call - best)."""
    setup = setup or {}
    outputs = {} if outputs is None else outputs
    names = list(callables)
    wall = {n: [] for n in names}
    cpu = {n: [] for n in names}
    first = {}
    for n in names:
        first[n], _, outputs[n] = _call(callables[n], setup.get(n))
    for r in range(rounds):
        for n in names if r % 2 == 0 else reversed(names):
            w, c, _ = _call(callables[n], setup.get(n))
            wall[n].append(w)
            cpu[n].append(c)
    return {n: {"first_s": first[n], "compile_s": max(first[n] - min(wall[n]), 0.0), "best_s": min(wall[n]),
                "median_s": statistics.median(wall[n]), "cpu_best_s": min(cpu[n]),
                "cpu_median_s": statistics.median(cpu[n]), "rounds": rounds, "times_s": wall[n]} for n in names}


def aot(jitted, *args):
    """(jitted.lower(*args).compile(), its compile time s): a jitted function compiled ahead of time (static
    arguments among args are bound)."""
    t0 = time.perf_counter()
    compiled = jitted.lower(*args).compile()
    return compiled, time.perf_counter() - t0


def add_timings(rows, timings):
    """Put each `time_rounds` entry (without its list of times) into the row of the same name, keeping what
    the row already says (e.g. an ahead-of-time compile time)."""
    for name, row in rows.items():
        row |= {k: v for k, v in strip_times(timings[name]).items() if k not in row}


def first_call(fn):
    """(fn(), its wall time in s): the first call of a JAX program, i.e. its tracing and compilation (and one
    run)."""
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn())
    return out, time.perf_counter() - t0


def _call(fn, setup):
    if setup is not None:
        setup()
    c0, t0 = time.process_time(), time.perf_counter()
    out = jax.block_until_ready(fn())
    return time.perf_counter() - t0, time.process_time() - c0, out


def ms(seconds):
    return f"{1e3 * seconds:.1f}" if seconds is not None else "-"


def ratio(slow, fast, loaded):
    """slow / fast, or None on a loaded machine (not published) or where either is missing."""
    return None if loaded or slow is None or fast is None else slow / fast


def target(what, bar, measured, met, loaded=False, comparative=False):
    """A row of the targets table: {"target", "bar", "measured", "status"}. comparative: a ratio against
    another code, not published on a loaded machine; an absolute time is published with the load said."""
    if comparative and loaded:
        measured, status = "loaded machine: ratio not published", "-"
    elif met is None:
        status = "not measured"
    else:
        status = ("met" if met else "not met") + (" (loaded machine)" if loaded else "")
    return {"target": what, "bar": bar, "measured": measured, "status": status}


def targets_section(rows, issue=13, note=None):
    """Markdown lines of the targets table of an issue, after a note (e.g. that the reference code is absent)."""
    lines = [f"\n{note}"] if note else []
    lines += [f"\n## Targets (issue {issue})\n", "| target | bar | measured | met? |", "|---|---|---|---|"]
    return lines + [f"| {r['target']} | {r['bar']} | {r['measured']} | {r['status']} |" for r in rows]


def header(title, report):
    """The first Markdown lines of a benchmark: title, machine, load."""
    return [f"# {title}\n", f"Machine: {describe(report['machine'])}.\n", load_line(report["load"]) + ".\n"]


def write(name, report, lines, out):
    """Write out/name.json (the report, NaN as null) and out/name.md (the lines), atomically; print the
    Markdown."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / f"{name}.json", report)
    text = "\n".join(lines) + "\n"
    write_text(out / f"{name}.md", text)
    print(text)
    print(f"written: {out / name}.json, .md")


def strip_times(timing):
    """A `time_rounds` entry without its list of every call's time (for compact JSON)."""
    return {k: v for k, v in timing.items() if k != "times_s"}


def _openblas_libs():
    """(path, set_num_threads, get_num_threads) of each OpenBLAS copy loaded in this process (numpy's and
    scipy's wheels each bundle one; jaxlib's CPU LAPACK kernels call scipy's)."""
    try:
        with open("/proc/self/maps") as f:
            paths = sorted({ln.split()[-1] for ln in f if "openblas" in ln.lower() and ".so" in ln})
    except OSError:
        return []
    libs = []
    for path in paths:
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        names = [f"{base}_{what}_num_threads{suffix}" for suffix in ("64_", "", "_")
                 for base in ("scipy_openblas", "openblas") for what in ("set", "get")]
        found = [n for n in names if hasattr(lib, n)]
        setter = next((getattr(lib, n) for n in found if "_set_" in n), None)
        getter = next((getattr(lib, n) for n in found if "_get_" in n), None)
        if setter is not None and getter is not None:
            setter.argtypes = [ctypes.c_int]
            libs.append((path, setter, getter))
    return libs


def blas_threads_now():
    """{library path: thread count} of the loaded OpenBLAS copies."""
    return {path: int(getter()) for path, _, getter in _openblas_libs()}


class blas_threads:
    """Context manager: run with `n` OpenBLAS threads in every loaded OpenBLAS, restoring the previous
    counts on exit; n=None changes nothing. On a shared 2-core machine OpenBLAS's default of one thread
    per core makes OpenAeroStruct 2-3 times slower (thread hand-offs in the small vector operations of its
    block Gauss-Seidel), so comparisons run with 1 thread, the same for both codes."""

    def __init__(self, n=1):
        self.n, self.saved = n, []

    def __enter__(self):
        if self.n is not None:
            for _, setter, getter in _openblas_libs():
                self.saved.append((setter, int(getter())))
                setter(int(self.n))
        return self

    def __exit__(self, *exc):
        for setter, n in self.saved:
            setter(n)
        self.saved = []
        return False
