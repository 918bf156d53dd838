"""SO(3) utilities: exponential and logarithm maps of rotation vectors.

All functions are exact, finite and differentiable at (and near) zero angle, using the double-``where``
pattern: the singular branch is never evaluated with an argument that makes its value or gradient infinite.
`log_so3` is also exact at and near an angle of pi (see there).
"""

import jax.numpy as jnp

__all__ = ["exp_so3", "inverse_left_jacobian", "inverse_left_jacobian_coefficients", "log_so3", "rotation_about",
           "skew", "unskew"]

_SMALL = 1e-4  # below this angle (rad) the Taylor series are exact to float64 round-off
_AT_PI = 1e-13  # sin t below this: the angle is pi to round-off, the sign of axial(R) is noise


def skew(v):
    """Skew-symmetric matrix ``[v]x`` with ``skew(v) @ w == cross(v, w)``; v: (..., 3)."""
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    o = jnp.zeros_like(x)
    return jnp.stack(
        [jnp.stack([o, -z, y], -1), jnp.stack([z, o, -x], -1), jnp.stack([-y, x, o], -1)], -2
    )


def unskew(m):
    """Axial vector of the skew part of m: (..., 3, 3) -> (..., 3)."""
    return 0.5 * jnp.stack(
        [m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]], -1
    )


def _safe_angle(v):
    """|v| and a mask of small angles, with |v| replaced where it is small so gradients stay finite."""
    t2 = jnp.sum(v * v, axis=-1)
    small = t2 < _SMALL**2
    t = jnp.sqrt(jnp.where(small, 1.0, t2))
    return t, t2, small


def exp_so3(v):
    """Rotation matrix of a rotation vector (Rodrigues): R = I + a [v] + b [v]^2.

    a = sin t / t, b = (1 - cos t) / t^2, t = |v|.  v: (..., 3) rad -> (..., 3, 3).
    """
    t, t2, small = _safe_angle(v)
    a = jnp.where(small, 1.0 - t2 / 6.0 + t2 * t2 / 120.0, jnp.sin(t) / t)
    b = jnp.where(small, 0.5 - t2 / 24.0 + t2 * t2 / 720.0, (1.0 - jnp.cos(t)) / (t * t))
    k = skew(v)
    eye = jnp.broadcast_to(jnp.eye(3, dtype=k.dtype), k.shape)
    return eye + a[..., None, None] * k + b[..., None, None] * (k @ k)


def log_so3(r):
    """Rotation vector of a rotation matrix, angle t in [0, pi]: (..., 3, 3) -> (..., 3) rad.

    t = atan2(|axial(R)|, (tr R - 1)/2). Away from pi, v = t / sin t * axial(R) (a series at zero angle).
    Near pi (cos t < 0, sin t < 1/2) the axial vector is too small to give the axis accurately, so the axis n
    comes from the symmetric part, sym(R) - cos t I = (1 - cos t) n n^T (its column of largest diagonal), with
    the sign of axial(R) = sin t n. At pi (sin t < 1e-13, the round-off of axial(R)) both n and -n are exact;
    the one returned has its largest-magnitude component positive (the branch is discontinuous there, so no
    gradient exists at pi; everywhere else the value and its gradient are finite).
    """
    w = unskew(r)
    s2 = jnp.sum(w * w, axis=-1)
    c = 0.5 * (jnp.trace(r, axis1=-2, axis2=-1) - 1.0)
    small = (s2 < _SMALL**2) & (c > 0.0)
    near_pi = (s2 < 0.25) & (c < 0.0)
    s = jnp.sqrt(jnp.where(small | (s2 == 0.0), 1.0, s2))
    t = jnp.arctan2(jnp.where(s2 == 0.0, 0.0, s), c)
    # t / sin t with sin t = s; near zero: 1 + s^2/6 + 3 s^4/40 (series of asin(s)/s, c > 0 there)
    f = jnp.where(small, 1.0 + s2 / 6.0 + 3.0 * s2 * s2 / 40.0, t / jnp.where(near_pi, 1.0, s))
    # near pi: the axis from the symmetric part
    b = 0.5 * (r + jnp.swapaxes(r, -1, -2)) - c[..., None, None] * jnp.eye(3, dtype=r.dtype)
    diag = jnp.diagonal(b, axis1=-2, axis2=-1)
    k = jnp.argmax(diag, axis=-1)
    column = jnp.take_along_axis(b, k[..., None, None], axis=-1)[..., 0]
    norm = jnp.sqrt(jnp.where(near_pi, jnp.take_along_axis(diag, k[..., None], -1)[..., 0] * (1.0 - c), 1.0))
    n = column / norm[..., None]
    sign = jnp.where((jnp.sum(n * w, axis=-1) < 0.0) & (s2 > _AT_PI**2), -1.0, 1.0)
    return jnp.where(near_pi[..., None], (sign * t)[..., None] * n, f[..., None] * w)


def inverse_left_jacobian_coefficients(x):
    """c(x) = (1 - (t/2) cot(t/2)) / t^2 and dc/dx at x = t^2: the [theta]^2 coefficient of the inverse left
    Jacobian of SO(3), J^-1(theta) = I - [theta]/2 + c [theta]^2. Series below t = 0.1 (Bernoulli numbers;
    relative truncation error below 1e-16 there), double-`where` safe at zero."""
    small = x < 1e-2
    xs = jnp.where(small, 1.0, x)
    t = jnp.sqrt(xs)
    h = 0.5 * t / jnp.tan(0.5 * t)  # (t/2) cot(t/2)
    dh = 0.5 / jnp.tan(0.5 * t) - 0.25 * t / jnp.sin(0.5 * t) ** 2  # dh/dt
    c = (1.0 - h) / xs
    dc = (-dh / xs - 2.0 * (1.0 - h) / (xs * t)) / (2.0 * t)
    c_series = 1.0 / 12.0 + x * (1.0 / 720.0 + x * (1.0 / 30240.0 + x * (1.0 / 1209600.0 + x / 47900160.0)))
    dc_series = 1.0 / 720.0 + x * (2.0 / 30240.0 + x * (3.0 / 1209600.0 + x * 4.0 / 47900160.0))
    return jnp.where(small, c_series, c), jnp.where(small, dc_series, dc)


def inverse_left_jacobian(v):
    """J_l^-1(v) of SO(3): log(exp(w) exp(v)) = v + J_l^-1(v) w + O(w^2) (a left increment w of the rotation
    exp(v) changes its rotation vector by J_l^-1 w): I - [v]/2 + c [v]^2
    (`inverse_left_jacobian_coefficients`); singular at an angle of 2 pi. v: (3,)."""
    k = skew(v)
    return jnp.eye(3, dtype=k.dtype) - 0.5 * k + inverse_left_jacobian_coefficients(v @ v)[0] * (k @ k)


def rotation_about(axis, angle):
    """Rotation matrix of ``angle`` (rad) about the unit vector ``axis``."""
    return exp_so3(jnp.asarray(angle)[..., None] * axis)
