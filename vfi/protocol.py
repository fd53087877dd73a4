"""The cell's wire protocol: what crosses between the cell (the simulator's
process) and a policy (its own process), and nothing else.

A policy sees what a real cell's hardware gives it: camera frames (RGB,
depth, monochrome) with their data-sheet intrinsics, the wrist F/T samples of
each control period, the encoders' joint positions and the tool pose the
kinematic model computes from them, and the time. It sends what a robot
controller takes: a tool-pose target per control period (with the gripper
command), the impedance stiffness, and camera requests. Each message is a
frozen dataclass of :data:`MESSAGES`; ``docs/architecture.md`` is the
contract, :data:`VERSION` its version.

On the wire a message is a JSON header (its type, its fields, the protocol
version) followed by the raw bytes of its numeric arrays: only ``None``,
bools, numbers, strings, lists, string-keyed dicts, numeric ndarrays and the
messages themselves can be encoded, and the decoder builds nothing else. No
pickle is involved in either direction, so no simulator object (nor any other
object) can cross, by construction; :func:`encode` says which one tried.
"""

from __future__ import annotations

import dataclasses
import json
import math
import struct
from dataclasses import dataclass, field

import numpy as np

from vfi.cell_calibration import CellCalibration, StereoCameras, WristCamera
from vfi.control.motion import Guard, GuardRun
from vfi.observation import CameraFrame, Observation

VERSION = 4
"""Protocol version: a message of another version is refused, not guessed at."""

_HEADER = struct.Struct("<I")
_ARRAY_KINDS = "biuf"
"""Array dtypes that cross: bool, signed and unsigned integers, floats."""


class ProtocolError(ValueError):
    """A message that is not of this protocol (its version, type or fields),
    or a value that cannot cross the boundary."""


# ---------------------------------------------------------------- cell -> policy

@dataclass(frozen=True)
class ArmState:
    """The arm as its encoders and kinematic model give it, after the last
    control period."""

    t: float
    """Time since the episode's arm was made (simulated s)."""
    q: np.ndarray
    """Encoder joint positions (9: seven arm joints, two fingers) (rad, m)."""
    X_WT: np.ndarray
    """Tool pose (the plug tip at its nominal grasp) from the kinematic model."""
    R_WF: np.ndarray
    """Rotation of the F/T sensor frame in the world (kinematic model)."""


@dataclass(frozen=True)
class Loaded:
    """The policy host made a fresh policy of the class asked for."""

    name: str
    uses_truth: bool
    """The class declares that it is told the true socket pose (the oracle):
    only then does :class:`EpisodeStart` carry it, and its records say so."""


@dataclass(frozen=True)
class EpisodeStart:
    """What a policy knows when an episode starts: the drawings, the data
    sheet's connector, the run's options and the arm's state."""

    episode: int
    socket: str
    """Target connector type (``vfi.connectors``)."""
    connector: dict
    """Its spec as plain data (``vfi.connectors.spec_data``): the host needs no spec files."""
    cell: dict
    """The nominal cell (``vfi.config.NominalCell`` fields)."""
    X_panel_s_cad: list
    """CAD pose of every port in the panel frame (the board drawing)."""
    port_types: list
    """CAD port types, left to right (the board drawing)."""
    calibration: CellCalibration
    """The run's calibration, read and checked once by the runner (the policy reads no file)."""
    force_limit: float
    dt: float
    """Control period (s)."""
    state: ArmState
    oracle_X_Ws: np.ndarray | None = None
    """The true target socket pose: only for a class that ``uses_truth``."""


@dataclass(frozen=True)
class Stepped:
    """Reply to :class:`Step`: the F/T samples of the period and the new state."""

    ft: np.ndarray
    """Raw wrist F/T samples [f; tau] in the sensor frame taken during the
    period, (n, 6), one per simulation step (N, N m)."""
    state: ArmState


@dataclass(frozen=True)
class SteppedMany:
    """Reply to :class:`Steps`: each period's F/T samples and the state after the last."""

    ft: list
    """One (n, 6) array of raw samples per period."""
    state: ArmState


@dataclass(frozen=True)
class GuardStopped:
    """Reply to :class:`Guarded`: what the trajectory did and the state after it."""

    run: GuardRun
    state: ArmState


@dataclass(frozen=True)
class Ack:
    """Reply to a command that returns nothing."""


# ---------------------------------------------------------------- policy -> cell

@dataclass(frozen=True)
class Load:
    """Runner to policy host: make a fresh policy for the next episode."""

    policy: str
    """A registered name or ``package.module:Class``."""
    path: list = field(default_factory=list)
    """The runner's module search path now: entries the host lacks are
    appended before it imports the class (a user's module found by the
    runner is found by the host)."""
    options: dict = field(default_factory=dict)
    """The policy's options (the fields of its class's ``Options``), checked
    by the runner: the host makes the policy with ``cls.from_options``."""


@dataclass(frozen=True)
class Step:
    """Command the tool target for one control period."""

    X_WD: np.ndarray
    gripper: float | None = None
    """Finger opening command (m); None holds the grasp."""


@dataclass(frozen=True)
class Steps:
    """Command the tool targets of several control periods in a row, one
    each (a trajectory the policy reads nothing back from before its end)."""

    X_WDs: np.ndarray
    """(n, 4, 4) tool targets."""
    gripper: float | None = None


@dataclass(frozen=True)
class Guarded:
    """Command a guarded trajectory: tool targets of several control periods,
    one each, that the cell's controller stops after the first period meeting
    one of ``guard``'s checks (``vfi.control.motion.run_guarded``)."""

    X_WDs: np.ndarray
    """(n, 4, 4) tool targets."""
    guard: Guard


@dataclass(frozen=True)
class SetStiffness:
    """Diagonal impedance stiffness (6) in frame k (``R_Wk``; None: world axes)."""

    K: np.ndarray
    R_Wk: np.ndarray | None = None


@dataclass(frozen=True)
class Observe:
    """Joint state, one F/T reading and the named cameras' frames."""

    cameras: list


@dataclass(frozen=True)
class Done:
    """The episode's end: the policy's ``PolicyOutcome``."""

    X_Ws_est: np.ndarray | None
    t_detect_s: float
    t_insert_s: float
    attempts: int
    peak_force_n: float
    failure: str | None
    extra: dict


@dataclass(frozen=True)
class Failed:
    """The policy (or the host making it) raised: its traceback."""

    error: str


MESSAGES: dict[str, type] = {c.__name__: c for c in (
    ArmState, Loaded, EpisodeStart, Stepped, SteppedMany, GuardRun, GuardStopped, CameraFrame, Observation, Ack,
    Load, Step, Steps, Guard, Guarded, SetStiffness, Observe, Done, Failed, CellCalibration, WristCamera, StereoCameras)}
"""Every message type, by its name on the wire. The reply to :class:`Observe`
is what a policy sees, :class:`vfi.observation.Observation` with its
:class:`vfi.observation.CameraFrame` values, sent as it is; the calibration
:class:`EpisodeStart` carries is :class:`vfi.cell_calibration.CellCalibration`
with its parts, likewise."""
_FIELDS = {name: (tuple(f.name for f in dataclasses.fields(c)),
                  frozenset(f.name for f in dataclasses.fields(c)
                            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING))
           for name, c in MESSAGES.items()}
"""Per message type: its field names, and those without a default."""


_SCALARS = (type(None), bool, int, float, str)


def _plain(v, arrays: list[np.ndarray]):
    """``v`` as JSON-able plain data, its arrays replaced by references into ``arrays``."""
    t = type(v)
    # The common exact types first (this runs on every control period).
    if t is np.ndarray:
        if v.dtype.kind not in _ARRAY_KINDS:
            raise ProtocolError(f"an array of dtype {v.dtype} cannot cross the cell boundary (numeric arrays only)")
        a = np.ascontiguousarray(v)
        arrays.append(a)
        return {"__array__": [len(arrays) - 1, a.dtype.str, list(a.shape)]}
    if t in _SCALARS:
        return v
    name = t.__name__
    if MESSAGES.get(name) is t:
        out = {"__message__": name}
        for k in _FIELDS[name][0]:
            out[k] = _plain(getattr(v, k), arrays)
        return out
    # Subclasses: what crosses is their plain value (a str, a number, a list, a dict).
    if isinstance(v, bool | str | int | float):
        return (bool if isinstance(v, bool) else str if isinstance(v, str) else int if isinstance(v, int) else float)(v)
    if isinstance(v, np.generic) and v.dtype.kind in _ARRAY_KINDS:
        return v.item()
    if isinstance(v, list | tuple):
        return [_plain(x, arrays) for x in v]
    if isinstance(v, dict):
        bad = [k for k in v if not isinstance(k, str) or k.startswith("__")]
        if bad:
            raise ProtocolError(f"dict key {bad[0]!r} cannot cross the cell boundary (string keys not starting '__')")
        return {k: _plain(x, arrays) for k, x in v.items()}
    raise ProtocolError(f"a {t.__module__}.{t.__qualname__} cannot cross the cell boundary "
                        "(plain values, numeric arrays and protocol messages only)")


def encode(msg) -> bytes:
    """One message as bytes: header length, JSON header, array bytes."""
    if type(msg).__name__ not in MESSAGES:
        raise ProtocolError(f"{type(msg).__qualname__} is not a message of the cell protocol")
    arrays: list[np.ndarray] = []
    header = json.dumps({"version": VERSION, "message": _plain(msg, arrays)}, separators=(",", ":")).encode()
    return b"".join([_HEADER.pack(len(header)), header, *(a.tobytes() for a in arrays)])


def decode(data: bytes):
    """The message :func:`encode` made (arrays are fresh, writable copies)."""
    try:
        (n,) = _HEADER.unpack_from(data)
        head = json.loads(data[_HEADER.size:_HEADER.size + n])
    except (struct.error, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ProtocolError(f"not a cell-protocol message: {e}") from None
    if not isinstance(head, dict) or head.get("version") != VERSION:
        got = head.get("version") if isinstance(head, dict) else None
        raise ProtocolError(f"cell-protocol version {got!r}; this side speaks version {VERSION}")
    offset = [_HEADER.size + n]

    def build(v):
        if isinstance(v, list):
            return [build(x) for x in v]
        if not isinstance(v, dict):
            return v
        if "__array__" in v:
            _, dtype, shape = v["__array__"]
            dt = np.dtype(dtype)
            if dt.kind not in _ARRAY_KINDS:
                raise ProtocolError(f"array of dtype {dt} in a message")
            count = math.prod(shape)
            a = np.frombuffer(data, dt, count, offset[0]).reshape(shape).copy()
            offset[0] += count * dt.itemsize
            return a
        if "__message__" in v:
            name = v["__message__"]
            cls = MESSAGES.get(name)
            if cls is None:
                raise ProtocolError(f"unknown message type {name!r}")
            fields = {k: build(x) for k, x in v.items() if k != "__message__"}
            names, required = _FIELDS[name]
            if not required <= fields.keys() <= set(names):
                raise ProtocolError(f"{name}: fields {sorted(fields)}, expected {sorted(names)}")
            return cls(**fields)
        return {k: build(x) for k, x in v.items()}

    msg = build(head.get("message"))
    if type(msg).__name__ not in MESSAGES:
        raise ProtocolError("a cell-protocol frame holds no message")
    if offset[0] != len(data):
        raise ProtocolError(f"{type(msg).__name__}: {len(data) - offset[0]} bytes beyond its arrays")
    return msg


class Link:
    """One end of a cell-protocol connection (a ``multiprocessing``
    ``Connection``, bytes only)."""

    def __init__(self, conn):
        self.conn = conn

    def send(self, msg) -> None:
        self.conn.send_bytes(encode(msg))

    def recv(self):
        """The next message; EOFError when the other end has closed."""
        return decode(self.conn.recv_bytes())

    def ask(self, msg, reply: type):
        """Send ``msg`` and return the reply, which must be a ``reply``."""
        self.send(msg)
        got = self.recv()
        if not isinstance(got, reply):
            raise ProtocolError(f"{type(msg).__name__} answered by {type(got).__name__}, expected {reply.__name__}")
        return got

    def close(self) -> None:
        self.conn.close()
