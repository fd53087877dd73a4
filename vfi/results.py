"""The one results module: per-record JSON Lines that survive a crash.

Every command that writes records goes through here. A resumable file holds
records of one configuration (each record carries it under ``config``); each
record is appended, flushed and fsynced as soon as it is complete, so a killed
run loses at most the record it was writing. Reading never writes: a torn last
line (a crash mid-write) is skipped by every reader and cut only by the writer
that resumes the file, before it appends. A bad line anywhere else is an error
naming the file and the line, and the file is left as it is. One writer at a
time: a writer holds an exclusive lock on its file from the moment it reads
what is done until it is closed, and a second writer of the same file is
refused, naming it, instead of interleaving its records.
"""

from __future__ import annotations

import fcntl
import json
import math
import os
from collections.abc import Iterable

from vfi.errors import InputError


class ResultsError(InputError):
    """A results file is unreadable, foreign, of another configuration, being
    written by another process, or cannot be written."""


def finite(obj):
    """``obj`` with every non-finite float (NaN, Infinity) as None: strict
    JSON has no such numbers, and a reading that is not finite is no reading."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [finite(v) for v in obj]
    return obj


def strict_dumps(obj) -> str:
    """``obj`` as strict JSON (non-finite floats as null)."""
    return json.dumps(finite(obj), allow_nan=False)


def normalise(obj):
    """``obj`` as a strict JSON round trip gives it back (tuples become lists,
    non-finite floats None), so a configuration compares equal to what a
    file holds."""
    return json.loads(strict_dumps(obj))


def check_output_path(path: str, option: str = "--out") -> None:
    """A clear error, before anything is built, when ``path`` cannot be a
    results file: a directory, a parent that is a file, a file this process
    may not write, or a nearest existing directory it may not create in."""
    if os.path.isdir(path):
        raise ResultsError(f"{option} {path!r} is a directory; give a file path")
    parent = os.path.dirname(os.path.abspath(path))
    while parent and not os.path.exists(parent):
        parent = os.path.dirname(parent)
    if parent and not os.path.isdir(parent):
        raise ResultsError(f"{option} {path!r}: {parent!r} is a file, not a directory")
    if os.path.exists(path):
        if not os.access(path, os.W_OK):
            raise ResultsError(f"{option} {path!r}: the file is not writable")
    elif not os.access(parent, os.W_OK | os.X_OK):
        raise ResultsError(f"{option} {path!r}: cannot create it, {parent!r} is not writable")


def _split(raw: bytes) -> tuple[bytes, bytes]:
    """(complete lines, torn tail)."""
    if raw.endswith(b"\n") or not raw:
        return raw, b""
    cut = raw.rfind(b"\n") + 1
    return raw[:cut], raw[cut:]


def _has(rec, key: str) -> bool:
    """Whether ``rec`` holds the dotted ``key`` ("config.policy": rec["config"]["policy"])."""
    for part in key.split("."):
        if not isinstance(rec, dict) or part not in rec:
            return False
        rec = rec[part]
    return True


def read_records(path: str, required: Iterable[str] = ("config",)) -> list[dict]:
    """The complete records of ``path`` (none if it does not exist), read only.
    Every record must hold each of ``required`` (dotted names reach into a
    nested object: ``config.policy``), or the file is refused, naming the line."""
    if os.path.isdir(path):
        raise ResultsError(f"results file {path!r} is a directory")
    if not os.path.exists(path):
        return []
    with open(path, "rb") as f:
        body, _torn = _split(f.read())
    out = []
    for n, line in enumerate(body.split(b"\n"), 1):
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
        except (json.JSONDecodeError, UnicodeDecodeError):
            raise ResultsError(f"{path}:{n}: not a JSON line (a corrupt results file; nothing was changed)") from None
        missing = [k for k in required if not _has(rec, k)]
        if missing:
            raise ResultsError(f"{path}:{n}: not a vfi record of this kind (missing {', '.join(missing)})")
        out.append(rec)
    return out


def config_difference(a: dict, b: dict) -> list[str]:
    return sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))


class ResultsWriter:
    """Appends records of one configuration to ``path``, resuming it.

    Making one creates ``path`` (and its directory) if need be and takes an
    exclusive lock on the file, held until it is closed (or its process
    dies): a second writer of the same file, in this process or another, is
    refused with a ResultsError naming it. ``done`` maps the ``key`` of every
    complete record already in the file, read under that lock, to the record.
    A file written by another configuration is refused untouched. Use as a
    context manager (leaving it releases the lock); :meth:`append` stamps
    ``config`` on the record.
    """

    def __init__(self, path: str, config: dict, key: str = "episode"):
        check_output_path(path)
        self.path, self.key, self.config = path, key, normalise(config)
        os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
        # Appending never changes what is there: a refused file stays as it was.
        self._f = open(path, "ab")
        try:
            self._lock()
            self.done = self._read_done()
        except BaseException:
            self._f.close()
            raise

    def _lock(self) -> None:
        try:
            fcntl.flock(self._f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise ResultsError(f"{self.path} is being written by another run (it holds the file's lock); "
                               "wait for that run to end or give another --out") from None

    def _read_done(self) -> dict:
        done = {}
        for rec in read_records(self.path, required=("config", self.key)):
            diff = config_difference(self.config, rec["config"])
            if diff:
                raise ResultsError(f"{self.path} holds results of a different configuration (differs in: "
                                   f"{', '.join(diff)}); use another --out")
            done[rec[self.key]] = rec
        return done

    def __enter__(self) -> ResultsWriter:
        size = self._f.tell()
        if size:
            with open(self.path, "rb") as r:
                _, torn = _split(r.read())
            if torn:
                # The writer's own incomplete last record: cut it so the next
                # record starts on a line of its own; that record is re-run.
                self._f.truncate(size - len(torn))
                self._f.seek(0, os.SEEK_END)
        return self

    def append(self, rec: dict) -> dict:
        rec = normalise(dict(rec, config=self.config))
        self._f.write((strict_dumps(rec) + "\n").encode())
        self._f.flush()
        os.fsync(self._f.fileno())
        self.done[rec[self.key]] = rec
        return rec

    def __exit__(self, *exc) -> None:
        # Closing the file releases its lock.
        self._f.close()


def write_records(path: str, records: Iterable[dict]) -> str:
    """Write a complete (non-resumable) records file at once: to a temporary
    name, fsynced, then renamed, so a reader never sees half of it."""
    check_output_path(path)
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        for r in records:
            f.write(strict_dumps(r) + "\n")
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    return path


RUN_IDENTITY_IGNORES = ("campaign_seed",)
"""Configuration fields that do not make episodes results of another run:
where a trial's seeds started (each record holds its own episode seed)."""


def run_identity(config: dict) -> str:
    """What makes two records results of the same run, as a canonical string:
    their whole configuration (policy, socket type, cell, force limit,
    calibration files and hashes, checkpoints, code version, ...) but
    :data:`RUN_IDENTITY_IGNORES`."""
    return json.dumps({k: v for k, v in config.items() if k not in RUN_IDENTITY_IGNORES}, sort_keys=True)


def unique_records(records: Iterable[dict]) -> tuple[list[dict], int]:
    """(``records`` with every episode once, how many were left out): of
    several records of one run identity and episode seed (the episode index
    where a record has no seed) the first is kept, so a file given twice, or
    a copy of one, is counted once."""
    seen, out, dropped = set(), [], 0
    for r in records:
        key = (run_identity(r["config"]), r.get("seed", r.get("episode")))
        if key in seen:
            dropped += 1
            continue
        seen.add(key)
        out.append(r)
    return out, dropped
