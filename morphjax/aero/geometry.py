"""Horseshoe panel geometry on the (deformed) beam: one panel per beam element (paper eqs. 7–9).

At each element end the deformed chord is c = R c0 (eq. 8): R the nodal rotation from the undeformed
state, c0 the undeformed chord vector (leading edge -> trailing edge, body frame, length = chord,
geometric twist included). The beam node lies at fraction ``axis`` of the chord from the leading edge,
so a point at chord fraction f is ``x_node + (f - axis) c``:

- quarter chord (bound vortex end)  f = 1/4,
- trailing edge (free-leg start)    f = 1,
- three-quarter chord               f = 3/4; the collocation point is the mean of the two ends.

Normal of a panel: n = (c_mean x s) / |c_mean x s|, c_mean the mean of the two deformed end chords and
s = QC_b - QC_a the bound vortex: the normal of the deformed mean panel plane, perpendicular to the mean
chord and to the quarter-chord line (upward for a right wing whose elements run root -> tip).
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

__all__ = [
    "MIRROR", "PanelGeometry", "Surface", "chord_lengths", "developed_area", "element_ends", "panel_from_ends",
    "panel_geometry",
]

# numpy, not jnp: a jnp array here would start JAX's backend on import (too early for jax.distributed)
MIRROR = np.array([1.0, -1.0, 1.0])  # reflection about the symmetry plane y = 0


class Surface(NamedTuple):
    """Undeformed aerodynamic mesh on the beam: one horseshoe per element (a pytree).

    elements: (n_el, 2) int, node indices of element ends a and b (a fold hinge uses two collocated
        nodes; nothing assumes element e joins nodes e and e+1).
    chord0: (n_el, 2, 3) m, undeformed chord vector at each element end, leading -> trailing edge,
        body frame, length = chord, geometric twist applied.
    axis: (n_el, 2), fraction of the chord from the leading edge where the beam reference line lies.
    reference_area: () m^2, area of the coefficients (both wings for a symmetric half model);
        see ``developed_area``.
    """

    elements: jax.Array
    chord0: jax.Array
    axis: jax.Array
    reference_area: jax.Array


class PanelGeometry(NamedTuple):
    """Physical (unstretched) geometry of the horseshoes, body frame, m.

    quarter_chord: (n_el, 2, 3) bound-vortex ends QC_a, QC_b.
    trailing_edge: (n_el, 2, 3) free-leg starts TE_a, TE_b.
    collocation: (n_el, 3) three-quarter-chord point at mid-element.
    normal: (n_el, 3) unit normal of the deformed panel.
    bound: (n_el, 3) bound vortex s = QC_b - QC_a.
    center: (n_el, 3) midpoint of the bound vortex, where the panel force acts.
    chord: (n_el,) mean chord length (|c0_a| + |c0_b|) / 2.
    """

    quarter_chord: jax.Array
    trailing_edge: jax.Array
    collocation: jax.Array
    normal: jax.Array
    bound: jax.Array
    center: jax.Array
    chord: jax.Array


def _unit(v):
    return v / jnp.linalg.norm(v, axis=-1, keepdims=True)


def panel_from_ends(x_end, c_end, axis_end, chord_len):
    """Geometry of one panel from its two element ends (eqs. 7–9).

    x_end: (2, 3) m node positions; c_end: (2, 3) m deformed chord vectors; axis_end: (2,);
    chord_len: () m mean chord. Returns a ``PanelGeometry`` of one panel (no leading n_el axis).
    """
    f = axis_end[:, None]
    qc = x_end + (0.25 - f) * c_end
    te = x_end + (1.0 - f) * c_end
    c75 = x_end + (0.75 - f) * c_end
    s = qc[1] - qc[0]
    n = _unit(jnp.cross(0.5 * (c_end[0] + c_end[1]), s))
    return PanelGeometry(qc, te, 0.5 * (c75[0] + c75[1]), n, s, 0.5 * (qc[0] + qc[1]), chord_len)


def element_ends(x, R, surface):
    """Node positions and deformed chords (eq. 8) at the element ends.

    x: (n_nodes, 3) m; R: (n_nodes, 3, 3) rotations. Returns x_end (n_el, 2, 3) m, c_end (n_el, 2, 3) m.
    """
    el = surface.elements
    return x[el], jnp.einsum("ekij,ekj->eki", R[el], surface.chord0)


def chord_lengths(surface):
    """Mean chord of each panel, (|c0_a| + |c0_b|) / 2: (n_el,) m."""
    return jnp.mean(jnp.linalg.norm(surface.chord0, axis=-1), axis=-1)


def panel_geometry(x, R, surface):
    """Horseshoe geometry of all panels on the deformed beam (eqs. 7–9).

    x: (n_nodes, 3) m nodal positions; R: (n_nodes, 3, 3) nodal rotations; surface: ``Surface``.
    Returns a ``PanelGeometry`` with a leading n_el axis.
    """
    x_end, c_end = element_ends(x, R, surface)
    return jax.vmap(panel_from_ends)(x_end, c_end, surface.axis, chord_lengths(surface))


def developed_area(x, elements, chord0, axis, *, symmetric=False):
    """Developed (true) area of the panels: sum of mean chord x bound-vortex length normal to the chord.

    S = sum_e (|c0_a| + |c0_b|)/2 * |s - (s . c) c|, s the bound vortex, c the unit mean chord: the exact
    area of each trapezoidal panel whose end chords are parallel (ribs parallel to the flow); equal to
    chord x bound length when the quarter-chord line is normal to the chord. Doubled when ``symmetric``
    (both wings). Pass the unloaded, unmorphed geometry to get the reference area of DESIGN.md section 3.

    x: (n_nodes, 3) m; elements: (n_el, 2) int; chord0: (n_el, 2, 3) m; axis: (n_el, 2).
    Returns () m^2.
    """
    x = jnp.asarray(x)
    chord0 = jnp.asarray(chord0)
    f = jnp.asarray(axis)[..., None]
    qc = x[jnp.asarray(elements)] + (0.25 - f) * chord0
    s = qc[:, 1] - qc[:, 0]
    c = _unit(chord0[:, 0] + chord0[:, 1])
    h = jnp.linalg.norm(s - jnp.sum(s * c, -1, keepdims=True) * c, axis=-1)
    area = jnp.sum(jnp.mean(jnp.linalg.norm(chord0, axis=-1), axis=-1) * h)
    return 2.0 * area if symmetric else area
