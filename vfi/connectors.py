"""Connector library: socket opening and plug cross-sections as data.

Each connector type is one :class:`ConnectorSpec`, read from a TOML file:
the shipped ones from ``vfi/connector_specs/NAME.toml`` (package data), a
user's from the directories :data:`ENV_VAR` names (``--connectors DIR`` on
any command); docs/connectors.md gives the format. Geometry is given in the socket frame ``s`` (origin
at the centre of the opening on the face, z out of the face, x along the long
side) in millimetres and converted to SI by the accessors. Cross-sections are
unions of 2-D boxes so that the simulator builds them from box primitives only
(convex hulls produced wrong-side normals at these scales, docs/cell.md).

Every opening keeps the one feature that leaves it a single mirror axis (the
y axis of ``s``): HDMI's bevelled lower corners, the RJ45 latch slot, the USB
tongue. Zhang et al. relies on that asymmetry to resolve yaw.

This module is nominal (data-sheet) data and may be read by any layer.
"""

from __future__ import annotations

import math
import os
import re
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path

from vfi.errors import InputError

MM = 1e-3


@dataclass(frozen=True)
class Box2:
    """A 2-D box of a cross-section, extruded along the socket/plug axis.

    ``cx, cy, w, h`` in mm in the socket (or plug) frame, ``angle`` in degrees
    about z. ``z0``/``z1`` limit the extrusion, in mm measured from the face
    (socket: into the socket; plug: back from the tip); ``z1=None`` runs to the
    end.
    """

    cx: float
    cy: float
    w: float
    h: float
    angle: float = 0.0
    z0: float = 0.0
    z1: float | None = None


@dataclass(frozen=True)
class ConnectorSpec:
    """Nominal geometry of one socket/plug pair."""

    name: str
    """Type name used on the command line (``--socket``)."""
    source: str
    """Where the dimensions come from."""
    opening: tuple[Box2, ...]
    """Axis-aligned boxes whose union is the hole cut into the face; the first
    is the main body, the one that carries the lead-in chamfer."""
    fills: tuple[Box2, ...]
    """Material inside the opening (bevelled corners, tongues)."""
    plug: tuple[Box2, ...]
    """Boxes whose union is the plug's insertable cross-section."""
    insertion_depth_mm: float
    """Depth of the seated plug tip below the face (the socket's back stop)."""
    chamfer_mm: float
    """Width (= depth, 45 degrees) of the lead-in chamfer on the main body edges."""
    seat_tolerance_mm: float
    """Seated means tip depth within this of the full insertion depth."""
    plug_mass_kg: float
    """Plug with a short length of cable, as the gripper carries it."""
    overmold_mm: tuple[float, float, float]
    """Plug overmold (grip body) width, height, length behind the shell."""
    shell_rgba: tuple[float, float, float, float]
    interior_rgba: tuple[float, float, float, float]
    plug_rgba: tuple[float, float, float, float]
    cell_mm: tuple[float, float] = field(default=(20.0, 16.0))
    """Panel area (w, h) one port of this type occupies."""

    @property
    def body_w(self) -> float:
        return self.opening[0].w * MM

    @property
    def body_h(self) -> float:
        return self.opening[0].h * MM

    @property
    def insertion_depth(self) -> float:
        return self.insertion_depth_mm * MM

    @property
    def chamfer(self) -> float:
        return self.chamfer_mm * MM

    @property
    def seat_tolerance(self) -> float:
        return self.seat_tolerance_mm * MM

    @property
    def plug_body_wh(self) -> tuple[float, float]:
        """Width and height (m) of the plug's main body (full-length boxes)."""
        w, h = _extent([b for b in self.plug if b.angle == 0.0 and b.z0 == 0.0])
        return w * MM, h * MM

    @property
    def opening_wh(self) -> tuple[float, float]:
        """Width and height (m) of the bounding rectangle of the whole opening."""
        w, h = _extent(self.opening)
        return w * MM, h * MM

    @property
    def opening_centre(self) -> tuple[float, float]:
        """Centre (x, y) of that rectangle in the socket frame (m; the RJ45
        latch slot included): where the centre of the opening's minimum-area
        rectangle lies."""
        x0, y0, x1, y1 = _bounds(self.opening)
        return (x0 + x1) / 2 * MM, (y0 + y1) / 2 * MM

    @property
    def clearance(self) -> tuple[float, float]:
        """Nominal clearance per side (x, y) of the main body, metres."""
        pw, ph = self.plug_body_wh
        return ((self.body_w - pw) / 2, (self.body_h - ph) / 2)

    @property
    def inner_stop(self) -> float | None:
        """Depth (m) at which the first recessed feature engages (a
        receptacle tongue, a plug's stepped latch), or None: a plug that stalls
        there may still be off laterally by more than the body's clearance."""
        z = [b.z0 for b in self.fills + self.plug if b.z0 > 0]
        return min(z) * MM if z else None

    @property
    def capture_range(self) -> tuple[float, float]:
        """Lateral offset (x, y) a compliant plug can still recover from: the
        chamfer plus the clearance (the two-camera paper, section 2)."""
        cx, cy = self.clearance
        return (self.chamfer + cx, self.chamfer + cy)


def _bounds(boxes) -> tuple[float, float, float, float]:
    """(x_min, y_min, x_max, y_max) (mm) of the bounding box of axis-aligned boxes."""
    xs = [v for b in boxes for v in (b.cx - b.w / 2, b.cx + b.w / 2)]
    ys = [v for b in boxes for v in (b.cy - b.h / 2, b.cy + b.h / 2)]
    return min(xs), min(ys), max(xs), max(ys)


def _extent(boxes) -> tuple[float, float]:
    """Width and height (mm) of the bounding box of axis-aligned boxes."""
    x0, y0, x1, y1 = _bounds(boxes)
    return x1 - x0, y1 - y0


# ---------------------------------------------------------------- spec files

SPEC_DIR = Path(__file__).with_name("connector_specs")
"""The shipped spec files, one ``NAME.toml`` per type (package data)."""
SHIPPED = ("rj45", "hdmi", "usb-a", "usb-c", "displayport")
"""The shipped types in their order in :data:`CONNECTORS`: the panel draws
its ports from that order, so the records of given seeds depend on it. A
user's types follow, in file-name order."""
ENV_VAR = "VFI_CONNECTORS"
"""Directories (``os.pathsep``-separated) whose ``*.toml`` specs are added to
the shipped ones when this module is imported; ``--connectors DIR`` appends
to it, so that every process the command starts loads the same types."""

_NAME = re.compile(r"[a-z0-9][a-z0-9_-]*")
_EPS = 1e-9
"""Geometric tolerance (mm): boxes that meet within it touch, not overlap."""
_BOX_KEYS = {"cx": True, "cy": True, "w": True, "h": True, "angle": False, "z0": False, "z1": False}
"""Fields of a box: required (True) or optional (False)."""


def checked_number(v, where: str, lo: float | None = None, hi: float | None = None, lo_open: bool = False) -> float:
    """``v`` as a float, or an InputError naming ``where`` and the allowed range."""
    rng = f"{'(' if lo_open or lo is None else '['}{'-inf' if lo is None else lo}, {'inf)' if hi is None else f'{hi}]'}"
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise InputError(f"{where}: expected a finite number in {rng}, got {v!r}")
    if (lo is not None and (v < lo or (lo_open and v <= lo))) or (hi is not None and v > hi):
        raise InputError(f"{where} = {v!r}: must be in {rng}")
    return float(v)


def _numbers(v, n: int, where: str, **range_) -> tuple[float, ...]:
    if not isinstance(v, list | tuple) or len(v) != n:
        raise InputError(f"{where}: expected a list of {n} numbers, got {v!r}")
    return tuple(checked_number(x, f"{where}[{i}]", **range_) for i, x in enumerate(v))


def _box(d, where: str) -> Box2:
    if not isinstance(d, dict):
        raise InputError(f"{where}: expected a table of {', '.join(_BOX_KEYS)}, got {d!r}")
    missing = [k for k, req in _BOX_KEYS.items() if req and k not in d]
    unknown = sorted(set(d) - set(_BOX_KEYS))
    if missing or unknown:
        what = f"missing field {missing[0]!r}" if missing else f"unknown field {unknown[0]!r}"
        raise InputError(f"{where}: {what}; a box has {', '.join(_BOX_KEYS)} (angle, z0, z1 optional)")
    z0 = checked_number(d.get("z0", 0.0), f"{where}.z0", lo=0.0)
    z1 = d.get("z1")
    return Box2(checked_number(d["cx"], f"{where}.cx"), checked_number(d["cy"], f"{where}.cy"),
                checked_number(d["w"], f"{where}.w", lo=0.0, lo_open=True), checked_number(d["h"], f"{where}.h", lo=0.0, lo_open=True),
                checked_number(d.get("angle", 0.0), f"{where}.angle", lo=-180.0, hi=180.0), z0,
                None if z1 is None else checked_number(z1, f"{where}.z1", lo=z0, lo_open=True))


def _boxes(v, where: str, least: int) -> tuple[Box2, ...]:
    if not isinstance(v, list) or len(v) < least:
        raise InputError(f"{where}: expected a list of at least {least} box table(s), got {v!r}")
    return tuple(_box(d, f"{where}[{i}]") for i, d in enumerate(v))


def _corners(b: Box2) -> list[tuple[float, float]]:
    a = math.radians(b.angle)
    c, s = math.cos(a), math.sin(a)
    return [(b.cx + c * u - s * v, b.cy + s * u + c * v)
            for u, v in ((-b.w / 2, -b.h / 2), (b.w / 2, -b.h / 2), (b.w / 2, b.h / 2), (-b.w / 2, b.h / 2))]


def _overlap(a: Box2, b: Box2) -> bool:
    """The two (possibly turned) boxes share more than a boundary (separating axes)."""
    pa, pb = _corners(a), _corners(b)
    for box in (a, b):
        t = math.radians(box.angle)
        for ax in ((math.cos(t), math.sin(t)), (-math.sin(t), math.cos(t))):
            ia = [x * ax[0] + y * ax[1] for x, y in pa]
            ib = [x * ax[0] + y * ax[1] for x, y in pb]
            if min(max(ia), max(ib)) - max(min(ia), min(ib)) <= _EPS:
                return False
    return True


def _aabb(b: Box2) -> tuple[float, float, float, float]:
    xs, ys = zip(*_corners(b))
    return min(xs), min(ys), max(xs), max(ys)


def _covered(r: tuple[float, float, float, float], boxes: tuple[Box2, ...]) -> bool:
    """The rectangle ``r`` (x0, y0, x1, y1) lies within the union of the
    axis-aligned ``boxes`` (checked cell by cell of the grid of their edges)."""
    xs = sorted({r[0], r[2], *(v for b in boxes for v in (b.cx - b.w / 2, b.cx + b.w / 2) if r[0] < v < r[2])})
    ys = sorted({r[1], r[3], *(v for b in boxes for v in (b.cy - b.h / 2, b.cy + b.h / 2) if r[1] < v < r[3])})
    for xa, xb in zip(xs, xs[1:]):
        for ya, yb in zip(ys, ys[1:]):
            if not any(b.cx - b.w / 2 - _EPS <= xa and xb <= b.cx + b.w / 2 + _EPS
                       and b.cy - b.h / 2 - _EPS <= ya and yb <= b.cy + b.h / 2 + _EPS for b in boxes):
                return False
    return True


def _check_geometry(s: ConnectorSpec, where: str) -> None:
    """The rules a spec's boxes obey beyond their own fields, so that the
    builders (``tasks.builders``) make the cell the spec describes:

    - ``opening``: axis-aligned through-boxes (no angle, z0 or z1). The first,
      the main body, is centred on the socket origin and carries the lead-in
      chamfer. Each further box is a notch (the RJ45 latch slot): it meets the
      main body's top or bottom edge, lies within its width, reaches beyond
      it, and overlaps no other notch; the shell ring and the chamfer's edge
      segments are built for that shape only.
    - ``fills``: material inside the opening (HDMI's bevels, USB-A's tongue):
      each overlaps the opening (a fill wholly in the wall is a misplaced
      box), starts above the back stop and ends at or above it.
    - ``plug``: the boxes that start at the tip and are not turned are the
      plug's main body; it is smaller than the opening's main body on both
      axes (a positive clearance), and every plug box lies within the opening
      (a turned box by its axis-aligned bound, the conservative check).
    - No plug box overlaps a fill at a depth the plug reaches: the nominal
      plug must seat.
    """
    body = s.opening[0]
    if body.cx != 0.0 or body.cy != 0.0:
        raise InputError(f"{where}: opening[0] (the main body) must be centred on the socket origin: cx = cy = 0, "
                         f"got ({body.cx!r}, {body.cy!r})")
    for i, b in enumerate(s.opening):
        if b.angle != 0.0 or b.z0 != 0.0 or b.z1 is not None:
            raise InputError(f"{where}: opening[{i}]: opening boxes are axis-aligned and run through the face "
                             "(no angle, z0 or z1)")
    W, H = body.w, body.h
    for i, n in enumerate(s.opening[1:], 1):
        y0, y1 = n.cy - n.h / 2, n.cy + n.h / 2
        on_edge = any(y0 - _EPS <= e <= y1 + _EPS for e in (H / 2, -H / 2))
        if not on_edge or abs(n.cx) + n.w / 2 > W / 2 + _EPS or (y1 <= H / 2 + _EPS and y0 >= -H / 2 - _EPS):
            raise InputError(f"{where}: opening[{i}] is a notch: it must meet the main body's top or bottom edge "
                             f"(y = +-{H / 2!r} mm), lie within its width (|x| <= {W / 2!r} mm) and reach beyond it")
        for j, m in enumerate(s.opening[1:i], 1):
            if _overlap(n, m):
                raise InputError(f"{where}: opening[{i}] overlaps opening[{j}]; notches are disjoint boxes")
    D = s.insertion_depth_mm
    for i, f in enumerate(s.fills):
        if not any(_overlap(f, o) for o in s.opening):
            raise InputError(f"{where}: fills[{i}] lies outside the opening; a fill is material inside it")
        if f.z0 >= D or (f.z1 is not None and f.z1 > D):
            raise InputError(f"{where}: fills[{i}]: z0 = {f.z0!r}, z1 = {f.z1!r} must lie within the insertion depth "
                             f"[0, {D!r}] mm (z0 < insertion_depth_mm)")
    if not any(b.angle == 0.0 and b.z0 == 0.0 for b in s.plug):
        raise InputError(f"{where}: plug: no main body (a box with no angle that starts at the tip, z0 = 0)")
    pw, ph = (v / MM for v in s.plug_body_wh)
    if pw >= W or ph >= H:
        raise InputError(f"{where}: plug: its main body {pw!r} x {ph!r} mm is not smaller than the opening's main body "
                         f"{W!r} x {H!r} mm: the clearance per side must be > 0")
    for i, p in enumerate(s.plug):
        if not _covered(_aabb(p), s.opening):
            raise InputError(f"{where}: plug[{i}] is larger than the opening: it reaches outside the union of the opening boxes")
        for j, f in enumerate(s.fills):
            if f.z0 < D - p.z0 and _overlap(p, f):
                raise InputError(f"{where}: plug[{i}] overlaps fills[{j}] at a depth the plug reaches: it cannot seat")
    if s.seat_tolerance_mm >= D or s.chamfer_mm >= D:
        raise InputError(f"{where}: chamfer_mm and seat_tolerance_mm must be < insertion_depth_mm = {D!r}")
    x0, y0, x1, y1 = _bounds(s.opening)
    need = (x1 - x0 + 2 * s.chamfer_mm, y1 - y0 + 2 * s.chamfer_mm)
    if s.cell_mm[0] <= need[0] or s.cell_mm[1] <= need[1]:
        raise InputError(f"{where}: cell_mm = {list(s.cell_mm)!r}: the panel cell must hold the chamfered opening, "
                         f"more than {need[0]!r} x {need[1]!r} mm")


_FIELDS = {f.name: f for f in fields(ConnectorSpec)}


def spec_from_data(data: dict, where: str) -> ConnectorSpec:
    """A spec from plain data (a parsed TOML file, or :func:`spec_data`'s
    dict off the wire), every field checked: an InputError naming ``where``
    (the file), the field and what it allows for a missing, unknown or
    mistyped field, a value out of its range, or boxes that break the rules
    of :func:`_check_geometry`."""
    if not isinstance(data, dict):
        raise InputError(f"{where}: expected a table of the fields {', '.join(_FIELDS)}")
    missing = [k for k in _FIELDS if k not in data]
    if missing:
        raise InputError(f"{where}: missing field {missing[0]!r} (a spec has {', '.join(_FIELDS)}; docs/connectors.md)")
    unknown = sorted(set(data) - set(_FIELDS))
    if unknown:
        raise InputError(f"{where}: unknown field {unknown[0]!r} (a spec has {', '.join(_FIELDS)}; docs/connectors.md)")
    name, source = data["name"], data["source"]
    if not isinstance(name, str) or not _NAME.fullmatch(name):
        raise InputError(f"{where}: name = {name!r}: expected lower-case letters, digits, '-' and '_'")
    if not isinstance(source, str) or not source.strip():
        raise InputError(f"{where}: source: expected the drawing's citation (a non-empty string), got {source!r}")
    pos = dict(lo=0.0, lo_open=True)
    spec = ConnectorSpec(
        name=name, source=source,
        opening=_boxes(data["opening"], f"{where}: opening", 1),
        fills=_boxes(data["fills"], f"{where}: fills", 0),
        plug=_boxes(data["plug"], f"{where}: plug", 1),
        insertion_depth_mm=checked_number(data["insertion_depth_mm"], f"{where}: insertion_depth_mm", **pos),
        chamfer_mm=checked_number(data["chamfer_mm"], f"{where}: chamfer_mm", **pos),
        seat_tolerance_mm=checked_number(data["seat_tolerance_mm"], f"{where}: seat_tolerance_mm", **pos),
        plug_mass_kg=checked_number(data["plug_mass_kg"], f"{where}: plug_mass_kg", **pos),
        overmold_mm=_numbers(data["overmold_mm"], 3, f"{where}: overmold_mm", **pos),
        shell_rgba=_numbers(data["shell_rgba"], 4, f"{where}: shell_rgba", lo=0.0, hi=1.0),
        interior_rgba=_numbers(data["interior_rgba"], 4, f"{where}: interior_rgba", lo=0.0, hi=1.0),
        plug_rgba=_numbers(data["plug_rgba"], 4, f"{where}: plug_rgba", lo=0.0, hi=1.0),
        cell_mm=_numbers(data["cell_mm"], 2, f"{where}: cell_mm", **pos),
    )
    _check_geometry(spec, where)
    return spec


def spec_data(spec: ConnectorSpec) -> dict:
    """``spec`` as plain data (lists, floats, strings) in the spec file's
    schema, :func:`spec_from_data`'s inverse: how a spec crosses the cell
    protocol to a policy's process."""
    def box(b: Box2) -> dict:
        d = {k: float(getattr(b, k)) for k in ("cx", "cy", "w", "h", "angle", "z0")}
        return d if b.z1 is None else dict(d, z1=float(b.z1))

    out = {}
    for k in _FIELDS:
        v = getattr(spec, k)
        out[k] = [box(b) for b in v] if k in ("opening", "fills", "plug") else list(v) if isinstance(v, tuple) else v
    return out


def load_spec_file(path: str | Path) -> ConnectorSpec:
    """The spec in one TOML file, named as the file is (``NAME.toml``)."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except tomllib.TOMLDecodeError as e:
        raise InputError(f"{path}: not a valid TOML file: {e}") from None
    spec = spec_from_data(data, str(path))
    if spec.name != path.stem:
        raise InputError(f"{path}: name = {spec.name!r}: must be the file's name without .toml ({path.stem!r})")
    return spec


CONNECTORS: dict[str, ConnectorSpec] = {}
"""Every known type by name: the shipped ones, then a user's."""
_SPEC_FILES: dict[str, Path] = {}
"""The file each type of :data:`CONNECTORS` came from."""
_LOADED_DIRS: set[Path] = set()


def add_connectors(directory: str | Path) -> list[str]:
    """Add the specs of ``directory/*.toml`` to :data:`CONNECTORS` (in
    file-name order) and return their names; a directory already added adds
    nothing. An InputError, before any is added, for a directory that is
    missing or holds no spec file, a bad file, or a type whose name another
    file already gave (the message names both files)."""
    d = Path(directory).expanduser().resolve()
    if d in _LOADED_DIRS:
        return []
    if not d.is_dir():
        raise InputError(f"--connectors {directory}: no such directory")
    files = sorted(d.glob("*.toml"))
    if not files:
        raise InputError(f"--connectors {directory}: holds no *.toml connector spec")
    specs = [load_spec_file(p) for p in files]
    for p, s in zip(files, specs):
        if s.name in _SPEC_FILES:
            raise InputError(f"{p}: connector type {s.name!r} is already defined by {_SPEC_FILES[s.name]}")
    for p, s in zip(files, specs):
        CONNECTORS[s.name] = s
        _SPEC_FILES[s.name] = p
    _LOADED_DIRS.add(d)
    return [s.name for s in specs]


def _load_shipped() -> None:
    for name in SHIPPED:
        p = SPEC_DIR / f"{name}.toml"
        CONNECTORS[name] = load_spec_file(p)
        _SPEC_FILES[name] = p


_load_shipped()
for _d in filter(None, os.environ.get(ENV_VAR, "").split(os.pathsep)):
    add_connectors(_d)


def get_spec(name: str) -> ConnectorSpec:
    """The spec of a connector type; a clear error for an unknown one."""
    try:
        return CONNECTORS[name]
    except KeyError:
        raise InputError(
            f"unknown socket type {name!r}; known types: {', '.join(sorted(CONNECTORS))}"
        ) from None
