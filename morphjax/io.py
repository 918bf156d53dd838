"""Result files, written atomically: a temporary file in the target's directory, flushed to disk, then
renamed over the target (`os.replace`), so an interruption leaves either the old file or the new one whole,
never a truncated one."""

import csv
import io
import json
import os
import tempfile
from pathlib import Path

import numpy as np

__all__ = ["write_atomic", "write_csv", "write_json", "write_npz", "write_text"]


def _umask():
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_atomic(path, write):
    """Write `path` through `write(file)` (a binary file object) atomically; returns the path."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_umask())  # the mode a plain open() would give (mkstemp makes it 0600)
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise
    return path


def _finite(obj):
    """`obj` with every non-finite float replaced by None (JSON has no NaN or infinity)."""
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return obj


def write_json(path, obj, indent=1):
    """A JSON file of `obj` (dicts, lists, numbers, strings), written atomically; NaN and infinities (in
    a failed solve's partial result) are written as null, so the file is standard JSON."""
    text = json.dumps(_finite(obj), indent=indent, allow_nan=False) + "\n"
    return write_atomic(path, lambda f: f.write(text.encode()))


def write_text(path, text):
    """A text file (UTF-8), written atomically."""
    return write_atomic(path, lambda f: f.write(text.encode()))


def write_npz(path, **arrays):
    """A numpy .npz archive of `arrays`, written atomically."""
    return write_atomic(path, lambda f: np.savez(f, **arrays))


def write_csv(path, header, rows):
    """A CSV file (a header line, then one line per row), written atomically."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(header)
    writer.writerows(rows)
    return write_text(path, out.getvalue())
