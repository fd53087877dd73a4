"""Calibration and other user-handed JSON files: written with a schema tag,
read back with validation and clear errors (no pickle, no yaml). Its
`check_schema` is the one format, version and required-key check of every
file the project loads (calibrations, detector and super-resolution
checkpoints, the detector's data set), each raising its own error type."""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable, Mapping
from typing import Any

from vfi.errors import InputError


class CalibrationError(InputError):
    """A calibration file is missing, corrupt or of the wrong kind."""


def check_schema(data: Any, path: Any, fmt: str, version: int | None = 1,
                 required: Mapping[str, type | tuple[type, ...] | None] | Iterable[str] = (), *,
                 error: type[ValueError] = CalibrationError, what: str | None = None, prefix: str = "") -> dict[str, Any]:
    """Check a loaded file's format name, version and required keys; return it.

    ``data``: what was read from ``path`` (named in every message); ``fmt``:
    the value its ``"schema"`` key must hold; ``version``: the ``"version"``
    it must hold (None: not checked); ``required``: keys that must be
    present, or a mapping of key to the type (or types) its value must be an
    instance of (None: any). Raises ``error`` (the caller's own file error,
    a ValueError) naming the file and what is wrong; ``what`` is what the
    file should be in the format message (default "a ``fmt`` file");
    ``prefix`` as in `check_fields`.
    """
    where = repr(str(path))
    if not isinstance(data, dict) or data.get("schema") != fmt:
        got = data.get("schema") if isinstance(data, dict) else type(data).__name__
        raise error(f"{where} is not {what or f'a {fmt} file'} (schema: {got!r})")
    if version is not None and data.get("version") != version:
        raise error(f"{where}: unsupported version {data.get('version')!r}")
    check_fields(data, path, required, error=error, prefix=prefix)
    return data


def check_fields(data: dict[str, Any], path: Any, required: Mapping[str, type | tuple[type, ...] | None] | Iterable[str],
                 *, error: type[ValueError] = CalibrationError, prefix: str = "") -> None:
    """The key and type part of `check_schema`, for a part of a file
    (``prefix``, e.g. ``"meta."``, names that part in the messages)."""
    types = required if isinstance(required, Mapping) else dict.fromkeys(required)
    for key, typ in types.items():
        if key not in data:
            raise error(f"{str(path)!r}: missing field {prefix + key!r}")
        if typ is not None and not isinstance(data[key], typ):
            want = typ.__name__ if isinstance(typ, type) else " or ".join(t.__name__ for t in typ)
            raise error(f"{str(path)!r}: {prefix}{key} must be a {want}, got {data[key]!r}")


def save_json(path: str, schema: str, payload: dict[str, Any], provenance: dict | None = None) -> str:
    """Write ``payload`` under a schema tag, with ``provenance`` (see
    :func:`vfi.provenance.provenance`: cell hardware seed, code version,
    command, date) when given; atomically (a temporary file renamed)."""
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    tmp = path + ".tmp"
    extra = {} if provenance is None else {"provenance": provenance}
    with open(tmp, "w") as f:
        json.dump({"schema": schema, "version": 1, **payload, **extra}, f, indent=1)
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
    check_schema(data, path, schema, 1, fields.keys())
    for key, (typ, n) in fields.items():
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
