"""Biot–Savart kernels of straight vortex filaments (unit circulation), safe on the filament itself.

A straight vortex induces no velocity on its own line, so a point on a segment (or exactly on its
end) gets zero velocity, and zero gradient, through the double-``where`` pattern: the singular branch
is never evaluated with a denominator that vanishes. A point on the segment's *extension* needs no
special case: there the closed forms below have a non-zero denominator and give the exact value (zero)
and the exact (finite) gradient. Points within a relative distance of about ``_CORE`` of the filament
(angle subtended at the point within ``_CORE`` of pi), or within ``_END`` (1e-9) times the segment
length of an end, are treated as lying on it.

Vectors are component-first: shape (3,) for one point, or (3, ...) arrays that broadcast against each
other (e.g. points (3, n, 1) against segments (3, 1, m)), which keeps the components in contiguous
blocks (several times faster on CPU than (..., 3) layouts). Lengths in m; velocities in m/s per m^2/s
of circulation (1/m).
"""

import jax.numpy as jnp

__all__ = [
    "cross", "dot", "horseshoe_segments", "horseshoe_velocity", "line_vortex_2d", "segment_influence",
    "segment_velocity", "semi_infinite_influence", "semi_infinite_velocity",
]

_CORE = 1e-6  # relative core size: points with 1 + cos(angle) below _CORE**2 count as on the filament
_END = 1e-9  # points within _END * length of a segment's end count as on it
_FOUR_PI = 4.0 * jnp.pi
_TWO_PI = 2.0 * jnp.pi
_TINY_2D = 1e-20  # m^2: a Trefftz-plane point this close to a trailing vortex gets no velocity from it


def dot(a, b):
    """a . b over the first (component) axis."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def cross(a, b):
    """a x b over the first (component) axis."""
    return jnp.stack([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _safe_sqrt(r2):
    """sqrt(r2) with a finite (zero) gradient at r2 = 0."""
    pos = r2 > 0.0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, r2, 1.0)), 0.0)


def _segment_terms(p, a, b):
    """Shared terms of the segment kernels: r1, r2, |r1|, |r2|, c = r1 x r2, k, and the on-filament mask.

    On the filament: 1 + cos(angle a p b) below _CORE^2 (on the segment), or within _END |b - a| of an
    end (where a point off the line by round-off would otherwise see a velocity ~ 1 / round-off).
    """
    r1 = p - a
    r2 = p - b
    n1 = _safe_sqrt(dot(r1, r1))
    n2 = _safe_sqrt(dot(r2, r2))
    n12 = n1 * n2
    r12 = dot(r1, r2)
    r0 = b - a
    c = cross(r0, r1)  # = r1 x r2, without the cancellation of two long vectors
    beside = r12 < 0.0
    k = jnp.where(beside, dot(c, c) / jnp.where(beside, n12 - r12, 1.0), n12 + r12)
    end = _END * _safe_sqrt(dot(r0, r0))
    on = (k <= _CORE**2 * n12) | (n1 <= end) | (n2 <= end)
    return r1, r2, n1, n2, c, k, on


def segment_velocity(p, a, b):
    """Velocity at p induced by a straight vortex a -> b of unit circulation (Biot–Savart).

    v = (|r1| + |r2|) (r1 x r2) / (4 pi |r1| |r2| k),  k = |r1| |r2| + r1 . r2,  r1 = p - a, r2 = p - b
    (the well-conditioned form of Katz & Plotkin eq. 10.115). Beside the segment (r1 . r2 < 0) k is
    evaluated as |r1 x r2|^2 / (|r1| |r2| - r1 . r2), free of the cancellation that would cost a long
    segment (a far wake leg) its accuracy near it. Zero, with zero gradient, on the segment.

    p, a, b: (3, ...) m, broadcasting -> (3, ...) 1/m.
    """
    r1, r2, n1, n2, c, k, on = _segment_terms(p, a, b)
    den = jnp.where(on, 1.0, _FOUR_PI * n1 * n2 * k)
    return jnp.where(on, 0.0, (n1 + n2) / den) * c


def semi_infinite_velocity(p, a, u):
    """Velocity at p induced by a vortex from a to infinity along the unit vector u, unit circulation.

    v = (u x r) / (4 pi |r| k),  k = |r| - u . r,  r = p - a  (the limit b -> a + L u, L -> inf, of
    ``segment_velocity``); downstream of a (u . r > 0) k = |u x r|^2 / (|r| + u . r). Zero, with zero
    gradient, on the ray; exact on its backward extension.

    p, a, u: (3, ...) (m, m, unit), broadcasting -> (3, ...) 1/m.
    """
    r = p - a
    n = _safe_sqrt(dot(r, r))
    ur = dot(u, r)
    c = cross(u, r)
    ahead = ur > 0.0
    k = jnp.where(ahead, dot(c, c) / jnp.where(ahead, n + ur, 1.0), n - ur)
    on = k <= _CORE**2 * n
    den = jnp.where(on, 1.0, _FOUR_PI * n * k)
    return jnp.where(on, 0.0, 1.0 / den) * c


def horseshoe_segments(corners, d, wake_length=None):
    """The straight pieces of six-point horseshoes (paper eq. 7), as kernel inputs.

    The vortex runs far wake -> TE_a -> QC_a -> QC_b -> TE_b -> far wake; the free legs follow the unit
    vector d (the free stream). With ``wake_length=None`` they are semi-infinite (exact); otherwise
    finite segments of that length, the horseshoe left open at the far end as in eq. 7.

    corners: (..., 4, 3) m, rows TE_a, QC_a, QC_b, TE_b; d: (3,) unit; wake_length: None (static) or m.
    Returns (a, b) finite segments (..., k, 3) and (start, sign) semi-infinite legs along d,
    (..., 2, 3) and (2,), or None when the wake is finite.
    """
    if wake_length is None:
        legs = corners[..., jnp.array([3, 0]), :]
        return (corners[..., :-1, :], corners[..., 1:, :]), (legs, jnp.array([1.0, -1.0]))
    far = corners[..., jnp.array([0, 3]), :] + wake_length * d
    pts = jnp.concatenate([far[..., :1, :], corners, far[..., 1:, :]], axis=-2)
    return (pts[..., :-1, :], pts[..., 1:, :]), None


def horseshoe_velocity(p, corners, d, wake_length=None):
    """Velocity at p induced by one six-point horseshoe of unit circulation (paper eq. 7).

    p: (3,) m; corners: (4, 3) m, rows TE_a, QC_a, QC_b, TE_b; d: (3,) unit free-leg direction;
    wake_length: None (semi-infinite free legs, static) or m. Returns (3,) 1/m.
    """
    (a, b), legs = horseshoe_segments(corners, d, wake_length)
    v = jnp.sum(segment_velocity(p[:, None], a.T, b.T), axis=1)
    if legs is not None:
        start, sign = legs
        v = v + semi_infinite_velocity(p[:, None], start.T, d[:, None]) @ sign
    return v


def line_vortex_2d(p, q, d):
    """Trefftz-plane velocity at p of an infinite vortex through q along the unit vector d, unit circulation.

    v = d x rho / (2 pi |rho|^2),  rho = (p - q) - ((p - q) . d) d. Zero, with zero gradient, when p lies
    on the vortex.

    p, q, d: (3, ...) broadcasting -> (3, ...) 1/m (in the plane normal to d).
    """
    r = p - q
    rho = r - dot(r, d) * d
    r2 = dot(rho, rho)
    on = r2 <= _TINY_2D
    den = jnp.where(on, 1.0, _TWO_PI * r2)
    return jnp.where(on, 0.0, 1.0 / den) * cross(d, rho)


def segment_influence(p, a, b, n):
    """Normal velocity n . v of a unit segment a -> b at p (``segment_velocity``) and its exact gradients.

    With f = (|r1| + |r2|) / (4 pi |r1| |r2| k) and g = n . (r1 x r2), n . v = f g and
    d(f g)/dr1 = f (r2 x n) + f g dln(f)/dr1, dln(f)/dr1 = e1/(|r1|+|r2|) - e1/|r1| - |r2| (e1 + e2)/k
    (e1, e2 the unit vectors of r1, r2; dk/dr1 = |r2| (e1 + e2), free of cancellation), and likewise
    for r2. Zero value and gradients on the segment, as ``segment_velocity``.

    p, a, b, n: (3, ...) broadcasting (n fixed, not differentiated). Returns (v, d/dp, d/da, d/db) of
    n . v: the velocity (3, ...) 1/m and three gradients (3, ...) 1/m^2.
    """
    r1, r2, n1, n2, c, k, on = _segment_terms(p, a, b)
    ks = jnp.where(on, 1.0, k)
    i1 = jnp.where(on, 0.0, 1.0 / jnp.where(on, 1.0, n1))
    i2 = jnp.where(on, 0.0, 1.0 / jnp.where(on, 1.0, n2))
    i12 = jnp.where(on, 0.0, 1.0 / jnp.where(on, 1.0, n1 + n2))
    f = (n1 + n2) * i1 * i2 / (_FOUR_PI * ks)
    val = f * dot(n, c)
    e1, e2 = r1 * i1, r2 * i2
    e = e1 + e2
    d1 = f * cross(r2, n) + val * (e1 * (i12 - i1) - n2 * e / ks)
    d2 = f * cross(n, r1) + val * (e2 * (i12 - i2) - n1 * e / ks)
    return f * c, d1 + d2, -d1, -d2


def semi_infinite_influence(p, a, u, n):
    """Normal velocity n . v of a unit semi-infinite vortex (``semi_infinite_velocity``) and its gradients.

    With f = 1 / (4 pi |r| k), k = |r| - u . r and g = n . (u x r): d(f g)/dr = f (n x u) + f g dln(f)/dr,
    dln(f)/dr = -e/|r| - (e - u)/k (e the unit vector of r), and d(f g)/du = f (r x n) + f g r / k.
    Zero value and gradients on the ray. (The component of d/du along u is that of k = |r| - u . r;
    for a unit u only the perpendicular part is meaningful, and exact.)

    p, a, u, n: (3, ...) broadcasting (n fixed). Returns (v, d/dp, d/da, d/du) of n . v.
    """
    r = p - a
    nr = _safe_sqrt(dot(r, r))
    ur = dot(u, r)
    c = cross(u, r)
    ahead = ur > 0.0
    k = jnp.where(ahead, dot(c, c) / jnp.where(ahead, nr + ur, 1.0), nr - ur)
    on = k <= _CORE**2 * nr
    ks = jnp.where(on, 1.0, k)
    inv = jnp.where(on, 0.0, 1.0 / jnp.where(on, 1.0, nr))
    f = inv / (_FOUR_PI * ks)
    val = f * dot(n, c)
    e = r * inv
    dr = f * cross(n, u) + val * (-e * inv - (e - u) / ks)
    du = f * cross(r, n) + val * r / ks
    return f * c, dr, -dr, du
