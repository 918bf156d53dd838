"""Panel forces, their mapping onto the beam nodes, and the Trefftz-plane induced drag (eqs. 11–14).

Per panel (bound vortex s = QC_b - QC_a, circulation Gamma, mean chord c, free stream V d):

- Kutta–Joukowski force with the free-stream velocity, ``F = rho Gamma V d x s`` (eq. 11 and DESIGN.md
  section 1); its magnitude is the panel lift ``L = rho V Gamma |s_p|`` with ``s_p = s - (s . d) d`` the
  projection of the bound vortex on the Trefftz plane.
- local lift coefficient ``cl = L / (q c |s_p|) = 2 Gamma / (V c)``,
- viscous drag ``D_v = q c |s_p| (C1 + C2 cl^2)`` along d (eq. 13), acting on the structure too,
- induced drag ``D_i`` along d, the panel's own Trefftz-plane contribution of eq. 12 (below), acting on the
  structure too unless switched off (``[aero] induced_drag_load``).

Paper section 5 builds the aerodynamic force vector from "the lifting force, the total drag and the
aerodynamic moment" per panel; the Kutta–Joukowski force with the free-stream velocity (eq. 11) has no
component along d, so the induced drag is not in it, and the panel's drag on the structure is
D_v + D_i with D_i of eq. 12 for that panel (its trailing-vortex trace, the induced velocity of the whole
wake and of the image). Both drags lie along d, normal to the lift direction, so the lift is unchanged.

All act on the quarter-chord line; since the circulation is constant along the bound vortex, each end
takes half the panel force, applied at its quarter-chord point. The nodal moment is then the moment
about the node, ``(QC_end - x_end) x F / 2 = (1/4 - axis) c_end x F / 2``: the aerodynamic moment about
the beam reference line (eq. 14). Total force and moment about any point are preserved exactly.

The induced drag comes from the Trefftz plane (eq. 12): the free legs of every horseshoe (and of its
mirror image) become two-dimensional point vortices at the traces of the trailing-edge points; each
panel's wake trace is the segment between them, with length |t|, normal d x t / |t| and its midpoint
as control point: ``D_i = -(rho/2) Gamma_i (w_i . n_i) |t_i|``, ``w_i = sum_j Gamma_j w_ij``, so
``D_i = -(rho/2) Gamma_i sum_j phi_ij Gamma_j`` with ``phi_ij = (d x t_i) . w_ij`` (``trefftz_influence``).
Valid for non-planar and folded wakes.
"""

import jax.numpy as jnp

from morphjax.aero.biot_savart import _TINY_2D
from morphjax.aero.geometry import MIRROR

__all__ = ["panel_end_loads", "scatter_to_nodes", "stream_directions", "trefftz_drag", "trefftz_influence"]


def _safe_norm(r):
    """|r| over the last axis, with a finite (zero) gradient at r = 0."""
    r2 = jnp.sum(r * r, axis=-1)
    pos = r2 > 0.0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, r2, 1.0)), 0.0)


def stream_directions(alpha):
    """Free-stream direction d = (cos a, 0, sin a) and lift direction (-sin a, 0, cos a); alpha in rad."""
    ca, sa = jnp.cos(alpha), jnp.sin(alpha)
    z = jnp.zeros_like(ca)
    return jnp.stack([ca, z, sa]), jnp.stack([-sa, z, ca])


def panel_end_loads(gamma, x_end, c_end, axis_end, chord_len, alpha, speed, density, viscous, induced=0.0):
    """Loads that one panel puts on its two element ends, and its force quantities (eqs. 11–14).

    gamma: () m^2/s; x_end: (2, 3) m; c_end: (2, 3) m deformed chords; axis_end: (2,); chord_len: () m;
    alpha: () rad; speed: () m/s; density: () kg/m^3; viscous: (2,) C1, C2; induced: () N, the panel's
    induced drag (eq. 12) that acts on the structure along d (0: none).
    Returns (loads (2, 6) [force N, moment about the node N m] per end,
             (force (3,) N, lift () N, cl (), viscous drag () N)).
    """
    d, _ = stream_directions(alpha)
    qc = x_end + (0.25 - axis_end[:, None]) * c_end
    s = qc[1] - qc[0]
    sp = _safe_norm(s - jnp.dot(s, d) * d)
    q = 0.5 * density * speed**2
    cl = 2.0 * gamma / (speed * chord_len)
    drag_v = q * chord_len * sp * (viscous[0] + viscous[1] * cl**2)
    force = density * gamma * speed * jnp.cross(d, s) + (drag_v + induced) * d
    half = jnp.broadcast_to(0.5 * force, (2, 3))
    moment = jnp.cross(qc - x_end, half)
    lift = density * speed * gamma * sp
    return jnp.concatenate([half, moment], axis=-1), (force, lift, cl, drag_v)


def scatter_to_nodes(end_values, elements, n_nodes):
    """Sum per-element-end values (n_el, 2, ...) onto the nodes: (n_nodes, ...)."""
    out = jnp.zeros((n_nodes,) + end_values.shape[2:], end_values.dtype)
    return out.at[elements[:, 0]].add(end_values[:, 0]).at[elements[:, 1]].add(end_values[:, 1])


def trefftz_influence(te, d, *, symmetric=False, gradients=False):
    """phi_ij of eq. 12 (D_i = -(rho/2) Gamma_i sum_j phi_ij Gamma_j) and, optionally, its exact gradients.

    Panel i's wake trace t_i = TE_b - TE_a, projected on the Trefftz plane, with midpoint m_i; the trailing
    vortices of panel j of unit circulation (+1 along d at TE_b, -1 at TE_a; with ``symmetric`` also the
    image, opposite signs) induce w_ij = sum_k s_k d x rho_k / (2 pi |rho_k|^2), rho_k = m_i - P_k projected
    (``line_vortex_2d``), so phi_ij = (d x t_i) . w_ij = sum_k s_k (t_i . rho_k) / (2 pi |rho_k|^2). With
    raw points, t . rho = T . R - (T . d)(R . d) and |rho|^2 = R . R - (R . d)^2 (T, R unprojected), whose
    derivatives are closed-form. A point within ``_TINY_2D`` of a vortex gets nothing from it.

    te: (n_el, 2, 3) m [TE_a, TE_b] in the lattice coordinates; d: (3,) unit free stream. Returns phi
    (n_el, n_el), and with ``gradients`` also d phi_ij / d te_i (n, n, 2, 3), d phi_ij / d te_j (n, n, 2, 3)
    and d phi_ij / d d (n, n, 3), 1/m or 1.
    """
    ends, signs, mirror = [1, 0], [1.0, -1.0], [False, False]
    if symmetric:
        ends, signs, mirror = ends + ends, signs + [-1.0, 1.0], mirror + [True, True]
    sgn = jnp.array(signs)
    flip = jnp.stack([MIRROR if m else jnp.ones(3) for m in mirror])  # (k, 3)
    T = te[:, 1] - te[:, 0]
    R = 0.5 * (te[:, 0] + te[:, 1])[:, None, None] - te[None, :, jnp.array(ends)] * flip  # (i, j, k, 3)
    Td, Rd = T @ d, R @ d
    u = jnp.einsum("ix,ijkx->ijk", T, R) - Td[:, None, None] * Rd
    r2 = jnp.sum(R * R, -1) - Rd**2
    on = r2 <= _TINY_2D
    inv = jnp.where(on, 0.0, 1.0 / jnp.where(on, 1.0, r2)) / (2.0 * jnp.pi)  # 1 / (2 pi |rho|^2)
    phi = jnp.einsum("ijk,k->ij", u * inv, sgn)
    if not gradients:
        return phi
    rho = R - Rd[..., None] * d
    t = T - Td[:, None] * d
    g_t = jnp.einsum("ijkx,k->ijx", rho * inv[..., None], sgn)  # d phi / dT
    both = 2.0 * jnp.pi * inv  # 1 / |rho|^2
    g_r = (t[:, None, None] - 2.0 * (u * both)[..., None] * rho) * (inv * sgn)[..., None]  # d phi / dR per k
    g_d = jnp.einsum("ijkx,k->ijx", ((-Rd[..., None] * T[:, None, None] - Td[:, None, None, None] * R)
                                     + 2.0 * (u * Rd * both)[..., None] * R) * inv[..., None], sgn)
    g_rs = jnp.sum(g_r, axis=2)
    g_i = jnp.stack([0.5 * g_rs - g_t, 0.5 * g_rs + g_t], axis=2)
    g_j = jnp.zeros_like(g_i)
    for k, e in enumerate(ends):
        g_j = g_j.at[:, :, e].add(-g_r[:, :, k] * flip[k])
    return phi, g_i, g_j, g_d


def trefftz_drag(gamma, te, d, density, *, symmetric=False):
    """Induced drag of each panel from a Trefftz-plane analysis (eq. 12), modelled half only:
    D_i = -(rho/2) Gamma_i sum_j phi_ij Gamma_j (``trefftz_influence``).

    gamma: (n_el,) m^2/s; te: (n_el, 2, 3) m trailing-edge points (the free-leg starts, in the lattice
    coordinates); d: (3,) unit free stream; density: () kg/m^3. With ``symmetric`` the mirror image wake
    induces velocity too (the whole-aircraft drag is then twice the sum). Returns (n_el,) N.
    """
    return -0.5 * density * gamma * (trefftz_influence(te, d, symmetric=symmetric) @ gamma)
