"""The case file (TOML) schema, DESIGN.md section 4: typed, validated once, errors name the key path."""

import json
import tomllib
from pathlib import Path
from typing import Annotated, Literal, Optional, Union

import jax.numpy as jnp
import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from morphjax.structure.section import NAMES as STIFFNESS_NAMES, check_spd


class CaseError(ValueError):
    """An invalid case: the message starts with the offending key path (e.g. ``segment.0.EA``)."""


Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]
Positive = Annotated[float, Field(gt=0.0)]
Distribution = Union[float, Annotated[list[float], Field(min_length=2, max_length=2)]]  # value or [root, tip]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, validate_default=True)


def _positive(value, what):
    values = value if isinstance(value, list) else [value]
    if any(not v > 0.0 for v in values):
        raise ValueError(f"{what} must be positive, got {value}")
    return value


class Segment(_Strict):
    """One straight (or polyline) piece of the beam reference line with its section properties."""

    start: Optional[Vec3] = None
    end: Optional[Vec3] = None
    points: Optional[Annotated[list[Vec3], Field(min_length=2)]] = None
    elements: Optional[Annotated[int, Field(ge=1)]] = None
    chord: Distribution = 1.0
    axis: Distribution = 0.5
    twist: Distribution = 0.0
    up: Vec3 = [0.0, 0.0, 1.0]
    EA: Optional[Distribution] = None
    GA_chord: Optional[Distribution] = None
    GA_normal: Optional[Distribution] = None
    GJ: Optional[Distribution] = None
    EI_flap: Optional[Distribution] = None
    EI_edge: Optional[Distribution] = None
    C: Optional[Annotated[list[Vec3 | list[float]], Field(min_length=6, max_length=6)]] = None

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

    node: int
    force: Vec3 = [0.0, 0.0, 0.0]
    moment: Vec3 = [0.0, 0.0, 0.0]
    follower: bool = False


class Flight(_Strict):
    speed: Positive
    density: Optional[Positive] = None
    altitude: Optional[Annotated[float, Field(ge=0.0, le=32000.0)]] = None  # m, ISA range
    mach: Optional[Annotated[float, Field(ge=0.0)]] = None
    alpha: float = 0.0
    weight: Annotated[float, Field(ge=0.0)] = 0.0
    load_factor: Positive = 1.0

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
    symmetric: bool = True
    viscous: Annotated[list[float], Field(min_length=2, max_length=2)] = [0.0, 0.0]
    wake_length: Optional[Positive] = None
    reference_area: Optional[Positive] = None


class _Mechanism(_Strict):
    angle: float

    @field_validator("angle")
    @classmethod
    def _angle_range(cls, v):
        if not -180.0 < v < 180.0:
            raise ValueError(f"angle must lie within (-180, 180) deg, got {v}")
        return v


class Fold(_Mechanism):
    node: int


class _SegmentMechanism(_Mechanism):
    segment: Optional[int] = None
    elements: Optional[Annotated[list[int], Field(min_length=2, max_length=2)]] = None

    @model_validator(mode="after")
    def _one_target(self):
        if (self.segment is None) == (self.elements is None):
            raise ValueError("give exactly one of segment or elements")
        return self


class Shear(_SegmentMechanism):
    skin_stiffness: Annotated[float, Field(ge=0.0)] = 0.0


class Twist(_SegmentMechanism):
    warping_stiffness: Annotated[float, Field(ge=0.0)] = 0.0


class Solver(_Strict):
    steps: Annotated[int, Field(ge=1)] = 1
    tolerance: Positive = 1e-10
    max_iterations: Annotated[int, Field(ge=1)] = 25
    max_alpha: Annotated[float, Field(gt=0.0, le=90.0)] = 30.0  # deg, the largest trimmed angle of attack
    energy_points: Annotated[int, Field(ge=1, le=64)] = 8  # Gauss points along a morphing path
    # continuation of the morphing angles: "first" (the unloaded wing morphs, then the loads grow) or
    # "together" (angles and loads grow with one parameter, as lambda in paper eq. 21)
    morphing: Literal["first", "together"] = "first"


class Case(_Strict):
    """A whole case file."""

    title: str = ""
    rigid: bool = False  # true: the structure does not deform (aerodynamics of the undeformed wing)
    segment: Annotated[list[Segment], Field(min_length=1)]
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
        return self


def _format_error(err: ValidationError) -> str:
    lines = []
    for e in err.errors():
        loc = ".".join(str(p) for p in e["loc"])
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
        try:
            data = tomllib.loads(Path(source).read_text())
        except tomllib.TOMLDecodeError as exc:
            raise CaseError(f"{source}: not valid TOML ({exc})") from None
    else:
        data = source
    try:
        case = Case.model_validate(data)
    except ValidationError as exc:
        raise CaseError(_format_error(exc)) from None
    _check_geometry(case)
    return case


def _check_geometry(case):
    """Checks that need the whole chain: continuity, zero-length pieces, element counts."""
    previous_end = None
    for i, seg in enumerate(case.segment):
        pts = np.asarray(segment_points(seg, previous_end))
        pieces = np.diff(pts, axis=0)
        lengths = np.linalg.norm(pieces, axis=1)
        if np.any(lengths <= 1e-12 * max(1.0, np.abs(pts).max())):
            raise CaseError(f"segment.{i}: zero-length segment (or polyline piece)")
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


def segment_points(seg, previous_end):
    """(k, 3) polyline of a segment; start defaults to the end of the previous segment."""
    if seg.points is not None:
        return jnp.asarray(seg.points, dtype=float)
    start = seg.start if seg.start is not None else previous_end
    return jnp.stack([jnp.asarray(start, dtype=float), jnp.asarray(seg.end, dtype=float)])


def to_toml(data) -> str:
    """The case-file text (TOML) of a case dictionary (tables of numbers, strings, booleans and arrays)."""
    def value(v):
        return str(v).lower() if isinstance(v, bool) else json.dumps(v)

    def tables(v):
        return [v] if isinstance(v, dict) else v if isinstance(v, list) and v and isinstance(v[0], dict) else None

    lines = [f"{k} = {value(v)}" for k, v in data.items() if tables(v) is None and v is not None]
    for key, v in data.items():
        for table in tables(v) or []:
            lines.append(f"[[{key}]]" if isinstance(v, list) else f"[{key}]")
            lines += [f"{k} = {value(x)}" for k, x in table.items() if x is not None]
    return "\n".join(lines) + "\n"


def dump_schema() -> dict:
    """JSON Schema of the case file (the reference page is generated from it)."""
    return Case.model_json_schema()

