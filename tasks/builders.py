"""Box-primitive builders for sockets, plugs and the port panel.

All geometry comes from :mod:`vfi.connectors`. The builders emit plain box
lists (pose, half-size, colour) so the same description drives collision and
visuals and can be checked without a simulator.

Why boxes only: PhysX convex hulls at millimetre scale lost corners and gave
wrong-side normals (ejected plugs, 1e5 N spikes; docs/cell.md). Why the grid
decomposition keeps seams off the faces a plug slides along: every face of the
opening that the plug slides over is a single box face; box joints run parallel
to the insertion axis.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vfi.connectors import MM, Box2, ConnectorSpec
from vfi.geometry import inv, make_pose, rot_x, rot_z
from vfi.hardware import plug_length_mm

PANEL_RGBA = (0.55, 0.56, 0.58, 1.0)
BACKSTOP_MM = 2.0
SHELL_RING_MM = 1.2


@dataclass(frozen=True)
class BoxPrim:
    """One box: pose of its centre in the parent frame (4x4), half sizes (m)."""

    X: np.ndarray
    half: tuple[float, float, float]
    rgba: tuple[float, float, float, float]
    collide: bool = True
    """Part of the collision geometry."""
    visual: bool = True
    """Drawn (what the cameras see)."""


def _inside(px: float, py: float, b: Box2) -> bool:
    return abs(px - b.cx) < b.w / 2 and abs(py - b.cy) < b.h / 2


def _grid_boxes(
    rect: tuple[float, float, float, float],
    holes: list[Box2],
    extra_x: list[float],
    extra_y: list[float],
) -> list[tuple[float, float, float, float]]:
    """Decompose ``rect`` (x0, x1, y0, y1, mm) minus the union of axis-aligned
    ``holes`` into few rectangles: grid cells, merged along rows, then rows
    with equal spans merged vertically."""
    x0, x1, y0, y1 = rect
    xs = {x0, x1, *[v for v in extra_x if x0 < v < x1]}
    ys = {y0, y1, *[v for v in extra_y if y0 < v < y1]}
    for h in holes:
        xs.update(v for v in (h.cx - h.w / 2, h.cx + h.w / 2) if x0 < v < x1)
        ys.update(v for v in (h.cy - h.h / 2, h.cy + h.h / 2) if y0 < v < y1)
    xs, ys = sorted(xs), sorted(ys)
    rows = []
    for j in range(len(ys) - 1):
        cy = 0.5 * (ys[j] + ys[j + 1])
        spans, start = [], None
        for i in range(len(xs) - 1):
            solid = not any(_inside(0.5 * (xs[i] + xs[i + 1]), cy, h) for h in holes)
            if solid and start is None:
                start = xs[i]
            if not solid and start is not None:
                spans.append((start, xs[i]))
                start = None
        if start is not None:
            spans.append((start, xs[-1]))
        rows.append((ys[j], ys[j + 1], spans))
    out, open_ = [], {}
    for ya, yb, spans in rows:
        nxt = {}
        for s in spans:
            nxt[s] = (open_.pop(s)[0], yb) if s in open_ else (ya, yb)
        for s, (a, b) in open_.items():
            out.append((s[0], s[1], a, b))
        open_ = nxt
    for s, (a, b) in open_.items():
        out.append((s[0], s[1], a, b))
    return out


def _slab(rects, d0: float, d1: float, colour_of) -> list[BoxPrim]:
    """Extrude rectangles (mm) between depths d0..d1 (mm below the face)."""
    prims = []
    for xa, xb, ya, yb in rects:
        c = ((xa + xb) / 2 * MM, (ya + yb) / 2 * MM, -(d0 + d1) / 2 * MM)
        half = ((xb - xa) / 2 * MM, (yb - ya) / 2 * MM, (d1 - d0) / 2 * MM)
        prims.append(BoxPrim(make_pose(p=c), half, colour_of((xa + xb) / 2, (ya + yb) / 2)))
    return prims


def _edge_intervals(spec: ConnectorSpec) -> list[tuple[float, float, float, float, float]]:
    """Chamfered edge segments of the main body as (angle_deg, e, a, b):
    the wall lies towards the rotated +y at distance e; [a, b] along local x.
    Parts of an edge that open into another opening box (the RJ45 latch slot)
    get no chamfer."""
    body = spec.opening[0]
    W, H, c = body.w, body.h, spec.chamfer_mm
    edges = []
    # (angle about z, distance of edge, half length, world axis along edge, sign)
    for ang, e, half in ((0.0, H / 2, W / 2), (180.0, H / 2, W / 2), (-90.0, W / 2, H / 2), (90.0, W / 2, H / 2)):
        cuts = []
        for o in spec.opening[1:]:
            # Express the other box in the edge's local frame.
            R = rot_z(np.radians(-ang))[:2, :2]
            ocx, ocy = R @ np.array([o.cx, o.cy])
            ow, oh = (o.w, o.h) if ang in (0.0, 180.0) else (o.h, o.w)
            if ocy - oh / 2 <= e + 1e-9 <= ocy + oh / 2:
                cuts.append((ocx - ow / 2, ocx + ow / 2))
        segs = [(-half - c, half + c)]
        for ca, cb in cuts:
            segs = [s for a, b in segs for s in ((a, min(b, ca)), (max(a, cb), b)) if s[1] - s[0] > 1e-9]
        edges += [(ang, e, a, b) for a, b in segs]
    return edges


def shell_ring(spec: ConnectorSpec) -> Box2:
    """The socket's shell outline on the face (socket frame, mm): the opening
    grown by the shell ring, tall enough to hold every opening box."""
    body = spec.opening[0]
    ring = Box2(body.cx, body.cy, body.w + 2 * SHELL_RING_MM, body.h + 2 * SHELL_RING_MM)
    for o in spec.opening[1:]:
        ring = Box2(ring.cx, ring.cy, ring.w, max(ring.h, 2 * (abs(o.cy) + o.h / 2 + SHELL_RING_MM)))
    return ring


def socket_prims(spec: ConnectorSpec, cell_w_mm: float, cell_h_mm: float, depth_mm: float) -> list[BoxPrim]:
    """Boxes of one socket cell (socket frame s, face at z=0, material z<0).

    ``depth_mm`` is the cell's total thickness (>= insertion depth + back stop)
    so cells of different types share one panel thickness.
    """
    rect = (-cell_w_mm / 2, cell_w_mm / 2, -cell_h_mm / 2, cell_h_mm / 2)
    ring = shell_ring(spec)

    def colour(x, y):
        return spec.shell_rgba if _inside(x, y, ring) else PANEL_RGBA

    walls, features = _cut(spec, rect, colour, ([ring.cx - ring.w / 2, ring.cx + ring.w / 2],
                                                [ring.cy - ring.h / 2, ring.cy + ring.h / 2]))
    back = _slab([rect[:2] + rect[2:]], spec.insertion_depth_mm, depth_mm, lambda x, y: spec.interior_rgba)
    return walls + back + features


def _cut(spec: ConnectorSpec, rect, colour, lines=((), ())) -> tuple[list[BoxPrim], list[BoxPrim]]:
    """The material of ``rect`` (x0, x1, y0, y1, mm, socket frame) the opening
    is cut into, from the face down to the insertion depth: (the wall slabs,
    the fills and lead-in wedges inside and around the opening). ``lines``
    (xs, ys, mm) split the slabs where ``colour`` changes."""
    c, D = spec.chamfer_mm, spec.insertion_depth_mm
    rx, ry = lines
    prims = _slab(_grid_boxes(rect, _front_holes(spec), rx, ry), 0.0, c, colour)
    prims += _slab(_grid_boxes(rect, list(spec.opening), rx, ry), c, D, colour)
    features = []
    # Lead-in chamfer: a 45 deg box per edge segment whose face is the chamfer
    # plane and whose body lies entirely in the wall (no protrusion). The
    # opening is convex, so the union of these wedges is the chamfered mouth.
    edges = list(_edge_intervals(spec))
    for f in spec.fills:
        d1 = D if f.z1 is None else f.z1
        z0 = f.z0
        if z0 < c:
            # A fill that reaches the face (HDMI's bevelled corners) gets the
            # same lead-in on its exposed face, else it leaves a flat ledge in
            # the chamfered mouth that catches the plug's corner.
            edges.append(_fill_edge(f, c))
            z0 = c
        X = make_pose(rot_z(np.radians(f.angle)), np.array([f.cx, f.cy, -(z0 + d1) / 2]) * MM)
        features.append(BoxPrim(X, (f.w / 2 * MM, f.h / 2 * MM, (d1 - z0) / 2 * MM), spec.interior_rgba))
    a = c * np.sqrt(2.0)
    for ang, e, sa, sb in edges:
        X = (
            make_pose(rot_z(np.radians(ang)))
            @ make_pose(p=np.array([(sa + sb) / 2, e + c, -c]) * MM)
            @ make_pose(rot_x(np.radians(45.0)))
        )
        features.append(BoxPrim(X, ((sb - sa) / 2 * MM, a / 2 * MM, a / 2 * MM), spec.shell_rgba))
    return prims, features


def _front_holes(spec: ConnectorSpec) -> list[Box2]:
    """The opening at the face (mm): the main body widened by the chamfer, the other boxes as drawn."""
    body = spec.opening[0]
    c = spec.chamfer_mm
    return [Box2(body.cx, body.cy, body.w + 2 * c, body.h + 2 * c), *spec.opening[1:]]


CAVITY_WALL_MM = 1.5
"""Face material the displaced cavity carries around its chamfered mouth (mm):
the cell's plate is cut back to within it, so the plate's seam with the
cavity lies in solid face, away from the rim the plug slides over."""
CAVITY_SEAM_MM = 0.8
"""Least distance (mm) of the plate's cut from the displaced mouth: about as far
out as the drawn cell's own seams at the shell ring."""


def cavity_collision_prims(spec: ConnectorSpec, cell_w_mm: float, cell_h_mm: float, depth_mm: float,
                           X_sc: np.ndarray) -> list[BoxPrim]:
    """Collision-only boxes of a socket cell whose mating cavity sits at
    ``X_sc`` (socket frame; a translation in the face plane and a turn about
    the socket axis) instead of under its visible opening.

    The cell's collision is (a) the cavity: the opening, its chamfer, fills
    and a CAVITY_WALL_MM rim of face, built as :func:`socket_prims` builds
    them and moved by ``X_sc``; (b) the plate: the cell rectangle with an
    axis-aligned cut that holds the moved mouth (CAVITY_SEAM_MM clear of it)
    and lies within the moved rim, so plate and cavity overlap in solid and
    meet flush at the face: the plug finds the drawn opening moved by
    ``X_sc``, the same face everywhere else, no gap; (c) the back stop, as
    drawn. ValueError if ``X_sc`` moves the cavity out of its rim or its cell."""
    D = spec.insertion_depth_mm
    rect = (-cell_w_mm / 2, cell_w_mm / 2, -cell_h_mm / 2, cell_h_mm / 2)
    front = _front_holes(spec)
    x0, x1 = min(b.cx - b.w / 2 for b in front), max(b.cx + b.w / 2 for b in front)
    y0, y1 = min(b.cy - b.h / 2 for b in front), max(b.cy + b.h / 2 for b in front)
    g = CAVITY_WALL_MM
    rim = (x0 - g, x1 + g, y0 - g, y1 + g)

    def moved(pts_mm: np.ndarray, X: np.ndarray) -> np.ndarray:
        return pts_mm @ X[:2, :2].T + X[:2, 3] / MM

    def corners(r) -> np.ndarray:
        return np.array([[r[0], r[2]], [r[1], r[2]], [r[1], r[3]], [r[0], r[3]]])

    mouth = moved(corners((x0, x1, y0, y1)), X_sc)
    (cx0, cy0), (cx1, cy1) = mouth.min(0) - CAVITY_SEAM_MM, mouth.max(0) + CAVITY_SEAM_MM
    cut = (cx0, cx1, cy0, cy1)
    # The cut's corners, taken back into the cavity frame, must lie inside its rim (else a gap opens at the face).
    back = moved(corners(cut), inv(X_sc))
    if not np.all((back > [rim[0], rim[2]]) & (back < [rim[1], rim[3]])):
        raise ValueError(f"cavity offset {X_sc[:2, 3] * 1e3} mm, {np.degrees(np.arctan2(X_sc[1, 0], X_sc[0, 0])):.2f} deg "
                         f"moves the {spec.name} mouth out of its {CAVITY_WALL_MM} mm rim")
    outer = moved(corners(rim), X_sc)
    if np.any(outer.min(0) < [rect[0], rect[2]]) or np.any(outer.max(0) > [rect[1], rect[3]]):
        raise ValueError(f"cavity offset {X_sc[:2, 3] * 1e3} mm moves the {spec.name} cavity out of its cell")

    def plain(x, y):
        return PANEL_RGBA

    walls, features = _cut(spec, rim, plain)
    cavity = [BoxPrim(X_sc @ p.X, p.half, p.rgba, visual=False) for p in walls + features]
    hole = Box2((cx0 + cx1) / 2, (cy0 + cy1) / 2, cx1 - cx0, cy1 - cy0)
    plate = _slab(_grid_boxes(rect, [hole], [], []), 0.0, D, plain) + _slab([rect], D, depth_mm, plain)
    return [BoxPrim(p.X, p.half, p.rgba, visual=False) for p in plate] + cavity


def _fill_edge(f: Box2, c: float) -> tuple[float, float, float, float]:
    """Chamfer segment (angle, e, a, b) of the face of fill ``f`` that looks
    towards the opening centre (the socket origin)."""
    R = rot_z(np.radians(f.angle))[:2, :2]
    centre = np.array([f.cx, f.cy])
    best = None
    for n_local, half_w, half_t in (((1, 0), f.w / 2, f.h / 2), ((-1, 0), f.w / 2, f.h / 2),
                                    ((0, 1), f.h / 2, f.w / 2), ((0, -1), f.h / 2, f.w / 2)):
        n_out = R @ np.array(n_local, float)
        mid = centre + n_out * half_w
        score = -float(n_out @ centre)
        if best is None or score > best[0]:
            best = (score, n_out, mid, half_t)
    _, n_out, mid, half_len = best
    n_wall = -n_out
    ang = np.degrees(np.arctan2(-n_wall[0], n_wall[1]))
    t = np.array([np.cos(np.radians(ang)), np.sin(np.radians(ang))])
    e, xm = float(mid @ n_wall), float(mid @ t)
    return (float(ang), e, xm - half_len - c, xm + half_len + c)


def plug_prims(spec: ConnectorSpec) -> list[BoxPrim]:
    """Boxes of the plug in the plug frame P: origin at the centre of the tip
    face, z back along the plug towards the cable, x along the long side. When
    seated, P sits at (0, 0, -insertion_depth) in the socket frame."""
    L = plug_length_mm(spec)
    prims = []
    for b in spec.plug:
        z1 = L if b.z1 is None else b.z1
        X = make_pose(rot_z(np.radians(b.angle)), np.array([b.cx, b.cy, (b.z0 + z1) / 2]) * MM)
        prims.append(BoxPrim(X, (b.w / 2 * MM, b.h / 2 * MM, (z1 - b.z0) / 2 * MM), spec.plug_rgba))
    ow, oh, ol = spec.overmold_mm
    X = make_pose(p=np.array([0.0, 0.0, L + ol / 2]) * MM)
    prims.append(BoxPrim(X, (ow / 2 * MM, oh / 2 * MM, ol / 2 * MM), (0.08, 0.08, 0.09, 1.0)))
    return prims


@dataclass(frozen=True)
class PanelLayout:
    """Port arrangement: types left to right and the cell centres (panel frame)."""

    types: tuple[str, ...]
    centres_mm: tuple[tuple[float, float], ...]
    size_mm: tuple[float, float, float]


PANEL_MARGIN_MM = 8.0


def panel_layout(types: list[str], specs: dict[str, ConnectorSpec], gap_mm: float = 4.0) -> PanelLayout:
    """Lay ports out in one row on the panel face, centred."""
    widths = [specs[t].cell_mm[0] for t in types]
    h = max(specs[t].cell_mm[1] for t in types) + 2 * PANEL_MARGIN_MM
    w = sum(widths) + gap_mm * (len(types) - 1) + 2 * PANEL_MARGIN_MM
    thick = max(specs[t].insertion_depth_mm for t in types) + BACKSTOP_MM
    x = -w / 2 + PANEL_MARGIN_MM
    centres = []
    for cw in widths:
        centres.append((x + cw / 2, 0.0))
        x += cw + gap_mm
    return PanelLayout(tuple(types), tuple(centres), (w, h, thick))


def panel_prims(layout: PanelLayout, specs: dict[str, ConnectorSpec],
                cavities: dict[int, np.ndarray] | None = None) -> list[BoxPrim]:
    """All boxes of the panel in the panel frame (face at z=0): port cells whose
    cell rectangle is the full panel height, and the material between them.

    ``cavities`` maps a port index to its mating cavity's pose in the socket
    frame (:func:`cavity_collision_prims`): that port is drawn as without it
    and collides as built at the cavity. The drawn boxes come in the same
    order with or without cavities, so the cameras see the same panel."""
    w, h, thick = layout.size_mm
    prims = []
    edges = [-w / 2]
    for i, (t, (cx, _)) in enumerate(zip(layout.types, layout.centres_mm)):
        cw = specs[t].cell_mm[0]
        edges += [cx - cw / 2, cx + cw / 2]
        X_ps = make_pose(p=np.array([cx, 0.0, 0.0]) * MM)
        X_sc = (cavities or {}).get(i)
        for p in socket_prims(specs[t], cw, h, thick):
            prims.append(BoxPrim(X_ps @ p.X, p.half, p.rgba, collide=X_sc is None))
        if X_sc is not None:
            prims += [BoxPrim(X_ps @ p.X, p.half, p.rgba, visual=False)
                      for p in cavity_collision_prims(specs[t], cw, h, thick, X_sc)]
    edges.append(w / 2)
    for xa, xb in zip(edges[0::2], edges[1::2]):
        if xb - xa > 1e-9:
            prims += _slab([(xa, xb, -h / 2, h / 2)], 0.0, thick, lambda x, y: PANEL_RGBA)
    return prims


def socket_pose_in_panel(layout: PanelLayout, index: int) -> np.ndarray:
    """X_panel_s of port ``index``."""
    cx, cy = layout.centres_mm[index]
    return make_pose(p=np.array([cx, cy, 0.0]) * MM)


def port_poses_in_panel(layout: PanelLayout) -> list[np.ndarray]:
    """X_panel_s of every port, left to right: the panel drawing a policy is handed."""
    return [socket_pose_in_panel(layout, i) for i in range(len(layout.types))]
