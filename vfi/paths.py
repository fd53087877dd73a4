"""Where vfi's shipped files are, their names, and the defaults several
commands share: one place, so that every command finds them from any
working directory."""

from __future__ import annotations

import os

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
"""The repository (the checkout vfi runs from)."""
CHECKPOINT_DIR = os.path.join(ROOT, "checkpoints")
"""The shipped model files."""
DETECTOR_CHECKPOINT = os.path.join(CHECKPOINT_DIR, "detector.pt")
ESPCN_CHECKPOINT = os.path.join(CHECKPOINT_DIR, "espcn_x4.pt")
MODELS_ENV = "VFI_MODELS"
"""Directories (``os.pathsep``-separated) of a user's model files, which
stand in for the shipped ones of the same name (``--models DIR``; the
processes a command starts inherit it): a detector trained with a new
connector type, that type's force networks."""

SHIPPED_CALIBRATION = os.path.join(ROOT, "calibration", "data")
"""The calibration files taught on the default cell and shipped with vfi."""
DEFAULT_CALIB_DIR = "calibration/data"
"""``--calib-dir``'s default as the records name it: the shipped files,
wherever the command runs (:func:`calib_path`)."""

FT_FILE = "ft.json"
"""The F/T sensor's bias and payload (``vfi calibrate ft``)."""
WRIST_INTRINSICS_FILE = "wrist_intrinsics.json"
"""The wrist camera's intrinsics (``vfi calibrate intrinsics``)."""
WRIST_FILE = "wrist.json"
"""The wrist camera's calibration, K, distortion and X_HC (``vfi calibrate hand-eye``)."""
STEREO_FILE = "stereo.json"
"""The fixed cameras' calibration (``vfi calibrate stereo``): the one file
whose identity includes them."""

DEFAULT_FORCE_LIMIT = 40.0
"""Wrench bound that stops a motion (N): the plugs' data-sheet insertion
forces are under it."""
APPROACH_DZ = 0.015
"""Approach height: the plug tip's hover above the socket face while the
fixed cameras look (m), the same when ``vfi calibrate stereo`` teaches them
and when the approach step, the force labelling and the evaluations use
them: high enough that the plug hides none of the opening from camera 1
over the +-2 mm work area, low enough that weak perspective holds."""


def calib_path(calib_dir: str | None) -> str | None:
    """The directory ``--calib-dir`` reads: the shipped files for the
    default, the given path otherwise (None: the data-sheet ablation)."""
    return SHIPPED_CALIBRATION if calib_dir == DEFAULT_CALIB_DIR else calib_dir


def model_file(path: str) -> str:
    """Where the model file ``path`` is read from: a shipped file
    (``checkpoints/NAME``) is taken from the first directory of
    :data:`MODELS_ENV` that holds a ``NAME``, else from ``checkpoints/``;
    any other path is itself."""
    if os.path.dirname(os.path.abspath(path)) != CHECKPOINT_DIR:
        return path
    for d in filter(None, os.environ.get(MODELS_ENV, "").split(os.pathsep)):
        p = os.path.join(d, os.path.basename(path))
        if os.path.isfile(p):
            return p
    return path
