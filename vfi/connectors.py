"""Connector library: socket opening and plug cross-sections as data.

Each connector type is one :class:`ConnectorSpec`; adding a type is adding a
spec to :data:`CONNECTORS`. Geometry is given in the socket frame ``s`` (origin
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

from dataclasses import dataclass, field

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


def _hdmi() -> ConnectorSpec:
    # HDMI Type A: receptacle 14.00 x 4.55 mm, plug 13.90 x 4.45 mm (HDMI 1.4a,
    # section 4.1.3, Type A mechanical drawings) -> 0.05 mm per side. The lower
    # corners are bevelled at 45 deg; the plug's bevel legs are 1.74 mm (bottom
    # edge 10.42 mm), the receptacle's bevel sits 0.05 mm outside it.
    pw, ph, pb = 13.90, 4.45, 1.74
    sw, sh = 14.00, 4.55
    # Receptacle bevel line offset outward by the clearance (normal distance).
    sb = (sw / 2 + sh / 2) - (pw / 2 + ph / 2) + pb - 0.05 * 2**0.5  # legs from the corner
    s_fill = sb * 2**0.5
    s_plug = pb * 2**0.5
    return ConnectorSpec(
        name="hdmi",
        source="HDMI Specification 1.4a, Type A receptacle/plug outline (14.00 x 4.55 / 13.90 x 4.45 mm)",
        opening=(Box2(0, 0, sw, sh),),
        fills=(
            Box2(-sw / 2, -sh / 2, s_fill, s_fill, 45.0),
            Box2(sw / 2, -sh / 2, s_fill, s_fill, 45.0),
        ),
        plug=(
            Box2(0, pb / 2, pw, ph - pb),
            Box2(0, 0, pw - 2 * pb, ph),
            Box2(-pw / 2 + pb, -ph / 2 + pb, s_plug, s_plug, 45.0),
            Box2(pw / 2 - pb, -ph / 2 + pb, s_plug, s_plug, 45.0),
        ),
        insertion_depth_mm=9.0,
        chamfer_mm=0.3,
        seat_tolerance_mm=0.3,
        plug_mass_kg=0.020,
        overmold_mm=(20.0, 8.0, 16.0),
        shell_rgba=(0.78, 0.78, 0.80, 1.0),
        interior_rgba=(0.04, 0.04, 0.05, 1.0),
        plug_rgba=(0.75, 0.75, 0.78, 1.0),
        cell_mm=(22.0, 12.0),
    )


def _rj45() -> ConnectorSpec:
    # 8P8C (RJ45) per FCC 47 CFR 68.500 subpart F, 8-position jack and plug:
    # jack opening 0.470 x 0.275 in (11.94 x 6.99 mm) with the 0.250 in
    # (6.35 mm) latch slot; plug 0.460 x 0.265 in (11.68 x 6.73 mm), latch tab
    # 6.10 mm wide, starting 2 mm behind the plug face.
    return ConnectorSpec(
        name="rj45",
        source="FCC 47 CFR 68.500 subpart F, 8-position miniature jack/plug (inch dimensions x 25.4)",
        opening=(Box2(0, 0, 11.94, 6.99), Box2(0, 3.495 + 0.8, 6.35, 1.6)),
        fills=(),
        plug=(Box2(0, 0, 11.68, 6.73), Box2(0, 3.365 + 0.7, 6.10, 1.4, z0=2.0)),
        insertion_depth_mm=12.0,
        chamfer_mm=0.4,
        seat_tolerance_mm=0.3,
        plug_mass_kg=0.015,
        overmold_mm=(14.0, 10.0, 14.0),
        shell_rgba=(0.10, 0.10, 0.11, 1.0),
        interior_rgba=(0.02, 0.02, 0.02, 1.0),
        plug_rgba=(0.85, 0.88, 0.92, 1.0),
        cell_mm=(18.0, 16.0),
    )


def _usb_a() -> ConnectorSpec:
    # USB 2.0 Specification, section 6.5.3 (Series "A" receptacle and plug):
    # receptacle opening 12.50 x 5.12 mm, plug shell 12.00 x 4.50 mm. The
    # receptacle tongue (1.84 mm thick, recessed 1 mm) sits in the plug's
    # pocket; its offset towards +y leaves one mirror axis.
    return ConnectorSpec(
        name="usb-a",
        source="USB 2.0 Specification rev. 2.0, section 6.5.3, Series A receptacle/plug",
        opening=(Box2(0, 0, 12.50, 5.12),),
        fills=(Box2(0, 0.77, 11.0, 1.84, z0=1.0),),
        plug=(
            Box2(0, -1.375, 12.0, 1.75),
            Box2(0, 2.125, 12.0, 0.25),
            Box2(-5.825, 0.75, 0.35, 2.5),
            Box2(5.825, 0.75, 0.35, 2.5),
        ),
        insertion_depth_mm=11.0,
        chamfer_mm=0.3,
        seat_tolerance_mm=0.3,
        plug_mass_kg=0.012,
        overmold_mm=(16.0, 8.0, 18.0),
        shell_rgba=(0.80, 0.80, 0.82, 1.0),
        interior_rgba=(0.05, 0.05, 0.06, 1.0),
        plug_rgba=(0.78, 0.78, 0.80, 1.0),
        cell_mm=(20.0, 12.0),
    )


CONNECTORS: dict[str, ConnectorSpec] = {s.name: s for s in (_rj45(), _hdmi(), _usb_a())}


def get_spec(name: str) -> ConnectorSpec:
    """The spec of a connector type; a clear error for an unknown one."""
    try:
        return CONNECTORS[name]
    except KeyError:
        raise InputError(
            f"unknown socket type {name!r}; known types: {', '.join(sorted(CONNECTORS))}"
        ) from None
