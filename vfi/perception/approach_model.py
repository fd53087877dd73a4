"""What the drawing predicts for the approach phase of "An integrated
vision-force system for peg-in-hole assembly operations" (the two-camera
paper), on the cell's two fixed monochrome cameras.

Contract: pure functions of the nominal (or calibrated) geometry only, never
of an image. A `MonoCamera` projects world points; `plug_outline` and
`opening_outline` put the plug's CAD outline (at the robot's tool pose) and
the opening's (at the coarse socket pose) into one image as `Outline`s, the
windows and references `vfi.perception.approach_measure` measures against;
`nominal_G` is the drawing's pixels per metre of horizontal plug
displacement (one row per camera), the stand-in for a taught calibration;
`tilt_from_angles` turns the two views' edge-angle changes into the plug's
tilt; `view_yaw_deg`, `socket_frame_error` and `shift_pose` are the pose
helpers the approach step uses. Poses are 4x4 homogeneous matrices, lengths
in metres, image coordinates in pixels.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from vfi.cameras import active_set
from vfi.connectors import MM, Box2, ConnectorSpec
from vfi.geometry import make_pose, transform_points

REFERENCE_MM_PER_PX = 1 / 3.15
"""The framing the measurement's pixel constants were first tuned at (the
``ccir`` camera set: 3150 px focal length at 1 m)."""


@dataclass(frozen=True)
class MonoCamera:
    """Nominal (or calibrated) pinhole model of one fixed camera."""

    K: np.ndarray
    X_WC: np.ndarray
    """Camera pose in the world, OpenCV axes."""
    mm_per_px: float = REFERENCE_MM_PER_PX
    """Size of a pixel at the working distance (mm; the camera's data sheet):
    the measurement's geometric windows and tolerances scale with it."""
    X_CW: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        object.__setattr__(self, "X_CW", np.linalg.inv(self.X_WC))

    def project(self, p_W: np.ndarray) -> np.ndarray:
        p_C = transform_points(self.X_CW, np.atleast_2d(p_W))
        uv = p_C @ self.K.T
        return uv[:, :2] / uv[:, 2:3]

    def shifted(self, d_uv) -> MonoCamera:
        """The same camera with its image moved by ``d_uv`` (px): a mount
        turned by a small angle, or moved by a small distance, off the
        drawing's, as seen over the few millimetres the plug works in."""
        K = np.array(self.K, float, copy=True)
        K[:2, 2] += np.asarray(d_uv, float)
        return MonoCamera(K, self.X_WC, self.mm_per_px)


@dataclass(frozen=True)
class Outline:
    """An object's near-vertical outline edges as the drawing puts them in one
    image: segments ``seg[k] = (lower end, upper end)`` in pixels. Its left and
    right bounds at a row are the extreme segments covering that row, so a
    plug's latch or a socket's slot counts only on the rows it spans. With
    ``side`` (-1 left, +1 right per segment) each bound comes from its own
    side's segments only: a slot seen slanted has rows that only one of its
    ends covers, and that end is not also the other bound."""

    seg: np.ndarray
    side: np.ndarray | None = None

    def bounds(self, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(u_left, u_right) at rows ``v``; NaN where no edge covers the row."""
        lo_end, hi_end = self.seg[:, 0], self.seg[:, 1]
        dv = lo_end[:, 1] - hi_end[:, 1]
        t = (v[None, :] - hi_end[:, 1:2]) / np.where(np.abs(dv) > 1e-9, dv, 1e-9)[:, None]
        u = hi_end[:, 0:1] + t * (lo_end[:, 0] - hi_end[:, 0])[:, None]
        cover = (t >= -1e-6) & (t <= 1 + 1e-6)
        cl = cr = cover
        if self.side is not None:
            cl, cr = cover & (self.side < 0)[:, None], cover & (self.side > 0)[:, None]
        ul = np.where(cl, u, np.inf).min(axis=0)
        ur = np.where(cr, u, -np.inf).max(axis=0)
        return np.where(cl.any(axis=0), ul, np.nan), np.where(cr.any(axis=0), ur, np.nan)

    @property
    def v_top(self) -> float:
        return float(self.seg[:, 1, 1].min())

    @property
    def v_bottom(self) -> float:
        return float(self.seg[:, 0, 1].max())


def nominal_mono_cameras(panel_xyz) -> list[MonoCamera]:
    """The two fixed cameras of the set in use as the drawing places them."""
    cams = active_set().cameras
    return [MonoCamera(c.K(), c.X_WC(panel_xyz), c.mm_per_px) for c in cams]


def fixed_views(frames: dict, cams: list[MonoCamera]) -> tuple[list[np.ndarray], list[MonoCamera]]:
    """The two fixed cameras' images of one exposure (``frames``: an
    observation's ``cameras``) and ``cams`` as those images' pixels see them:
    each image is a window read out at its frame's ``origin`` on the sensor
    (a region-of-interest readout), so its principal point moves by -origin."""
    fs = [frames["mono1"], frames["mono2"]]
    return [f.image for f in fs], [c.shifted(-np.asarray(f.origin, float)) if any(f.origin) else c
                                   for c, f in zip(cams, fs)]


def view_yaw_deg(cam: MonoCamera, X_WT: np.ndarray) -> float:
    """The plug's yaw as one camera sees it: the angle about world z from the
    camera's horizontal image axis to the plug's x axis, folded into
    [-45, 45) deg (which of the plug's sides faces the camera is fixed by
    the cell, not by this angle)."""
    x_C, x_T = cam.X_WC[:3, 0], X_WT[:3, 0]
    a = np.degrees(np.arctan2(x_C[0] * x_T[1] - x_C[1] * x_T[0], x_C[0] * x_T[0] + x_C[1] * x_T[1]))
    return float((a + 45.0) % 90.0 - 45.0)


def _rect_corners(b: Box2) -> np.ndarray:
    c, s = np.cos(np.radians(b.angle)), np.sin(np.radians(b.angle))
    hw, hh = b.w / 2, b.h / 2
    pts = np.array([[-hw, -hh], [hw, -hh], [hw, hh], [-hw, hh]])
    return (pts @ np.array([[c, s], [-s, c]]) + [b.cx, b.cy]) * MM


def plug_outline(cam: MonoCamera, X_WT: np.ndarray, spec: ConnectorSpec, visible_mm: float,
                 boxes=None) -> Outline:
    """The vertical edges of the plug's boxes from the tip up to ``visible_mm``
    (tip frame T = plug frame P, z back along the plug)."""
    ends = []
    for b in spec.plug if boxes is None else boxes:
        z0 = b.z0 * MM
        z1 = visible_mm * MM if b.z1 is None else min(b.z1, visible_mm) * MM
        if z1 > z0:
            ends += [[*xy, z] for xy in _rect_corners(b) for z in (z0, z1)]
    return Outline(cam.project(transform_points(X_WT, np.array(ends))).reshape(-1, 2, 2))


def opening_outline(cam: MonoCamera, X_Ws: np.ndarray, spec: ConnectorSpec, rim: bool = True) -> Outline:
    """The sides of the opening's boxes that run along this camera's view, on
    the face: the body widened by its lead-in chamfer, whose rim is what shows
    (``rim=False``: the chamfer's inner edge, the body one chamfer deep).
    Each side is drawn as its own bound (see `Outline`)."""
    b0 = spec.opening[0]
    if rim:
        boxes = [(Box2(b0.cx, b0.cy, b0.w + 2 * spec.chamfer_mm, b0.h + 2 * spec.chamfer_mm, b0.angle), 0.0)]
    else:
        boxes = [(b0, -spec.chamfer_mm * MM)]
    boxes += [(b, 0.0) for b in spec.opening[1:]]
    segs, side = [], []
    for b, z in boxes:
        uv = cam.project(transform_points(X_Ws, np.column_stack([_rect_corners(b), np.full(4, z)])))
        sides = [(uv[i], uv[(i + 1) % 4]) for i in range(4)]
        vert = [abs(q[1] - p[1]) / (np.linalg.norm(q - p) + 1e-12) for p, q in sides]
        i = int(np.argmax(vert))
        pair = [sides[i], sides[(i + 2) % 4]]
        first_left = pair[0][0][0] + pair[0][1][0] < pair[1][0][0] + pair[1][1][0]
        for (p, q), lr in zip(pair, (-1, 1) if first_left else (1, -1)):
            segs.append((p, q) if p[1] >= q[1] else (q, p))
            side.append(lr)
    return Outline(np.array(segs), np.array(side))


def nominal_G(cams: list[MonoCamera], X_WT: np.ndarray, step: float = 1e-4) -> np.ndarray:
    """Delta X_i per metre of horizontal plug displacement from the drawing
    (2 x 2, rows: cameras); the uncalibrated stand-in for `calibrate stereo`."""
    G = np.zeros((len(cams), 2))
    p = X_WT[:3, 3]
    for i, cam in enumerate(cams):
        for j in range(2):
            d = np.zeros(3)
            d[j] = step
            G[i, j] = (cam.project(p + d)[0, 0] - cam.project(p - d)[0, 0]) / (2 * step)
    return G


def tilt_from_angles(angles_deg: np.ndarray, cams: list[MonoCamera]) -> np.ndarray:
    """Plug tilt about world x and y from the edge-angle changes in two views.

    A vertical line tilted by phi towards a camera's image x axis shows at
    atan(tan(phi) / cos(t)) from the image vertical (t: the axis' depression),
    so phi = atan(tan(theta) cos(t)); each view sees the component across it.
    """
    rows, rhs = [], []
    for ang, cam in zip(angles_deg, cams):
        x_C = cam.X_WC[:3, 0]
        t = np.arcsin(abs(cam.X_WC[2, 2]))
        # Image angle positive = u grows downward = tilt of the axis' top towards -x_C.
        phi = np.arctan(np.tan(np.radians(ang)) * np.cos(t))
        # Rotation about world x moves the top towards -y; about y towards +x.
        rows.append([-x_C[1], x_C[0]])
        rhs.append(-phi)
    sol, *_ = np.linalg.lstsq(np.array(rows), np.array(rhs), rcond=None)
    return sol


def socket_frame_error(E_W: np.ndarray, X_Ws: np.ndarray) -> np.ndarray:
    """E in the socket's x, y (m): the components the capture range is given in."""
    return (X_Ws[:3, :3].T @ np.r_[E_W, 0.0])[:2]


def shift_pose(X: np.ndarray, d_W: np.ndarray) -> np.ndarray:
    """``X`` translated by a horizontal world displacement ``d_W`` (2,)."""
    return make_pose(p=np.r_[d_W, 0.0]) @ X
