"""The ATR 42 winglet study's results dictionary (`results.json`, notes/winglet_results_schema.md): its keys,
`check_results` that names the first missing or malformed one, and the quantities the report and the figures
derive from it (phases, relative energies, active RBM bounds, the descent's shear-back share). No JAX."""

__all__ = ["ANGLES", "CASES", "LABELS", "LOAD_KEYS", "MEASURES", "MECHANISMS", "PER_POINT_KEYS", "POINT_KEYS",
           "RBM_ACTIVE", "START_KEYS", "WINGLETS", "ResultsKeyError", "active_points", "check_results",
           "descent_shear_back", "phase", "relative"]

CASES = ("original", "morphing", "fixed_flight", "fixed_cruise")
WINGLETS = CASES[1:]
LABELS = {"original": "Original", "morphing": "Morphing winglet", "fixed_flight": "Fixed winglet flight",
          "fixed_cruise": "Fixed winglet cruise"}
ANGLES = ("fold", "shear", "twist")
MECHANISMS = ("fold", "shear", "twist", "shear_with_skin", "shear_with_skin_paper")
MEASURES = ("work", "clipped", "energy")
RBM_ACTIVE = 0.995  # a point's RBM bound counts as active at rbm >= 0.995 rbm_allow

_TOP = ("quick", "wing", "mission", "weights", "rbm_allow", "rbm_allow_per_point", "cases", "transitions",
        "actuation", "loads", "shapes", "decisions", "discussion", "timing")
_WING = ("span", "area", "aspect_ratio", "root_chord", "tip_chord", "winglet_length", "winglet_area", "elements")
POINT_KEYS = ("phase", "altitude", "eas", "tas", "mach", "mass", "weight", "dive_eas", "dive_tas", "dive_mach",
              "distance")
PER_POINT_KEYS = ("drag", "rbm", "cl_min", "cl_max", "cl_min_dive", "cl_max_dive", "induced_drag", "viscous_drag",
                  "alpha")
_CASE = ("angles", *PER_POINT_KEYS, "kkt", "energy", "relative_energy")
START_KEYS = ("straight", "previous", "fixed_flight", "chosen")
_ACTUATION = (*MEASURES, "total_work", "total_clipped", "total_energy")
LOAD_KEYS = ("fold_moment", "shear_moment", "twist_moment", "tip_force_lift", "tip_force_chord")
_SHAPE = ("beam", "leading_edge", "trailing_edge")
_TIMING = ("total_s", "pieces", "machine")


class ResultsKeyError(KeyError):
    """A key of the results schema is missing; the message names its dotted path (e.g. ``cases.morphing.kkt``)."""

    def __str__(self):
        return self.args[0]


def _keys(tree, path, keys):
    """Raise ResultsKeyError naming `path.key` for the first of `keys` missing from the dict `tree`."""
    if not isinstance(tree, dict):
        raise ValueError(f"results: '{path}' must be a JSON object, got {type(tree).__name__}")
    for key in keys:
        if key not in tree:
            raise ResultsKeyError(f"results: missing key '{path + '.' if path else ''}{key}'")


def _length(value, path, length):
    """Raise ValueError unless `value` is a list of `length` entries."""
    if not isinstance(value, list) or len(value) != length:
        got = f"{len(value)} entries" if isinstance(value, list) else type(value).__name__
        raise ValueError(f"results: '{path}' must be a list of {length} entries, got {got}")


def check_results(results):
    """Validate `results` against the schema (notes/winglet_results_schema.md); return n, the flight points.

    Raises ResultsKeyError (a KeyError) naming the first missing key path, or ValueError naming a list of the
    wrong length (per point: n; per transition: n + 1; angles: [fold, shear, twist]).
    """
    _keys(results, "", _TOP)
    _keys(results["wing"], "wing", _WING)
    n = len(results["mission"])
    if n < 2:
        raise ValueError(f"results: 'mission' must list at least 2 flight points, got {n}")
    for k, point in enumerate(results["mission"]):
        _keys(point, f"mission.{k}", POINT_KEYS)
    for key in ("weights", "rbm_allow_per_point"):
        _length(results[key], key, n)
    _keys(results["cases"], "cases", CASES)
    for name in CASES:
        case, path = results["cases"][name], f"cases.{name}"
        _keys(case, path, _CASE + (("starts",) if name == "morphing" else ()))
        for key in PER_POINT_KEYS:
            _length(case[key], f"{path}.{key}", n)
        if name != "original":
            _length(case["angles"], f"{path}.angles", n)
            for k, angles in enumerate(case["angles"]):
                _length(angles, f"{path}.angles.{k}", 3)
    _length(results["cases"]["morphing"]["kkt"], "cases.morphing.kkt", n)
    _length(results["cases"]["morphing"]["starts"], "cases.morphing.starts", n)
    for k, start in enumerate(results["cases"]["morphing"]["starts"]):
        _keys(start, f"cases.morphing.starts.{k}", START_KEYS)
    _length(results["transitions"], "transitions", n + 1)
    _keys(results["actuation"], "actuation", MECHANISMS)
    for name in MECHANISMS:
        _keys(results["actuation"][name], f"actuation.{name}",
              _ACTUATION + (("skin_stiffness",) if "skin" in name else ()))
        for key in MEASURES:
            _length(results["actuation"][name][key], f"actuation.{name}.{key}", n + 1)
    _keys(results["loads"], "loads", LOAD_KEYS)
    for key in LOAD_KEYS:
        _length(results["loads"][key], f"loads.{key}", n)
    for name, points in results["shapes"].items():
        for k, shape in points.items():
            if not (k.isdigit() and int(k) < n):
                raise ValueError(f"results: 'shapes.{name}.{k}' must be a flight point index below {n}")
            _keys(shape, f"shapes.{name}.{k}", _SHAPE)
    _keys(results["timing"], "timing", _TIMING)
    return n


def phase(point):
    """The phase word of a mission point ('climb', 'cruise', 'descent', 'hold'), lower case."""
    return str(point["phase"]).split()[0].lower()


def relative(results):
    """Flight drag energy E = sum_k w_k D_k per case (N m, from `cases.*.energy`) and E / E_original - 1."""
    energy = {c: float(results["cases"][c]["energy"]) for c in CASES}
    return energy, {c: energy[c] / energy["original"] - 1.0 for c in CASES}


def active_points(results, case, bound=None):
    """1-based flight points where the 2.5 g dive RBM of `case` is at least RBM_ACTIVE x its bound."""
    rbm = results["cases"][case]["rbm"]
    bound = bound or [results["rbm_allow"]] * len(rbm)
    return [k + 1 for k, (m, b) in enumerate(zip(rbm, bound)) if m >= RBM_ACTIVE * b]


def descent_shear_back(results, mechanism="shear_with_skin"):
    """Share of `mechanism`'s non-regenerative energy spent shearing back (|shear| falls) during descent.

    Transition j (0..n) runs from point j-1 (take-off straight for j = 0) to point j (landing straight for
    j = n); it counts when it arrives at a descent point, or at landing from a descent point.
    """
    mission, angles = results["mission"], results["cases"]["morphing"]["angles"]
    n = len(mission)
    shear = [0.0] + [a[1] for a in angles] + [0.0]
    energy = results["actuation"][mechanism]["energy"]
    back = sum(energy[j] for j in range(n + 1)
               if phase(mission[min(j, n - 1)]) == "descent" and abs(shear[j + 1]) < abs(shear[j]))
    total = results["actuation"][mechanism]["total_energy"]
    return back / total if total else None
