"""The Patil-Hodges HALE wing (paper Tables 1-2, REFERENCES.md E1) as a case dictionary, with references."""

import math

__all__ = [
    "AXIS", "CHORD", "DENSITY", "DIVERGENCE_SPEED", "HALF_SPAN", "SHARPY_TIP", "SPEED", "STRIP_TIP_DEFLECTION_2DEG",
    "STRIP_TIP_TWIST_2DEG", "case", "strip_divergence_speed",
]

HALF_SPAN = 16.0  # m
CHORD = 1.0  # m
AXIS = 0.5  # beam at mid-chord
EI_FLAP, GJ, EI_EDGE = 2e4, 1e4, 5e6  # N m^2
DENSITY = 0.0889  # kg/m^3 (20 km)
SPEED = 25.0  # m/s

# SHARPy's regression values of the tip (y, z) in m (REFERENCES.md E1)
SHARPY_TIP = {2.0: (15.599, 3.326), 4.0: (14.87, 5.508)}
STRIP_TIP_DEFLECTION_2DEG = 4.771  # m, linear 2-D strip theory
STRIP_TIP_TWIST_2DEG = 2.069  # deg
DIVERGENCE_SPEED = 37.29  # m/s, Patil, Hodges & Cesnik (2001), strip theory


def case(alpha=2.0, speed=SPEED, elements=16, weight=0.0, steps=1, **flight):
    """HALE wing case: 16 m half span along +y, rigid in extension and shear (EA = GA = 1e9 N)."""
    return {
        "title": f"HALE wing, {speed:g} m/s, {alpha:g} deg",
        "segment": [{"start": [0.0, 0.0, 0.0], "end": [0.0, HALF_SPAN, 0.0], "elements": elements,
                     "chord": CHORD, "axis": AXIS, "EA": 1e9, "GA_chord": 1e9, "GA_normal": 1e9,
                     "GJ": GJ, "EI_flap": EI_FLAP, "EI_edge": EI_EDGE}],
        "flight": {"speed": speed, "density": DENSITY, "alpha": alpha, "weight": weight, **flight},
        "aero": {"symmetric": True},
        "solver": {"steps": steps},
    }


def strip_divergence_speed(lift_slope=2 * math.pi):
    """Closed-form torsional divergence of the uniform cantilever in strip theory:
    q_D = pi^2 GJ / (4 L^2 e c a), e = (axis - 1/4) c the aerodynamic-centre offset; V_D = sqrt(2 q_D / rho)."""
    e = (AXIS - 0.25) * CHORD
    q = math.pi**2 * GJ / (4 * HALF_SPAN**2 * e * CHORD * lift_slope)
    return math.sqrt(2 * q / DENSITY)
