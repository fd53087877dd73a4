"""Calibration and other user-handed JSON files: written with a schema tag,
read back with validation and clear errors (no pickle, no yaml)."""

from __future__ import annotations

import json
import math
import os
from typing import Any


class CalibrationError(ValueError):
    """A calibration file is missing, corrupt or of the wrong kind."""


def save_json(path: str, schema: str, payload: dict[str, Any]) -> str:
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        json.dump({"schema": schema, "version": 1, **payload}, f, indent=1)
    os.replace(tmp, path)
    return path


def load_json(path: str, schema: str, fields: dict[str, tuple[type, int | None]]) -> dict[str, Any]:
    """Load a file written by :func:`save_json` and check its schema.

    ``fields`` maps a key to (type, length): length None for a scalar, else the
    length of a list of numbers.
    """
    if not os.path.exists(path):
        raise CalibrationError(f"calibration file {path!r} does not exist")
    try:
        with open(path) as f:
            data = json.load(f)
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise CalibrationError(f"calibration file {path!r} is corrupt: {e}") from None
    if not isinstance(data, dict) or data.get("schema") != schema:
        got = data.get("schema") if isinstance(data, dict) else type(data).__name__
        raise CalibrationError(f"{path!r} is not a {schema} file (schema: {got!r})")
    if data.get("version") != 1:
        raise CalibrationError(f"{path!r}: unsupported version {data.get('version')!r}")
    for key, (typ, n) in fields.items():
        if key not in data:
            raise CalibrationError(f"{path!r}: missing field {key!r}")
        v = data[key]
        if n is None:
            ok = isinstance(v, typ) and not isinstance(v, bool) and (not isinstance(v, float) or math.isfinite(v))
        else:
            ok = isinstance(v, list) and len(v) == n and all(
                isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v)
        if not ok:
            want = typ.__name__ if n is None else f"a list of {n} finite numbers"
            raise CalibrationError(f"{path!r}: field {key!r} must be {want}, got {v!r}")
    return data
