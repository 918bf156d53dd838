"""Aerodynamic stiffness: exact Jacobian of the nodal loads, assembled from local derivatives.

Nodal loads f(q, alpha) depend on the nodal perturbations q_k = (dx_k, dtheta_k) (x -> x + dx,
R -> exp([dtheta]) R, dtheta spatial, at q = 0) through the panel geometry and the circulation,
A(q) Gamma = b(q). With r = A Gamma - b,

    df/dq = (df/dq)|_Gamma - (df/dGamma) A^-1 (dr/dq)|_Gamma        (same for alpha).

Every factor is local (DESIGN.md section 7): a panel's geometry depends on its two nodes; a_ij on
collocation i (panel i), horseshoe j (panel j) and alpha (through the free-leg direction d); a panel's
end loads on its own circulation, nodes and alpha. So the Jacobian is assembled from

- the analytic gradients of every Biot–Savart kernel w.r.t. its own points (``segment_influence``,
  ``semi_infinite_influence``), evaluated with the influence matrix in one broadcast pass: the
  per-pair derivatives da_ij/d(p_i, corners_j, d), then weighted by Gamma_j,
- jacfwd per panel of its geometry (12 tangents) and of its end loads (14 tangents),
- one LU factorisation of A, reused for Gamma and for the 6 n_nodes + 1 right-hand sides,

instead of pushing 6 n_nodes + 1 tangents through the whole influence matrix as a global jacfwd does
(about 20x faster at 20 panels per side, benchmarks/results/aero.md).

Induced drag on the structure (eq. 12, ``forces``): D_i = -(rho/2) Gamma_i sum_j phi_ij Gamma_j with
phi_ij = phi(TE_i, TE_j, d) (``trefftz_influence``) depends on the circulation, on the trailing-edge
points of panels i and j and on alpha (through d), so

    dD_i/dGamma_m = -(rho/2) (delta_im sum_j phi_ij Gamma_j + Gamma_i phi_im),
    dD_i/dTE_m    = -(rho/2) Gamma_i (delta_im sum_j Gamma_j d1phi_ij + Gamma_m d2phi_im),
    dD_i/dd       = -(rho/2) Gamma_i sum_j Gamma_j d3phi_ij,

with the per-pair gradients d1, d2, d3 in closed form (``trefftz_influence``) and the trailing-edge
Jacobians of the panel geometry above; D_i enters the end loads as one more local input.

Strip theory (``strip=True``): the influence matrix is diagonal, so each circulation is a function of its
own panel alone, Gamma_k = -V d(alpha) . n_k / a_kk (``strip_influence``); its local Jacobian w.r.t. the
panel's 12 end perturbations and alpha is a jacfwd per panel (13 tangents), scattered onto the nodes,
and the end loads are differentiated as in the lattice. Exact, and equal to jacfwd of
``nodal_loads(..., strip=True)``.
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax.scipy.linalg import lu_factor, lu_solve

from morphjax.aero.biot_savart import segment_influence, semi_infinite_influence
from morphjax.aero.forces import panel_end_loads, stream_directions, trefftz_influence
from morphjax.aero.geometry import MIRROR, chord_lengths, panel_from_ends
from morphjax.aero.weissinger import (
    _finish,
    _panels,
    _wake,
    lattice_points,
    prandtl_glauert_beta,
    strip_influence,
)

__all__ = ["AeroStiffness", "solve_aero_with_stiffness"]


class AeroStiffness(NamedTuple):
    """Jacobian of the nodal loads L (n_nodes, 6) = [force N, moment N m].

    dq: (n_nodes, 6, n_nodes, 6), dq[i, a, k, b] = dL[i, a] / dq[k, b] with q_k = (dx_k m,
        dtheta_k rad), dtheta a spatial rotation perturbation R_k -> exp([dtheta_k]) R_k;
        ``dq.reshape(6 n, 6 n)`` is the matrix in node-major order.
    dalpha: (n_nodes, 6), dL / dalpha per rad.
    """

    dq: jax.Array
    dalpha: jax.Array


def _local_geometry(dq, x_end, c_end, axis_end, chord_len, beta):
    """Stretched collocation (3), physical normal (3), stretched corners (4, 3) of one panel."""
    g = panel_from_ends(x_end + dq[:, :3], c_end + jnp.cross(dq[:, 3:], c_end), axis_end, chord_len)
    p, corners = lattice_points(g, beta)
    return p, g.normal, corners


def _influence_with_gradients(colloc, normal, corners, d, wake_length, symmetric):
    """Velocities w_ij and the gradients of a_ij = n_i . w_ij w.r.t. p_i, the corners of j and d.

    colloc, normal: (n, 3); corners: (m, 4, 3) stretched lattice; d: (3,). Returns w (3, n, m),
    d/dp (3, n, m), d/dcorners (3, n, m, 4), d/dd (3, n, m), from the analytic kernel gradients
    (``segment_influence``, ``semi_infinite_influence``), all segments in one broadcast call.
    """
    m = corners.shape[0]
    hs = jnp.concatenate([corners, corners * MIRROR]) if symmetric else corners  # (h, 4, 3)
    if wake_length is None:
        pts = hs
    else:
        far = hs[:, jnp.array([0, 3])] + wake_length * d
        pts = jnp.concatenate([far[:, :1], hs, far[:, 1:]], axis=1)  # (h, 6, 3)
    p, n = colloc.T[:, :, None], normal.T[:, :, None]  # (3, n, 1)

    def flat(z):  # (h, k, 3) -> (3, 1, k h)
        return jnp.transpose(z, (2, 1, 0)).reshape(3, 1, -1)

    def unflat(z, k):  # (3, n, k h) -> (3, n, k, h)
        return z.reshape(3, z.shape[1], k, -1)

    k = pts.shape[1] - 1
    v, g_p, g_a, g_b = (unflat(z, k) for z in segment_influence(p, flat(pts[:, :-1]), flat(pts[:, 1:]), n))
    pad = [(0, 0), (0, 0), (0, 1), (0, 0)]
    g_pts = jnp.pad(g_a, pad) + jnp.pad(g_b, [(0, 0), (0, 0), (1, 0), (0, 0)])  # (3, n, k + 1, h)
    v, g_p = jnp.sum(v, axis=2), jnp.sum(g_p, axis=2)
    if wake_length is None:
        sign = jnp.array([1.0, -1.0])
        vs, gs_p, gs_a, gs_u = (
            unflat(z, 2) * sign[:, None]
            for z in semi_infinite_influence(p, flat(pts[:, jnp.array([3, 0])]), d[:, None, None], n)
        )
        v, g_p = v + jnp.sum(vs, axis=2), g_p + jnp.sum(gs_p, axis=2)
        g_c = g_pts.at[:, :, 3].add(gs_a[:, :, 0]).at[:, :, 0].add(gs_a[:, :, 1])
        g_d = jnp.sum(gs_u, axis=2)
    else:
        g_c = jnp.stack([g_pts[:, :, 0] + g_pts[:, :, 1], g_pts[:, :, 2], g_pts[:, :, 3],
                         g_pts[:, :, 4] + g_pts[:, :, 5]], axis=2)
        g_d = wake_length * (g_pts[:, :, 0] + g_pts[:, :, 5])
    g_c = jnp.moveaxis(g_c, 2, 3)  # (3, n, h, 4)
    if symmetric:  # the image carries -Gamma on the reflected points
        mirror = MIRROR[:, None, None]
        v, g_p, g_d = (z[:, :, :m] - z[:, :, m:] for z in (v, g_p, g_d))
        g_c = g_c[:, :, :m] - mirror[..., None] * g_c[:, :, m:]
    return v, g_p, g_c, g_d


def _strip_circulation(x_end, c_end, axis, chord, flight, beta, el, n_nodes):
    """Strip-theory circulation (n_el,) and its exact Jacobian (n_el, 6 n_nodes + 1) w.r.t. (q, alpha).

    Gamma_k = -V d(alpha) . n_k / a_kk depends on panel k's two end perturbations and alpha only: one
    jacfwd per panel (13 tangents), scattered onto the columns of its two nodes.
    """
    zero = jnp.zeros((2, 6), x_end.dtype)

    def local(xe, ce, ax, cl):
        def f(q, alpha):
            p, n, corners = _local_geometry(q, xe, ce, ax, cl, beta)
            d, _ = stream_directions(alpha)
            return -flight.speed * (n @ d) / strip_influence(p, corners, n)

        return (f(zero, flight.alpha),) + jax.jacfwd(f, argnums=(0, 1))(zero, flight.alpha)

    gamma, g_q, g_a = jax.vmap(local)(x_end, c_end, axis, chord)  # (n_el,), (n_el, 2, 6), (n_el,)
    n_el = el.shape[0]
    rows = jnp.arange(n_el)
    dg = jnp.zeros((n_el, n_nodes, 6), x_end.dtype)
    dg = dg.at[rows, el[:, 0]].add(g_q[:, 0]).at[rows, el[:, 1]].add(g_q[:, 1])
    return gamma, jnp.concatenate([dg.reshape(n_el, 6 * n_nodes), g_a[:, None]], axis=1)


def _lattice_circulation(x_end, c_end, axis, chord, flight, beta, d, e_lift, el, n_nodes, wl, symmetric):
    """Lattice circulation (n_el,) and its exact Jacobian (n_el, 6 n_nodes + 1) w.r.t. (q, alpha)."""
    n_el = el.shape[0]
    zero = jnp.zeros((2, 6), x_end.dtype)

    # panel geometry and its local Jacobian w.r.t. the 12 end perturbations
    def local(xe, ce, ax, cl):
        f = lambda q: _local_geometry(q, xe, ce, ax, cl, beta)  # noqa: E731
        return f(zero), jax.jacfwd(f)(zero)

    (colloc, normal, corners), (j_p, j_n, j_c) = jax.vmap(local)(x_end, c_end, axis, chord)

    # influence matrix, its per-pair gradients (analytic kernels), and the circulation
    w, g_p, g_c, g_d = _influence_with_gradients(colloc, normal, corners, d, wl, symmetric)
    lu = lu_factor(jnp.einsum("xij,ix->ij", w, normal))
    gamma = lu_solve(lu, -flight.speed * (normal @ d))

    # dr/d(local inputs) at fixed Gamma, r = A Gamma - b, b = -V d . n
    dr_p = jnp.einsum("xij,j->ix", g_p, gamma)
    dr_n = jnp.einsum("xij,j->ix", w, gamma) + flight.speed * d
    dr_d = jnp.einsum("xij,j->ix", g_d, gamma)
    own = jnp.einsum("kx,kxem->kem", dr_p, j_p) + jnp.einsum("kx,kxem->kem", dr_n, j_n)
    dr = jnp.einsum("xikc,k,kcxem->ikem", g_c, gamma, j_c)
    dr = dr.at[jnp.arange(n_el), jnp.arange(n_el)].add(own)
    dr_q = jnp.zeros((n_el, n_nodes, 6), x_end.dtype)
    dr_q = dr_q.at[:, el[:, 0]].add(dr[:, :, 0]).at[:, el[:, 1]].add(dr[:, :, 1])
    dr_alpha = (dr_d + flight.speed * normal) @ e_lift  # dd/dalpha = e_lift
    rhs = jnp.concatenate([dr_q.reshape(n_el, 6 * n_nodes), dr_alpha[:, None]], axis=1)
    te = jnp.array([0, 3])
    # (n_el,), (n_el, 6 n_nodes + 1), trailing edges (n_el, 2, 3) and their Jacobians (n_el, 2, 3, 2, 6)
    return gamma, -lu_solve(lu, rhs), corners[:, te], j_c[:, te]


def _induced_drag_with_jacobian(gamma, dgamma, te, j_te, d, e_lift, density, el, n_nodes, symmetric):
    """Panel induced drag D (n_el,) N (eq. 12) and its exact Jacobian (n_el, 6 n_nodes + 1) w.r.t. (q, alpha).

    gamma, dgamma: circulation and its Jacobian; te (n_el, 2, 3), j_te (n_el, 2, 3, 2, 6): stretched
    trailing-edge points and their Jacobians w.r.t. each panel's end perturbations (module docstring).
    """
    n_el = el.shape[0]

    phi, g1, g2, g3 = trefftz_influence(te, d, symmetric=symmetric, gradients=True)
    c = -0.5 * density
    w = phi @ gamma
    drag = c * gamma * w
    d_gamma = c * (jnp.diag(w) + gamma[:, None] * phi)
    d_te = c * gamma[:, None, None, None] * gamma[None, :, None, None] * g2
    own = c * gamma[:, None, None] * jnp.einsum("ijkx,j->ikx", g1, gamma)
    d_te = d_te.at[jnp.arange(n_el), jnp.arange(n_el)].add(own)
    d_local = jnp.einsum("imkx,mkxel->imel", d_te, j_te)  # (n_el, n_el, 2, 6): panel m's end perturbations
    d_q = jnp.zeros((n_el, n_nodes, 6), te.dtype)
    d_q = d_q.at[:, el[:, 0]].add(d_local[:, :, 0]).at[:, el[:, 1]].add(d_local[:, :, 1])
    d_alpha = c * gamma * (jnp.einsum("ijx,j->ix", g3, gamma) @ e_lift)  # dd/dalpha = e_lift
    direct = jnp.concatenate([d_q.reshape(n_el, 6 * n_nodes), d_alpha[:, None]], axis=1)
    return drag, d_gamma @ dgamma + direct


def _loads_with_stiffness(gamma, dgamma, drag, ddrag, x_end, c_end, chord, surface, flight, beta, d, e_lift,
                          n_nodes, symmetric, strip, induced_drag_load):
    """``AeroResult`` and ``AeroStiffness`` from the circulation and its Jacobian dgamma (n_el, 6 n + 1), and
    the induced drag on the structure and its Jacobian (None: no induced-drag load)."""
    el = surface.elements
    dtype = x_end.dtype
    zero = jnp.zeros((2, 6), dtype)
    # end loads and their local Jacobian w.r.t. (Gamma_k, end perturbations, alpha, induced drag D_k)
    visc = jnp.asarray(flight.viscous)

    def end_loads(g, xe, ce, ax, cl, dk):
        def f(gk, q, al, di):
            return panel_end_loads(
                gk, xe + q[:, :3], ce + jnp.cross(q[:, 3:], ce), ax, cl, al,
                flight.speed, flight.density, visc, di,
            )[0]

        return jax.jacfwd(f, argnums=(0, 1, 2, 3))(g, zero, flight.alpha, dk)

    no_drag = drag is None
    l_g, l_q, l_a, l_d = jax.vmap(end_loads)(gamma, x_end, c_end, surface.axis, chord,
                                             jnp.zeros_like(gamma) if no_drag else drag)
    # l_g, l_d: (n_el, 2, 6); l_q: (n_el, 2, 6, 2, 6); l_a: (n_el, 2, 6)

    k_el = jnp.einsum("kea,kn->kean", l_g, dgamma)  # through Gamma: (n_el, 2, 6, 6 n_nodes + 1)
    if not no_drag:
        k_el = k_el + jnp.einsum("kea,kn->kean", l_d, ddrag)  # through the induced drag
    full = jnp.zeros((n_nodes, 6, 6 * n_nodes + 1), dtype)
    full = full.at[el[:, 0]].add(k_el[:, 0]).at[el[:, 1]].add(k_el[:, 1])
    stiff = full[:, :, :-1].reshape(n_nodes, 6, n_nodes, 6)
    for e in range(2):
        for f in range(2):
            stiff = stiff.at[el[:, e], :, el[:, f], :].add(l_q[:, e, :, f, :])
    dalpha = full[:, :, -1]
    dalpha = dalpha.at[el[:, 0]].add(l_a[:, 0]).at[el[:, 1]].add(l_a[:, 1])

    geom = jax.vmap(panel_from_ends)(x_end, c_end, surface.axis, chord)
    result = _finish(
        gamma, x_end, c_end, geom, surface, flight, beta, d, e_lift, n_nodes, symmetric, strip, induced_drag_load
    )
    return result, AeroStiffness(stiff, dalpha)


def solve_aero_with_stiffness(x, R, surface, flight, *, symmetric=False, wake_length=None, strip=False,
                              induced_drag_load=True):
    """Weissinger solution and the exact aerodynamic stiffness d(nodal loads)/d(q, alpha).

    Same arguments and first result as ``solve_aero`` (``strip=True``: 2-D strip theory;
    ``induced_drag_load``: the panel induced drag of eq. 12 on the structure; see ``solve_aero``); the
    second result is an ``AeroStiffness`` (equal to ``jax.jacfwd`` of the nodal loads to round-off, at a
    fraction of its cost).
    """
    n_nodes = x.shape[0]
    el = surface.elements
    beta = prandtl_glauert_beta(flight.mach)
    d, e_lift = stream_directions(flight.alpha)
    x_end, c_end = _panels(x, R, surface)
    chord = chord_lengths(surface)
    drag = ddrag = None  # strip theory: no trailing vorticity, no induced drag
    if strip:
        gamma, dgamma = _strip_circulation(x_end, c_end, surface.axis, chord, flight, beta, el, n_nodes)
    else:
        gamma, dgamma, te, j_te = _lattice_circulation(
            x_end, c_end, surface.axis, chord, flight, beta, d, e_lift, el, n_nodes,
            _wake(wake_length, beta), symmetric,
        )
        if induced_drag_load:
            drag, ddrag = _induced_drag_with_jacobian(gamma, dgamma, te, j_te, d, e_lift, flight.density, el,
                                                      n_nodes, symmetric)
    return _loads_with_stiffness(
        gamma, dgamma, drag, ddrag, x_end, c_end, chord, surface, flight, beta, d, e_lift, n_nodes, symmetric,
        strip, induced_drag_load,
    )
