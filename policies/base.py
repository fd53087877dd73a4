"""The policy interface: what an episode-level strategy sees and returns.

A policy gets an :class:`EpisodeContext` (the narrow arm, the nominal cell, the
board drawing, the calibration the runner read) and never the simulator's truth:
nothing reachable from it by attribute is a simulator object or a truth-named
member (``tests/test_boundary.py`` walks it). The one sanctioned exception is
``oracle_X_Ws``, filled in by the runner only for the ``oracle`` policy and
marked as such in the results.
"""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass, field

import numpy as np

from vfi.cell_calibration import CellCalibration
from vfi.config import NominalCell
from vfi.connectors import ConnectorSpec
from vfi.errors import InputError
from vfi.paths import DEFAULT_FORCE_LIMIT, STEREO_FILE, WRIST_FILE

CALIB_FILES = (WRIST_FILE, STEREO_FILE)
"""The calibration files a policy may declare (those with a loader the runner checks them with)."""


@dataclass
class EpisodeContext:
    arm: object
    """A :class:`vfi.control.motion.Arm` with ``observe()`` and ``t`` (the
    cell's ``tasks.interface.CellArm``, or a test double)."""
    spec: ConnectorSpec
    """Nominal data of the plug/socket type."""
    cell: NominalCell
    """The cell as its drawings give it (nominal panel pose, fixture tolerances)."""
    X_panel_s_cad: list[np.ndarray]
    """CAD pose of every port in the panel frame (the board drawing)."""
    port_types: list[str]
    """CAD port types, left to right (the board drawing)."""
    calibration: CellCalibration = field(default_factory=CellCalibration.nominal)
    """The calibration files the policy declares (:attr:`Policy.calib_files`),
    checked (provenance, cell, schema) and read by the runner before the run;
    the data-sheet values for ``--calib-dir none``. A policy reads no file."""
    force_limit: float = DEFAULT_FORCE_LIMIT
    """Wrench bound that stops a motion (N)."""
    oracle_X_Ws: np.ndarray | None = None
    """True target socket pose: set for the oracle policy only."""


@dataclass
class PolicyOutcome:
    X_Ws_est: np.ndarray | None
    """The socket pose the policy inserted at (its estimate)."""
    t_detect_s: float = 0.0
    """Wall-clock time of perception (s)."""
    t_insert_s: float = 0.0
    """Simulated time from having the pose to the end of insertion (s)."""
    attempts: int = 1
    peak_force_n: float = 0.0
    failure: str | None = None
    """Why the policy stopped early, or None."""
    extra: dict = field(default_factory=dict)


@dataclass(frozen=True)
class NoOptions:
    """The options of a policy that has none."""


class Policy:
    """What a policy is: ``run(ctx)``, its options, and what it needs,
    declared on its class for the runner to check before anything is built.
    The declarations are checked when a subclass is made (a TypeError naming
    the class and the declaration); a user's class that does not derive from
    this one is given it when it is loaded (``policies.policy_class``)."""

    name: str = ""
    """The policy's name in messages (the records name it as given)."""
    uses_truth: bool = False
    """Told the true target pose by the runner (the oracle); its records say so."""
    calib_files: tuple[str, ...] = ()
    """Calibration files it needs (of :data:`CALIB_FILES`): the runner checks
    and reads them, and the policy gets their content as
    ``ctx.calibration`` (:class:`~vfi.cell_calibration.CellCalibration`)."""
    checkpoints: tuple[str, ...] = ()
    """Model files it loads for every socket type."""
    needs_approach_cameras: bool = False
    """It needs the cell's two fixed cameras."""
    Options: type = NoOptions
    """Its options: a frozen dataclass, every field with a default and a
    docstring, of type bool, int, float or str (or one of those or None).
    Set with ``--policy-option KEY=VALUE`` (:func:`parse_options`), checked
    by the dataclass's ``__post_init__`` (an InputError naming the option
    and what it allows), sent to the policy host and written into every
    record's ``config.policy_options``."""

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        check_declarations(cls)

    @classmethod
    def from_options(cls, options) -> Policy:
        """A fresh policy with ``options`` (an :attr:`Options`): by default
        its fields as the constructor's keyword arguments."""
        return cls(**dataclasses.asdict(options))

    @classmethod
    def extra_checkpoints(cls, socket: str, options) -> tuple[str, ...]:
        """Model files it loads for ``socket`` with ``options`` beyond
        :attr:`checkpoints`: known from the class, no policy made."""
        return ()

    def run(self, ctx: EpisodeContext) -> PolicyOutcome:
        raise NotImplementedError(f"{type(self).__name__} has no run(ctx)")


def check_declarations(cls: type) -> None:
    """A TypeError naming ``cls`` and the declaration that is not of its kind."""
    def bad(attr: str, want: str):
        return TypeError(f"policy class {cls.__module__}.{cls.__qualname__}: {attr} must be {want}, "
                         f"not {getattr(cls, attr)!r}")

    if not isinstance(cls.name, str):
        raise bad("name", "a string")
    for attr in ("uses_truth", "needs_approach_cameras"):
        if not isinstance(getattr(cls, attr), bool):
            raise bad(attr, "True or False")
    for attr in ("calib_files", "checkpoints"):
        v = getattr(cls, attr)
        if not isinstance(v, tuple) or not all(isinstance(x, str) for x in v):
            raise bad(attr, "a tuple of strings")
    unknown = [f for f in cls.calib_files if f not in CALIB_FILES]
    if unknown:
        raise bad("calib_files", f"a tuple of {' or '.join(CALIB_FILES)}")
    opts = cls.Options
    if not (isinstance(opts, type) and dataclasses.is_dataclass(opts) and opts.__dataclass_params__.frozen):
        raise bad("Options", "a frozen dataclass")
    hints = typing.get_type_hints(opts)
    for f in dataclasses.fields(opts):
        if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise bad("Options", f"a dataclass whose fields have defaults ({f.name} has none)")
        if _scalar_type(hints[f.name]) is None:
            raise bad("Options", f"a dataclass of bool, int, float or str fields ({f.name}: {hints[f.name]})")
    declared = next(k.__dict__["extra_checkpoints"] for k in cls.__mro__ if "extra_checkpoints" in k.__dict__)
    if not isinstance(declared, (classmethod, staticmethod)):
        raise bad("extra_checkpoints", "a classmethod (socket, options) -> tuple of file names")


def _scalar_type(t) -> tuple[type, bool] | None:
    """(the scalar type, whether None is allowed) of an option's annotation, or None."""
    args = typing.get_args(t)
    optional = type(None) in args
    base = [a for a in args if a is not type(None)] if args else [t]
    if len(base) == 1 and base[0] in (bool, int, float, str):
        return base[0], optional
    return None


def _convert(cls: type, key: str, text: str, kind: type, optional: bool):
    opt = f"--policy-option {key}={text}"
    if optional and text.lower() == "none":
        return None
    if kind is bool:
        if text.lower() not in ("true", "false"):
            raise InputError(f"{opt}: {cls.__name__}'s {key} is true or false")
        return text.lower() == "true"
    try:
        return kind(text)
    except ValueError:
        raise InputError(f"{opt}: {cls.__name__}'s {key} is a{'n' if kind is int else ''} {kind.__name__}"
                         + (" or none" if optional else "")) from None


def option_names(cls: type) -> set[str]:
    """The keys ``--policy-option`` may set for the policy class ``cls``."""
    return {f.name for f in dataclasses.fields(cls.Options)}


def parse_options(policies: dict[str, type], items: list[str], option: str = "--policy-option") -> dict:
    """Each policy's :attr:`Policy.Options` from ``KEY=VALUE`` items: a key
    goes to every policy of ``policies`` (name -> class) whose options have
    it, and must be one of at least one (each key once); a value is read as
    its field's type ('none' for None where allowed); the dataclass checks
    its values. An InputError naming the option if any is bad."""
    kv: dict[str, str] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise InputError(f"{option} {item!r}: give KEY=VALUE")
        if key in kv:
            raise InputError(f"{option} {key}: given more than once")
        kv[key] = value
    known = {name: option_names(c) for name, c in policies.items()}
    for key in kv:
        if not any(key in k for k in known.values()):
            offered = "; ".join(f"{n}: {', '.join(sorted(k)) or 'none'}" for n, k in known.items())
            raise InputError(f"{option} {key}: no policy here has that option (options: {offered})")
    out = {}
    for name, c in policies.items():
        hints = typing.get_type_hints(c.Options)
        given = {k: _convert(c, k, v, *_scalar_type(hints[k])) for k, v in kv.items() if k in known[name]}
        out[name] = c.Options(**given)
    return out
