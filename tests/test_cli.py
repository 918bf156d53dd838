"""The `morphjax` command: every bad input ends in one line naming the key and exit code 2 before any
solve; results are written atomically; validity warnings reach the JSON; interrupted sweeps resume exactly."""

import json
import os
import random
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

from morphjax.case import MAX_ELEMENTS, to_toml
from morphjax.studies import beams
from test_fuzz import TINY, clean_refusal, run

SCRIPT = Path(sys.executable).with_name("morphjax")  # the installed console script
ENV = {**os.environ, "PYTHONPATH": str(Path(__file__).parents[1])}


def write(path, case):
    path.write_text(to_toml(case))
    return str(path)


@pytest.mark.parametrize("make,expected", [
    (lambda d: d / "missing.toml", "missing.toml: no such file"),
    (lambda d: d, "is a directory"),
    (lambda d: (d / "bin.toml").write_bytes(bytes(range(256))) and d / "bin.toml", "not a text (UTF-8) file"),
    (lambda d: (d / "bad.toml").write_text("[[segment]\nend = [0, 1, 0]\n") and d / "bad.toml", "not valid TOML"),
    (lambda d: (d / "nul.toml").write_text("title = 'a\x00b'\n") and d / "nul.toml", "not valid TOML"),
])
def test_unreadable_case_files(tmp_path, make, expected):
    """A missing file, a directory, a binary file, malformed TOML: exit 2, one line, no traceback (before:
    FileNotFoundError, IsADirectoryError and UnicodeDecodeError tracebacks with exit 1)."""
    path = str(make(tmp_path))
    for command in ("solve", "check"):
        code, out, err = run([command, path])
        clean_refusal(code, err, where=path)
        assert expected in err


@pytest.mark.parametrize("edit,expected", [
    (lambda c: c["segment"][0].update(EA="1e9"),
     "segment.0.EA: must be a number or a list [root, tip] of two numbers, got '1e9'"),
    (lambda c: c["load"][0].update(follower=1), "load.0.follower"),
    (lambda c: c["load"][0].update(force=[0.0, "1", 0.0]), "load.0.force.1: must be a number, not str '1'"),
    (lambda c: c["segment"][0].update(elements=10**9), f"segment.0.elements: Input should be less than or equal "
                                                       f"to {MAX_ELEMENTS}"),
    (lambda c: c["segment"].extend([{"end": [0.0, 2.0 + k, 0.0], "elements": MAX_ELEMENTS, "EA": 1.0,
                                     "GA_chord": 1.0, "GA_normal": 1.0, "GJ": 1.0, "EI_flap": 1.0, "EI_edge": 1.0}
                                    for k in range(2)]), f"more than the limit of {MAX_ELEMENTS}"),
    (lambda c: c["solver"].update(steps=10**8), "solver.steps: at most"),
    (lambda c: c.update(flight={"speed": 10.0, "density": 1.0, "altitude": 1000.0}),
     "flight: give either density or altitude, not both"),
    (lambda c: c.update(flight={"speed": 400.0, "altitude": 11000.0}), "not subsonic"),  # Mach from ISA
    (lambda c: c["segment"][0].update(end=[0.0, 1e308, 1e308]), "segment.0: coordinates too large"),
    (lambda c: c["segment"][0].update(up=[0.0, 1.0, 0.0]), "segment.0.up: parallel to the beam axis"),
])
def test_bad_values_are_refused_before_solving(tmp_path, edit, expected):
    """Wrong types (strings or booleans for numbers), huge element counts and solver steps (which would hang
    the solver), conflicting keys, a supersonic ISA Mach, overflowing coordinates: exit 2 naming the key."""
    case = json.loads(json.dumps(TINY))
    edit(case)
    code, out, err = run(["solve", write(tmp_path / "case.toml", case), "-o", str(tmp_path / "r.json")])
    clean_refusal(code, err)
    assert expected in err and not (tmp_path / "r.json").exists()


def test_command_line_errors(tmp_path):
    """--sensitivities without outputs, an unknown output or input, an output folder that does not exist:
    exit 2 before solving (no result file)."""
    path = write(tmp_path / "case.toml", TINY)
    out = str(tmp_path / "r.json")
    code, _, err = run(["solve", path, "-o", out, "--sensitivities", "segment.0.GJ"])
    assert code == 2 and "needs the outputs after --" in err
    code, _, err = run(["solve", path, "-o", out, "--sensitivities", "segment.0.GJ", "--", "tip.bogus"])
    clean_refusal(code, err)
    assert "tip.bogus: no output 'bogus'" in err
    code, _, err = run(["solve", path, "-o", out, "--sensitivities", "segment.0.XX", "--", "tip.twist"])
    clean_refusal(code, err)
    assert "segment.0.XX" in err and not Path(out).exists()
    code, _, err = run(["solve", path, "-o", str(tmp_path / "no" / "r.json")])
    assert code == 2 and "the folder" in err and "does not exist" in err
    code, _, err = run(["frobnicate"])
    assert code == 2 and "invalid choice" in err


def test_large_strain_warns_in_the_json(tmp_path):
    """The 1 m cantilever with EA = 1e7 and a 1e9 N tip force "converged" to an axial strain of 100 without a
    word; now the result (and the JSON) says so, and a moderate load (strains 1e-6) gives no warning."""
    big = beams.cantilever(4, EI=1.0, GJ=1.0, stiff=1e7, force=[0.0, 0.0, 1e9], moment=[0.0, 0.0, 0.0])
    out = tmp_path / "r.json"
    code, _, err = run(["solve", write(tmp_path / "case.toml", big), "-o", str(out)])
    result = json.loads(out.read_text())
    assert code == 0 and result["converged"]
    assert any(w.startswith("axial strain up to 100") for w in result["warnings"]), result["warnings"]
    assert "warning: axial strain" in err
    small = json.loads(json.dumps(big))
    small["load"][0]["force"] = [0.0, 0.0, 1.0]
    code, _, err = run(["solve", write(tmp_path / "case.toml", small), "-o", str(out)])
    assert code == 0 and json.loads(out.read_text())["warnings"] == [] and "warning" not in err


def test_result_file_is_replaced_atomically(tmp_path, monkeypatch):
    """The JSON goes to a temporary file in the same folder and is renamed over the target: a write that
    fails halfway leaves the previous result whole and no temporary file behind."""
    from morphjax import io

    out = tmp_path / "r.json"
    io.write_json(out, {"converged": True, "x": [1.0, float("nan")]})
    assert json.loads(out.read_text()) == {"converged": True, "x": [1.0, None]}  # standard JSON, no NaN token
    assert oct(out.stat().st_mode & 0o777) == oct(0o666 & ~io._umask())

    def broken(obj):
        raise OSError("disk full")

    monkeypatch.setattr(io.json, "dumps", lambda *a, **k: '{"half": ' + broken(None))
    with pytest.raises(OSError):
        io.write_json(out, {"converged": False})
    assert json.loads(out.read_text())["converged"] is True and sorted(p.name for p in tmp_path.iterdir()) == ["r.json"]


def test_installed_script(tmp_path):
    """The console script itself (a real subprocess): `validate --help`, `check`, the clean refusals, and a
    failed solve's exit status 1, printed summary and partial result."""
    assert SCRIPT.exists(), SCRIPT
    done = subprocess.run([SCRIPT, "validate", "--help"], capture_output=True, text=True, env=ENV, timeout=120)
    assert done.returncode == 0 and "--output" in done.stdout
    path = write(tmp_path / "case.toml", TINY)
    done = subprocess.run([SCRIPT, "check", path], capture_output=True, text=True, env=ENV, timeout=120)
    assert done.returncode == 0 and "valid case" in done.stdout
    for args in (["solve", str(tmp_path / "missing.toml")], ["solve", str(tmp_path)], ["check", sys.executable]):
        done = subprocess.run([SCRIPT, *args], capture_output=True, text=True, env=ENV, timeout=120)
        assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr
        assert len(done.stderr.strip().splitlines()) == 1 and done.stderr.startswith("morphjax: ")
    # a solve that stops partway, through a pipe (buffered: PYTHONUNBUFFERED unset): the process leaves with
    # `os._exit` (`cli.run`), so this checks that its exit status, its flushed output and its partial result get out
    case = json.loads(json.dumps(TINY)) | {"solver": {"steps": 1, "max_iterations": 2}}
    case["load"][0]["force"] = [0.0, 0.0, 50.0]
    out = tmp_path / "partial.json"
    buffered = {k: v for k, v in ENV.items() if k != "PYTHONUNBUFFERED"}
    done = subprocess.run([SCRIPT, "solve", write(tmp_path / "hard.toml", case), "-o", out], capture_output=True,
                          text=True, env=buffered, timeout=300)
    assert done.returncode == 1, done.stderr
    assert "NOT converged" in done.stdout and done.stdout.rstrip().splitlines()[-1].startswith("  root moment")
    assert "reached load level" in done.stderr
    assert json.loads(out.read_text())["converged"] is False


CHILD = """
import sys
import jax.numpy as jnp
import numpy as np
import morphjax

def f(p):  # a cheap point function with a large output, so that the checkpoint writes take most of the time
    return jnp.sin(p[0] * jnp.arange(1.0, 3001.0)) * p[1]

points = np.stack([np.linspace(0.0, 1.0, 150), np.linspace(1.0, 2.0, 150)], axis=1)
out = morphjax.sweep(f, points, chunk_size=1, progress=False, checkpoint=sys.argv[1])
np.save(sys.argv[2], out)
"""


def _chunks_done(path):
    """How many chunks a checkpoint holds (0 before the first is written); it is replaced atomically."""
    try:
        with zipfile.ZipFile(path) as archive:
            return len(archive.namelist()) - 1
    except (FileNotFoundError, zipfile.BadZipFile):
        return 0


def test_sweep_killed_and_resumed_gives_identical_results(tmp_path):
    """A sweep (150 chunks, a checkpoint after each) killed with SIGKILL three times, each at a random moment
    after a random number of finished chunks, then resumed, gives results identical to an uninterrupted run.
    With the checkpoint written in place (np.savez on the target), a kill during a write leaves a truncated
    archive and the resumed run fails to read it. The kills follow the checkpoint, not the clock, so a busy or
    an idle machine moves them alike (timed from a reference run, all three once came after the end)."""
    script = tmp_path / "child.py"
    script.write_text(CHILD)
    checkpoint, out = tmp_path / "sweep.npz", tmp_path / "out.npy"
    rng = random.Random(15)
    subprocess.run([sys.executable, script, tmp_path / "ref.npz", tmp_path / "ref.npy"], env=ENV, check=True,
                   timeout=300)
    for target in sorted(rng.sample(range(10, 130), 3)):
        child = subprocess.Popen([sys.executable, script, checkpoint, out], env=ENV)
        deadline = time.monotonic() + 300
        while _chunks_done(checkpoint) < target and child.poll() is None and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(rng.uniform(0.0, 0.05))  # somewhere in the next chunk's evaluation or checkpoint write
        assert child.poll() is None, f"the sweep ended before it was killed after {target} chunks"
        os.kill(child.pid, signal.SIGKILL)
        child.wait(timeout=60)
    assert not out.exists()
    subprocess.run([sys.executable, script, checkpoint, out], env=ENV, check=True, timeout=300)
    np.testing.assert_array_equal(np.load(out), np.load(tmp_path / "ref.npy"))


def test_compilation_cache_is_kept_between_runs(tmp_path):
    """`morphjax solve` keeps its compiled programs in MORPHJAX_CACHE (real processes): the first run stores
    them and the case family's lowered program (`cache.stored_program`, in morphjax/), a second identical run
    finds every one (it stores nothing new) and writes the same result, to the last bit, as a run without the
    cache (which traces and compiles everything itself); `--no-cache` and MORPHJAX_CACHE=off store nothing. A
    damaged stored program is said and made again. Without a cache this test fails on the first assert."""
    path = write(tmp_path / "case.toml", TINY)
    folder = tmp_path / "cache"

    def solve(*flags, cache=str(folder)):
        out = tmp_path / "result.json"
        done = subprocess.run([sys.executable, "-m", "morphjax.cli", *flags, "solve", path, "-o", out],
                              capture_output=True, text=True, env={**ENV, "MORPHJAX_CACHE": cache}, timeout=300)
        assert done.returncode == 0, done.stderr
        return json.loads(out.read_text()), done.stderr

    def contents():
        return sorted(str(p.relative_to(folder)) for p in folder.rglob("*") if p.is_file())

    first, _ = solve()
    stored = contents()
    assert stored, "nothing was stored in the compilation cache"
    programs = [name for name in stored if name.startswith("morphjax/") and name.endswith(".jaxexport")]
    assert len(programs) == 1, stored
    assert solve()[0] == first
    assert contents() == stored
    other = tmp_path / "other"
    solve("--no-cache", cache=str(other))
    assert not other.exists()
    assert solve(cache="off")[0] == first and contents() == stored
    (folder / programs[0]).write_bytes(b"not a program")
    again, said = solve()
    assert again == first and "unreadable" in said and (folder / programs[0]).stat().st_size > 1000
