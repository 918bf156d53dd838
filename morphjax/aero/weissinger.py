"""Weissinger lifting-line solve on the deformed beam, with Prandtl–Glauert compressibility (eqs. 7–14).

Unknown circulations Gamma_j of the horseshoes satisfy flow tangency at the collocation points,
``sum_j a_ij Gamma_j = -V d . n_i`` (eq. 10), a_ij = n_i . w_j(p_i) the normal velocity at p_i induced by
horseshoe j of unit circulation (plus its mirror image for a symmetric half model, which carries the
opposite circulation on the reflected points).

Compressibility (Göthert rule, REFERENCES.md A3). The linearised potential equation at Mach M becomes
Laplace's equation when the streamwise coordinate is stretched by 1/beta, beta = sqrt(1 - M^2), with the
potential itself unchanged and the same incidences. So the lattice (collocation points, bound and
chordwise legs, trailing-edge points) is stretched, x -> x / beta along the body x axis (the streamwise
axis of the linearised theory), the free legs still follow d (length ``wake_length / beta``), and the
tangency condition keeps the physical normals, i.e. the physical incidences. The circulation so found is
the physical one (the potential jump does not change under the stretch), so the forces need no further
factor: Kutta–Joukowski with the physical bound vortex (lift = that of the stretched incompressible wing
at the same incidences, i.e. CL = CL_stretched(on S/beta) / beta, the Göthert rule); 2-D: 2 pi alpha/beta.
The Trefftz-plane drag uses the stretched lattice's wake (its transverse velocities equal the physical
ones). The core does not check M < 1 (M >= 1 gives NaN); ``validate_flight`` does, on the host.

Strip theory (``strip=True``, static). Each panel is an independent 2-D section: its circulation comes only
from its own bound vortex taken as an infinite 2-D vortex on the quarter-chord line (through the bound
vortex midpoint, along the unit bound vortex u = s / |s|), with tangency at its own three-quarter-chord
collocation point p (the 1/4-3/4 chord rule of thin-airfoil theory). The influence matrix is diagonal,

    a_ii = n_i . v_i,   v_i = u x rho / (2 pi |rho|^2),   rho = (p_i - m_i) - ((p_i - m_i) . u) u

(``line_vortex_2d``; m_i the bound vortex midpoint, all on the stretched lattice), with no trailing legs and
no mirror image, so Gamma_i = -V (d . n_i) / a_ii. In the plane normal to u the collocation point lies at
rho = c_perp / 2 behind the vortex (c_perp the mean chord vector normal to u), and v_i is along -n_i, so
a_ii = -1 / (pi |c_perp|) and, at M = 0, Gamma_i = pi |c_perp| V sin(phi_i), sin(phi_i) = d . n_i the sine of
the angle between the free stream and the panel plane: cl = 2 Gamma / (V c) = 2 pi sin(phi) (|c_perp| = c
for a panel with streamwise ribs, equal end chords and a bound vortex normal to them). Compressibility:
the same stretched lattice; for an untwisted section (incidence from the free stream) the stretched
section has chord c / beta and the tangency keeps the physical normal, so a_ii = -beta / (pi c) and
cl = 2 pi sin(alpha) / beta exactly, the 2-D Göthert / Prandtl–Glauert rule; with a geometric incidence
theta the stretch also changes the section's height, a_ii = -(sin^2 theta + cos^2 theta / beta) /
(pi c (cos^2 theta / beta^2 + sin^2 theta)), so cl = 2 pi sin(phi) / beta (1 + O(theta^2)), as in the
lattice. Forces and nodal loads are those of the lattice (Kutta–Joukowski with the free stream, viscous
drag, moments about the nodes); the induced drag is zero (no trailing vorticity): ``panel_induced_drag``,
``induced_drag`` and ``CDi`` are 0. Whole-aircraft totals are still doubled when ``symmetric``.
"""

import warnings
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from morphjax.aero.biot_savart import (
    dot,
    horseshoe_segments,
    line_vortex_2d,
    segment_velocity,
    semi_infinite_velocity,
)
from morphjax.aero.forces import (
    panel_end_loads,
    scatter_to_nodes,
    stream_directions,
    trefftz_drag,
)
from morphjax.aero.geometry import MIRROR, chord_lengths, element_ends, panel_from_ends

__all__ = [
    "AeroResult", "Flight", "MACH_WARN", "induced_velocities", "lattice_points", "nodal_loads", "prandtl_glauert_beta",
    "solve_aero", "strip_influence", "validate_flight",
]

MACH_WARN = 0.7  # above this Prandtl–Glauert is outside its usual range of validity


class Flight(NamedTuple):
    """Flight condition (a pytree; every field may be traced).

    alpha: () rad angle of attack; speed: () m/s; density: () kg/m^3; mach: () free-stream Mach number;
    viscous: (2,) C1, C2 of the section drag polar cd = C1 + C2 cl^2 (eq. 13).
    """

    alpha: jax.Array
    speed: jax.Array
    density: jax.Array
    mach: jax.Array = 0.0
    viscous: jax.Array = (0.0, 0.0)


class AeroResult(NamedTuple):
    """Weissinger solution. Per-panel arrays and nodal loads are those of the modelled half; the totals
    and coefficients are whole-aircraft (both wings when symmetric), on ``Surface.reference_area``.

    gamma: (n_el,) m^2/s circulation; force, moment: (n_nodes, 3) N, N m nodal loads (moments about the
    nodes; Kutta–Joukowski + viscous drag + the Trefftz induced drag unless ``induced_drag_load=False``);
    panel_force: (n_el, 3) N, the same per panel; panel_lift: (n_el,) N (eq. 11); panel_cl: (n_el,);
    panel_induced_drag: (n_el,) N (eq. 12); panel_viscous_drag: (n_el,) N; panel_center: (n_el, 3) m
    bound-vortex midpoints; lift, side_force, induced_drag, viscous_drag, drag: () N;
    CL, CDi, CDv, CD: (); area: () m^2; dynamic_pressure: () Pa.
    """

    gamma: jax.Array
    force: jax.Array
    moment: jax.Array
    panel_force: jax.Array
    panel_lift: jax.Array
    panel_cl: jax.Array
    panel_induced_drag: jax.Array
    panel_viscous_drag: jax.Array
    panel_center: jax.Array
    lift: jax.Array
    side_force: jax.Array
    induced_drag: jax.Array
    viscous_drag: jax.Array
    drag: jax.Array
    CL: jax.Array
    CDi: jax.Array
    CDv: jax.Array
    CD: jax.Array
    area: jax.Array
    dynamic_pressure: jax.Array


def prandtl_glauert_beta(mach):
    """beta = sqrt(1 - M^2) (NaN for M >= 1; no check, safe under jit)."""
    return jnp.sqrt(1.0 - jnp.asarray(mach) ** 2)


def validate_flight(flight):
    """Host-side check of a flight condition: refuse M >= 1 (ValueError), warn for M > 0.7.

    Also refuses negative Mach, non-positive speed and negative density. Returns ``flight``.
    """
    mach = float(np.asarray(flight.mach))
    if not mach < 1.0:
        raise ValueError(f"mach = {mach}: Prandtl–Glauert needs subsonic flow, mach < 1")
    if mach < 0.0:
        raise ValueError(f"mach = {mach} is negative")
    if mach > MACH_WARN:
        warnings.warn(
            f"mach = {mach} > {MACH_WARN}: the Prandtl–Glauert correction loses accuracy "
            "(transonic effects are not modelled)",
            stacklevel=2,
        )
    if not float(np.asarray(flight.speed)) > 0.0:
        raise ValueError(f"speed = {float(np.asarray(flight.speed))} must be positive")
    if float(np.asarray(flight.density)) < 0.0:
        raise ValueError(f"density = {float(np.asarray(flight.density))} must not be negative")
    return flight


# --- lattice ---------------------------------------------------------------------------------------


def lattice_points(geom, beta):
    """Stretched lattice: collocation (..., 3) and horseshoe corners (..., 4, 3) [TE_a, QC_a, QC_b, TE_b].

    Streamwise (body x) coordinates divided by beta (Prandtl–Glauert); geom: ``PanelGeometry``.
    """
    scale = jnp.stack([1.0 / beta, jnp.ones_like(beta), jnp.ones_like(beta)])
    qc, te = geom.quarter_chord * scale, geom.trailing_edge * scale
    corners = jnp.stack([te[..., 0, :], qc[..., 0, :], qc[..., 1, :], te[..., 1, :]], axis=-2)
    return geom.collocation * scale, corners


def induced_velocities(colloc, corners, d, wake_length=None, symmetric=False):
    """Velocity at every point of every horseshoe of unit circulation (with its image if symmetric).

    colloc: (n, 3) m; corners: (m, 4, 3) m [TE_a, QC_a, QC_b, TE_b]; d: (3,) free-leg direction;
    wake_length: None (static) or m. Returns (3, n, m) 1/m, component first: w[:, i, j] is the velocity
    at point i of horseshoe j. All segments are evaluated in one broadcast kernel call.
    """
    m = corners.shape[0]
    if symmetric:  # the image: reflected points, opposite circulation
        corners = jnp.concatenate([corners, corners * MIRROR])
    (a, b), legs = horseshoe_segments(corners, d, wake_length)  # (h, k, 3)
    p = colloc.T[:, :, None]  # (3, n, 1)

    def flat(z):  # (h, k, 3) -> (3, 1, k h): the long axis last, where the CPU vectorises
        return jnp.transpose(z, (2, 1, 0)).reshape(3, 1, -1)

    def per_horseshoe(v, k):  # (3, n, k h) -> (3, n, k, h)
        return v.reshape(3, v.shape[1], k, -1)

    k = a.shape[-2]
    v = jnp.sum(per_horseshoe(segment_velocity(p, flat(a), flat(b)), k), axis=2)
    if legs is not None:
        start, sign = legs
        vs = per_horseshoe(semi_infinite_velocity(p, flat(start), d[:, None, None]), 2)
        v = v + jnp.einsum("xnkh,k->xnh", vs, sign)
    return v[:, :, :m] - v[:, :, m:] if symmetric else v


def strip_influence(colloc, corners, normal):
    """Strip-theory diagonal a_ii: normal velocity at each collocation point of its own 2-D bound vortex.

    a_ii = n_i . u x rho / (2 pi |rho|^2) (``line_vortex_2d``): a unit infinite vortex through the bound
    vortex midpoint m = (QC_a + QC_b) / 2 along u = (QC_b - QC_a) / |QC_b - QC_a|, seen at p in the plane
    normal to u (rho = (p - m) minus its component along u). Equal to -1 / (pi |c_perp|) on the lattice
    (c_perp the mean chord normal to u); see the module docstring.

    colloc: (..., 3) m and corners (..., 4, 3) m [TE_a, QC_a, QC_b, TE_b] of the (stretched) lattice;
    normal: (..., 3) unit physical normals. Returns (...) 1/m.
    """
    qa, qb = corners[..., 1, :], corners[..., 2, :]
    s = qb - qa
    u = s / jnp.linalg.norm(s, axis=-1, keepdims=True)

    def first(z):  # (..., 3) -> (3, ...): the kernels are component-first
        return jnp.moveaxis(z, -1, 0)

    v = line_vortex_2d(first(colloc), first(0.5 * (qa + qb)), first(u))
    return dot(first(normal), v)


def _wake(wake_length, beta):
    return None if wake_length is None else wake_length / beta


def _panels(x, R, surface, dq=None):
    """Per-panel geometry, with optional end perturbations dq (n_el, 2, 6) = (dx, dtheta)."""
    x_end, c_end = element_ends(x, R, surface)
    if dq is not None:
        x_end = x_end + dq[..., :3]
        c_end = c_end + jnp.cross(dq[..., 3:], c_end)
    return x_end, c_end


def _finish(gamma, x_end, c_end, geom, surface, flight, beta, d, e_lift, n_nodes, symmetric,
            strip=False, induced_drag_load=True):
    """Trefftz drag, loads, totals and coefficients from the circulation.

    Every force is linear in the density: they are evaluated per unit density and scaled, so that the
    coefficients stay defined at zero density (a continuation in dynamic pressure starts there). With
    ``strip`` (static) there is no trailing vorticity and the induced drag is zero. With
    ``induced_drag_load`` (static) each panel's induced drag is part of its load on the structure.
    """
    visc = jnp.asarray(flight.viscous)
    rho = flight.density
    if strip:
        pdi = jnp.zeros_like(gamma)
    else:
        _, corners = lattice_points(geom, beta)
        pdi = trefftz_drag(gamma, corners[:, jnp.array([0, 3])], d, 1.0, symmetric=symmetric)
    loads, (pforce, plift, pcl, pdv) = jax.vmap(
        panel_end_loads, (0, 0, 0, 0, 0, None, None, None, None, 0)
    )(gamma, x_end, c_end, surface.axis, geom.chord, flight.alpha, flight.speed, 1.0, visc,
      pdi if induced_drag_load else jnp.zeros_like(pdi))
    nodal = rho * scatter_to_nodes(loads, surface.elements, n_nodes)
    k = 2.0 if symmetric else 1.0
    lift = k * jnp.sum(pforce @ e_lift)  # all per unit density from here
    side = 0.0 * lift if symmetric else jnp.sum(pforce[:, 1])
    di, dv = k * jnp.sum(pdi), k * jnp.sum(pdv)
    qs = 0.5 * flight.speed**2 * surface.reference_area
    return AeroResult(
        gamma=gamma,
        force=nodal[:, :3],
        moment=nodal[:, 3:],
        panel_force=rho * pforce,
        panel_lift=rho * plift,
        panel_cl=pcl,
        panel_induced_drag=rho * pdi,
        panel_viscous_drag=rho * pdv,
        panel_center=geom.center,
        lift=rho * lift,
        side_force=rho * side,
        induced_drag=rho * di,
        viscous_drag=rho * dv,
        drag=rho * (di + dv),
        CL=lift / qs,
        CDi=di / qs,
        CDv=dv / qs,
        CD=(di + dv) / qs,
        area=jnp.asarray(surface.reference_area, dtype=lift.dtype),
        dynamic_pressure=0.5 * rho * flight.speed**2,
    )


def _system(geom, flight, beta, d, wake_length, symmetric, strip=False):
    """Influence matrix a_ij (eq. 10) and right-hand side -V d . n_i.

    With ``strip`` (static) only the diagonal, (n_el,) (``strip_influence``).
    """
    colloc, corners = lattice_points(geom, beta)
    rhs = -flight.speed * (geom.normal @ d)
    if strip:
        return strip_influence(colloc, corners, geom.normal), rhs
    w = induced_velocities(colloc, corners, d, _wake(wake_length, beta), symmetric)
    a = jnp.einsum("xij,ix->ij", w, geom.normal)
    return a, rhs


def solve_aero(x, R, surface, flight, *, symmetric=False, wake_length=None, strip=False, induced_drag_load=True):
    """Weissinger solution on the deformed beam: circulation, nodal loads, forces and coefficients.

    Solves eq. 10 on the Prandtl–Glauert-stretched lattice, then eqs. 11–14 (see module docstring).
    Pure and jittable; ``symmetric``, ``strip``, ``induced_drag_load`` (bools) and whether ``wake_length``
    is None are static.

    x: (n_nodes, 3) m nodal positions, body frame; R: (n_nodes, 3, 3) nodal rotations from the
    undeformed state; surface: ``Surface``; flight: ``Flight``; symmetric: mirror image wing about y = 0;
    wake_length: None (semi-infinite free legs) or m; strip: 2-D strip theory instead of the lattice,
    Gamma_i = -V (d . n_i) / a_ii with the diagonal ``strip_influence`` (cl = 2 pi sin(phi) / beta, zero
    induced drag; ``wake_length`` and the mirror image are then unused; module docstring);
    induced_drag_load: each panel's induced drag (eq. 12) acts on the structure along d at its quarter
    chord (paper section 5; ``forces``), else only lift, viscous drag and moment do. Returns ``AeroResult``.
    """
    beta = prandtl_glauert_beta(flight.mach)
    d, e_lift = stream_directions(flight.alpha)
    x_end, c_end = _panels(x, R, surface)
    geom = jax.vmap(panel_from_ends)(x_end, c_end, surface.axis, chord_lengths(surface))
    a, rhs = _system(geom, flight, beta, d, wake_length, symmetric, strip)
    gamma = rhs / a if strip else jnp.linalg.solve(a, rhs)
    return _finish(gamma, x_end, c_end, geom, surface, flight, beta, d, e_lift, x.shape[0], symmetric,
                   strip, induced_drag_load)


def nodal_loads(x, R, surface, flight, *, symmetric=False, wake_length=None, strip=False, induced_drag_load=True):
    """Nodal aerodynamic loads only: (n_nodes, 6) [force N, moment N m about the node], body frame.

    Keywords as ``solve_aero`` (``strip=True``: 2-D strip theory).
    """
    r = solve_aero(x, R, surface, flight, symmetric=symmetric, wake_length=wake_length, strip=strip,
                   induced_drag_load=induced_drag_load)
    return jnp.concatenate([r.force, r.moment], axis=-1)
