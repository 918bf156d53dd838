import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from morphjax.rotations import exp_so3, inverse_left_jacobian, log_so3, skew, unskew


@pytest.mark.parametrize("angle", [0.0, 1e-9, 1e-5, 1e-3, 0.5, 2.0, 3.0])
def test_exp_log_against_scipy(angle):
    rng = np.random.default_rng(0)
    axis = rng.normal(size=3)
    v = angle * axis / np.linalg.norm(axis)
    R = exp_so3(jnp.asarray(v))
    np.testing.assert_allclose(R, Rotation.from_rotvec(v).as_matrix(), atol=1e-15)
    np.testing.assert_allclose(log_so3(R), v, atol=1e-13)


def test_finite_gradients_at_zero():
    z = jnp.zeros(3)
    J = jax.jacfwd(exp_so3)(z)
    np.testing.assert_allclose(J, jax.vmap(skew, in_axes=1, out_axes=2)(jnp.eye(3)), atol=1e-15)
    H = jax.hessian(lambda v: jnp.sum(exp_so3(v) ** 2))(z)
    assert np.all(np.isfinite(H))
    g = jax.jacfwd(lambda v: log_so3(exp_so3(v)))(z)
    np.testing.assert_allclose(g, np.eye(3), atol=1e-14)
    assert np.all(np.isfinite(jax.hessian(lambda v: jnp.sum(log_so3(exp_so3(v)) ** 2))(z)))


@pytest.mark.parametrize("angle", [1e-6, 1e-4 * 0.999, 1e-4 * 1.001, 0.3])
def test_log_derivative_is_continuous_across_the_series_switch(angle):
    """The Jacobian of log(exp(v)) is I for any v along one axis; check it on both sides of the switch."""
    v = jnp.array([angle, 0.0, 0.0])
    np.testing.assert_allclose(jax.jacfwd(lambda u: log_so3(exp_so3(u)))(v)[0, 0], 1.0, atol=1e-10)


def test_skew_unskew():
    v = jnp.array([0.3, -1.2, 2.0])
    w = jnp.array([1.0, 0.5, -0.7])
    np.testing.assert_allclose(skew(v) @ w, np.cross(v, w), atol=1e-15)
    np.testing.assert_allclose(unskew(skew(v)), v)


def _axis(seed):
    a = np.random.default_rng(seed).normal(size=3)
    return a / np.linalg.norm(a)


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("angle", [np.pi, np.pi - 1e-8, np.pi - 1e-5, np.pi - 0.4])
def test_log_at_and_near_pi(angle, seed):
    """log_so3 through pi (it fed NaN into nodes.rotation at pi): the rotation vector of norm `angle`,
    equal to scipy's, exp(log R) = R to round-off; at exactly pi the sign is the documented one (largest
    component positive). The axial-vector formula alone gives NaN at pi and an error of 1e-8 at pi - 1e-8."""
    n = _axis(seed)
    R = Rotation.from_rotvec(angle * n).as_matrix()
    v = np.asarray(log_so3(jnp.asarray(R)))
    assert np.all(np.isfinite(v))
    assert np.linalg.norm(v) == pytest.approx(angle, abs=1e-14)
    np.testing.assert_allclose(exp_so3(jnp.asarray(v)), R, atol=1e-15)
    if angle == np.pi:
        assert v[np.argmax(np.abs(v))] > 0.0
        np.testing.assert_allclose(np.abs(v), np.pi * np.abs(n), atol=1e-14)
    else:
        np.testing.assert_allclose(v, angle * n, atol=1e-14)
        np.testing.assert_allclose(v, Rotation.from_matrix(R).as_rotvec(), atol=1e-14)


def test_log_of_random_rotations_against_scipy():
    """Uniformly random rotations (angles over the whole of [0, pi)): log_so3 equals scipy's as_rotvec."""
    rotations = Rotation.random(500, random_state=3)
    v = np.asarray(log_so3(jnp.asarray(rotations.as_matrix())))
    np.testing.assert_allclose(v, rotations.as_rotvec(), atol=1e-13)


@pytest.mark.parametrize("angle", [np.pi - 1e-8, np.pi - 1e-3, 2.9])
def test_log_gradient_near_pi(angle):
    """Below pi the log is smooth: d log(exp(v)) / dv = I, and the gradient of a function of the rotation
    vector matches central differences along the manifold; at exactly pi the Jacobian is still finite."""
    v = jnp.asarray(angle * _axis(5))
    np.testing.assert_allclose(jax.jacfwd(lambda u: log_so3(exp_so3(u)))(v), np.eye(3), atol=1e-7)
    R = exp_so3(v)

    def f(d):  # a scalar function of log(R exp(d)), d a perturbation in the tangent space
        return jnp.sum(jnp.sin(log_so3(R @ exp_so3(d))))

    g = np.asarray(jax.grad(f)(jnp.zeros(3)))
    h = 1e-2 * (np.pi - angle) if angle > 3.0 else 1e-6  # the log bends on the scale of pi - angle
    fd = [(float(f(jnp.asarray(h * e))) - float(f(jnp.asarray(-h * e)))) / (2 * h) for e in np.eye(3)]
    np.testing.assert_allclose(g, fd, rtol=1e-4, atol=1e-8)
    at_pi = jax.jacfwd(lambda u: log_so3(exp_so3(u)))(jnp.asarray(np.pi * _axis(5)))
    assert np.all(np.isfinite(at_pi))


@pytest.mark.parametrize("angle", [0.0, 1e-9, 9e-5, 1.1e-4, 0.5, 2.0, 3.0])
def test_inverse_left_jacobian_is_the_derivative_of_log_under_a_left_increment(angle):
    """d/dw log(exp(w) exp(v)) at w = 0 (central differences of scipy's rotations, step 1e-6) equals
    J_l^-1(v) to 1e-8, on both sides of the series switch at 1e-4 rad; J_l^-1(0) = I."""
    rng = np.random.default_rng(1)
    axis = rng.normal(size=3)
    v = angle * axis / np.linalg.norm(axis)
    R = Rotation.from_rotvec(v)
    h = 1e-6
    fd = np.stack([(Rotation.from_rotvec(h * e) * R).as_rotvec() - (Rotation.from_rotvec(-h * e) * R).as_rotvec()
                   for e in np.eye(3)], axis=1) / (2 * h)
    np.testing.assert_allclose(inverse_left_jacobian(jnp.asarray(v)), fd, atol=1e-8)
    if angle == 0.0:
        np.testing.assert_array_equal(inverse_left_jacobian(jnp.asarray(v)), np.eye(3))
