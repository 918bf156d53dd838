"""The case-file text (TOML) of a case dictionary: `to_toml`, the writer that `load_case` reads back
(Python's tomllib reads TOML but does not write it)."""

import json
import math
import re

import numpy as np

__all__ = ["to_toml"]


def _value(v):
    """A TOML value: booleans, integers, floats (nan, inf), strings, arrays and inline tables."""
    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        v = float(v)
        return "nan" if v != v else ("inf" if v > 0 else "-inf") if v in (math.inf, -math.inf) else repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items() if x is not None) + "}"
    return "[" + ", ".join(_value(x) for x in list(v)) + "]"


def _key(key):
    return key if re.fullmatch(r"[A-Za-z0-9_-]+", key) else json.dumps(key, ensure_ascii=False)


def to_toml(data) -> str:
    """The case-file text (TOML) of a case dictionary (tables of numbers, strings, booleans and arrays;
    non-finite numbers as TOML's nan and inf). `load_case(to_toml(d))` reads the case `d`."""
    def tables(v):
        return ([v] if isinstance(v, dict) else
                v if isinstance(v, list) and v and all(isinstance(t, dict) for t in v) else None)

    lines = [f"{_key(k)} = {_value(v)}" for k, v in data.items() if tables(v) is None and v is not None]
    for key, v in data.items():
        for table in tables(v) or []:
            lines.append(f"[[{_key(key)}]]" if isinstance(v, list) else f"[{_key(key)}]")
            lines += [f"{_key(k)} = {_value(x)}" for k, x in table.items() if x is not None]
    return "\n".join(lines) + "\n"
