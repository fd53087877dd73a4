"""Where a file or a result came from: code version, hashes, the cell it was
made on, and the check that a calibration belongs to the cell it is used on."""

from __future__ import annotations

import datetime
import functools
import hashlib
import json
import os
import shlex
import subprocess
import sys

from vfi.errors import InputError
from vfi.paths import ROOT, SHIPPED_CALIBRATION, STEREO_FILE  # noqa: F401  (their old home; importers use them)


def code_version() -> str:
    """``<package version>+<commit>``, with ``-dirty`` when the working tree has
    uncommitted changes to tracked files (results of unreleased code never
    resume into, nor pass for, those of a commit)."""
    import vfi

    try:
        h = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, timeout=5, cwd=ROOT)
        if h.returncode != 0:
            return vfi.__version__
        d = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], capture_output=True, text=True,
                           timeout=10, cwd=ROOT)
        return f"{vfi.__version__}+{h.stdout.strip()}" + ("-dirty" if d.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return vfi.__version__


def sha256(path: str) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


_ARGV: list[str] | None = None


def set_command(argv: list[str]) -> None:
    """The ``vfi`` arguments being run (the CLI sets them; files record them)."""
    global _ARGV
    _ARGV = list(argv)


def command_line() -> str:
    return "vfi " + " ".join(shlex.quote(x) for x in (sys.argv[1:] if _ARGV is None else _ARGV))


CELL_ID_ITERATIONS = 200_000
"""PBKDF2 rounds of :func:`cell_id`: slow on purpose, since hardware seeds
(below 2**31) are few enough to search through a plain hash."""


@functools.lru_cache(maxsize=64)
def cell_id(hardware_seed: int) -> str:
    """The name files give a cell: a slow one-way hash of its hardware seed.
    The seed itself would let anything that reads the file (a policy reads
    its calibration) draw the cell's true errors again, as the simulator
    does; the name only tells two cells apart."""
    key = hashlib.pbkdf2_hmac("sha256", str(int(hardware_seed)).encode(), b"vfi.cell", CELL_ID_ITERATIONS)
    return "cell-" + key.hex()[:16]


def without_hardware_seed(v):
    """``v`` (a file's metadata: dicts and lists) with every cell's
    ``hardware_seed`` replaced by its :func:`cell_id` (``cell_id``), for a
    file a policy may read: a force network carries its collection's cell."""
    if isinstance(v, list):
        return [without_hardware_seed(x) for x in v]
    if not isinstance(v, dict):
        return v
    out = {k: without_hardware_seed(x) for k, x in v.items() if k != "hardware_seed"}
    if isinstance(v.get("hardware_seed"), int) and not isinstance(v["hardware_seed"], bool):
        out["cell_id"] = cell_id(v["hardware_seed"])
    return out


def provenance(cell_hardware: dict, command: str | None = None) -> dict:
    """What a calibration file records about its making: the cell it was
    taught on (:func:`cell_id`, never the hardware seed), the rest of that
    cell's hardware (``CellConfig.hardware()``: error magnitudes, no
    errors), code version, command and date."""
    hardware = {k: v for k, v in cell_hardware.items() if k != "hardware_seed"}
    return dict(cell=cell_id(cell_hardware["hardware_seed"]), cell_hardware=hardware, code_version=code_version(),
                command=command or command_line(),
                date=datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"))


def taught_on(prov) -> str | None:
    """The :func:`cell_id` a file's provenance names: its ``cell``, or for a
    file written before cells were named so, the id of its ``hardware_seed``
    (such files stay readable); None if it names no cell."""
    if not isinstance(prov, dict):
        return None
    if isinstance(prov.get("cell"), str):
        return prov["cell"]
    seed = prov.get("hardware_seed")
    return cell_id(seed) if isinstance(seed, int) and not isinstance(seed, bool) else None


class ProvenanceError(InputError):
    """A file was made on another cell, or does not say where it was made."""


def parse_calib_dir(value: str | None) -> str | None:
    """``--calib-dir``: a directory, or ``none`` (the data-sheet ablation)."""
    if value is None or value.strip().lower() == "none":
        return None
    return value


def check_calibration(calib_dir: str | None, files: tuple[str, ...], cell_hardware: dict) -> dict[str, str]:
    """Check, before anything is built, that each of ``files`` is in
    ``calib_dir``, is a JSON object that records its provenance, and was
    taught on this cell (:func:`taught_on`: the file's cell id) with this
    hardware (``CellConfig.hardware()``: the error magnitudes; the fixed
    cameras' fields count for stereo.json only); returns {file: sha256}. With
    ``calib_dir`` None (the data-sheet ablation) nothing is read."""
    from vfi.cameras import load_camera_set
    from vfi.config import FIXED_CAMERA_IDENTITY, CellConfig

    if calib_dir is None:
        return {}
    this_cell = cell_id(cell_hardware["hardware_seed"])
    default_hardware = CellConfig().hardware()
    if not os.path.isdir(calib_dir):
        what = "is a file, not a directory" if os.path.exists(calib_dir) else "does not exist"
        raise ProvenanceError(f"--calib-dir {calib_dir!r} {what} (give 'none' for the data-sheet values)")
    hashes = {}
    for name in files:
        path = os.path.join(calib_dir, name)
        if not os.path.isfile(path):
            raise ProvenanceError(f"--calib-dir {calib_dir!r} lacks {name}, which this policy reads "
                                  "(teach it with `vfi calibrate`, or give --calib-dir none)")
        try:
            with open(path) as f:
                data = json.load(f)
        except (json.JSONDecodeError, UnicodeDecodeError) as e:
            raise ProvenanceError(f"calibration file {path!r} is corrupt: {e}") from None
        prov = data.get("provenance") if isinstance(data, dict) else None
        taught_cell = taught_on(prov)
        if taught_cell is None:
            raise ProvenanceError(f"calibration file {path!r} does not record the cell it was taught on "
                                  "(provenance.cell); re-teach it with `vfi calibrate`")
        if taught_cell != this_cell:
            raise ProvenanceError(f"calibration file {path!r} was taught on another cell ({taught_cell}, this cell "
                                  f"{this_cell}); re-teach it on this cell")
        # A field the file does not name had its default then (it did not exist yet).
        # Files taught before the cameras were data were taught with the first set.
        taught = {**default_hardware, "cameras": load_camera_set("ccir").identity, **prov.get("cell_hardware", {})}
        # The seed is the cell's name, checked above; the other fields here.
        relevant = {k: v for k, v in cell_hardware.items() if k != "hardware_seed"
                    and (name == STEREO_FILE or k not in FIXED_CAMERA_IDENTITY)}
        differ = [k for k, v in relevant.items() if taught.get(k) != v]
        if differ:
            k = differ[0]
            raise ProvenanceError(f"calibration file {path!r} was taught on another cell ({k} {taught[k]}, this cell "
                                  f"{cell_hardware[k]}); re-teach it on this cell")
        hashes[name] = sha256(path)
    return hashes


def checkpoint_hashes(paths: tuple[str, ...]) -> dict[str, str]:
    """{file name: sha256} of the model files a policy loads."""
    return {os.path.basename(p): sha256(p) for p in paths if os.path.exists(p)}
