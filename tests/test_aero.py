"""Weissinger aerodynamics (morphjax.aero): references A1–A3 of REFERENCES.md, invariances, non-planar
wings, the Biot–Savart kernels on their own lines, and the derivatives of the nodal loads."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import morphjax  # noqa: F401  (float64)
from morphjax.aero import (
    Flight,
    Surface,
    developed_area,
    nodal_loads,
    solve_aero,
    solve_aero_with_stiffness,
    validate_flight,
)
from morphjax.aero.biot_savart import (
    horseshoe_velocity,
    line_vortex_2d,
    segment_influence,
    segment_velocity,
    semi_infinite_influence,
    semi_infinite_velocity,
)
from morphjax.rotations import exp_so3, rotation_about

# --- meshes -------------------------------------------------------------------------------------------


def make_wing(y, chord, *, twist=None, xqc=None, z=None, axis=0.25, symmetric=True, area=None):
    """Straight-element wing through nodes at (xqc, y, z) of the quarter-chord line, ribs streamwise.

    y, chord, twist (rad, nose up), xqc, z: (n+1,) node values, root to tip. Returns (x, R, Surface).
    """
    y = np.asarray(y, float)
    n = len(y) - 1
    twist = np.zeros_like(y) if twist is None else np.asarray(twist, float)
    xqc = np.zeros_like(y) if xqc is None else np.asarray(xqc, float)
    z = np.zeros_like(y) if z is None else np.asarray(z, float)
    cv = np.asarray(chord, float)[:, None] * np.stack([np.cos(twist), 0 * y, -np.sin(twist)], 1)
    x = np.stack([xqc, y, z], 1) + (axis - 0.25) * cv
    el = np.stack([np.arange(n), np.arange(1, n + 1)], 1)
    c0 = np.stack([cv[el[:, 0]], cv[el[:, 1]]], 1)
    ax = np.full((n, 2), float(axis))
    if area is None:
        area = developed_area(x, el, c0, ax, symmetric=symmetric)
    s = Surface(jnp.asarray(el), jnp.asarray(c0), jnp.asarray(ax), jnp.asarray(area, float))
    return jnp.asarray(x), identity(len(y)), s


def identity(n):
    return jnp.broadcast_to(jnp.eye(3), (n, 3, 3))


def avl_wing(n=12, stretch=1.0, spacing="uniform"):
    """REFERENCES.md A1: root chord 2.2 (LE x = 0), tip chord 1.8 at y = 7.5 (LE x = 0.4), +2 deg."""
    y = spanwise(7.5, n, spacing)
    xle = 0.4 * y / 7.5 * stretch
    c = (2.2 - 0.4 * y / 7.5) * stretch
    tw = np.full_like(y, np.radians(2.0))
    return make_wing(y, c, twist=tw, xqc=xle + 0.25 * c * np.cos(tw), z=-0.25 * c * np.sin(tw),
                     axis=0.0, area=30.0 * stretch)


def spanwise(b, n, spacing):
    if spacing == "uniform":
        return np.linspace(0.0, b, n + 1)
    return b * np.sin(np.linspace(0.0, 0.5 * np.pi, n + 1))  # cosine, clustered at the tip


def elliptic_wing(n, b=5.0, c0=1.0):
    y = spanwise(b, n, "cosine")
    return make_wing(y, c0 * np.sqrt(np.clip(1.0 - (y / b) ** 2, 0.0, None)))


@pytest.fixture(scope="module")
def solve_sym():
    return jax.jit(lambda x, R, s, f: solve_aero(x, R, s, f, symmetric=True))


@pytest.fixture(scope="module")
def solve_full():
    return jax.jit(lambda x, R, s, f: solve_aero(x, R, s, f, symmetric=False))


def _f64(v):
    return jnp.asarray(np.asarray(v, np.float64))  # strong float64: one compiled function for all


def flight(alpha_deg=1.0, mach=0.0, viscous=(0.0, 0.0), speed=10.0, density=1.0):
    return Flight(_f64(np.radians(alpha_deg)), _f64(speed), _f64(density), _f64(mach), _f64(viscous))


def efficiency(r, span):
    """Span efficiency e = L^2 / (pi q b^2 D_i) (= CL^2 / (pi AR CDi), independent of the area)."""
    return float(r.lift**2 / (np.pi * r.dynamic_pressure * span**2 * r.induced_drag))


# --- Biot–Savart kernels ------------------------------------------------------------------------------

_SEG = jax.jit(segment_velocity)
_SEG_JAC = jax.jit(jax.jacfwd(segment_velocity, argnums=(0, 1, 2)))
_SEMI = jax.jit(semi_infinite_velocity)


def test_segment_kernel_limits():
    # long straight vortex: |v| = 1/(2 pi h), right-handed about the vortex; semi-infinite at its foot: half
    h = 0.7
    p = jnp.array([h, 0.0, 0.0])
    v = segment_velocity(p, jnp.array([0.0, -1e5, 0.0]), jnp.array([0.0, 1e5, 0.0]))
    np.testing.assert_allclose(v, [0.0, 0.0, -1.0 / (2 * np.pi * h)], rtol=1e-9, atol=1e-15)
    v = semi_infinite_velocity(p, jnp.zeros(3), jnp.array([0.0, 1.0, 0.0]))
    np.testing.assert_allclose(v, [0.0, 0.0, -1.0 / (4 * np.pi * h)], rtol=1e-14, atol=1e-15)
    # the semi-infinite kernel is the limit of long segments
    p = jnp.array([0.3, -0.4, 0.9])
    u = jnp.array([0.6, 0.0, 0.8])
    far = segment_velocity(p, jnp.zeros(3), 1e7 * u)
    np.testing.assert_allclose(semi_infinite_velocity(p, jnp.zeros(3), u), far, rtol=1e-6)


@pytest.mark.parametrize("where", ["middle", "start", "end", "extension_after", "extension_before"])
def test_segment_kernel_on_its_line(where):
    """On the segment: zero velocity, zero gradient; on the extension: exact value 0 and exact gradient."""
    a, b = jnp.array([0.1, 0.2, 0.3]), jnp.array([0.5, 1.4, 0.1])
    t = {"middle": 0.4, "start": 0.0, "end": 1.0, "extension_after": 1.7, "extension_before": -0.6}[where]
    p = a + t * (b - a)  # on the line up to round-off (1e-16 m), so |v| ~ 1e-19 on the extension
    jac = _SEG_JAC(p, a, b)
    np.testing.assert_allclose(_SEG(p, a, b), 0.0, atol=1e-15)
    assert all(bool(jnp.all(jnp.isfinite(j))) for j in jac)
    jrev = jax.jit(jax.jacrev(segment_velocity))(p, a, b)
    assert bool(jnp.all(jnp.isfinite(jrev)))
    if where.startswith("extension"):
        eps = 1e-6
        fd = jnp.stack([(_SEG(p + eps * e, a, b) - _SEG(p - eps * e, a, b)) / (2 * eps)
                        for e in jnp.eye(3)], 1)
        np.testing.assert_allclose(jac[0], fd, rtol=1e-6, atol=1e-9)
        assert float(jnp.abs(jac[0]).max()) > 1e-3  # a real, non-zero gradient there
    else:
        np.testing.assert_array_equal(jac[0], 0.0)


@pytest.mark.parametrize("t", [0.0, 2.5, -1.5])
def test_semi_infinite_kernel_on_its_line(t):
    a, u = jnp.array([0.2, -0.1, 0.4]), jnp.array([0.0, 0.6, 0.8])
    p = a + t * u
    np.testing.assert_allclose(_SEMI(p, a, u), 0.0, atol=1e-15)
    jac = jax.jit(jax.jacfwd(semi_infinite_velocity, argnums=(0, 1, 2)))(p, a, u)
    assert all(bool(jnp.all(jnp.isfinite(j))) for j in jac)
    if t < 0.0:  # backward extension: exact gradient
        eps = 1e-6
        f = _SEMI
        fd = jnp.stack([(f(p + eps * e, a, u) - f(p - eps * e, a, u)) / (2 * eps) for e in jnp.eye(3)], 1)
        np.testing.assert_allclose(jac[0], fd, rtol=1e-6, atol=1e-9)
    else:
        np.testing.assert_array_equal(jac[0], 0.0)


def test_horseshoe_and_trefftz_kernels_finite_on_filaments():
    corners = jnp.array([[1.0, 0.0, 0.0], [0.25, 0.0, 0.0], [0.25, 1.0, 0.0], [1.0, 1.0, 0.0]])
    d = jnp.array([1.0, 0.0, 0.0])
    # on the bound vortex, on a free leg, on the backward extension of a free leg
    pts = jnp.array([[0.25, 0.5, 0.0], [3.0, 1.0, 0.0], [-2.0, 0.0, 0.0]])
    for wl in (None, 50.0):
        g = jax.jit(jax.vmap(jax.jacfwd(lambda q, wl=wl: horseshoe_velocity(q, corners, d, wl))))(pts)
        assert bool(jnp.all(jnp.isfinite(g)))
    g = jax.jit(jax.jacfwd(line_vortex_2d))(jnp.array([2.0, 1.0, 0.0]), jnp.array([0.0, 1.0, 0.0]), d)
    assert bool(jnp.all(jnp.isfinite(g)))


def test_analytic_kernel_gradients():
    """segment_influence / semi_infinite_influence equal autodiff of n . v, including on the lines."""
    rng = np.random.default_rng(5)
    a, b, n = (jnp.asarray(rng.normal(size=3)) for _ in range(3))
    u = (b - a) / jnp.linalg.norm(b - a)
    ps = jnp.concatenate([jnp.asarray(rng.normal(size=(6, 3))),
                          jnp.stack([a + t * (b - a) for t in (0.3, 1.0, 1.6, -0.4)])])

    def seg_ad(p):
        return jax.grad(lambda p, a, b: n @ segment_velocity(p, a, b), argnums=(0, 1, 2))(p, a, b)

    def semi_ad(p):
        return jax.grad(lambda p, a, u: n @ semi_infinite_velocity(p, a, u), argnums=(0, 1, 2))(p, a, u)

    ref = jax.jit(jax.vmap(seg_ad))(ps)
    v, *got = jax.jit(segment_influence)(ps.T, a[:, None], b[:, None], n[:, None])
    np.testing.assert_allclose(v.T, jax.vmap(segment_velocity, (0, None, None))(ps, a, b), atol=1e-14)
    for g, r in zip(got, ref):
        np.testing.assert_allclose(g.T, r, rtol=1e-11, atol=1e-12)
    ref = jax.jit(jax.vmap(semi_ad))(ps)
    v, *got = jax.jit(semi_infinite_influence)(ps.T, a[:, None], u[:, None], n[:, None])
    perp = jnp.eye(3) - jnp.outer(u, u)  # d/du matters only normal to the unit vector u
    for g, r, proj in zip(got, ref, (jnp.eye(3), jnp.eye(3), perp)):
        np.testing.assert_allclose(g.T @ proj, r @ proj, rtol=1e-11, atol=1e-12)


# --- references ---------------------------------------------------------------------------------------


def test_avl_trapezoidal_wing(solve_sym):
    """REFERENCES.md A1 (AVL, 1 x 12 uniform panels per side, S_ref 30): CL within 0.1%, CDi within 2%."""
    x, R, s = avl_wing()
    r = solve_sym(x, R, s, flight(1.0))
    assert abs(float(r.CL) / 0.24324 - 1.0) < 1e-3, float(r.CL)
    assert abs(float(r.CDi) / 0.00245 - 1.0) < 2e-2, float(r.CDi)


def test_developed_area_of_avl_wing():
    # exact trapezoid area without incidence: 2 * 7.5 * (2.2 + 1.8) / 2 = 30 m^2, on both wings
    y = np.linspace(0, 7.5, 13)
    c = 2.2 - 0.4 * y / 7.5
    _, _, s = make_wing(y, c, xqc=0.4 * y / 7.5 + 0.25 * c)
    np.testing.assert_allclose(s.reference_area, 30.0, rtol=1e-13)


@pytest.fixture(scope="module")
def elliptic_e(solve_sym):
    return {n: efficiency(solve_sym(*elliptic_wing(n), flight(2.0)), 10.0) for n in (20, 40, 80)}


def test_elliptic_span_efficiency(elliptic_e):
    """REFERENCES.md A2: e within 1% of 1 at 80 cosine panels per side, approaching 1 monotonically."""
    e = elliptic_e
    assert abs(e[80] - 1.0) < 1e-2, e
    assert abs(e[80] - 1.0) < abs(e[40] - 1.0) < abs(e[20] - 1.0), e
    # about first order (REFERENCES: ~1.03 at 20, ~1.007 at 80): the error halves per doubling
    assert 1.6 < (e[20] - 1.0) / (e[40] - 1.0) < 2.4 and 1.6 < (e[40] - 1.0) / (e[80] - 1.0) < 2.4, e


def test_goethert_rule(solve_sym):
    """REFERENCES.md A3: CL(M) = CL(stretched wing, M = 0, on the stretched area) / beta, within 0.1%.

    Exact (to round-off) for an untwisted wing; the A1 wing's 2 deg incidence differs only through the
    stretched trailing-edge height, a second-order effect (~1e-4 here).
    """
    mach = 0.5
    beta = np.sqrt(1.0 - mach**2)
    for incidence in (0.0, 2.0):
        x, R, s = avl_wing()
        xs, Rs, ss = avl_wing(stretch=1.0 / beta)
        if incidence == 0.0:
            x, R, s = _untwist(x, s)
            xs, Rs, ss = _untwist(xs, ss)
        r = solve_sym(x, R, s, flight(1.0, mach))
        r0 = solve_sym(xs, Rs, ss, flight(1.0, 0.0))
        cl_goethert = float(r0.lift / (r0.dynamic_pressure * ss.reference_area)) / beta
        assert abs(float(r.CL) / cl_goethert - 1.0) < (1e-12 if incidence == 0.0 else 1e-3)
        assert float(r.CL) > 1.1 * float(solve_sym(x, R, s, flight(1.0, 0.0)).CL)


def _untwist(x, s):
    """Remove the incidence of a make_wing mesh (rotate chords back to +x about the node)."""
    c = jnp.linalg.norm(s.chord0, axis=-1, keepdims=True) * jnp.array([1.0, 0.0, 0.0])
    return x, identity(x.shape[0]), s._replace(chord0=c)


def test_high_aspect_ratio_limit(solve_sym):
    """REFERENCES.md A3: lift slope of a very high aspect ratio wing -> 2 pi / beta at M = 0.5, within 2%.

    Rectangular wing, AR = 400 (lifting-line deficit 2 / (beta AR) = 0.6%), 20 cosine panels per side.
    """
    mach = 0.5
    y = spanwise(200.0, 20, "cosine")
    x, R, s = make_wing(y, np.ones_like(y))
    alpha = 1.0
    r = solve_sym(x, R, s, flight(alpha, mach))
    slope = float(r.CL) / np.radians(alpha)
    assert abs(slope / (2 * np.pi / np.sqrt(1 - mach**2)) - 1.0) < 2e-2, slope


def test_validate_flight():
    validate_flight(flight(2.0, 0.5))
    with pytest.raises(ValueError, match="mach"):
        validate_flight(flight(2.0, 1.0))
    with pytest.raises(ValueError, match="mach"):
        validate_flight(flight(2.0, 1.3))
    with pytest.warns(UserWarning, match="Prandtl"):
        validate_flight(flight(2.0, 0.8))
    with pytest.raises(ValueError, match="speed"):
        validate_flight(flight(2.0, 0.3, speed=0.0))


# --- consistency and invariance -----------------------------------------------------------------------


def test_symmetric_half_equals_full_wing(solve_sym, solve_full):
    """The mirror image in the influence matrix and the Trefftz plane equals modelling both wings."""
    x, R, s = avl_wing()
    xf = jnp.concatenate([x[:0:-1] * jnp.array([1.0, -1.0, 1.0]), x])
    n = s.elements.shape[0]
    el = jnp.stack([jnp.arange(2 * n), jnp.arange(1, 2 * n + 1)], 1)
    c0 = jnp.concatenate([s.chord0[::-1, ::-1], s.chord0])
    sf = Surface(el, c0, jnp.concatenate([s.axis, s.axis]), s.reference_area)
    f = flight(3.0, 0.4, (0.01, 0.02))
    rh = solve_sym(x, R, s, f)
    rf = solve_full(xf, identity(xf.shape[0]), sf, f)
    np.testing.assert_allclose(rf.gamma[n:], rh.gamma, rtol=1e-12)
    for k in ("lift", "induced_drag", "viscous_drag", "CL", "CDi", "CDv", "CD"):
        np.testing.assert_allclose(getattr(rf, k), getattr(rh, k), rtol=1e-12, err_msg=k)
    np.testing.assert_allclose(rf.force[n + 1:], rh.force[1:], rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(rf.side_force, 0.0, atol=1e-10)


def test_loads_preserve_totals_and_moment_about_beam(solve_sym):
    """Nodal loads sum to the panel forces (force and moment about any point); eq. 14 pitching moment."""
    y = np.linspace(0, 6.0, 13)  # 12 panels: the shape of the A1 mesh, compiled once
    c = 1.2 - 0.05 * y
    x, R, s = make_wing(y, c, xqc=0.1 * y, z=0.05 * y, axis=0.4)
    R = exp_so3(jnp.asarray(np.random.default_rng(1).normal(size=(13, 3))) * 0.05)
    r = solve_sym(x, R, s, flight(4.0, 0.3, (0.01, 0.03)))
    np.testing.assert_allclose(r.force.sum(0), r.panel_force.sum(0), rtol=1e-12)
    p0 = jnp.array([0.3, -1.0, 2.0])
    m_nodes = jnp.sum(jnp.cross(x - p0, r.force) + r.moment, 0)
    m_panels = jnp.sum(jnp.cross(r.panel_center - p0, r.panel_force), 0)
    np.testing.assert_allclose(m_nodes, m_panels, rtol=1e-12, atol=1e-9)
    # viscous drag cd = C1 + C2 cl^2 on q c |s_p| and the Trefftz induced drag of each panel, along the free
    # stream (paper section 5: the total drag loads the structure)
    d = jnp.array([np.cos(np.radians(4.0)), 0.0, np.sin(np.radians(4.0))])
    np.testing.assert_allclose(r.panel_force @ d, r.panel_viscous_drag + r.panel_induced_drag, rtol=1e-12)
    np.testing.assert_allclose(2.0 * r.force.sum(0) @ d, r.drag, rtol=1e-12)
    assert float(r.induced_drag) > 0.1 * float(r.viscous_drag)  # both parts are seen
    area_p = r.panel_lift / (r.dynamic_pressure * r.panel_cl)
    cdv = 2 * jnp.sum(area_p * (0.01 + 0.03 * r.panel_cl**2)) / s.reference_area
    np.testing.assert_allclose(r.CDv, cdv, rtol=1e-12)
    np.testing.assert_allclose(r.CD, r.CDi + r.CDv, rtol=1e-14)
    # eq. 14 on a planar untwisted wing, beam at half chord: the lift at the quarter chord gives the
    # nose-up moment about the beam line M_y = sum 0.25 c F_z (F_x has no arm in z)
    x, R, s = make_wing(y, c, axis=0.5)
    r = solve_sym(x, R, s, flight(2.0))
    chord = jnp.mean(jnp.linalg.norm(s.chord0, axis=-1), -1)
    np.testing.assert_allclose(r.moment[:, 1].sum(), jnp.sum(0.25 * chord * r.panel_force[:, 2]),
                               rtol=1e-12)


def test_translation_invariance(solve_full, solve_sym):
    x, R, s = avl_wing()
    f = flight(3.0, 0.3, (0.01, 0.02))
    # a full (non-mirrored) wing may move anywhere; a mirrored one within its symmetry plane
    for solve, shift in ((solve_full, [1.3, -0.7, 2.1]), (solve_sym, [-4.0, 0.0, 1.5])):
        r0 = solve(x, R, s, f)
        r1 = solve(x + jnp.asarray(shift), R, s, f)
        np.testing.assert_allclose(r1.gamma, r0.gamma, rtol=1e-11)
        np.testing.assert_allclose(r1.force, r0.force, rtol=1e-10, atol=1e-10)
        for k in ("CL", "CDi", "CDv", "side_force"):
            np.testing.assert_allclose(getattr(r1, k), getattr(r0, k), rtol=1e-11, atol=1e-12)


def test_rigid_rotation_equals_angle_of_attack(solve_sym):
    """Pitching the whole wing nose-up by delta about the root equals alpha + delta (mach 0, exact), and
    the change of CL matches the lift slope dCL/dalpha to first order."""
    x, R, s = avl_wing()
    delta = np.radians(0.5)
    rot = rotation_about(jnp.array([0.0, 1.0, 0.0]), delta)  # nose up: chord +x -> (cos, 0, -sin)
    root = x[0]
    xr = root + (x - root) @ rot.T
    Rr = jnp.broadcast_to(rot, R.shape)
    r_rot = solve_sym(xr, Rr, s, flight(1.0))
    r_alpha = solve_sym(x, R, s, flight(1.0 + np.degrees(delta)))
    for k in ("CL", "CDi", "gamma"):
        np.testing.assert_allclose(getattr(r_rot, k), getattr(r_alpha, k), rtol=1e-11, err_msg=k)
    h = 1e-3  # deg; central difference of the lift slope, error ~1e-9 relative
    slope = (solve_sym(x, R, s, flight(1.0 + h)).CL - solve_sym(x, R, s, flight(1.0 - h)).CL) / (
        2 * np.radians(h))
    base = solve_sym(x, R, s, flight(1.0))
    np.testing.assert_allclose(r_rot.CL - base.CL, slope * delta, rtol=2e-3)


def test_fold_hinge_with_collocated_nodes(solve_sym):
    """A hinge's collocated nodes (arbitrary node numbering) at zero fold give the unhinged result."""
    y = np.linspace(0, 8.0, 13)
    c = 1.0 - 0.05 * y
    x, R, s = make_wing(y, c, xqc=0.05 * y, axis=0.35)
    f = flight(2.0, 0.2, (0.01, 0.01))
    r = solve_sym(x, R, s, f)
    # duplicate node 6 (hinge) and renumber the nodes in a scrambled order
    xh = jnp.concatenate([x[:7], x[6:]])  # nodes 0..6, 6', 7..12  -> 14 nodes
    elh = np.array([[i, i + 1] for i in range(6)] + [[i + 1, i + 2] for i in range(6, 12)])
    perm = np.random.default_rng(3).permutation(14)  # new index of old node k is perm[k]
    xp = jnp.zeros_like(xh).at[perm].set(xh)
    sh = s._replace(elements=jnp.asarray(perm[elh]))
    rh = solve_sym(xp, identity(14), sh, f)
    np.testing.assert_allclose(rh.gamma, r.gamma, rtol=1e-12)
    fh = rh.force[perm]  # back to the unscrambled numbering
    np.testing.assert_allclose(fh[6] + fh[7], r.force[6], rtol=1e-12)
    np.testing.assert_allclose(jnp.delete(fh, jnp.array([6, 7]), axis=0),
                               jnp.delete(r.force, 6, axis=0), rtol=1e-12, atol=1e-12)


# --- non-planar ---------------------------------------------------------------------------------------


def _winglet_mesh(n_wing, n_let, b, h, fold_deg):
    """Planar wing 0..b (n_wing panels) and an outboard part of length h folded up by fold_deg about the
    hinge's chord axis; the hinge has two collocated nodes (n_wing and n_wing + 1)."""
    yw = np.linspace(0.0, b, n_wing + 1)
    t = np.linspace(0.0, h, n_let + 1)
    phi = np.radians(fold_deg)
    pts = np.concatenate([np.stack([0 * yw, yw, 0 * yw], 1),
                          np.stack([0 * t, b + t * np.cos(phi), t * np.sin(phi)], 1)])
    nn = len(pts)
    el = np.array([[i, i + 1] for i in range(n_wing)] + [[n_wing + 1 + i, n_wing + 2 + i]
                                                         for i in range(n_let)])
    c0 = np.broadcast_to(np.array([1.0, 0.0, 0.0]), (len(el), 2, 3))
    ax = np.full((len(el), 2), 0.25)
    rot = np.asarray(rotation_about(jnp.array([1.0, 0.0, 0.0]), phi))
    R = np.broadcast_to(np.eye(3), (nn, 3, 3)).copy()
    R[n_wing + 1:] = rot
    x = pts.copy()
    area = developed_area(x, el, c0, ax, symmetric=True)
    return jnp.asarray(x), jnp.asarray(R), Surface(jnp.asarray(el), jnp.asarray(c0), jnp.asarray(ax), area)


def test_vertical_winglet_lowers_induced_drag(solve_sym):
    """Munk: at the same span and lift, a vertical winglet gives less Trefftz drag than the planar wing."""
    b, f = 8.0, flight(3.0)
    y = np.linspace(0.0, b, 21)
    xp, Rp, sp = make_wing(y, np.ones_like(y))
    rp = solve_sym(xp, Rp, sp, f)
    xw, Rw, sw = _winglet_mesh(16, 4, b, 1.0, 90.0)
    rw = solve_sym(xw, Rw, sw, f)
    ep, ew = efficiency(rp, 2 * b), efficiency(rw, 2 * b)
    # D / L^2 (the drag at equal lift, the lattice being linear in alpha to second order) is lower
    assert float(rw.induced_drag / rw.lift**2) < 0.95 * float(rp.induced_drag / rp.lift**2)
    assert ew > 1.05 * ep and ep < 1.0, (ep, ew)


def test_folded_winglet_side_force_no_lift(solve_sym):
    """A 90-degree folded winglet carries side force (inboard, with positive circulation) but no lift."""
    x, R, s = _winglet_mesh(16, 4, 8.0, 1.0, 90.0)
    f = flight(4.0)
    r = solve_sym(x, R, s, f)
    let = slice(16, 20)
    e_lift = jnp.array([-np.sin(np.radians(4.0)), 0.0, np.cos(np.radians(4.0))])
    lift_let = r.panel_force[let] @ e_lift
    side_let = r.panel_force[let, 1].sum()
    assert float(jnp.abs(lift_let).max()) < 1e-12 * float(r.lift)
    assert float(-side_let) > 0.02 * float(r.lift / 2)  # about 4% of the half-wing lift here
    np.testing.assert_allclose(r.panel_lift[let], -r.panel_force[let, 1], rtol=1e-12)
    assert float(r.side_force) == 0.0  # whole aircraft: the mirror winglet cancels it


# --- mesh convergence ---------------------------------------------------------------------------------


def test_convergence_and_spacing(solve_sym):
    """CL converges with the panel count; uniform and cosine spacing agree better as the mesh refines."""
    cl = {(sp, n): float(solve_sym(*avl_wing(n, spacing=sp), flight(1.0)).CL)
          for sp in ("uniform", "cosine") for n in (20, 40, 80)}
    for sp in ("uniform", "cosine"):
        d1 = abs(cl[sp, 40] - cl[sp, 20])
        d2 = abs(cl[sp, 80] - cl[sp, 40])
        assert d2 < 0.7 * d1, (sp, cl)
    gaps = [abs(cl["uniform", n] - cl["cosine", n]) for n in (20, 40, 80)]
    assert gaps[2] < gaps[1] < gaps[0] and gaps[2] < 5e-3 * cl["cosine", 80], cl


# --- derivatives --------------------------------------------------------------------------------------


def _deformed_case(hinge):
    """A swept, tapered, twisted wing with random nodal displacements and rotations (6 panels)."""
    y = np.linspace(0, 6.0, 7)
    x, R, s = make_wing(y, 1.1 - 0.05 * y, twist=np.radians(1 - 0.3 * y), xqc=0.1 * y, z=0.02 * y,
                        axis=0.4)
    rng = np.random.default_rng(7)
    if hinge:  # node 4 duplicated; elements 4.. use the collocated copy
        x = jnp.concatenate([x[:5], x[4:]])
        el = np.array([[0, 1], [1, 2], [2, 3], [3, 4], [5, 6], [6, 7]])
        s = s._replace(elements=jnp.asarray(el))
    n = x.shape[0]
    x = x + 0.05 * jnp.asarray(rng.normal(size=(n, 3)))
    R = exp_so3(0.1 * jnp.asarray(rng.normal(size=(n, 3))))
    return x, R, s


_CASES = {"mirror-hinge": (True, None, True), "full-finite-wake": (False, 40.0, False)}


def _stiffness_and_jacfwd(hinge, **kw):
    """On the deformed test wing at M 0.4: the jitted nodal loads(q, alpha), q0, their jax.jacfwd (jq, ja)
    and the fast stiffness (res, st) with the settings kw."""
    x, R, s = _deformed_case(hinge)
    f = flight(3.0, 0.4, (0.01, 0.02), speed=30.0, density=1.1)

    def loads(q, alpha):
        return nodal_loads(x + q[:, :3], exp_so3(q[:, 3:]) @ R, s, f._replace(alpha=alpha), **kw)

    q0 = jnp.zeros((x.shape[0], 6))
    jq, ja = jax.jit(jax.jacfwd(loads, argnums=(0, 1)))(q0, f.alpha)
    res, st = jax.jit(lambda x, R, s, f: solve_aero_with_stiffness(x, R, s, f, **kw))(x, R, s, f)
    return jax.jit(loads), q0, f, jq, ja, res, st


@pytest.fixture(scope="module", params=list(_CASES))
def load_jacobians(request):
    """Plain loads (jitted), their jax.jacfwd and the fast stiffness, for one case."""
    symmetric, wake_length, hinge = _CASES[request.param]
    loads, q0, f, jq, ja, res, st = _stiffness_and_jacfwd(hinge, symmetric=symmetric, wake_length=wake_length)
    return dict(loads=loads, q0=q0, alpha=f.alpha, jq=jq, ja=ja, res=res, st=st,
                plain=loads(q0, f.alpha), case=(hinge, dict(symmetric=symmetric, wake_length=wake_length)))


def test_stiffness_equals_jacfwd(load_jacobians):
    """The fast local/adjoint-assembled stiffness equals jax.jacfwd of the plain loads to 1e-10."""
    c = load_jacobians
    st, jq, ja = c["st"], c["jq"], c["ja"]
    np.testing.assert_allclose(st.dq, jq, rtol=0, atol=1e-10 * float(jnp.abs(jq).max()))
    np.testing.assert_allclose(st.dalpha, ja, rtol=0, atol=1e-10 * float(jnp.abs(ja).max()))
    loads = jnp.concatenate([c["res"].force, c["res"].moment], -1)
    np.testing.assert_allclose(loads, c["plain"], rtol=1e-12, atol=1e-12)


def test_induced_drag_load_and_its_stiffness(load_jacobians):
    """The induced-drag part of the loads (default on minus ``induced_drag_load=False``) lies along the free
    stream, sums to the Trefftz drag and leaves the lift alone; its stiffness (on minus off) equals the same
    difference of jax.jacfwd to 1e-9 of its own largest entry, per block (dq and dalpha).

    Measured: the term is 96 N/m (dq) and 129 N/rad (dalpha) against 1510 for the whole stiffness (mirror,
    hinge), and matches jacfwd to 2e-15 of itself. Mutations of ``_induced_drag_with_jacobian``, error over
    the term's largest entry: per-pair geometry terms dropped (d_te = 0) 0.70 (dq); the own-panel part of
    d_te dropped 0.19 (dq); d_gamma dropped 0.59 (dq), 1.0 (dalpha); the alpha term dropped 3.7e-4
    (dalpha): each fails here."""
    c = load_jacobians
    hinge, kw = c["case"]
    _, _, f, jq_off, ja_off, res_off, st_off = _stiffness_and_jacfwd(hinge, induced_drag_load=False, **kw)
    res = c["res"]
    d = jnp.array([jnp.cos(f.alpha), 0.0, jnp.sin(f.alpha)])
    extra = res.force - res_off.force
    np.testing.assert_allclose(extra - (extra @ d)[:, None] * d, 0.0, atol=1e-12 * float(jnp.abs(extra).max()))
    np.testing.assert_allclose(jnp.sum(extra @ d), jnp.sum(res.panel_induced_drag), rtol=1e-12)
    np.testing.assert_allclose(res.lift, res_off.lift, rtol=1e-13)
    np.testing.assert_allclose(res_off.force.sum(0) @ d, jnp.sum(res_off.panel_viscous_drag), rtol=1e-12)
    for fast, exact in ((c["st"].dq - st_off.dq, c["jq"] - jq_off), (c["st"].dalpha - st_off.dalpha,
                                                                      c["ja"] - ja_off)):
        scale = float(jnp.abs(exact).max())
        assert scale > 1e-3 * float(jnp.abs(c["jq"]).max())  # a term of its own size, not round-off
        np.testing.assert_allclose(fast, exact, rtol=0, atol=1e-9 * scale)


def test_load_jacobian_matches_finite_differences(load_jacobians):
    """jax.jacfwd of the nodal loads w.r.t. nodal displacements, rotations (R -> exp(dtheta) R) and
    alpha equals central finite differences (step 1e-5) to 1e-6 relative."""
    c = load_jacobians
    loads, q0, alpha = c["loads"], c["q0"], c["alpha"]
    n = q0.size
    jac = jnp.concatenate([c["jq"].reshape(n, n), c["ja"].reshape(n, 1)], 1)
    h = 1e-5
    cols = []
    for k in range(n):
        e = jnp.zeros(n).at[k].set(h).reshape(q0.shape)
        cols.append(((loads(e, alpha) - loads(-e, alpha)) / (2 * h)).ravel())
    cols.append(((loads(q0, alpha + h) - loads(q0, alpha - h)) / (2 * h)).ravel())
    fd = jnp.stack(cols, 1)
    err = float(jnp.abs(jac - fd).max() / jnp.abs(jac).max())
    assert err < 1e-6, err


def test_jit_vmap_over_flight_points(solve_sym):
    """Every flight number is traced: one compiled function, vmapped over alpha and Mach."""
    x, R, s = avl_wing()
    alphas = jnp.radians(jnp.array([0.0, 1.0, 2.0]))
    machs = jnp.array([0.0, 0.3, 0.6])
    batch = Flight(alphas, _f64(np.full(3, 10.0)), _f64(np.ones(3)), machs, _f64(np.zeros((3, 2))))
    cl = jax.jit(jax.vmap(lambda fl: solve_aero(x, R, s, fl, symmetric=True).CL))(batch)
    for i in range(3):
        one = solve_sym(x, R, s, flight(float(np.degrees(alphas[i])), float(machs[i])))
        np.testing.assert_allclose(cl[i], one.CL, rtol=1e-12)


def test_finite_wake_and_zero_density(solve_sym):
    """A long finite wake tends to the semi-infinite one; coefficients stay defined at zero density."""
    x, R, s = avl_wing()
    f = flight(3.0, 0.3)
    r = solve_sym(x, R, s, f)
    finite = jax.jit(lambda x, R, s, f: solve_aero(x, R, s, f, symmetric=True, wake_length=1e4))
    rw = finite(x, R, s, f)
    # the far ends of the legs change the downwash by ~ (span / wake length)^2: 2.6e-8 relative here
    np.testing.assert_allclose(rw.CL, r.CL, rtol=1e-7)
    r0 = solve_sym(x, R, s, f._replace(density=_f64(0.0)))
    np.testing.assert_allclose(r0.CL, r.CL, rtol=1e-14)
    np.testing.assert_allclose(r0.CDi, r.CDi, rtol=1e-14)
    assert float(jnp.abs(r0.force).max()) == 0.0


# --- 2-D strip theory (strip=True) --------------------------------------------------------------------


@pytest.fixture(scope="module")
def solve_strip():
    return jax.jit(lambda x, R, s, f: solve_aero(x, R, s, f, symmetric=True, strip=True))


def test_strip_untwisted_wing_is_thin_airfoil_theory(solve_strip):
    """Strip theory on an untwisted, tapered wing: every panel has cl = 2 pi sin(alpha) (Gamma = pi c V
    sin(alpha), the 1/4-3/4 chord rule, no tip loss), CL = 2 pi sin(alpha), and no induced drag."""
    y = np.linspace(0.0, 4.0, 9)
    c = 1.2 - 0.15 * y
    x, R, s = make_wing(y, c, axis=0.4)
    alpha = np.radians(2.0)
    f = flight(2.0, viscous=(0.01, 0.02), speed=20.0, density=1.2)
    r = solve_strip(x, R, s, f)
    cl = 2 * np.pi * np.sin(alpha)
    np.testing.assert_allclose(r.panel_cl, cl, rtol=1e-10)
    chord = 0.5 * (c[:-1] + c[1:])
    np.testing.assert_allclose(r.gamma, np.pi * chord * 20.0 * np.sin(alpha), rtol=1e-10)
    np.testing.assert_allclose(r.panel_lift, r.dynamic_pressure * chord * np.diff(y) * cl, rtol=1e-10)
    np.testing.assert_allclose(r.CL, cl, rtol=1e-10)  # reference area = developed area (both wings)
    assert float(r.CDi) == 0.0 and float(r.induced_drag) == 0.0
    assert float(jnp.abs(r.panel_induced_drag).max()) == 0.0
    np.testing.assert_allclose(r.CD, r.CDv, rtol=1e-14)
    # no mirror influence: the half model alone has the same panels; its totals are not doubled
    rh = jax.jit(lambda x, R, s, f: solve_aero(x, R, s, f, symmetric=False, strip=True))(x, R, s, f)
    np.testing.assert_allclose(rh.gamma, r.gamma, rtol=1e-14)
    np.testing.assert_allclose(2.0 * rh.lift, r.lift, rtol=1e-14)


def test_strip_goethert_2d(solve_strip):
    """At M = 0.5 the strip lift slope is the 2-D Göthert / Prandtl–Glauert 2 pi / beta.

    Untwisted (incidence from the free stream): cl = 2 pi sin(alpha) / beta exactly, and 2 pi alpha / beta
    within alpha^2 / 6 for small alpha. With a geometric incidence theta the stretched section gives
    cl = 2 pi sin(theta + alpha) (cos^2 theta / beta^2 + sin^2 theta) / (sin^2 theta + cos^2 theta / beta).
    """
    mach = 0.5
    beta = np.sqrt(1.0 - mach**2)
    y = np.linspace(0.0, 4.0, 9)
    x, R, s = make_wing(y, np.ones_like(y))
    for alpha_deg in (0.1, 3.0):
        a = np.radians(alpha_deg)
        r = solve_strip(x, R, s, flight(alpha_deg, mach))
        np.testing.assert_allclose(r.panel_cl, 2 * np.pi * np.sin(a) / beta, rtol=1e-12)
        if alpha_deg < 1.0:
            np.testing.assert_allclose(r.panel_cl, 2 * np.pi * a / beta, rtol=1e-6)
    theta = np.radians(3.0)
    x, R, s = make_wing(y, np.ones_like(y), twist=np.full_like(y, theta))  # equal end chords
    r = solve_strip(x, R, s, flight(1.0, mach))
    c2, s2 = np.cos(theta) ** 2, np.sin(theta) ** 2
    exact = 2 * np.pi * np.sin(theta + np.radians(1.0)) * (c2 / beta**2 + s2) / (s2 + c2 / beta)
    np.testing.assert_allclose(r.panel_cl, exact, rtol=1e-12)
    np.testing.assert_allclose(r.panel_cl, 2 * np.pi * np.sin(theta + np.radians(1.0)) / beta, rtol=2e-3)


def test_lattice_tends_to_strip_theory_at_high_aspect_ratio(solve_sym, solve_strip):
    """Rectangular wings, 20 cosine panels per side: the lattice CL is within 2% of the strip CL at
    AR 200 (1.76%) and 1% at AR 400 (0.93%), the deficit about halving as the aspect ratio doubles."""
    deficit = {}
    for ar in (200.0, 400.0):
        y = spanwise(ar / 2, 20, "cosine")
        x, R, s = make_wing(y, np.ones_like(y))
        f = flight(2.0)
        deficit[ar] = 1.0 - float(solve_sym(x, R, s, f).CL / solve_strip(x, R, s, f).CL)
    assert 0.0 < deficit[200.0] < 2e-2 and 0.0 < deficit[400.0] < 1e-2, deficit
    assert 1.7 < deficit[200.0] / deficit[400.0] < 2.3, deficit


@pytest.mark.parametrize("symmetric", [True, False])
def test_strip_stiffness_equals_jacfwd_and_finite_differences(symmetric):
    """Strip stiffness (local per-panel path) = jax.jacfwd of the strip nodal loads to 1e-10, and
    central finite differences (step 1e-5) to 1e-6; deformed, swept, twisted wing with a hinge, M 0.4."""
    kw = dict(symmetric=symmetric, strip=True)
    loads, q0, f, jq, ja, res, st = _stiffness_and_jacfwd(True, **kw)
    np.testing.assert_allclose(st.dq, jq, rtol=0, atol=1e-10 * float(jnp.abs(jq).max()))
    np.testing.assert_allclose(st.dalpha, ja, rtol=0, atol=1e-10 * float(jnp.abs(ja).max()))
    plain = solve_aero(*_deformed_case(True), f, **kw)
    np.testing.assert_allclose(jnp.concatenate([res.force, res.moment], -1), loads(q0, f.alpha),
                               rtol=1e-12, atol=1e-12)
    for k in ("gamma", "CL", "CDv", "CDi"):
        np.testing.assert_allclose(getattr(res, k), getattr(plain, k), rtol=1e-12, atol=0, err_msg=k)
    n = q0.size
    jac = jnp.concatenate([jq.reshape(n, n), ja.reshape(n, 1)], 1)
    h = 1e-5
    cols = []
    for k in range(n):
        e = jnp.zeros(n).at[k].set(h).reshape(q0.shape)
        cols.append(((loads(e, f.alpha) - loads(-e, f.alpha)) / (2 * h)).ravel())
    cols.append(((loads(q0, f.alpha + h) - loads(q0, f.alpha - h)) / (2 * h)).ravel())
    err = float(jnp.abs(jac - jnp.stack(cols, 1)).max() / jnp.abs(jac).max())
    assert err < 1e-6, err


def _hale_wing(n, twist_root_deg=0.0, twist_tip_deg=0.0):
    """REFERENCES.md E1 planform: 16 m half span, chord 1, straight beam along y at 50% chord, built-in
    twist linear from root to tip (end chords of a panel differ)."""
    y = np.linspace(0.0, 16.0, n + 1)
    th = np.radians(np.linspace(twist_root_deg, twist_tip_deg, n + 1))
    cv = np.stack([np.cos(th), 0 * y, -np.sin(th)], 1)
    x = np.stack([0 * y, y, 0 * y], 1)
    el = np.stack([np.arange(n), np.arange(1, n + 1)], 1)
    c0 = np.stack([cv[el[:, 0]], cv[el[:, 1]]], 1)
    ax = np.full((n, 2), 0.5)
    area = developed_area(x, el, c0, ax, symmetric=True)
    return jnp.asarray(x), identity(n + 1), Surface(jnp.asarray(el), jnp.asarray(c0), jnp.asarray(ax), area)


def test_strip_hale_moment_about_beam_axis(solve_strip):
    """Twisted HALE-like wing at its rigid (built-in) twist, strip theory, alpha 2 deg: the moment about
    the beam axis (y) is the 2-D lift per unit span L' = rho V Gamma times the arm (axis - 1/4) c.

    Exact: each end takes M_y = (axis - 1/4) L' dy (c_end . d) / 2 (the lift is normal to the free stream,
    so its arm is the chord's projection on d, c cos(theta + alpha)); per unit span summed over the panel,
    M_y / dy = L' (axis - 1/4) (c_mean . d), = L' (axis - 1/4) c to O((theta + alpha)^2) (1 - cos 5 deg =
    3.8e-3 at the root, 2.0e-3 on the total).
    Circulation Gamma = pi |c_perp| V sin(phi), phi the angle between the free stream and the panel plane
    (normal c_mean x s), c_perp the mean chord normal to the bound vortex s (|c_perp| = c to 1e-6 here).
    """
    n = 16
    x, R, s = _hale_wing(n, 3.0, -1.0)
    alpha = np.radians(2.0)
    f = flight(2.0, speed=25.0, density=0.0889)
    r = solve_strip(x, R, s, f)
    d = np.array([np.cos(alpha), 0.0, np.sin(alpha)])
    c0 = np.asarray(s.chord0)  # (n, 2, 3); R = I
    cmean = c0.mean(axis=1)
    dy = np.diff(np.asarray(x[:, 1]))
    qc = np.asarray(x)[np.asarray(s.elements)] - 0.25 * c0  # quarter chord, axis at 1/2
    bound = qc[:, 1] - qc[:, 0]  # not quite along y: the end chords differ
    u = bound / np.linalg.norm(bound, axis=1, keepdims=True)
    c_perp = cmean - np.sum(cmean * u, 1, keepdims=True) * u
    normal = np.cross(cmean, bound)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    np.testing.assert_allclose(r.gamma, np.pi * np.linalg.norm(c_perp, axis=1) * 25.0 * (normal @ d),
                               rtol=1e-12)
    np.testing.assert_allclose(r.panel_cl, 2 * np.pi * (normal @ d), rtol=1e-5)  # |c_perp| = c (1 - 1e-6)
    lift_per_span = 0.0889 * 25.0 * np.asarray(r.gamma)  # L' = rho V Gamma
    end_m = 0.25 * lift_per_span[:, None] * dy[:, None] * (c0 @ d) / 2  # (n, 2), axis - 1/4 = 0.25
    m_nodes = np.zeros(n + 1)
    np.add.at(m_nodes, np.asarray(s.elements[:, 0]), end_m[:, 0])
    np.add.at(m_nodes, np.asarray(s.elements[:, 1]), end_m[:, 1])
    np.testing.assert_allclose(r.moment[:, 1], m_nodes, rtol=1e-12, atol=1e-12 * np.abs(m_nodes).max())
    # total, per unit span of each panel: L' (axis - 1/4) (c_mean . d), and the small-angle L' (axis - 1/4) c
    total = float(r.moment[:, 1].sum())
    np.testing.assert_allclose(total, np.sum(0.25 * lift_per_span * dy * (cmean @ d)), rtol=1e-12)
    np.testing.assert_allclose(total, np.sum(0.25 * lift_per_span * dy * 1.0), rtol=4e-3)  # 2.0e-3


def test_strip_divergence_speed_of_hale_wing():
    """REFERENCES.md E1: torsional divergence of the HALE wing (GJ 1e4 N m^2, rho 0.0889) with the strip
    stiffness of the code at alpha 0 and a linear-element torsion model: V_D -> 37.15 m/s (closed form
    V_D^2 = pi^2 GJ / (2 rho e c a L^2), e = 1/4, a = 2 pi), second order in the element size.

    At alpha 0 on the flat wing the lift depends on the twist only (bending does not feed back), so the
    torsion block of the stiffness decides divergence: GJ K_t theta = q K_hat theta.
    """
    gj, rho, span = 1e4, 0.0889, 16.0
    closed = np.sqrt(np.pi**2 * gj / (2 * rho * 0.25 * 2 * np.pi * span**2))
    np.testing.assert_allclose(closed, 37.15, atol=5e-3)
    speeds = {}
    for n in (16, 32):
        x, R, s = _hale_wing(n)
        f = flight(0.0, speed=25.0, density=rho)
        _, st = jax.jit(lambda x, R, s, f: solve_aero_with_stiffness(x, R, s, f, symmetric=True,
                                                                     strip=True))(x, R, s, f)
        k_hat = np.asarray(st.dq[1:, 4, 1:, 4]) / (0.5 * rho * 25.0**2)  # d M_y / d theta_y per unit q
        h = span / n
        kt = np.zeros((n + 1, n + 1))
        for e in range(n):
            kt[e:e + 2, e:e + 2] += gj / h * np.array([[1.0, -1.0], [-1.0, 1.0]])
        lam = np.linalg.eigvals(np.linalg.solve(kt[1:, 1:], k_hat))
        speeds[n] = float(np.sqrt(2.0 / (rho * np.max(lam.real))))
    assert abs(speeds[32] / closed - 1.0) < 1e-3, speeds  # 37.161 at 32 elements
    assert 3.5 < (speeds[16] - closed) / (speeds[32] - closed) < 4.5, speeds
