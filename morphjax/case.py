"""The case file (TOML) schema, DESIGN.md section 4: typed, validated once, errors name the key path."""

import json
import re
import tomllib
from pathlib import Path
from typing import Annotated, Literal, Optional, Union

import jax.numpy as jnp
import numpy as np
from pydantic import (BaseModel, BeforeValidator, ConfigDict, Field, StrictBool, ValidationError, WrapValidator,
                      field_validator, model_validator)

from morphjax.case_toml import to_toml
from morphjax.structure.section import NAMES as STIFFNESS_NAMES, check_spd

__all__ = [
    "Aero", "Bool", "Case", "CaseError", "Distribution", "Flight", "Fold", "Int", "Load", "MAX_ELEMENTS",
    "MAX_ITERATIONS", "MAX_STEPS", "Positive", "Real", "Segment", "Shear", "Solver", "Twist", "Vec3", "load_case",
    "segment_points", "to_toml",
]


class CaseError(ValueError):
    """An invalid case: the message starts with the offending key path (e.g. ``segment.0.EA``)."""


MAX_ELEMENTS = 1000  # beam elements in a case (the tangent is dense: 6 (n + 1) unknowns, O(n^3) per step)
MAX_STEPS = 10_000  # [solver] steps
MAX_ITERATIONS = 1000  # [solver] max_iterations


def _number(v):
    """Refuse strings and booleans where a number is expected (pydantic would read "1e9" or true as one)."""
    if isinstance(v, (str, bool)):
        raise ValueError(f"must be a number, not {type(v).__name__} {v!r}")
    return v


Real = Annotated[float, BeforeValidator(_number)]  # every real number of the schema
Int = Annotated[int, BeforeValidator(_number)]
Bool = StrictBool  # true or false, not 1 or "yes"
Vec3 = Annotated[list[Real], Field(min_length=3, max_length=3)]
Positive = Annotated[Real, Field(gt=0.0)]


def _one_value_or_two(value, handler):
    """A number or [root, tip]: one clear message instead of one per member of the union."""
    try:
        return handler(value)
    except ValidationError as exc:
        what = "finite " if any(e["type"] == "finite_number" for e in exc.errors()) else ""
        raise ValueError(f"must be a {what}number or a list [root, tip] of two {what}numbers, got {value!r}") from None


Distribution = Annotated[Union[Real, Annotated[list[Real], Field(min_length=2, max_length=2)]],  # value or [root, tip]
                         WrapValidator(_one_value_or_two)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, validate_default=True)


def _positive(value, what):
    values = value if isinstance(value, list) else [value]
    if any(not v > 0.0 for v in values):
        raise ValueError(f"{what} must be positive, got {value}")
    return value


class Segment(_Strict):
    """One straight (or polyline) piece of the beam reference line with its section properties."""

    start: Optional[Vec3] = Field(None, description=(
        "m, body frame: the segment's first point; omitted: where the previous segment ended (the first "
        "segment: the root, [0, 0, 0])"))
    end: Optional[Vec3] = Field(None, description="m, body frame: the segment's last point (or give points)")
    points: Optional[Annotated[list[Vec3], Field(min_length=2, max_length=MAX_ELEMENTS + 1)]] = Field(
        None, description="m, body frame: a polyline [[x, y, z], ...] instead of start/end (e.g. a curved beam)")
    elements: Optional[Annotated[Int, Field(ge=1, le=MAX_ELEMENTS)]] = Field(None, description=(
        "number of beam elements (and aerodynamic strips); with points: default one per polyline piece, else "
        "a multiple of the pieces, each divided equally"))
    chord: Distribution = Field(1.0, description="m, > 0; a number, or [root, tip] for a linear taper")
    axis: Distribution = Field(0.5, description=(
        "the beam's position on the chord as a fraction from the leading edge, in [0, 1]; or [root, tip]"))
    twist: Distribution = Field(0.0, description="deg, geometric incidence (nose up), in (-90, 90); or [root, tip]")
    up: Vec3 = Field([0.0, 0.0, 1.0], description=(
        "the section normal direction (body frame), made orthogonal to the segment's tangent"))
    EA: Optional[Distribution] = Field(None, description="N, axial stiffness; a number or [root, tip]")
    GA_chord: Optional[Distribution] = Field(None, description="N, shear stiffness along the chord")
    GA_normal: Optional[Distribution] = Field(None, description="N, shear stiffness along the section normal")
    GJ: Optional[Distribution] = Field(None, description="N m^2, torsional stiffness")
    EI_flap: Optional[Distribution] = Field(None, description="N m^2, bending stiffness out of the chord plane")
    EI_edge: Optional[Distribution] = Field(None, description="N m^2, bending stiffness in the chord plane")
    C: Optional[Annotated[list[Annotated[list[Real], Field(min_length=6, max_length=6)]],
                          Field(min_length=6, max_length=6)]] = Field(None, description=(
        "the full 6x6 section stiffness (symmetric positive definite; strains: axial, shear chord, shear "
        "normal; curvatures: torsion, flap, edge) instead of the six numbers"))

    @field_validator("chord", "EA", "GA_chord", "GA_normal", "GJ", "EI_flap", "EI_edge")
    @classmethod
    def _check_positive(cls, v, info):
        return v if v is None else _positive(v, info.field_name)

    @field_validator("axis")
    @classmethod
    def _check_axis(cls, v):
        if any(not 0.0 <= a <= 1.0 for a in (v if isinstance(v, list) else [v])):
            raise ValueError(f"axis must lie in [0, 1] (fraction of the chord), got {v}")
        return v

    @field_validator("twist")
    @classmethod
    def _check_twist(cls, v):
        if any(not -90.0 < t < 90.0 for t in (v if isinstance(v, list) else [v])):
            raise ValueError(f"twist must lie within (-90, 90) deg (a geometric incidence), got {v}")
        return v

    @field_validator("C")
    @classmethod
    def _check_C(cls, v):
        if v is not None:
            check_spd(np.array(v, dtype=float), "C")
        return v

    @model_validator(mode="after")
    def _check_shape_and_stiffness(self):
        if self.points is not None and (self.start is not None or self.end is not None):
            raise ValueError("give either points or start/end, not both")
        if self.points is None and self.end is None:
            raise ValueError("missing end (or points)")
        named = [n for n in STIFFNESS_NAMES if getattr(self, n) is not None]
        if self.C is not None and named:
            raise ValueError(f"give either C or the named stiffnesses, not both ({', '.join(named)})")
        return self

    def missing_stiffness(self):
        """Names of the stiffnesses not given (empty when C is given)."""
        return [] if self.C is not None else [n for n in STIFFNESS_NAMES if getattr(self, n) is None]


class Load(_Strict):
    """A concentrated load on a beam node (body frame); follower loads turn with the node."""

    node: Int = Field(description="node index along the chain from the root (0); negative counts from the tip")
    force: Vec3 = Field([0.0, 0.0, 0.0], description="N, body frame")
    moment: Vec3 = Field([0.0, 0.0, 0.0], description="N m, body frame")
    follower: Bool = Field(False, description="true: the load turns with the node")


class Flight(_Strict):
    """The flight condition; without it a case is purely structural."""

    speed: Positive = Field(description="m/s, true airspeed")
    density: Optional[Positive] = Field(None, description="kg/m^3 (or give altitude)")
    altitude: Optional[Annotated[Real, Field(ge=0.0, le=32000.0)]] = Field(None, description=(
        "m, ISA (0 to 32 km): sets the density and, unless given, the Mach number"))
    mach: Optional[Annotated[Real, Field(ge=0.0)]] = Field(None, description=(
        "free-stream Mach number for Prandtl-Glauert, below 1; default: from the ISA speed of sound at the "
        "altitude, else 0"))
    alpha: Real = Field(0.0, description="deg, root angle of attack (the initial guess when trimming)")
    weight: Annotated[Real, Field(ge=0.0)] = Field(0.0, description=(
        "N, whole aircraft; > 0: alpha is trimmed so that the lift of both wings is load_factor x weight"))
    load_factor: Positive = Field(1.0, description="the trimmed lift over the weight")

    @field_validator("alpha")
    @classmethod
    def _attached(cls, v):
        if not -90.0 < v < 90.0:
            raise ValueError(f"alpha must lie within (-90, 90) deg, got {v}")
        return v

    @field_validator("mach")
    @classmethod
    def _subsonic(cls, v):
        if v is not None and v >= 1.0:
            raise ValueError(f"mach must be below 1 (Prandtl-Glauert is subsonic), got {v}")
        return v

    @model_validator(mode="after")
    def _density_or_altitude(self):
        if self.density is None and self.altitude is None:
            raise ValueError("missing density (or altitude)")
        if self.density is not None and self.altitude is not None:
            raise ValueError("give either density or altitude, not both")
        return self


class Aero(_Strict):
    """The vortex lattice and the section polar."""

    symmetric: Bool = Field(True, description="true: the mirror image wing is modelled too (y -> -y)")
    viscous: Annotated[list[Real], Field(min_length=2, max_length=2)] = Field([0.0, 0.0], description=(
        "[C1, C2] of the section drag polar cd = C1 + C2 cl^2"))
    wake_length: Optional[Positive] = Field(None, description=(
        "m, length of the trailing vortex legs; default: semi-infinite (exact)"))
    reference_area: Optional[Positive] = Field(None, description=(
        "m^2, for the coefficients; default: the developed area of the unmorphed, unloaded panels, both wings "
        "when symmetric"))
    induced_drag_load: bool = Field(True, description=(
        "each panel's Trefftz-plane induced drag (paper eq. 12) acts on the structure along the free stream at "
        "the panel's quarter chord (paper section 5); false: lift, viscous drag and moment only"))


class _Mechanism(_Strict):
    angle: Real = Field(description="deg, the prescribed mechanism angle, in (-180, 180)")

    @field_validator("angle")
    @classmethod
    def _angle_range(cls, v):
        if not -180.0 < v < 180.0:
            raise ValueError(f"angle must lie within (-180, 180) deg, got {v}")
        return v


class Fold(_Mechanism):
    """A hinge at an interior node about the undeformed chord direction there; positive: outboard part up."""

    node: Int = Field(description="the hinge node (an interior node of the chain; negative counts from the tip)")


class _SegmentMechanism(_Mechanism):
    segment: Optional[Int] = Field(None, description="the index of the [[segment]] that morphs")
    elements: Optional[Annotated[list[Int], Field(min_length=2, max_length=2)]] = Field(None, description=(
        "[first, last] element indices that morph, instead of segment"))

    @model_validator(mode="after")
    def _one_target(self):
        if (self.segment is None) == (self.elements is None):
            raise ValueError("give exactly one of segment or elements")
        return self


class Shear(_SegmentMechanism):
    """A sweep of the elements in the wing plane, ribs kept parallel to the flow; positive: swept back (the
    outboard rib moves downstream). Every element of the segment sweeps by the angle."""

    skin_stiffness: Annotated[Real, Field(ge=0.0)] = Field(0.0, description=(
        "N m/rad, a linear skin restraint added to the shear actuation moment"))


class Twist(_SegmentMechanism):
    """The relative rotation of the segment's end ribs about the beam axis, shared equally by its elements;
    positive: nose up (wash-in)."""

    warping_stiffness: Annotated[Real, Field(ge=0.0)] = Field(0.0, description=(
        "N m/rad, a linear restraint added to the twist actuation moment"))


class Solver(_Strict):
    """Newton with load continuation (paper eq. 21); the defaults are the fast path."""

    steps: Annotated[int, Field(ge=1)] = Field(1, description=(
        "initial continuation steps (adapted automatically: halved on failure, doubled when fast)"))
    tolerance: Positive = Field(1e-10, description=(
        "the residual norm at convergence, relative to the load scale"))
    max_iterations: Annotated[int, Field(ge=1)] = Field(25, description="Newton iterations per step")
    max_alpha: Annotated[float, Field(gt=0.0, le=90.0)] = Field(30.0, description=(
        "deg, the largest trimmed angle of attack"))
    energy_points: Annotated[int, Field(ge=1, le=64)] = Field(8, description=(
        "Gauss points along a morphing path (actuation work and energy)"))
    morphing: Literal["first", "together"] = Field("first", description=(
        '"first": the unloaded wing morphs (closed form), then the loads grow; "together": angles and loads '
        "grow with one parameter, as lambda in paper eq. 21"))


class Case(_Strict):
    """A whole case file."""

    title: str = Field("", description="free text, copied into the result")
    rigid: Bool = Field(False, description="true: the structure does not deform (aerodynamics of the undeformed wing)")
    segment: Annotated[list[Segment], Field(min_length=1)] = Field(description=(
        "the beam reference line: a chain of segments from the root (node 0, clamped)"))
    load: list[Load] = []
    flight: Optional[Flight] = None
    aero: Aero = Aero()
    fold: list[Fold] = []
    shear: list[Shear] = []
    twist: list[Twist] = []
    solver: Solver = Solver()

    @model_validator(mode="after")
    def _chain(self):
        for i, seg in enumerate(self.segment):
            if seg.points is None and seg.start is None and i == 0:
                raise ValueError("segment.0: missing start (the root)")
            if not self.rigid and seg.missing_stiffness():
                raise ValueError(f"segment.{i}: missing stiffness {', '.join(seg.missing_stiffness())} "
                                 "(or a full 6x6 C, or rigid = true)")
        if self.rigid and (self.fold or self.shear or self.twist):
            raise ValueError("rigid: morphing mechanisms need a deformable structure (rigid = false)")
        for key, limit in (("steps", MAX_STEPS), ("max_iterations", MAX_ITERATIONS)):
            if getattr(self.solver, key) > limit:
                raise ValueError(f"solver.{key}: at most {limit}, got {getattr(self.solver, key)}")
        return self


def _format_error(err: ValidationError) -> str:
    lines = []
    for e in err.errors():
        loc = ".".join(p if isinstance(p, str) and re.fullmatch(r"[A-Za-z0-9_-]+", p) else
                       json.dumps(p, ensure_ascii=False) if isinstance(p, str) else str(p) for p in e["loc"])
        msg = e["msg"].removeprefix("Value error, ")
        if e["type"] == "extra_forbidden":
            msg = "unknown key"
        elif e["type"] == "missing":
            msg = "missing required key"
        lines.append(f"{loc}: {msg}" if loc else msg)
    return "invalid case: " + "; ".join(lines)


def load_case(source) -> Case:
    """Parse and validate a case: a TOML path, a TOML string path-like, a dict, or a `Case`."""
    if isinstance(source, Case):
        return source
    if isinstance(source, (str, Path)):
        data = _read_toml(Path(source))
    elif isinstance(source, dict):
        data = source
    else:
        raise CaseError(f"a case is a TOML file path, a dict or a Case, not {type(source).__name__}")
    try:
        case = Case.model_validate(data)
    except ValidationError as exc:
        raise CaseError(_format_error(exc)) from None
    _check_geometry(case)
    return case


def _read_toml(path):
    """The table of a TOML case file, or a CaseError saying why it cannot be read."""
    try:
        text = path.read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise CaseError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise CaseError(f"{path}: is a directory, not a case file") from None
    except UnicodeDecodeError:
        raise CaseError(f"{path}: not a text (UTF-8) file; a case file is TOML") from None
    except OSError as exc:
        raise CaseError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CaseError(f"{path}: not valid TOML ({exc})") from None


def _check_geometry(case):
    """Checks that need the whole chain: continuity, zero-length pieces, element counts."""
    with np.errstate(over="ignore", invalid="ignore"):  # coordinates near the float limit: refused there
        _check_chain(case)


def _check_chain(case):
    previous_end = None
    for i, seg in enumerate(case.segment):
        pts = np.asarray(segment_points(seg, previous_end))
        pieces = np.diff(pts, axis=0)
        lengths = np.linalg.norm(pieces, axis=1)
        if not np.all(np.isfinite(lengths)):
            raise CaseError(f"segment.{i}: coordinates too large (a length overflows the float range)")
        if np.any(lengths <= 1e-12 * max(1.0, np.abs(pts).max())):
            raise CaseError(f"segment.{i}: zero-length segment (or polyline piece)")
        if not np.isfinite(np.linalg.norm(seg.up)):
            raise CaseError(f"segment.{i}.up: too large (its length overflows the float range)")
        if not np.linalg.norm(seg.up) > 0.0:
            raise CaseError(f"segment.{i}.up: the zero vector gives no section normal")
        up = np.asarray(seg.up) / np.linalg.norm(seg.up)
        if np.any(np.linalg.norm(np.cross(pieces / lengths[:, None], up), axis=1) < 1e-8):
            raise CaseError(f"segment.{i}.up: parallel to the beam axis (it must give the section normal)")
        if previous_end is not None and not np.allclose(pts[0], previous_end, rtol=0, atol=1e-9 * (1 + lengths.sum())):
            raise CaseError(f"segment.{i}.start: does not meet the end of segment {i - 1} at {list(previous_end)}")
        if seg.elements is not None and seg.elements % (len(pts) - 1):
            raise CaseError(f"segment.{i}.elements: must be a multiple of the {len(pts) - 1} polyline pieces")
        previous_end = pts[-1]
    total = sum(seg.elements or len(seg.points or [0, 0]) - 1 for seg in case.segment)
    if total > MAX_ELEMENTS:
        raise CaseError(f"segment: {total} elements in all, more than the limit of {MAX_ELEMENTS} (morphjax.case."
                        "MAX_ELEMENTS: the tangent is a dense matrix of 6 (n + 1) unknowns)")


def segment_points(seg, previous_end):
    """(k, 3) polyline of a segment; start defaults to the end of the previous segment."""
    if seg.points is not None:
        return jnp.asarray(seg.points, dtype=float)
    start = seg.start if seg.start is not None else previous_end
    return jnp.stack([jnp.asarray(start, dtype=float), jnp.asarray(seg.end, dtype=float)])
