"""Corotational beam: REFERENCES.md B1-B4, objectivity, follower loads, tangent, mesh convergence."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp
from scipy.optimize import fsolve
from scipy.spatial.transform import Rotation

from morphjax import equilibrium, linear, solver
from morphjax.api import solve_case
from morphjax.case import load_case
from jacobian_blocks import block_errors, dof_sets
from morphjax.equilibrium import Config, expand, structural_params
from morphjax.model import Loads, build_model, undeformed_state
from morphjax.structure.assembly import update_state
from morphjax.rotations import skew
from morphjax.structure.element import force_and_tangent, internal_force, local_stiffness
from morphjax.studies import beams

N = 20  # one mesh for most tests: one compilation
OPTIONS = solver.Options(steps=1)


@pytest.fixture(scope="module")
def cantilever():
    return build_model(load_case(beams.tip_load_case(1.0, elements=N)))


def tip_loads(model, force=(0, 0, 0), moment=(0, 0, 0), follower=False):
    n = model.topology.n_nodes
    z = jnp.zeros((n, 3))
    f, m = z.at[-1].set(jnp.asarray(force, float)), z.at[-1].set(jnp.asarray(moment, float))
    return Loads(z, z, f, m) if follower else Loads(f, m, z, z)


def solve(model, loads, beam=None, options=OPTIONS):
    sol = equilibrium.solve(model.topology, Config(), structural_params(model.beam if beam is None else beam, loads),
                            options)
    assert bool(sol.status.converged), sol.status
    return sol


@pytest.mark.parametrize("p", sorted(beams.MATTIASSON))
def test_B1_dead_tip_load(cantilever, p):
    """REFERENCES.md B1 (Mattiasson): u/L, w/L and tip rotation within 0.5% with 20 elements."""
    u, w, theta = beams.MATTIASSON[p]
    sol = solve(cantilever, tip_loads(cantilever, force=(0, 0, p)))
    tip = np.asarray(sol.state.x[-1])
    R = np.asarray(sol.state.R[-1])
    assert abs((1.0 - tip[1]) - u) <= 5e-3 * u
    assert abs(tip[2] - w) <= 5e-3 * w
    assert abs(math.atan2(R[2, 1], R[1, 1]) - theta) <= 5e-3 * theta
    np.testing.assert_allclose(sol.reaction[:3], [0, 0, -p], atol=1e-8 * p)


@pytest.mark.parametrize("follower", [False, True])
@pytest.mark.parametrize("k", [1, 2, 3, 4])
def test_B2_tip_moment_circle(cantilever, k, follower):
    """REFERENCES.md B2: tip moment to 2 pi EI/L (full circle), intermediate shapes exact within 0.5%.

    A follower moment about the bending axis gives the same constant-curvature arcs."""
    t = k * math.pi / 2
    sol = solve(cantilever, tip_loads(cantilever, moment=(t, 0, 0), follower=follower))
    x = np.asarray(sol.state.x)
    u, w, _ = beams.pure_bending(t)
    if k < 4:
        assert abs(x[-1, 1] - 1.0 - u) <= 5e-3 * abs(u)
        assert abs(x[-1, 2] - w) <= 5e-3 * w
    chord = 2 * math.sin(t / 2) / t  # |tip - root| of the arc, 0 for the circle (was: <= 1.0, always true for k < 4)
    assert abs(np.linalg.norm(x[-1] - x[0]) - chord) <= (5e-3 * chord if k < 4 else 0.01)
    # constant curvature: all nodes on one circle (least-squares fit), of radius L/t within 0.5%
    A = np.stack([2 * x[:, 1], 2 * x[:, 2], np.ones(len(x))], 1)
    a, b, c = np.linalg.lstsq(A, x[:, 1] ** 2 + x[:, 2] ** 2, rcond=None)[0]
    radius = np.sqrt(c + a * a + b * b)
    np.testing.assert_allclose(np.hypot(x[:, 1] - a, x[:, 2] - b), radius, rtol=1e-8)
    assert abs(radius - 1.0 / t) <= 5e-3 / t
    # the tip triad has turned by t about x (a full turn at k = 4)
    np.testing.assert_allclose(sol.state.R[-1], Rotation.from_rotvec([t, 0, 0]).as_matrix(), atol=5e-3)


@pytest.mark.parametrize("load,ref", sorted(beams.BEND45.items()))
def test_B3_bend45(load, ref):
    """REFERENCES.md B3: the tip within 1% of Simo & Vu-Quoc's (measured 0.63% at P = 600, 0.69% at 300) and
    every coordinate within 1.5% ("about 1%"; measured 1.25% on x at P = 600, 0.99% on z at 300; the mesh
    is not the cause: 16 and 32 elements give 1.42% and 1.46% on x); 1% of the radius allowed 6% on x.
    With GJ = 8.333e5 (the other torsion constant) x is 5% off and this fails."""
    r = solve_case(beams.bend45_case(load))
    tip = np.array(r["tip"]["position"])
    assert np.linalg.norm(tip - ref) <= 1e-2 * np.linalg.norm(ref)
    err = np.abs(tip - ref) / np.abs(ref)
    assert err.max() <= 1.5e-2, err


def linear_tip_compliance(C_root, C_tip, L):
    """Flexibility integral over the whole beam (body-independent, local frame): int E^T C(x)^-1 E dx."""
    def integrand(x, i, j):
        C = C_root + (C_tip - C_root) * x / L
        arm = np.array([[0, 0, 0], [0, 0, -1], [0, 1, 0]]) * (L - x)
        E = np.block([[np.eye(3), np.zeros((3, 3))], [arm, np.eye(3)]])
        return (E.T @ np.linalg.solve(C, E))[i, j]

    return np.array([[quad(integrand, 0, L, args=(i, j), epsabs=0, epsrel=1e-13)[0] for j in range(6)]
                     for i in range(6)])


def test_B4_linear_limits(cantilever):
    """REFERENCES.md B4: bending with shear, torsion and axial tip compliances at tiny loads, 1e-6 relative."""
    EI, GA, GJ, EA, L = 2.0, 50.0, 3.0, 400.0, 1.0
    C = jnp.diag(jnp.array([EA, GA, GA, GJ, EI, EI]))
    beam = cantilever.beam._replace(C=jnp.broadcast_to(C, cantilever.beam.C.shape))
    P = 1e-7
    sol = solve(cantilever, tip_loads(cantilever, force=(0, 0, P)), beam)
    assert abs(sol.state.x[-1, 2] - (P * L**3 / (3 * EI) + P * L / GA)) <= 1e-6 * P * L**3 / (3 * EI)
    sol = solve(cantilever, tip_loads(cantilever, moment=(0, P, 0)), beam)
    twist = Rotation.from_matrix(np.asarray(sol.state.R[-1])).as_rotvec()[1]
    assert abs(twist - P * L / GJ) <= 1e-6 * P * L / GJ
    sol = solve(cantilever, tip_loads(cantilever, force=(0, P, 0)), beam)
    assert abs(sol.state.x[-1, 1] - L - P * L / EA) <= 1e-6 * P * L / EA


@pytest.mark.parametrize("taper", [1.0, 2.0])
def test_B4_coupled_stiffness_is_the_flexibility_integral(cantilever, taper):
    """A full anisotropic 6x6 C (linearly varying for taper != 1): tip compliance = int E^T C^-1 E."""
    rng = np.random.default_rng(1)
    A = rng.normal(size=(6, 6))
    C_root = A @ A.T + 6 * np.eye(6)
    C_tip = C_root * taper
    L, n = 1.0, N
    s = np.linspace(0, 1, n + 1)
    Cs = np.stack([[C_root + (C_tip - C_root) * s[e + k] for k in (0, 1)] for e in range(n)])
    beam = cantilever.beam._replace(C=jnp.asarray(Cs))
    T0 = np.asarray(cantilever.beam.T0[0])  # local -> body
    G = linear_tip_compliance(C_root, C_tip, L)
    load_local = 1e-7 * rng.normal(size=6)
    lb = np.concatenate([T0 @ load_local[:3], T0 @ load_local[3:]])
    sol = solve(cantilever, tip_loads(cantilever, force=lb[:3], moment=lb[3:]), beam)
    d = np.concatenate([T0.T @ (np.asarray(sol.state.x[-1]) - [0, L, 0]),
                        T0.T @ np.array(Rotation.from_matrix(np.asarray(sol.state.R[-1])).as_rotvec())])
    expected = G @ load_local
    np.testing.assert_allclose(d, expected, rtol=0, atol=1e-6 * np.abs(expected).max())


def test_objectivity(cantilever):
    """The whole model rotated by a random rotation, loaded with the rotated loads: the rotated answer."""
    Q = Rotation.random(random_state=3).as_matrix()
    load = np.array([0.3, -0.5, 2.0]), np.array([0.4, 0.2, -0.3])
    sol = solve(cantilever, tip_loads(cantilever, *load))
    b = cantilever.beam
    rotated = b._replace(x0=b.x0 @ Q.T, T0=jnp.einsum("ij,ejk->eik", Q, b.T0))
    sol_q = solve(cantilever, tip_loads(cantilever, Q @ load[0], Q @ load[1]), rotated)
    np.testing.assert_allclose(sol_q.state.x, np.asarray(sol.state.x) @ Q.T, atol=1e-9)
    np.testing.assert_allclose(sol_q.state.R, np.einsum("ij,njk,lk->nil", Q, sol.state.R, Q), atol=1e-9)
    np.testing.assert_allclose(sol_q.reaction[:3], Q @ np.asarray(sol.reaction[:3]), atol=1e-9)


def test_rigid_body_motion_gives_zero_internal_force():
    """A rigid rotation (large) and translation of an element produce zero internal force."""
    T0 = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    K = local_stiffness(jnp.stack([jnp.diag(jnp.array([1e6, 1e5, 1e5, 2.0, 3.0, 4.0]))] * 2), 0.5)
    Q = jnp.asarray(Rotation.from_rotvec([1.1, -2.0, 0.7]).as_matrix())
    c = jnp.array([3.0, -1.0, 2.0])
    x1, x2 = jnp.zeros(3), jnp.array([0.0, 0.5, 0.0])
    f, k = force_and_tangent(Q @ x1 + c, Q @ x2 + c, Q, Q, jnp.asarray([T0, T0]), 0.5, K)
    np.testing.assert_allclose(f, 0.0, atol=1e-9)
    assert np.all(np.isfinite(k))


def test_tangent_is_symmetric_at_equilibrium(cantilever):
    """At an equilibrium under conservative (dead force) loading the tangent is symmetric, block by block
    (each column of each translation/rotation block against its own largest entry, 1e-8; measured 3e-15);
    a follower load makes it unsymmetric (measured 2e-3), so the check can fail."""
    loads = cantilever.loads._replace(force=cantilever.loads.force.at[-1].set([0.8, -0.4, 3.0])
                                      .at[N // 2].set([0.5, 0.2, -1.0]))
    sol = solve(cantilever, loads)
    params = structural_params(cantilever.beam, loads)
    top = cantilever.topology
    residual = jax.jit(lambda s, p: equilibrium.residual(top, Config(), s, p, 1.0))
    J = residual(sol.state, params)[1]
    sets = dof_sets(top.free_dofs)
    errors = block_errors(J, J.T, sets, sets)
    assert max(errors.values()) <= 1e-8, errors
    Jf = residual(sol.state, params._replace(loads=tip_loads(cantilever, (0, 0, 3.0), follower=True)))[1]
    assert max(block_errors(Jf, Jf.T, sets, sets).values()) > 1e-3


def folded_near_equilibrium():
    """The cantilever with a fold hinge (node 12, 25 deg) under a tip force and moment and a mid-span force,
    near its equilibrium (Newton in load steps of 1/4; a small residual keeps the finite differences clean):
    (topology, params, state, residual_after(dz), dof sets)."""
    case = beams.tip_load_case(1.0, elements=N) | {"fold": [{"node": 12, "angle": 25.0}]}
    model = build_model(load_case(case))
    top = model.topology
    loads = model.loads._replace(force=model.loads.force.at[-1].set([0.8, -0.4, 3.0]).at[N // 2].set(
        [0.5, 0.2, -1.0]), moment=model.loads.moment.at[-1].set([0.3, 0.2, 0.1]))
    params = structural_params(model.beam, loads)
    n_free = top.free_dofs.size
    residual = jax.jit(lambda s, p, lam: equilibrium.residual(top, Config(), s, p, lam))

    def after(state, dz):
        s = update_state(state, expand(top, dz[:n_free]))
        return s._replace(mu=s.mu + dz[n_free:].reshape(s.mu.shape))

    state = undeformed_state(model.beam)
    for lam in np.repeat([0.25, 0.5, 0.75, 1.0], 5):
        r, J, _ = residual(state, params, lam)
        state = after(state, jnp.linalg.solve(J, -r))
    sets = dof_sets(top.free_dofs, {"fold": range(state.mu.size)})
    return top, params, state, lambda dz: residual(after(state, dz), params, 1.0)[0], sets


def test_tangent_blocks_equal_finite_differences():
    """The Jacobian of the structural residual with a fold hinge (free dofs and fold multipliers) equals
    central finite differences (step 1e-6) per block: force/moment rows x translation/rotation/multiplier
    columns and the fold-constraint rows, each column against its own largest entry in the block, 1e-6
    (measured 8e-9). EA = 1e7 makes the largest entry 4e8, so the former check (1e-6 of the
    largest entry) saw none of the blocks far below it.

    Measured by perturbing the code, largest block error (the former check's error over the largest entry):
    geometric stiffness G dropped from `force_and_tangent` 0.13 (4.5e-7: it passed); torsion stiffness 1% off
    in the tangent only 9.6e-3 (1e-9); hinge stiffness H dropped 7.4e-3 (6e-10); constraint rows 1% off on
    the master rotations 1.0e-2 (2e-10): each now fails."""
    top, params, state, residual_after, sets = folded_near_equilibrium()
    J = equilibrium.residual(top, Config(), state, params, 1.0)[1]
    n = J.shape[0]
    h = 1e-6
    fd = jnp.stack([(residual_after(h * e) - residual_after(-h * e)) / (2 * h) for e in jnp.eye(n)], axis=1)
    errors = block_errors(J, fd, sets, sets)
    assert max(errors.values()) <= 1e-6, errors


def follower_elastica(p):
    """Tip (y, z) of a unit cantilever (EI = 1) under a tip force p that stays perpendicular to the tip,
    by shooting: y' = cos th, z' = sin th, th' = m, m' = -(cos th F_z - sin th F_y), th(0) = 0, m(1) = 0."""
    def shoot(unknowns):
        m0, th_tip = unknowns
        F = p * np.array([-np.sin(th_tip), np.cos(th_tip)])
        rhs = lambda s, q: [np.cos(q[2]), np.sin(q[2]), q[3], -(np.cos(q[2]) * F[1] - np.sin(q[2]) * F[0])]  # noqa: E731
        return solve_ivp(rhs, (0, 1), [0, 0, 0, m0], rtol=1e-12, atol=1e-12).y[:, -1]

    def residual(unknowns):
        end = shoot(unknowns)
        return [end[3], end[2] - unknowns[1]]

    m0, th = fsolve(residual, [p, 0.5 * p], xtol=1e-12)
    return shoot([m0, th])[:2]


def test_follower_tip_force_matches_elastica(cantilever):
    p = 3.0
    sol = solve(cantilever, tip_loads(cantilever, (0, 0, p), follower=True), options=solver.Options(steps=3))
    y, z = follower_elastica(p)
    tip = np.asarray(sol.state.x[-1])
    assert np.hypot(tip[1] - y, tip[2] - z) <= 5e-3 * np.hypot(y, z)
    dead = solve(cantilever, tip_loads(cantilever, (0, 0, p)))
    assert np.linalg.norm(np.asarray(dead.state.x[-1]) - tip) > 0.1  # dead and follower differ


def test_mesh_convergence_rate():
    """Tip deflection error under a tip moment (exact arc) falls at second order with refinement."""
    t = math.pi / 2
    _, w, _ = beams.pure_bending(t)
    errors = []
    for n in (5, 10, 20):  # 20 elements: the compiled solve of the other tests
        r = solve_case(beams.tip_moment_case(t, elements=n))
        errors.append(abs(r["tip"]["position"][2] - w))
    rates = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(rates > 1.8), (errors, rates)


def autodiff_force_and_tangent(x1, x2, R1, R2, T0, l0, K):
    """The definition: forces = jax.grad of the strain energy, tangent = jax.jacfwd of those forces, both with
    respect to (du1, dtheta1, du2, dtheta2), spatial rotation increments."""
    def spin(v):  # exp(v) to second order: exact first derivatives at v = 0
        return jnp.eye(3) + skew(v) + 0.5 * skew(v) @ skew(v)

    def force_after(dp):
        return internal_force(x1 + dp[0:3], x2 + dp[6:9], spin(dp[3:6]) @ R1, spin(dp[9:12]) @ R2, T0, l0, K)

    zero = jnp.zeros(12)
    return force_after(zero), jax.jacfwd(force_after)(zero)


@pytest.mark.parametrize("scale", [0.0, 1e-6, 1e-3, 0.05, 0.3])
def test_analytic_element_tangent_equals_autodiff(scale):
    """GXBeam-style element check: the closed-form forces and tangent of `force_and_tangent` equal jax.grad of
    the energy and jax.jacfwd of those forces (1e-11 of the largest entry), from a straight stress-free
    element (scale 0: the zero-rotation series branches) to local rotations of ~0.5 rad and 5% stretch,
    with a full (coupled, tapered) section stiffness and a random element orientation."""
    rng = np.random.default_rng(int(1e6 * scale) + 7)
    n = 12
    A = rng.normal(size=(n, 2, 6, 6))
    C = jnp.asarray(np.einsum("neij,nekj->neik", A, A) + 6 * np.eye(6) * np.array([1e3, 1e3, 1e3, 1, 1, 1]))
    l0 = jnp.asarray(rng.uniform(0.2, 1.0, n))
    K = jax.vmap(local_stiffness)(C, l0)
    Q = jnp.asarray(Rotation.random(n, random_state=rng.integers(1 << 30)).as_matrix())
    T0 = jnp.stack([Q, Q @ jnp.asarray(Rotation.from_rotvec(0.1 * rng.normal(size=(n, 3))).as_matrix())], 1)
    turn = lambda: jnp.asarray(Rotation.from_rotvec(scale * rng.normal(size=(n, 3))).as_matrix())  # noqa: E731
    x1 = jnp.asarray(rng.normal(size=(n, 3)))
    x2 = x1 + l0[:, None] * Q[:, :, 0] * (1 + 0.1 * scale) + scale * l0[:, None] * jnp.asarray(rng.normal(size=(n, 3)))
    args = (x1, x2, turn(), turn(), T0, l0, K)
    f, k = jax.jit(jax.vmap(force_and_tangent))(*args)
    f_ad, k_ad = jax.jit(jax.vmap(autodiff_force_and_tangent))(*args)
    assert jnp.max(jnp.abs(f - f_ad)) <= 1e-11 * jnp.max(jnp.abs(f_ad)) + 1e-12
    assert jnp.max(jnp.abs(k - k_ad)) <= 1e-11 * jnp.max(jnp.abs(k_ad))


def chain_matrix(rng, nodes, block=6):
    """A random nonsymmetric block-tridiagonal (chain) matrix, 6 dofs per node."""
    J = np.zeros((block * nodes, block * nodes))
    for i in range(nodes):
        s = slice(block * i, block * (i + 1))
        J[s, s] = rng.normal(size=(block, block)) + 3 * np.eye(block)
        if i:
            t = slice(block * (i - 1), block * i)
            J[s, t], J[t, s] = rng.normal(size=(block, block)), rng.normal(size=(block, block))
    return J


@pytest.mark.parametrize("nodes", [8, 13, 40, 41])
def test_chain_solve_equals_dense_solve(nodes):
    """The substructured solve of a chain Jacobian (`linear.chain_solve`) equals the dense LU solve, with
    the sign of det J, padding to whole groups included; a chain with a singular substructure is reported
    unusable (ok false: the Newton iteration fails and its step is halved), where dense LU is still exact.
    Which one a solve uses is decided from the static topology (`equilibrium.is_chain`)."""
    rng = np.random.default_rng(nodes)
    dense = jax.jit(lambda J, b: (linear.solve(linear.factor(J, "lu")[0], b), linear.factor(J, "lu")[1]))
    chain = jax.jit(lambda J, b: linear.chain_solve(J, b, linear.chain_group_size(J.shape[0])))
    for _ in range(4):
        J, b = chain_matrix(rng, nodes), rng.normal(size=6 * nodes)
        x, sign, ok = chain(J, b)
        assert bool(ok)
        np.testing.assert_allclose(J @ np.asarray(x), b, atol=1e-10 * np.abs(b).max())
        assert int(sign) == int(np.linalg.slogdet(J)[0])
        x2, sign2 = dense(J, b)
        np.testing.assert_allclose(np.asarray(x2), np.asarray(x), rtol=0, atol=1e-12 * np.abs(x).max())
        assert int(sign2) == int(sign)
    # a singular interior block: the first dof of the first group coupled to its separator only (J regular)
    J = chain_matrix(rng, nodes)
    J[0, :] = 0.0
    J[0, 6 * linear.chain_group_size(J.shape[0]) - 6] = 1.0
    assert not bool(chain(J, b)[2])
    x, sign = dense(J, b)
    np.testing.assert_allclose(J @ np.asarray(x), b, atol=1e-10 * np.abs(b).max())
    assert int(sign) == int(np.linalg.slogdet(J)[0])


def test_chain_and_dense_solves_give_the_same_equilibrium(cantilever):
    """The 20-element cantilever at P L^2/EI = 10 by the chain solve (default) and by dense LU: the same
    equilibrium to round-off, in the same Newton iterations."""
    loads = tip_loads(cantilever, force=(0, 0, 10.0))
    auto = solve(cantilever, loads)
    dense = solve(cantilever, loads, options=solver.Options(steps=1, linear_solver="lu"))
    np.testing.assert_allclose(auto.state.x, dense.state.x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(auto.state.R, dense.state.R, rtol=0, atol=1e-12)
    assert int(auto.status.iterations) == int(dense.status.iterations)
