"""Issue 6: implicit differentiation of converged equilibria, `case_function`, vmapped and sharded sweeps."""

import json
import os
import subprocess
import sys
import textwrap

import jax
import jax.extend
import jax.numpy as jnp
import numpy as np
import pytest

from morphjax import lanes as lane_queue
from morphjax import cli, solver
from morphjax.case import CaseError, load_case, to_toml
from morphjax.sensitivity import case_function, case_value, value_and_jacobian, with_values
from morphjax.studies import hale
from morphjax.sweep import sweep


def morphed_hale():
    """Trimmed HALE wing (16 elements) with an outboard 4 m part folded up, swept back and washed out. EA
    and GA are 1e7 N instead of 1e9 (still rigid for these loads): with 1e9 the converged states carry
    round-off strains whose forces make central differences of the mechanism moments noisy at 1e-5."""
    c = hale.case(alpha=2.0, elements=16, weight=300.0)
    c["segment"][0] |= {"EA": 1e7, "GA_chord": 1e7, "GA_normal": 1e7}
    inner = dict(c["segment"][0], end=[0.0, 12.0, 0.0], elements=12)
    outer = dict(c["segment"][0], start=None, end=[0.0, 16.0, 0.0], elements=4)
    return c | {"segment": [inner, outer], "fold": [{"node": 12, "angle": 10.0}],
                "shear": [{"segment": 1, "angle": 5.0}], "twist": [{"segment": 1, "angle": -3.0}]}


INPUTS = ["fold.0.angle", "shear.0.angle", "twist.0.angle", "segment.0.GJ", "flight.speed", "flight.weight"]
STEPS = np.array([1e-2, 1e-2, 1e-2, 1.0, 1e-3, 1e-2])  # central-difference steps, in the inputs' units
OUTPUTS = ["aero.CD", "root.bending_moment", "tip.displacement.2", "morphing.fold.0.moment", "aero.CL",
           "tip.twist", "aero.panels.cl.3", "alpha", "morphing.twist.0.moment", "morphing.shear.0.moment"]


@pytest.fixture(scope="module")
def morphed():
    f = case_function(morphed_hale(), INPUTS, OUTPUTS)
    forward = value_and_jacobian(f, "forward")
    y, J = forward(f.x0)
    return f, forward, np.asarray(y), np.asarray(J)


def test_gradients_of_a_trimmed_morphed_wing_match_central_differences(morphed):
    f, forward, y, J = morphed
    assert np.all(np.isfinite(y))
    fd = np.stack([(np.asarray(forward(f.x0 + h * e)[0]) - np.asarray(forward(f.x0 - h * e)[0])) / (2 * h)
                   for h, e in zip(STEPS, np.eye(len(INPUTS)))], axis=1)
    scale = np.abs(J).max(axis=1, keepdims=True)
    np.testing.assert_array_less(np.abs(fd - J), 1e-5 * np.abs(J) + 1e-7 * scale)
    cl = OUTPUTS.index("aero.CL")  # trimmed: CL = W / (q S) whatever the morphing and the stiffness
    others = np.arange(len(OUTPUTS)) != cl
    assert np.all(np.abs(J[others, :3]).max(axis=1) > 1e-3 * scale[others, 0])  # the morph angles matter
    q_area = 0.5 * hale.DENSITY * hale.SPEED**2 * 2 * hale.HALF_SPAN * hale.CHORD
    np.testing.assert_allclose(J[cl], [0, 0, 0, 0, -2 * y[cl] / hale.SPEED, 1 / q_area], rtol=1e-9, atol=1e-14)


def test_forward_and_reverse_mode_agree(morphed):
    f, _, y, J = morphed
    y_rev, J_rev = value_and_jacobian(f, "reverse")(f.x0)
    np.testing.assert_allclose(y_rev, y, rtol=1e-12)
    np.testing.assert_allclose(J_rev, J, rtol=1e-9, atol=1e-9 * np.abs(J).max())


def _while_carries(jaxpr):
    """Numbers of carried values of every while loop in a (closed) jaxpr, nested ones included."""
    found = []
    for eqn in jaxpr.eqns:
        if eqn.primitive.name == "while":
            found.append(len(eqn.params["body_jaxpr"].jaxpr.invars))
        for param in eqn.params.values():
            for sub in param if isinstance(param, (tuple, list)) else [param]:
                if isinstance(sub, (jax.extend.core.ClosedJaxpr, jax.extend.core.Jaxpr)):
                    found += _while_carries(getattr(sub, "jaxpr", sub))
    return found


def test_the_implicit_rule_is_what_runs_not_the_newton_loop():
    case = {"segment": [{"start": [0, 0, 0], "end": [1, 0, 0], "elements": 4, "EA": 1e7, "GA_chord": 1e7,
                         "GA_normal": 1e7, "GJ": 1e2, "EI_flap": 1e2, "EI_edge": 1e2}],
            "load": [{"node": -1, "force": [0.0, 0.0, 50.0]}]}
    f = case_function(case, ["segment.0.EI_flap"], ["tip.displacement.2"])
    primal = _while_carries(jax.make_jaxpr(f)(f.x0).jaxpr)
    tangent = _while_carries(jax.make_jaxpr(lambda x: jax.jvp(f, (x,), (jnp.ones_like(x),)))(f.x0).jaxpr)
    assert primal and tangent == primal  # the same loops, carrying no tangents
    jax.make_jaxpr(jax.grad(lambda x: f(x)[0]))(f.x0)  # reverse mode through a while_loop would raise


def test_structural_sensitivities_equal_the_linear_beam_formulas():
    """Cantilever (Timoshenko), small tip force P: w = P L^3 / (3 EI) + P L / GA, so dw/dEI = -P L^3 / (3 EI^2),
    dw/dL = P L^2 / EI + P / GA, dw/dP = w / P; the geometry input moves the mesh itself."""
    L, EI, GA, P = 2.0, 1e4, 1e9, 1e-2
    case = {"segment": [{"start": [0, 0, 0], "end": [0, L, 0], "elements": 8, "EA": 1e9, "GA_chord": 1e9,
                         "GA_normal": GA, "GJ": 1e4, "EI_flap": EI, "EI_edge": 1e6}],
            "load": [{"node": -1, "force": [0.0, 0.0, P]}]}
    f = case_function(case, ["segment.0.EI_flap", "segment.0.end.1", "load.0.force.2"], ["tip.displacement.2"])
    w, J = (np.asarray(a) for a in value_and_jacobian(f)(f.x0))
    np.testing.assert_allclose(w[0], P * L**3 / (3 * EI) + P * L / GA, rtol=1e-7)
    np.testing.assert_allclose(J[0], [-P * L**3 / (3 * EI**2), P * L**2 / EI + P / GA, w[0] / P], rtol=1e-6)


def test_actuation_energy_gradients_match_central_differences():
    """Work and actuator energy along the morphing path (8 Gauss points, solved at once under vmap) of a
    loaded cantilever with a twisting and a folding outboard part."""
    case = {"segment": [{"start": [0, 0, 0], "end": [0, 3.0, 0], "elements": 3, "EA": 1e7, "GA_chord": 1e7,
                         "GA_normal": 1e7, "GJ": 2e3, "EI_flap": 4e3, "EI_edge": 1e5},
                        {"end": [0, 4.0, 0], "elements": 2, "EA": 1e7, "GA_chord": 1e7, "GA_normal": 1e7,
                         "GJ": 2e3, "EI_flap": 4e3, "EI_edge": 1e5}],
            "load": [{"node": -1, "force": [0.0, 0.0, 300.0], "moment": [0.0, 200.0, 0.0]}],
            "fold": [{"node": 3, "angle": -20.0}], "twist": [{"segment": 1, "angle": -8.0, "warping_stiffness": 50.0}]}
    outputs = ["morphing.fold.0.energy", "morphing.fold.0.work", "morphing.twist.0.energy", "morphing.twist.0.work"]
    f = case_function(case, ["fold.0.angle", "twist.0.angle", "load.0.force.2", "segment.1.GJ"], outputs)
    y, J = (np.asarray(a) for a in value_and_jacobian(f)(f.x0))
    assert np.all(np.abs(y) > 1.0) and np.all(np.isfinite(J))
    fd = np.stack([(np.asarray(f(f.x0 + h * e)) - np.asarray(f(f.x0 - h * e))) / (2 * h)
                   for h, e in zip([1e-4, 1e-4, 1e-3, 1e-1], np.eye(4))], axis=1)
    np.testing.assert_allclose(J, fd, rtol=1e-5, atol=1e-7 * np.abs(J).max())


def test_bad_inputs_and_outputs_are_refused_naming_the_path():
    case = load_case(hale.case(elements=4))
    assert case_value(case, "segment.0.GJ") == hale.GJ
    for path, words in [("flight.sped", "unknown key"), ("segment.0.elements", "mesh or the solver"),
                        ("solver.tolerance", "mesh or the solver"), ("segment.3.GJ", "no index"),
                        ("segment.0.start", "list of 3"), ("segment.0.GJ.0", "single number"),
                        ("flight.mach", "not set"), ("aero.symmetric", "not a real number")]:
        with pytest.raises(CaseError, match=path.replace(".", r"\.") + ".*" + words):
            case_value(case, path)
    with pytest.raises(CaseError, match=r"aero\.CX: no output 'CX'"):
        case_function(case, ["flight.speed"], ["aero.CX"])
    with pytest.raises(CaseError, match=r"tip\.displacement: names an array"):
        case_function(case, ["flight.speed"], ["tip.displacement"])
    # with_values leaves the validated case alone
    assert with_values(case, {"flight.speed": 30.0}).flight.speed == 30.0 and case.flight.speed == hale.SPEED


# --- sweeps ------------------------------------------------------------------------------------------

USER_COMPILATION = {"xla_backend_optimization_level": 3}  # XLA:CPU's default (the same bits), a user's programs
SWEEP_CASE = hale.case(alpha=2.0, elements=8, steps=10)
SWEEP_INPUTS = ["flight.speed", "flight.alpha"]
SWEEP_OUTPUTS = ["tip.displacement.2", "aero.CL", "root.bending_moment"]
DIVERGING = 5


def sweep_points():
    """16 flight points; point 5 is beyond the divergence speed (about 40 m/s)."""
    points = np.stack([np.linspace(15.0, 30.0, 16), np.linspace(1.0, 3.0, 16)], axis=1)
    points[DIVERGING] = [45.0, 0.0]
    return points


@pytest.fixture(scope="module")
def swept():
    f = case_function(SWEEP_CASE, SWEEP_INPUTS, SWEEP_OUTPUTS, with_status=True)
    return f, sweep(f, sweep_points(), progress=False)


def test_vmapped_sweep_equals_single_solves_and_flags_the_diverging_point(swept):
    f, (y, status) = swept
    singles = [f(p) for p in sweep_points()]
    ok = np.arange(16) != DIVERGING
    assert status.converged[ok].all() and not status.converged[DIVERGING] and status.singular[DIVERGING]
    assert not bool(singles[DIVERGING][1].converged) and np.isnan(y[DIVERGING]).all()
    loop = np.stack([np.asarray(s[0]) for s in singles])
    np.testing.assert_allclose(y[ok], loop[ok], rtol=1e-10)
    np.testing.assert_array_equal(status.iterations, [int(s[1].iterations) for s in singles])


def test_sweep_sharded_on_two_host_devices_equals_the_unsharded_one(swept, tmp_path):
    _, (y, status) = swept
    script = textwrap.dedent(f"""
        import sys, warnings
        import numpy as np
        import jax
        from morphjax.sweep import host_devices
        host_devices(2)  # before anything starts JAX: 2 CPU devices, and NPROC for their thread pool
        sys.path.insert(0, {os.path.dirname(__file__)!r})
        from test_sensitivity import SWEEP_CASE, SWEEP_INPUTS, SWEEP_OUTPUTS, sweep_points
        from morphjax.sensitivity import case_function
        from morphjax.sweep import sweep
        assert len(jax.devices()) == 2, jax.devices()
        f = case_function(SWEEP_CASE, SWEEP_INPUTS, SWEEP_OUTPUTS, with_status=True)
        with warnings.catch_warnings():
            warnings.simplefilter("error", RuntimeWarning)  # no falling back to one device
            y, status = sweep(f, sweep_points(), progress=False)
        np.savez({str(tmp_path / 'sharded.npz')!r}, y=y, converged=status.converged)
    """)
    env = {k: v for k, v in os.environ.items() if k not in ("NPROC", "XLA_FLAGS")}
    subprocess.run([sys.executable, "-c", script], check=True, env=env, timeout=900)
    sharded = np.load(tmp_path / "sharded.npz")
    np.testing.assert_array_equal(sharded["converged"], status.converged)
    np.testing.assert_allclose(sharded["y"], y, rtol=1e-12)


def cubic(x, load, lam):
    """r = x^3 + x / 10 - lam load: Newton from 0 overshoots to lam load / 0.1, so larger loads need more
    iterations and, with 8 of them per step, continuation steps."""
    r = x**3 + 0.1 * x - lam * load
    return r, jnp.diag(3.0 * x**2 + 0.1), jnp.abs(lam * load) + 1e-300


@pytest.mark.parametrize("n, lanes", [(2, 2), (11, 3), (11, 1)])
def test_vmapped_solve_queues_points_and_keeps_each_path(n, lanes, monkeypatch):
    """Under vmap the solver iterates `lanes.lanes(n)` points at once and refills a lane when its point is
    done (11 points through 3 lanes or through 1; 2 points both at once). Every point's state and status
    equal its own solve's, whatever its neighbours' paths (1 to 7 continuation steps here)."""
    monkeypatch.setattr(lane_queue, "lanes", lambda m: min(m, lanes))
    options = solver.Options(max_iterations=8)
    loads = jnp.logspace(-2, 3, n)

    def solve(load):
        return solver.solve(cubic, lambda x, dz, p: x + dz, jnp.zeros(1), load, 1.0, options)

    # bit for bit, as a user's programs compile (XLA's default level; the suite's own compile at -O0,
    # tests/conftest.py, where the batched and the single programs' round-off differs)
    x, status = jax.jit(jax.vmap(solve), compiler_options=USER_COMPILATION)(loads)
    singles = [jax.jit(solve, compiler_options=USER_COMPILATION)(load) for load in loads]
    assert len({int(s[1].steps) for s in singles}) >= min(n, 3) and bool(jnp.all(status.converged))
    np.testing.assert_allclose(x, jnp.stack([s[0] for s in singles]), rtol=1e-14)
    for field in ("iterations", "steps", "load_level", "residual_norm"):
        np.testing.assert_array_equal(getattr(status, field), [getattr(s[1], field) for s in singles])


def test_a_wandering_newton_step_is_given_up_early():
    """r = x^3 - 2 x + 2 from x = 0: Newton cycles 0, 1, 0, 1, ... (residuals 2, 1, 2, 1). The step stalls
    (no tenfold gain over 8 iterations) and is given up after 17 evaluations instead of 26."""
    def cycle(x, _, lam):
        return x**3 - 2.0 * x + 2.0 * lam, jnp.diag(3.0 * x**2 - 2.0), 2.0

    def first_step(stall):
        options = solver.Options(max_steps=1, stall_iterations=stall)
        return jax.jit(solver.solve, static_argnums=(0, 1, 5))(cycle, lambda x, dz, p: x + dz, jnp.zeros(1),
                                                              0.0, 1.0, options)[1]

    stalled, patient = first_step(8), first_step(0)
    assert not stalled.converged and not patient.converged
    np.testing.assert_allclose(stalled.history[:17], np.tile([2.0, 1.0], 9)[:17], rtol=1e-12)
    assert int(stalled.iterations) == 16 and np.isnan(stalled.history[17])
    assert int(patient.iterations) == 25 and np.isfinite(patient.history).all()


def test_chunked_sweep_checkpoints_and_resumes(tmp_path, capsys):
    def fun(x):
        return {"square": x**2, "sum": jnp.sum(x)}

    points = np.arange(14.0).reshape(7, 2)
    checkpoint = tmp_path / "sweep.npz"
    out = sweep(fun, points, chunk_size=3, checkpoint=checkpoint, progress=True)
    np.testing.assert_array_equal(out["square"], points**2)
    assert "3/3" in capsys.readouterr().err  # the progress bar counted the chunks
    # an interrupted sweep: only the first chunk is on disk (marked, to see that it is reused)
    with np.load(checkpoint) as data:
        saved = {k: data[k] for k in data.files if k == "key" or k.startswith("0_")}
    saved["0_0"] = saved["0_0"] + 1000.0
    np.savez(checkpoint, **saved)
    out = sweep(fun, points, chunk_size=3, checkpoint=checkpoint, progress=False)
    np.testing.assert_array_equal(out["square"][3:], points[3:] ** 2)
    np.testing.assert_array_equal(out["square"][:3], points[:3] ** 2 + 1000.0)  # leaves sorted: square, sum
    # other points: the checkpoint is not theirs
    out = sweep(fun, points + 1.0, chunk_size=3, checkpoint=checkpoint, progress=False)
    np.testing.assert_array_equal(out["sum"], (points + 1.0).sum(1))


def test_cli_prints_and_writes_the_jacobian_table(tmp_path, capsys):
    """`morphjax solve --sensitivities`, with the flight and section inputs the other tests leave out
    (density, Mach, chord, the viscous polar), against central differences."""
    case = SWEEP_CASE | {"flight": SWEEP_CASE["flight"] | {"mach": 0.2}, "aero": {"viscous": [0.01, 0.005]}}
    inputs = ["flight.density", "flight.mach", "segment.0.chord", "aero.viscous.1"]
    outputs = ["aero.CL", "aero.CD", "tip.displacement.2", "root.bending_moment"]
    path, toml = tmp_path / "result.json", tmp_path / "case.toml"
    toml.write_text(to_toml(case))
    assert cli.main(["solve", str(toml), "-o", str(path), "--sensitivities", *inputs, "--", *outputs]) == 0
    out = capsys.readouterr().out
    assert "| output | value | d/d flight.density | d/d flight.mach |" in out and "| aero.CD |" in out
    J = np.array(json.loads(path.read_text())["sensitivities"]["jacobian"])
    f = value_and_jacobian(case_function(case, inputs, outputs))  # the same program: compiled once
    x0 = np.array([hale.DENSITY, 0.2, hale.CHORD, 0.005])
    fd = np.stack([(np.asarray(f(x0 + h * e)[0]) - np.asarray(f(x0 - h * e)[0])) / (2 * h)
                   for h, e in zip([1e-5, 1e-4, 1e-4, 1e-5], np.eye(4))], axis=1)
    np.testing.assert_allclose(J, fd, rtol=1e-5, atol=1e-9 * np.abs(J).max())
    assert np.all(np.abs(J).max(axis=0) > 0)
    assert cli.main(["solve", str(toml), "--sensitivities", "flight.sped", "--", "aero.CL"]) == 2
    assert "flight.sped: unknown key" in capsys.readouterr().err
