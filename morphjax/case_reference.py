"""The case-file reference page (docs/case-file.md), generated from the schema of `morphjax.case` so that it
cannot drift from it: `python -m morphjax.case_reference > docs/case-file.md` (a test compares the two)."""

import json

from morphjax.case import Case

__all__ = ["markdown"]

_BOUNDS = (("minimum", ">="), ("ge", ">="), ("exclusiveMinimum", ">"), ("gt", ">"), ("maximum", "<="),
           ("le", "<="), ("exclusiveMaximum", "<"), ("lt", "<"))


def _kind(p, plural=False):
    """A field's type in words, from its JSON schema."""
    if "anyOf" in p:
        return " or ".join(_kind(q, plural) for q in p["anyOf"] if q.get("type") != "null")
    if "enum" in p:
        return " or ".join(json.dumps(v) for v in p["enum"])
    if p.get("type") == "array":
        n = (p.get("minItems"), p.get("maxItems"))
        size = f"{n[0]} " if n[0] == n[1] and n[0] is not None else ""
        return f"list{'s' if plural else ''} of {size}{_kind(p['items'], True)}"
    bounds = ", ".join(f"{op} {p[k]:g}" for k, op in _BOUNDS if k in p)
    return p.get("type", "any") + ("s" if plural else "") + (f" ({bounds})" if bounds else "")


def _default(name, p, required):
    if name in required:
        return "required"
    value = p.get("default")
    if value is None:
        return "not set"
    if isinstance(value, dict):
        return "see its table"
    return "`" + json.dumps(value) + "`"


def _table(schema):
    required = set(schema.get("required", []))
    rows = ["| key | type | default | meaning |", "|---|---|---|---|"]
    for name, p in schema["properties"].items():
        if "$ref" in p or (p.get("type") == "array" and "$ref" in p.get("items", {})) or (
                "anyOf" in p and any("$ref" in q for q in p["anyOf"])):
            continue  # a table of its own
        text = p.get("description", "").replace("|", "\\|")
        rows.append(f"| `{name}` | {_kind(p)} | {_default(name, p, required)} | {text} |")
    return rows


def markdown():
    """The reference page: one section per TOML table of a case file, one row per key."""
    schema = Case.model_json_schema()
    defs = schema["$defs"]
    lines = ["# Case-file reference", "",
             "Generated from the schema (`morphjax/case.py`) by `python -m morphjax.case_reference`; do not edit.",
             "A case file is TOML; unknown keys are refused, naming the key. Angles are in degrees, lengths in m,",
             "forces in N, moments in N m, in the body frame (x downstream, y along the right wing, z up).", "",
             "## Top level", ""]
    lines += _table(schema)
    for name, p in schema["properties"].items():
        ref = p.get("$ref") or p.get("items", {}).get("$ref") or next(
            (q["$ref"] for q in p.get("anyOf", []) if "$ref" in q), None)
        if ref is None:
            continue
        sub = defs[ref.split("/")[-1]]
        many = p.get("type") == "array"
        lines += ["", f"## `{'[[' if many else '['}{name}{']]' if many else ']'}`", ""]
        about = ". ".join(d.rstrip(".") for d in (p.get("description"), sub.get("description")) if d)
        about = " ".join(about.split())
        count = (" One or more." if p.get("minItems") else " Any number of them.") if many else ""
        lines += [about[0].upper() + about[1:] + ("" if about.endswith(".") else ".") + count, ""]
        lines += _table(sub)
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    print(markdown(), end="")
