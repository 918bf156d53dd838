"""Beam validation cases of REFERENCES.md (B1-B3) as case dictionaries, with their reference values."""

import math

import numpy as np

__all__ = [
    "BEND45", "BEND45_RADIUS", "MATTIASSON", "bend45_case", "cantilever", "pure_bending", "tip_load_case",
    "tip_moment_case",
]

# B1: Mattiasson (1981), cantilever under a dead tip load; P L^2/EI -> (u/L, w/L, theta rad)
MATTIASSON = {
    1: (0.05643, 0.30172, 0.46135),
    2: (0.16064, 0.49346, 0.78175),
    3: (0.25442, 0.60325, 0.98602),
    4: (0.32894, 0.66996, 1.12124),
    5: (0.38763, 0.71379, 1.21537),
    6: (0.43459, 0.74457, 1.28370),
    7: (0.47293, 0.76737, 1.33496),
    8: (0.50483, 0.78498, 1.37443),
    9: (0.53182, 0.79906, 1.40547),
    10: (0.55500, 0.81061, 1.43029),
}

# B3: Simo & Vu-Quoc (1986) tip positions of the 45-degree bend under a dead tip load P along +z
BEND45 = {300.0: (22.33, 58.84, 40.08), 600.0: (15.79, 47.23, 53.37)}
BEND45_RADIUS = 100.0


def cantilever(elements=20, length=1.0, EI=1.0, GJ=1.0, stiff=1e7, **loads):
    """Straight cantilever along +y; `stiff` for EA and both GA (inextensible, shear-rigid limit)."""
    return {
        "title": "cantilever",
        "segment": [{"start": [0.0, 0.0, 0.0], "end": [0.0, length, 0.0], "elements": elements,
                     "EA": stiff, "GA_chord": stiff, "GA_normal": stiff, "GJ": GJ, "EI_flap": EI, "EI_edge": EI}],
        "load": [{"node": -1, **loads}] if loads else [],
        "solver": {"steps": 1},
    }


def tip_load_case(load_parameter, elements=20):
    """B1: dead tip load P (P L^2 / EI = load_parameter) along +z on a unit cantilever along +y."""
    return cantilever(elements, force=[0.0, 0.0, float(load_parameter)])


def tip_moment_case(moment, elements=20, follower=False):
    """B2: tip moment about +x, bending the +y cantilever up (+z) into an arc of curvature M/EI."""
    return cantilever(elements, moment=[float(moment), 0.0, 0.0], follower=follower)


def pure_bending(t):
    """B2 exact tip (u/L, w/L, theta) for t = M L / EI: u/L = sin t / t - 1, w/L = (1 - cos t)/t."""
    return math.sin(t) / t - 1.0, (1.0 - math.cos(t)) / t, t


def bend45_case(load, elements=8):
    """B3: 45-degree arc of radius 100 in the x-y plane from the origin, tangent +y, curving to +x."""
    E, G, A, I = 1e7, 0.5e7, 1.0, 1.0 / 12.0
    phi = np.linspace(0.0, math.pi / 4, elements + 1)
    points = np.stack([BEND45_RADIUS * (1 - np.cos(phi)), BEND45_RADIUS * np.sin(phi), 0 * phi], 1)
    return {
        "title": f"45-degree bend, P = {load}",
        "segment": [{"points": points.tolist(), "EA": E * A, "GA_chord": 5 / 6 * G * A, "GA_normal": 5 / 6 * G * A,
                     "GJ": 0.1406 * G, "EI_flap": E * I, "EI_edge": E * I}],
        "load": [{"node": -1, "force": [0.0, 0.0, float(load)]}],
        "solver": {"steps": 4},
    }

