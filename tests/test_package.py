"""The package as a library: importing it changes nothing of the host process but JAX's float64 switch, a solve
without float64 says which setting to turn back on, the `morphjax` command runs with one OpenBLAS thread, one
XLA:CPU pool thread and XLA:CPU's faster-compiling emitters; every module declares its public names
(`__all__`) and no module imports itself back through others."""

import ast
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from morphjax import compiler
from morphjax.case import to_toml
from morphjax.studies import beams

ROOT = Path(__file__).parents[1]
# the environment of a fresh interpreter: no thread settings of this process's own
ENV = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_NUM_THREADS", "NPROC", "MPLBACKEND", "XLA_FLAGS")}
ENV["PYTHONPATH"] = str(ROOT)
SMALL = beams.cantilever(4, EI=1.0, GJ=1.0, stiff=1e4, force=[0.0, 0.0, 1e-3], moment=[0.0, 0.0, 0.0])


def run(script, *args):
    done = subprocess.run([sys.executable, "-c", textwrap.dedent(script), *args], capture_output=True, text=True,
                          env=ENV, cwd=ROOT, timeout=300)
    assert done.returncode == 0, done.stderr
    return done.stdout


def public_modules():
    """Every module of the package (the studies and the optimiser included), as dotted names."""
    names = []
    for path in sorted((ROOT / "morphjax").rglob("*.py")):
        parts = path.relative_to(ROOT).with_suffix("").parts
        names.append(".".join(parts[:-1] if parts[-1] == "__init__" else parts))
    return names


def test_import_leaves_the_environment_and_matplotlib_alone():
    """Importing morphjax and every one of its modules leaves os.environ and matplotlib's backend setting as
    they were (an `os.environ.setdefault` or a `matplotlib.use` at import would show), and turns float64 on."""
    out = run("""
        import importlib, json, os, sys
        import matplotlib
        environ, backend = dict(os.environ), dict.__getitem__(matplotlib.rcParams, "backend")
        import jax
        for name in sys.argv[1:]:
            importlib.import_module(name)
        print(json.dumps({"environ": dict(os.environ) == environ,
                          "changed": sorted(set(os.environ.items()) ^ set(environ.items())),
                          "backend": dict.__getitem__(matplotlib.rcParams, "backend") == backend,
                          "x64": jax.config.jax_enable_x64}))
        """, *public_modules())
    result = json.loads(out)
    assert result["environ"], result["changed"]
    assert result["backend"] and result["x64"]


def test_a_solve_without_float64_names_the_setting():
    """With jax_enable_x64 turned off after import, a solve stops before solving with a message naming the
    setting; turned back on, the same case solves. In a process of its own: run in the test process, the
    switch left something of float32 behind (a later sweep of test_grid.py in the same process started from
    it and converged 1e-9 away from a fresh process's answer, beyond that test's 1e-12)."""
    out = run("""
        import jax, json, sys
        from morphjax.api import solve_case
        case = json.loads(sys.argv[1])
        jax.config.update("jax_enable_x64", False)
        try:
            solve_case(case)
        except RuntimeError as exc:
            print("refused:", exc)
        jax.config.update("jax_enable_x64", True)
        print("converged:", solve_case(case)["converged"])
    """, json.dumps(SMALL))
    assert "refused: " in out and "jax_enable_x64" in out.split("refused: ")[1].splitlines()[0]
    assert "converged: True" in out


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2,
                    reason="one core: the library process has one thread of each too, nothing to tell apart")
def test_the_command_runs_with_one_thread_and_the_fast_compiling_emitters(tmp_path):
    """After a solve, SciPy's OpenBLAS (JAX's CPU LAPACK) and XLA:CPU's intra-op pool (its threads are named
    tf_XLAEigen) have one thread each in the `morphjax` command's process and more in a library process of the
    same environment (so the test can tell); the command's XLA_FLAGS ask for XLA:CPU's faster-compiling
    emitters (`compiler.FLAG`, which XLA knew: it aborts on a flag it does not know), the library's do not."""
    (tmp_path / "small.toml").write_text(to_toml(SMALL))
    script = """
        import ctypes, os, sys
        from pathlib import Path
        if sys.argv[1] == "cli":
            from morphjax import cli
            assert cli.main(["solve", sys.argv[2]]) == 0
        else:
            import morphjax
            assert morphjax.solve_case(morphjax.load_case(sys.argv[2]))["converged"]
        lib = next(line.split()[-1] for line in open("/proc/self/maps") if "libscipy_openblas" in line)
        print("flags", repr(os.environ.get("XLA_FLAGS", "")))
        print("blas", ctypes.CDLL(lib).scipy_openblas_get_num_threads())
        print("pool", sum(t.read_text().strip() == "tf_XLAEigen" for t in Path("/proc/self/task").glob("*/comm")))
        """
    out = {mode: run(script, mode, str(tmp_path / "small.toml")).splitlines()[-3:] for mode in ("cli", "library")}
    threads = {mode: [int(line.split()[-1]) for line in lines[1:]] for mode, lines in out.items()}
    assert threads["cli"] == [1, 1] and min(threads["library"]) > 1, threads
    assert compiler.FLAG in out["cli"][0] and compiler.FLAG not in out["library"][0], out


def test_one_thread_sets_the_pool_and_blas_before_the_backend_starts_and_warns_after():
    """`compiler.one_thread()` sets NPROC and OPENBLAS_NUM_THREADS to 1 where the environment does not set them
    (a value it gives is kept) and says True; once JAX's backend has started it changes nothing, says False and
    warns why."""
    out = run("""
        import os, warnings
        os.environ["OPENBLAS_NUM_THREADS"] = "3"
        from morphjax import compiler
        assert compiler.one_thread() and compiler.one_thread()
        print(os.environ["NPROC"], os.environ["OPENBLAS_NUM_THREADS"])
        import jax.numpy as jnp
        jnp.ones(2).block_until_ready()
        del os.environ["NPROC"]
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            print(compiler.one_thread(), "NPROC" in os.environ, str(caught[0].message))
        """)
    first, late = out.splitlines()
    assert first == "1 3"
    assert late.startswith("False False one_thread: JAX's backend has already started"), late


def test_fast_compile_sets_the_flag_before_the_backend_starts_and_warns_after():
    """`compiler.fast_compile()` adds its flag to XLA_FLAGS once (kept with the flags already there) and says
    True; once JAX's backend has started it changes nothing, says False and warns why."""
    out = run("""
        import os, warnings
        os.environ["XLA_FLAGS"] = "--xla_cpu_enable_fast_math=false"
        from morphjax import compiler
        assert compiler.fast_compile() and compiler.fast_compile()
        print(os.environ["XLA_FLAGS"])
        import jax.numpy as jnp
        jnp.ones(2).block_until_ready()
        os.environ["XLA_FLAGS"] = ""
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            print(compiler.fast_compile(), repr(os.environ["XLA_FLAGS"]), str(caught[0].message))
        """)
    flags, late = out.splitlines()
    assert flags == "--xla_cpu_enable_fast_math=false " + compiler.FLAG
    assert late.startswith("False '' fast_compile: JAX's backend has already started"), late


def module_imports(name):
    """The package modules that module `name` imports at its top level (not inside functions): `import a.b`,
    `from a import b` (b a module, else a), `from . import x` and `from .x import y`."""
    path = ROOT / (name.replace(".", "/") + ("/__init__.py" if (ROOT / name.replace(".", "/")).is_dir() else ".py"))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")
                base = ".".join(parts[:len(parts) - node.level + 1] + ([base] if base else []))
            found |= {f"{base}.{a.name}" if f"{base}.{a.name}" in MODULES else base for a in node.names}
    return {m for m in found if m in MODULES and m != name}


MODULES = set(public_modules())


def test_no_import_circle():
    """The graph of top-level imports between the package's modules has no cycle (a depth-first search that
    meets a module still on its stack names the circle)."""
    graph = {m: module_imports(m) for m in MODULES}
    assert graph["morphjax.optimize.driver"] >= {"morphjax.optimize.problem", "morphjax.optimize.augmented_lagrangian"}
    done, stack = set(), []

    def visit(m):
        if m in stack:
            raise AssertionError("import circle: " + " -> ".join(stack[stack.index(m):] + [m]))
        if m not in done:
            stack.append(m)
            for n in sorted(graph[m]):
                visit(n)
            stack.pop()
            done.add(m)

    for m in sorted(graph):
        visit(m)


def test_every_module_declares_its_public_names():
    """Every module has an `__all__` whose names it defines, and `from morphjax import *` gives the package's
    `__all__` (all of them imported in one fresh interpreter)."""
    out = run("""
        import importlib, json, sys
        missing = {}
        for name in sys.argv[1:]:
            module = importlib.import_module(name)
            names = getattr(module, "__all__", None)
            missing[name] = None if names is None else [n for n in names if not hasattr(module, n)]
        star = {}
        exec("from morphjax import *", star)
        import morphjax
        print(json.dumps({"missing": missing, "star": sorted(set(star) - {"__builtins__"}),
                          "all": sorted(morphjax.__all__)}))
        """, *sorted(MODULES))
    result = json.loads(out)
    assert {m for m, names in result["missing"].items() if names is None} == set(), "modules without __all__"
    assert all(names == [] for names in result["missing"].values()), result["missing"]
    assert result["star"] == result["all"] and "solve_case" in result["star"]
