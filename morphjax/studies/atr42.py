"""The ATR 42-300 wing, its morphing winglet and the 20-point mission of paper section 9, as data.

Every number carries its source (../shared/ATR42.md): [paper] the seed paper (Table 3, section 9),
[type] public type data, [est] an engineering estimate (ATR42.md section 2 gives the method). Nothing here is
tuned toward the paper's results. `case(point, angles, dive)` is the case dictionary of one analysis of the
study, so that any of its numbers can be re-solved with `morphjax.solve_case`.
"""

import math
from typing import NamedTuple

import numpy as np

from morphjax.atmosphere import G0, isa

__all__ = [
    "AXIS", "BOUNDS", "CL_LIMIT", "DIVE_LOAD_FACTOR", "EA", "EDGE_TO_FLAP", "EI_FLAP", "ELEMENTS", "FIRST_CRUISE",
    "FlightPoint", "GA", "GJ", "HALF_SPAN", "KINK", "MISSION", "POLAR", "QUICK_ELEMENTS", "QUICK_POINTS",
    "RBM_INCREASE", "RHO0", "ROOT_CHORD", "STATIONS", "TIP_CHORD", "WINGLET_LENGTH", "WINGLET_TAPER", "case", "chord",
    "flight", "hinge_node", "log_linear", "mission", "segments", "skin_stiffness", "trapezoid_weights", "true_airspeed",
    "wing_area", "wing_nodes", "winglet_area",
]

# --- wing (ATR42.md section 2) -------------------------------------------------------------------------
HALF_SPAN = 12.30  # m [paper] Table 3: span 24.60 m
ROOT_CHORD = 2.57  # m [paper] Table 3
TIP_CHORD = 1.45  # m [paper] Table 3
KINK = 4.691  # m [est] end of the constant-chord part: gives S = 54.70 m^2 [paper] exactly
AXIS = 0.35  # fraction of chord [est] elastic axis (sensitivity 0.40)
# stiffness stations, log-linear in between [est] (thin-walled box, spars at 15/55 %, t/c 0.18 -> 0.13, Al)
STATIONS = np.array([0.0, 4.83, 9.21, 12.30])  # m
EI_FLAP = np.array([6.7e7, 4.8e7, 8.5e6, 1.6e6])  # N m^2 [est]
GJ = np.array([3.3e7, 2.5e7, 5.2e6, 1.2e6])  # N m^2 [est]
EDGE_TO_FLAP = 7.0  # EI_edge / EI_flap [est] (box width / height)^2
EA = GA = 1e9  # N [est] (">= 1e9 N")
POLAR = (0.0064, 0.0026)  # cd = C1 + C2 cl^2 [est] NACA 23015 at Re ~ 9e6, valid for 0 <= cl <= 1
ELEMENTS = (9, 15)  # wing elements inboard / outboard of the kink [est] (ATR42.md: about 24 per side)
QUICK_ELEMENTS = (3, 6)  # --quick mesh

# --- winglet [paper] section 9 / [est] ATR42.md section 2 ----------------------------------------------
WINGLET_LENGTH = 1.5  # m [paper]
WINGLET_TAPER = 0.5  # [paper]: chord 1.45 -> 0.725 m
BOUNDS = {"fold": (-90.0, 90.0), "shear": (-60.0, 60.0), "twist": (-57.0, 57.0)}  # deg [paper] Table 4

# --- constraints [paper] section 9.2, ATR42.md section 4 -----------------------------------------------
CL_LIMIT = 1.0  # |panel cl| <= 1 [paper]
RBM_INCREASE = 0.025  # RBM increase at most 2.5 % at dive speed [paper]
DIVE_LOAD_FACTOR = 2.5  # [paper]
RHO0 = 1.225  # kg/m^3, ISA sea level (EAS -> TAS)


class FlightPoint(NamedTuple):
    """One mission point [est] ATR42.md section 3: phase, geopotential altitude (m), equivalent airspeed
    (m/s), aircraft mass (kg), dive speed (m/s EAS), distance flown along the air path (m)."""

    phase: str
    altitude: float
    eas: float
    mass: float
    dive_eas: float
    distance: float


# ATR42.md section 3 [est, from type data]: the 20-point mission, about 800 km (906 km of air path with the hold)
MISSION = tuple(FlightPoint(p, h, v, m, vd, 1e3 * s) for p, h, v, m, vd, s in (
    ("climb", 460, 82.3, 16360, 154.3, 0), ("climb", 1500, 82.2, 16329, 154.3, 13),
    ("climb", 2750, 82.1, 16288, 154.3, 32), ("climb", 4000, 81.9, 16241, 154.3, 57),
    ("climb", 5182, 81.8, 16189, 152.2, 87),
    ("cruise", 5182, 104.6, 16189, 152.2, 87), ("cruise", 5182, 104.6, 16051, 152.2, 191),
    ("cruise", 5182, 104.6, 15914, 152.2, 295), ("cruise", 5182, 104.6, 15777, 152.2, 399),
    ("cruise", 5182, 104.6, 15640, 152.2, 503), ("cruise", 5182, 104.6, 15504, 152.2, 607),
    ("cruise", 5182, 104.6, 15369, 152.2, 711),
    ("descent", 4000, 112.2, 15356, 154.3, 733), ("descent", 2750, 112.6, 15342, 154.3, 755),
    ("descent", 1500, 112.9, 15328, 154.3, 775),
    ("hold", 1500, 82.2, 15328, 154.3, 775), ("hold", 1500, 82.2, 15274, 154.3, 828),
    ("hold", 1500, 82.2, 15219, 154.3, 881),
    ("descent", 1000, 92.5, 15207, 154.3, 894), ("descent", 600, 82.3, 15192, 154.3, 906),
))
FIRST_CRUISE = 5  # 0-based index of the first cruise point (the fixed "cruise" winglet's design point)
QUICK_POINTS = (0, 5, 11, 15, 19)  # --quick: first climb, first and last cruise, hold, approach


def mission(quick=False):
    """The flight points of the study (all 20, or the `QUICK_POINTS`)."""
    return tuple(MISSION[k] for k in QUICK_POINTS) if quick else MISSION


def true_airspeed(eas, altitude):
    """(TAS m/s, Mach) of an equivalent airspeed at an ISA altitude: TAS = EAS sqrt(rho0 / rho(h))."""
    atm = isa(altitude)
    tas = eas * math.sqrt(RHO0 / float(atm.density))
    return tas, tas / float(atm.speed_of_sound)


def trapezoid_weights(distance):
    """Weights w_k (m) of the trapezoid rule over the air path: E = int D ds ~ sum_k w_k D_k (ATR42.md 3)."""
    s = np.asarray(distance, dtype=float)
    ds = np.diff(s)
    return np.concatenate([[0.0], ds / 2]) + np.concatenate([ds / 2, [0.0]])


def log_linear(values, y):
    """Stiffness at span stations y (m), log-linear between `STATIONS` [est]."""
    return np.exp(np.interp(y, STATIONS, np.log(values)))


def chord(y):
    """Wing chord (m) at span y: constant to `KINK`, then linear to the tip [est] ATR42.md section 2."""
    return np.where(y <= KINK, ROOT_CHORD, ROOT_CHORD + (TIP_CHORD - ROOT_CHORD) * (y - KINK) / (HALF_SPAN - KINK))


def wing_nodes(quick=False):
    """Spanwise node stations (m) of the wing: `ELEMENTS` equal elements inboard and outboard of the kink."""
    inboard, outboard = QUICK_ELEMENTS if quick else ELEMENTS
    return np.concatenate([np.linspace(0.0, KINK, inboard + 1), np.linspace(KINK, HALF_SPAN, outboard + 1)[1:]])


def _segment(y0, y1, c, ei, gj):
    """One straight element along y with [root, tip] chord and stiffness."""
    return {"start": [0.0, float(y0), 0.0], "end": [0.0, float(y1), 0.0], "elements": 1,
            "chord": [float(c[0]), float(c[1])], "axis": AXIS, "EA": EA, "GA_chord": GA, "GA_normal": GA,
            "GJ": [float(gj[0]), float(gj[1])], "EI_flap": [float(ei[0]), float(ei[1])],
            "EI_edge": [EDGE_TO_FLAP * float(ei[0]), EDGE_TO_FLAP * float(ei[1])]}


def segments(winglet=True, quick=False):
    """The beam: one segment per wing element (exact chord, stiffness log-linear at its nodes and linear
    within it), then the one-element winglet with the tip's section stiffness [est]."""
    y = wing_nodes(quick)
    ei, gj, c = log_linear(EI_FLAP, y), log_linear(GJ, y), chord(y)
    out = [_segment(y[i], y[i + 1], c[i:i + 2], ei[i:i + 2], gj[i:i + 2]) for i in range(len(y) - 1)]
    if winglet:
        tip = [ei[-1], ei[-1]], [gj[-1], gj[-1]]
        out.append(_segment(HALF_SPAN, HALF_SPAN + WINGLET_LENGTH, (TIP_CHORD, WINGLET_TAPER * TIP_CHORD), *tip))
    return out


def hinge_node(quick=False):
    """The fold hinge: the wing-tip node, where the winglet starts."""
    return len(wing_nodes(quick)) - 1


def flight(point, dive=False, alpha=4.0):
    """The [flight] table of a mission point: the 1 g analysis at its speed, or (dive) the 2.5 g analysis at
    its dive speed; TAS and Mach from the EAS by ISA; trimmed (lift = load factor x weight). alpha: the
    trim's initial guess (deg)."""
    eas = point.dive_eas if dive else point.eas
    tas, mach = true_airspeed(eas, point.altitude)
    return {"speed": tas, "density": float(isa(point.altitude).density), "mach": mach, "alpha": alpha,
            "weight": point.mass * G0, "load_factor": DIVE_LOAD_FACTOR if dive else 1.0}


def case(point, angles=(0.0, 0.0, 0.0), dive=False, winglet=True, quick=False, skin_stiffness=0.0):
    """The case dictionary of flight point `point` (0-based index into `mission(quick)`): the wing with the
    winglet at `angles` = (fold, shear, twist) in degrees (fold < 0 folds down, shear > 0 sweeps back,
    twist < 0 washes out; DESIGN.md section 3), or without it (`winglet=False`, angles must be zero).
    The 1 g analysis at the point's speed, or with `dive` the 2.5 g analysis at its dive speed."""
    p = mission(quick)[point]
    fold, shear, twist = (float(a) for a in angles)
    out = {"title": f"ATR 42-300 {'with' if winglet else 'without'} winglet, point {point + 1} ({p.phase}), "
                    f"{'2.5 g dive' if dive else '1 g'}",
           "segment": segments(winglet, quick), "flight": flight(p, dive),
           "aero": {"symmetric": True, "viscous": list(POLAR)}, "solver": {"steps": 1}}
    if winglet:
        last = len(out["segment"]) - 1
        out |= {"fold": [{"node": hinge_node(quick), "angle": fold}],
                "shear": [{"segment": last, "angle": shear, "skin_stiffness": skin_stiffness}],
                "twist": [{"segment": last, "angle": twist}]}
    elif any(angles):
        raise ValueError("angles need the winglet (winglet=True)")
    return out


def skin_stiffness(paper=False):
    """Shear skin restraint k (N m / rad) [est] ATR42.md decision 6: G t x 2 x winglet planform area (two
    skins, 1 mm, G = 1 GPa) = 3.26e6; paper=True: root chord x length instead (k ~ 4.35e6, the value the
    paper's 4.28e6 N m fits), a sensitivity only."""
    g_t = 1e9 * 1e-3  # N/m [paper] 1 mm skin, shear modulus 1 GPa
    if paper:
        return g_t * 2 * TIP_CHORD * WINGLET_LENGTH
    return g_t * 2 * winglet_area()


def winglet_area():
    """Winglet planform (m^2): 1.5 m x mean of 1.45 and 0.725 m = 1.631 m^2 [est]."""
    return WINGLET_LENGTH * TIP_CHORD * (1 + WINGLET_TAPER) / 2


def wing_area():
    """Planform of both wings (m^2) of the chord law `chord`: 54.70 [paper]."""
    return 2 * (ROOT_CHORD * KINK + (ROOT_CHORD + TIP_CHORD) / 2 * (HALF_SPAN - KINK))
