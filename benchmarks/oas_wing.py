"""The HALE wing (`morphjax.studies.hale`, REFERENCES.md E1) in OpenAeroStruct's terms: its tube beam and mesh.

OAS's tube beam is a *linear* 6-DOF Euler-Bernoulli frame with an axisymmetric section (I_y = I_z = I,
J = 2 I), so the stiffnesses are matched like this: pick a tube (outer radius r, wall t, constant along the
span), compute I = pi (r^4 - (r - t)^4) / 4 exactly as OAS does, and set E = EI / I and G = GJ / (2 I).
E*I_y (flapwise) and G*J then equal the wing's 2e4 and 1e4 N m^2 to round-off; the edgewise stiffness is
necessarily E*I_z = 2e4 too (the wing's 5e6 cannot be represented by a tube), and the axial stiffness is
E*A = EI A / I = 4 EI / (r^2 + (r - t)^2): set by the tube's size (`tube_for_axial` picks the size that
gives a chosen E*A).
"""

import numpy as np

from morphjax.studies.hale import CHORD, DENSITY, EI_EDGE, EI_FLAP, GJ, HALF_SPAN, SPEED

ALPHA_DEG = 2.0
# default tube (only I matters for EI and GJ; r and t fix A, i.e. E*A and the unused structural mass)
RADIUS = 0.05
THICKNESS = 0.005
WALL = 0.1  # t / r of `tube_for_axial`
S_REF = 2.0 * HALF_SPAN * CHORD  # m^2, the whole wing

__all__ = ["ALPHA_DEG", "CHORD", "DENSITY", "EI_EDGE", "EI_FLAP", "GJ", "HALF_SPAN", "RADIUS", "SPEED", "S_REF",
           "THICKNESS", "hale_mesh", "tube_for_axial", "tube_properties"]


def tube_properties(radius=RADIUS, thickness=THICKNESS, EI=EI_FLAP, GJ_=GJ):
    """E and G (Pa) of an OAS tube of outer radius and wall (m) so that E*I = EI and G*J = GJ (N m^2,
    J = 2 I), and its section (A m^2, I, J m^4) and stiffnesses (N m^2, EA in N)."""
    r1, r2 = radius - thickness, radius
    I = np.pi * (r2 ** 4 - r1 ** 4) / 4.0
    A = np.pi * (r2 ** 2 - r1 ** 2)
    J = 2.0 * I
    E = EI / I
    G = GJ_ / J
    return {"radius": radius, "thickness": thickness, "A": A, "I": I, "J": J, "E": E, "G": G,
            "EI_flap": E * I, "EI_edge": E * I, "GJ": G * J, "EA": E * A}


def tube_for_axial(EA, wall=WALL, EI=EI_FLAP):
    """(radius, thickness) in m of the tube of wall t = wall r whose E*A is EA (N) when E*I = EI:
    E A = 4 EI / (r^2 + (r - t)^2), so r = sqrt(4 EI / (EA (1 + (1 - wall)^2)))."""
    radius = float(np.sqrt(4.0 * EI / (EA * (1.0 + (1.0 - wall) ** 2))))
    return radius, wall * radius


def hale_mesh(n_panels_half=20):
    """OAS mesh (2, n + 1, 3) of the left half wing: x chordwise (LE at 0), y from -16 (tip) to 0 (root)."""
    y = np.linspace(-HALF_SPAN, 0.0, n_panels_half + 1)
    mesh = np.zeros((2, n_panels_half + 1, 3))
    mesh[0, :, 1] = y
    mesh[1, :, 1] = y
    mesh[1, :, 0] = CHORD
    return mesh
