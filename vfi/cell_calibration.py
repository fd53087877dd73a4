"""The cell's calibration as a run uses it: read and provenance-checked once,
by the runner, into a :class:`CellCalibration` that the policy receives as
data (a message of the cell protocol, :mod:`vfi.protocol`).

A policy does no file I/O for its calibration: it declares the files it
needs (``Policy.calib_files``), the runner checks them (present, schema,
taught on this cell) and reads them before anything is built, and the
episode's :class:`~vfi.protocol.EpisodeStart` carries what they hold. A
campaign reads them once in its driver and hands the same object to every
worker. ``--calib-dir none`` (the data-sheet ablation) is
:meth:`CellCalibration.nominal`.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field, fields

import numpy as np

from vfi.paths import STEREO_FILE, WRIST_FILE


@dataclass(frozen=True)
class WristCamera:
    """What the wrist pipeline needs of its camera (``wrist.json``, or the
    data sheet and the CAD mount)."""

    K: np.ndarray
    """3x3 camera matrix (OpenCV convention)."""
    dist: np.ndarray
    """Distortion (k1, k2, p1, p2, k3); zeros for the data-sheet camera."""
    X_HC: np.ndarray
    """Camera (OpenCV axes) in the hand frame (``panda_hand``): the hand-eye calibration."""
    method: str
    """Hand-eye solver that gave ``X_HC``, or ``nominal`` for the data-sheet/CAD values."""


@dataclass(frozen=True)
class StereoCameras:
    """What the approach step needs of the two fixed cameras (``stereo.json``)."""

    G: np.ndarray
    """Pixels of Delta X_i per metre of horizontal plug displacement (2 x 2:
    rows cameras, columns world x, y)."""
    image_shift_px: np.ndarray
    """Per camera, where its image of the taught hover lies against the drawing's (2 x 2: du, dv px)."""
    zeros: dict = field(default_factory=dict)
    """Per taught socket type, its zero error: the fields of
    :class:`vfi.perception.approach_measure.TaughtZero` by name."""

    def zero(self, socket_type: str):
        """The :class:`~vfi.perception.approach_measure.TaughtZero` taught for ``socket_type`` (None if it was not)."""
        from vfi.perception.approach_measure import TaughtZero

        z = self.zeros.get(socket_type)
        return None if z is None else TaughtZero(**z)

    def cameras(self, drawn: list) -> list:
        """The drawing's cameras (``MonoCamera``) moved by the taught image shifts."""
        return [c.shifted(s) for c, s in zip(drawn, self.image_shift_px)]


@dataclass(frozen=True)
class CellCalibration:
    """The calibration a run's policy is given: each part a declared file's
    content, checked by the runner, or the data sheet's (:meth:`nominal`)."""

    files: dict = field(default_factory=dict)
    """Provenance: {file name: sha256} of the files read (empty for the data-sheet values)."""
    wrist: WristCamera | None = None
    """The wrist camera; None when the policy did not declare ``wrist.json``."""
    stereo: StereoCameras | None = None
    """The fixed cameras as taught; None when no ``stereo.json`` was read (not
    declared, ``--calib-dir none``, or a cell without fixed cameras): the
    drawing's cameras and the data-sheet geometry are all there is."""

    @classmethod
    def nominal(cls) -> CellCalibration:
        """The data-sheet values (``--calib-dir none``): the wrist camera's
        data-sheet intrinsics and CAD mount, the fixed cameras untaught."""
        from vfi.hardware import WRIST_K_NOMINAL, X_HC_CAD

        return cls(wrist=WristCamera(WRIST_K_NOMINAL.copy(), np.zeros(5), X_HC_CAD.copy(), "nominal"))

    @classmethod
    def read(cls, calib_dir: str | None, files: tuple[str, ...], cell_hardware: dict) -> CellCalibration:
        """Check ``files`` in ``calib_dir`` (:func:`vfi.provenance.check_calibration`:
        present, a provenance, taught on this cell) and read each with its
        loader (a corrupt or invalid file is an InputError here, before the
        run); with ``calib_dir`` None, :meth:`nominal`. ``stereo.json`` is
        read only in a cell with fixed cameras (``cell_hardware``'s
        ``approach_cameras``): without them there is nothing it calibrates."""
        from vfi.provenance import check_calibration

        if calib_dir is None:
            return cls.nominal()
        files = tuple(f for f in files if f != STEREO_FILE or cell_hardware["approach_cameras"])
        hashes = check_calibration(calib_dir, files, cell_hardware)
        wrist = stereo = None
        if WRIST_FILE in files:
            from calibration.wrist import load_wrist_calibration

            w = load_wrist_calibration(os.path.join(calib_dir, WRIST_FILE))
            wrist = WristCamera(w.K, w.dist, w.X_HC, w.method)
        if STEREO_FILE in files:
            from calibration.stereo import StereoCalibration

            s = StereoCalibration.load(os.path.join(calib_dir, STEREO_FILE))
            zeros = {t: {f.name: getattr(z, f.name) for f in fields(z)} for t, z in s.zeros.items()}
            stereo = StereoCameras(s.G, s.image_shift_px, zeros)
        return cls(hashes, wrist, stereo)
