"""The corotational Timoshenko beam element (Battini & Pacoste 2002; paper section 4).

Local element (paper eqs. 1-2): linear, shear-flexible, with the full 6x6 section stiffness C interpolated
linearly along the element. Its stiffness comes from the flexibility method: the compliance of the free end of
the element clamped at its first node is G = int_0^l0 E(x)^T C(x)^-1 E(x) dx, E(x) the transfer of an end load
to the section at x, so K = G^-1 is exact for any C(x) (no shear locking) up to the Gauss quadrature of C^-1.

Corotational kinematics (paper eqs. 3-6): the rigid element frame Tr has its first axis along the chord of the
deformed element and its others set by the mean of the nodal triads' second axes (Battini & Pacoste); the
local deformations are the elongation l - l0 and the nodal rotations theta_i = log(Tr^T T_i) of the triads
T_i = R_i T0 in that frame. The strain
energy is U = 1/2 d^T K d with d the end-2 deformation relative to end 1 in the rigid frame; internal forces are
its gradient with respect to nodal translations and spatial rotation increments (R -> exp(dtheta) R).

`force_and_tangent` evaluates the forces f = B^T K d and their consistent tangent k = B^T K B + G in closed form
(B = dd/dq, G = d(B^T m)/dq at fixed m = K d), the variations of Battini & Pacoste (2002, section 3): equal to
`jax.grad` of the energy and to `jax.jacfwd` of those forces to round-off (tests/test_beam.py), at a fraction
of their cost (one Newton iteration evaluates every element's tangent; DESIGN.md section 7).
"""

import numpy as np
import jax
import jax.numpy as jnp

from morphjax.rotations import inverse_left_jacobian_coefficients, log_so3, skew

__all__ = [
    "force_and_tangent", "internal_force", "local_deformation", "local_stiffness", "rigid_frame", "strain_energy",
]

_GAUSS_X, _GAUSS_W = np.polynomial.legendre.leggauss(4)  # exact for constant C (integrand quadratic)


def local_stiffness(C_ends, l0):
    """Stiffness (6, 6) of the free end of an element clamped at end 1, in the element frame.

    C_ends: (2, 6, 6) section stiffness at the two ends (linear in between); l0: undeformed length (m).
    Returns K = G^-1 with G = int_0^l0 E^T C^-1 E dx, E = [[I, 0], [(l0 - x) [e1]x, I]].
    """
    e1 = jnp.array([1.0, 0.0, 0.0])
    eye = jnp.eye(3)
    zero = jnp.zeros((3, 3))

    def integrand(xi):  # xi in [0, 1]
        C = (1.0 - xi) * C_ends[0] + xi * C_ends[1]
        arm = (1.0 - xi) * l0 * skew(e1)
        E = jnp.block([[eye, zero], [arm, eye]])
        return E.T @ jnp.linalg.solve(C, E)

    xi = 0.5 * (jnp.asarray(_GAUSS_X) + 1.0)
    G = 0.5 * l0 * jnp.einsum("g,gij->ij", jnp.asarray(_GAUSS_W), jax.vmap(integrand)(xi))
    return jnp.linalg.inv(0.5 * (G + G.T))


def rigid_frame(x1, x2, T1, T2):
    """Rigid element frame Tr (columns r1, r2, r3), Battini & Pacoste (2002): r1 along x2 - x1,
    r3 = r1 x q / |r1 x q|, r2 = r3 x r1, with q the mean of the nodal triads' second axes."""
    r1 = (x2 - x1) / jnp.linalg.norm(x2 - x1)
    q = 0.5 * (T1[:, 1] + T2[:, 1])
    r3 = jnp.cross(r1, q)
    r3 = r3 / jnp.linalg.norm(r3)
    return jnp.stack([r1, jnp.cross(r3, r1), r3], axis=1)


def local_deformation(x1, x2, T1, T2, l0):
    """Deformation d (6,) of end 2 relative to end 1 in the rigid frame (m, rad), from the nodal triads."""
    Tr = rigid_frame(x1, x2, T1, T2)
    th1 = log_so3(Tr.T @ T1)
    th2 = log_so3(Tr.T @ T2)
    stretch = jnp.linalg.norm(x2 - x1) - l0
    e1 = jnp.array([1.0, 0.0, 0.0])
    return jnp.concatenate([stretch * e1 + l0 * jnp.cross(e1, th1), th2 - th1])


def strain_energy(x1, x2, R1, R2, T0, l0, K):
    """Strain energy (J) of one element: 1/2 d^T K d (paper eq. 1).

    R_i: nodal rotations; T0: (2, 3, 3) stress-free frames of the two element ends (the section frame, turned
    by the shear and twist morphing, see `morphjax.structure.assembly.element_frames`)."""
    d = local_deformation(x1, x2, R1 @ T0[0], R2 @ T0[1], l0)
    return 0.5 * d @ K @ d


def _spin(v):
    """I + [v] + [v]^2 / 2: equals exp_so3(v) to second order, so first and second derivatives at v = 0 are
    exact and cheap (only derivatives at zero increment are ever taken)."""
    k = skew(v)
    return jnp.eye(3) + k + 0.5 * k @ k


def _perturbed_energy(dq, x1, x2, R1, R2, T0, l0, K):
    """Energy after nodal increments dq = (du1, dtheta1, du2, dtheta2) (12,), rotations spatial."""
    return strain_energy(x1 + dq[0:3], x2 + dq[6:9], _spin(dq[3:6]) @ R1, _spin(dq[9:12]) @ R2, T0, l0, K)


def internal_force(x1, x2, R1, R2, T0, l0, K):
    """Nodal internal forces and moments (12,) = dU/d(du1, dtheta1, du2, dtheta2) at zero (paper eq. 4)."""
    return jax.grad(_perturbed_energy)(jnp.zeros(12), x1, x2, R1, R2, T0, l0, K)


def _outer(a, b):
    return a[:, None] * b[None, :]


def force_and_tangent(x1, x2, R1, R2, T0, l0, K):
    """Internal forces (12,) and their consistent tangent (12, 12) in closed form (paper eqs. 4-5).

    Same arguments as `strain_energy`. Dofs dq = (du1, dw1, du2, dw2), dw_i spatial rotation increments
    (T_i -> exp(dw_i) T_i). The rigid frame Tr = [r1 r2 r3] (`rigid_frame`) turns by the spin omega = Omega dq
    (in Tr): omega_2, omega_3 from dr1 = (I - r1 r1^T)(du2 - du1) / l, omega_1 from keeping r3 . q = 0. The
    local rotations theta_i = log(Tr^T T_i) vary as dtheta_i = J^-1(theta_i) (Tr^T dw_i - omega) (J the left
    Jacobian of SO(3)), so dd = B dq = [e1 dl + l0 e1 x dtheta_1, dtheta_2 - dtheta_1]. Then f = B^T m,
    m = K d, and k = B^T K B + d(B^T m)/dq at fixed m, every term a product of 3 x 12 variation matrices.
    Equal to jax.grad of `strain_energy` and jax.jacfwd of those forces to round-off (tests/test_beam.py).
    """
    dtype = jnp.result_type(x1, R1, K)
    eye, zero = jnp.eye(3, dtype=dtype), jnp.zeros((3, 3), dtype)
    T1, T2 = R1 @ T0[0], R2 @ T0[1]
    t1, t2 = T1[:, 1], T2[:, 1]
    dx = x2 - x1
    l = jnp.linalg.norm(dx)
    r1 = dx / l
    q = 0.5 * (t1 + t2)
    c = jnp.cross(r1, q)
    r3 = c / jnp.linalg.norm(c)
    r2 = jnp.cross(r3, r1)
    Tr = jnp.stack([r1, r2, r3], axis=1)
    th1, th2 = log_so3(Tr.T @ T1), log_so3(Tr.T @ T2)
    e1 = jnp.array([1.0, 0.0, 0.0], dtype)
    d = jnp.concatenate([(l - l0) * e1 + l0 * jnp.cross(e1, th1), th2 - th1])
    Ks = 0.5 * (K + K.T)  # U = 1/2 d^T K d: its gradient sees the symmetric part
    m = Ks @ d

    # first variations, as (3, 12) or (12,) matrices acting on dq
    X = jnp.concatenate([-eye, zero, eye, zero], axis=1)  # d(x2 - x1)
    E1 = jnp.concatenate([zero, eye, zero, zero], axis=1)  # dtheta_1
    E2 = jnp.concatenate([zero, zero, zero, eye], axis=1)  # dtheta_2
    q1, q2 = q @ r1, q @ r2
    eta = q1 / q2
    n1, n2 = jnp.cross(t1, r3), jnp.cross(t2, r3)
    dl = r1 @ X
    om2, om3 = -(r3 @ X) / l, (r2 @ X) / l
    om1 = eta * om2 + (n1 @ E1 + n2 @ E2) / (2.0 * q2)
    Omega = jnp.stack([om1, om2, om3])  # local spin of the rigid frame
    W = Tr @ Omega  # its spatial spin

    def jinv(th):
        k = skew(th)
        cc, dcc = inverse_left_jacobian_coefficients(th @ th)
        return eye - 0.5 * k + cc * (k @ k), cc, dcc

    J1, c1, dc1 = jinv(th1)
    J2, c2, dc2 = jinv(th2)
    Th1 = J1 @ (Tr.T @ E1 - Omega)
    Th2 = J2 @ (Tr.T @ E2 - Omega)
    B = jnp.concatenate([_outer(e1, dl) + l0 * skew(e1) @ Th1, Th2 - Th1])

    # forces: m . dd = m0 dl + a1 . dtheta_1 + a2 . dtheta_2 = m0 dl + b_i . (Tr^T dtheta_i - omega)
    a1 = l0 * jnp.cross(m[:3], e1) - m[3:]
    a2 = m[3:]
    b1, b2 = J1.T @ a1, J2.T @ a2
    s = b1 + b2
    cs = s[0] / (2.0 * q2)
    gb = ((s[0] * eta + s[1]) * r3 - s[2] * r2) / l
    g = gb + m[0] * r1
    Tb1, Tb2 = Tr @ b1, Tr @ b2
    f = jnp.concatenate([-g, Tb1 - cs * n1, g, Tb2 - cs * n2])

    # geometric part: variation of f at fixed m
    def dJt_a(th, a, cc, dcc):  # d(J^-T(theta) a) / dtheta, J^-T a = a + theta x a / 2 + c theta x (theta x a)
        ta = th @ a
        txtxa = th * ta - a * (th @ th)
        return -0.5 * skew(a) + cc * (ta * eye + _outer(th, a) - 2.0 * _outer(a, th)) + 2.0 * dcc * _outer(txtxa, th)

    db1 = dJt_a(th1, a1, c1, dc1) @ Th1
    db2 = dJt_a(th2, a2, c2, dc2) @ Th2
    ds = db1 + db2
    dr1, dr2, dr3 = -skew(r1) @ W, -skew(r2) @ W, -skew(r3) @ W
    dq = -0.5 * (skew(t1) @ E1 + skew(t2) @ E2)
    dq1, dq2 = r1 @ dq + q @ dr1, r2 @ dq + q @ dr2
    deta = (dq1 - eta * dq2) / q2
    dcs = (ds[0] - 2.0 * cs * dq2) / (2.0 * q2)
    dg = (_outer(r3, ds[0] * eta + s[0] * deta + ds[1]) + (s[0] * eta + s[1]) * dr3 - _outer(r2, ds[2])
          - s[2] * dr2 - _outer(gb, dl)) / l + m[0] * dr1
    R3 = skew(r3)

    def dfw(Tb, db, t, n, E):  # variation of Tr b - cs (t x r3)
        return (-skew(Tb) @ W + Tr @ db - _outer(n, dcs) - cs * (R3 @ skew(t) @ E - skew(t) @ R3 @ W))

    G = jnp.concatenate([-dg, dfw(Tb1, db1, t1, n1, E1), dg, dfw(Tb2, db2, t2, n2, E2)])
    return f, B.T @ Ks @ B + G
