"""The cell's two fixed monochrome cameras as data, as a connector type is.

A camera set is a directory of two TOML files, ``mono1.toml`` and
``mono2.toml`` (docs/cell.md gives the format and the shipped sets): each
names its sensor (pixel count and pitch), its lens (focal length), where it
stands (working distance, azimuth, depression of its optical axis), how it is
read (the region-of-interest window around the tool and the samples per pixel
side the simulator integrates), its lens blur, noise and exposure. The
shipped sets live in ``vfi/camera_specs/NAME/``; ``--cameras DIR`` (or a
shipped set's name) on any command selects one, through :data:`ENV_VAR`, so
the processes a command starts use the same. A set's :attr:`CameraSet.identity`
(its name and a digest of its files) is part of the cell's hardware, so a
stereo calibration taught with other cameras is refused.

The two-camera paper ("An integrated vision-force system for peg-in-hole
assembly operations") frames its 40 mm peg across a 567-row CCIR image,
~70 um per pixel (section 7); the set ``paper`` reproduces that framing, the
default set frames the whole panel's range at the same scale with a
12-megapixel global-shutter sensor read out as a window (docs/cell.md).

This module is nominal (data-sheet) data and may be read by any layer.
"""

from __future__ import annotations

import functools
import hashlib
import os
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vfi.connectors import checked_number
from vfi.errors import InputError
from vfi.geometry import look_at

SPEC_DIR = Path(__file__).with_name("camera_specs")
"""The shipped sets, one directory each (package data)."""
SHIPPED = ("default", "paper", "ccir")
DEFAULT = "default"
ENV_VAR = "VFI_CAMERAS"
"""The camera set in use: a directory of camera files or a shipped set's
name (unset: :data:`DEFAULT`); ``--cameras`` sets it."""
FILES = ("mono1.toml", "mono2.toml")
AIM_ABOVE_FACE_M = 0.012
"""Both cameras aim this far above the nominal panel face centre (the fixture
drawing): the plug's tip hovers about there during the approach step."""


@dataclass(frozen=True)
class FixedCameraSpec:
    """One fixed monochrome camera: sensor, lens, placement, readout."""

    name: str
    """``mono1`` or ``mono2`` (the file's name)."""
    source: str
    """Where the sensor's and lens's figures come from (data sheets)."""
    sensor: str
    """The sensor's model, as its data sheet names it."""
    width_px: int
    """Active pixels per row."""
    height_px: int
    """Active rows."""
    pixel_um: float
    """Pixel pitch (um, square pixels)."""
    lens: str
    """The lens's model or kind."""
    focal_mm: float
    """Lens focal length (mm)."""
    working_distance_m: float
    """Distance from the lens to the point it aims at (m)."""
    azimuth_deg: float
    """Direction the optical axis looks along, about world z from world x (deg)."""
    elevation_deg: float
    """Depression of the optical axis below the horizontal (deg)."""
    window_mm: float
    """Side of the region-of-interest readout around the tool, at the working
    distance (mm): what the approach measurement reads."""
    supersample: int
    """Samples per pixel side the simulator integrates over a pixel's area in
    the window (a rasteriser samples pixel centres only)."""
    blur_px: float
    """Lens blur, Gaussian sigma (px)."""
    noise_scale: float
    """Multiplier on the cell's image noise model for this camera."""
    strobe: float
    """Intensity of the camera's strobed lamp beside the lens."""
    room_light: float
    """Share of the room light an exposure collects (the shutter is open for
    the strobe pulse only)."""

    @property
    def focal_px(self) -> float:
        return self.focal_mm * 1e3 / self.pixel_um

    @property
    def mm_per_px(self) -> float:
        """Size of a pixel at the working distance (mm)."""
        return self.working_distance_m * 1e3 / self.focal_px

    @property
    def window_px(self) -> int:
        """Side of the readout window (px), even, within the sensor."""
        n = 2 * round(self.window_mm / self.mm_per_px / 2)
        return int(min(n, self.width_px - self.width_px % 2, self.height_px - self.height_px % 2))

    @property
    def field_of_view_mm(self) -> tuple[float, float]:
        return self.width_px * self.mm_per_px, self.height_px * self.mm_per_px

    def K(self, focal_px: float | None = None) -> np.ndarray:
        """Nominal intrinsics in OpenCV's pixel convention (pixel centres at
        integers): the optical axis meets the sensor's centre."""
        f = self.focal_px if focal_px is None else focal_px
        return np.array([[f, 0, (self.width_px - 1) / 2], [0, f, (self.height_px - 1) / 2], [0, 0, 1]])

    def X_WC(self, panel_xyz) -> np.ndarray:
        """World pose (OpenCV axes) of the camera on the fixture drawing,
        aimed :data:`AIM_ABOVE_FACE_M` above the nominal panel face centre."""
        target = np.asarray(panel_xyz, float) + np.array([0.0, 0.0, AIM_ABOVE_FACE_M])
        a, t = np.radians(self.azimuth_deg), np.radians(self.elevation_deg)
        back = np.array([-np.cos(a) * np.cos(t), -np.sin(a) * np.cos(t), np.sin(t)])
        return look_at(target + self.working_distance_m * back, target)


@dataclass(frozen=True)
class CameraSet:
    """The two fixed cameras of a cell."""

    name: str
    cameras: tuple[FixedCameraSpec, FixedCameraSpec]
    digest: str
    """First 12 hex digits of the SHA-256 of the two files."""
    directory: str

    @property
    def identity(self) -> str:
        """What a cell's hardware and a stereo calibration record of the set."""
        return f"{self.name}@{self.digest}"

    def K(self) -> list[np.ndarray]:
        return [c.K() for c in self.cameras]

    def poses(self, panel_xyz) -> list[np.ndarray]:
        return [c.X_WC(panel_xyz) for c in self.cameras]


_SCHEMA: dict[str, dict[str, tuple]] = {
    "": {"source": (str,)},
    "sensor": {"model": (str,), "width_px": (int, 64, 20000), "height_px": (int, 64, 20000),
               "pixel_um": (float, 0.5, 30.0)},
    "lens": {"model": (str,), "focal_mm": (float, 2.0, 500.0)},
    "placement": {"working_distance_m": (float, 0.1, 3.0), "azimuth_deg": (float, -360.0, 360.0),
                  "elevation_deg": (float, 5.0, 60.0)},
    "readout": {"window_mm": (float, 10.0, 80.0), "supersample": (int, 1, 16)},
    "image": {"blur_px": (float, 0.0, 5.0), "noise_scale": (float, 0.0, 10.0)},
    "exposure": {"strobe": (float, 0.0, 10.0), "room_light": (float, 0.0, 1.0)},
}
"""Tables and fields of a camera file: (type, lowest, highest)."""


def _field(v, where: str, kind: tuple):
    t = kind[0]
    if t is str:
        if not isinstance(v, str) or not v.strip():
            raise InputError(f"{where}: expected a non-empty string, got {v!r}")
        return v
    if t is int and (isinstance(v, bool) or not isinstance(v, int)):
        raise InputError(f"{where}: expected an integer in [{kind[1]}, {kind[2]}], got {v!r}")
    return t(checked_number(v, where, kind[1], kind[2]))


def load_camera_file(path: str | Path) -> FixedCameraSpec:
    """The camera in one TOML file, named as the file is; an InputError naming
    the file, the field and the allowed range on a bad or missing field."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as e:
        raise InputError(f"{path}: not a valid TOML file: {e}") from None
    values = {}
    for table, fields_ in _SCHEMA.items():
        d = data if not table else data.get(table)
        if not isinstance(d, dict):
            raise InputError(f"{path}: missing table [{table}]")
        extra = sorted(set(d) - set(fields_) - (set(_SCHEMA) if not table else set()))
        if extra:
            raise InputError(f"{path}: [{table or 'top level'}] unknown field {extra[0]!r}; "
                             f"fields: {', '.join(fields_)}")
        for k, kind in fields_.items():
            if k not in d:
                raise InputError(f"{path}: [{table or 'top level'}] missing field {k!r}")
            values[f"{table}.{k}" if table else k] = _field(d[k], f"{path}: {table + '.' if table else ''}{k}", kind)
    spec = FixedCameraSpec(
        name=path.stem, source=values["source"], sensor=values["sensor.model"], width_px=values["sensor.width_px"],
        height_px=values["sensor.height_px"], pixel_um=values["sensor.pixel_um"], lens=values["lens.model"],
        focal_mm=values["lens.focal_mm"], working_distance_m=values["placement.working_distance_m"],
        azimuth_deg=values["placement.azimuth_deg"], elevation_deg=values["placement.elevation_deg"],
        window_mm=values["readout.window_mm"], supersample=values["readout.supersample"],
        blur_px=values["image.blur_px"], noise_scale=values["image.noise_scale"],
        strobe=values["exposure.strobe"], room_light=values["exposure.room_light"])
    if spec.window_mm > min(spec.field_of_view_mm):
        raise InputError(f"{path}: readout.window_mm = {spec.window_mm}: larger than the sensor's field of view "
                         f"({min(spec.field_of_view_mm):.1f} mm at the working distance)")
    return spec


def load_camera_set(where: str | Path) -> CameraSet:
    """A directory of ``mono1.toml`` and ``mono2.toml``, or a shipped set's name."""
    d = Path(where).expanduser()
    if not d.is_dir() and str(where) in SHIPPED:
        d = SPEC_DIR / str(where)
    if not d.is_dir():
        raise InputError(f"--cameras {where}: no such directory (give a directory holding {' and '.join(FILES)}, "
                         f"or a shipped set: {', '.join(SHIPPED)})")
    missing = [f for f in FILES if not (d / f).is_file()]
    if missing:
        raise InputError(f"--cameras {where}: holds no {missing[0]} (a set is {' and '.join(FILES)})")
    h = hashlib.sha256()
    for f in FILES:
        h.update((d / f).read_bytes())
    cams = tuple(load_camera_file(d / f) for f in FILES)
    return CameraSet(name=d.resolve().name, cameras=cams, digest=h.hexdigest()[:12], directory=str(d.resolve()))


@functools.lru_cache(maxsize=8)
def _cached(where: str) -> CameraSet:
    return load_camera_set(where)


def active_set() -> CameraSet:
    """The camera set this process uses (:data:`ENV_VAR`, else :data:`DEFAULT`)."""
    return _cached(os.environ.get(ENV_VAR) or DEFAULT)
