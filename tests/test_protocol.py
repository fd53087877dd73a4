"""The cell protocol: every message's round trip, bit for bit, and what may
not cross (anything but plain values, numeric arrays and its messages)."""

import dataclasses
import json
import multiprocessing as mp

import numpy as np
import pytest

from vfi import protocol as P
from vfi.protocol import ProtocolError, decode, encode

RNG = np.random.default_rng(0)
STATE = P.ArmState(t=0.42, q=RNG.normal(size=9), X_WT=np.eye(4) + RNG.normal(size=(4, 4)) * 1e-3, R_WF=np.eye(3))
FRAME = P.Frame(image=RNG.integers(0, 255, (48, 64, 3), dtype=np.uint8), K=np.eye(3) * 600.0,
                depth=RNG.random((48, 64)).astype(np.float32))
EXAMPLES = {
    "ArmState": STATE,
    "Loaded": P.Loaded(name="vision-only", uses_truth=False),
    "EpisodeStart": P.EpisodeStart(
        episode=3, socket="hdmi", cell=dict(panel_xyz=[0.55, 0.0, 0.08], panel_pos_range=0.03, n_ports=5,
                                            approach_cameras=True),
        X_panel_s_cad=[np.eye(4), np.eye(4) * 2], port_types=["hdmi", "rj45"], calib_dir=None, force_limit=40.0,
        dt=0.02, state=STATE, oracle_X_Ws=np.arange(16.0).reshape(4, 4) / 7),
    "Stepped": P.Stepped(ft=RNG.normal(size=(10, 6)), state=STATE),
    "Frame": FRAME,
    "Observed": P.Observed(t=1.0 / 3, q=np.zeros(9), dq=np.ones(9), ft=RNG.normal(size=6),
                           cameras={"wrist": FRAME, "mono1": P.Frame(image=np.zeros((4, 5), np.uint8), K=np.eye(3))}),
    "Ack": P.Ack(),
    "Load": P.Load(policy="my_pkg.mod:MyPolicy", path=["/opt/policies", ""]),
    "Step": P.Step(X_WD=RNG.normal(size=(4, 4)), gripper=0.004),
    "SetStiffness": P.SetStiffness(K=np.array([400.0, 400, 800, 40, 40, 40]), R_Wk=RNG.normal(size=(3, 3))),
    "Observe": P.Observe(cameras=["wrist", "mono2"]),
    "Done": P.Done(X_Ws_est=None, t_detect_s=0.1, t_insert_s=5.5, attempts=2, peak_force_n=3.25, failure="not_seated",
                   extra=dict(force_steps=[dict(offset=[0.1, -0.2, 1e-300], seated=False, X_WT=np.eye(4).tolist())],
                              nan=float("nan"), nested={"a": [1, "b", None, True]})),
    "Failed": P.Failed(error="Traceback ...\nValueError: boom"),
}


def _same(a, b) -> bool:
    """Equal including array dtypes and shapes, NaN equal to NaN."""
    if isinstance(a, np.ndarray):
        return isinstance(b, np.ndarray) and a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b, equal_nan=True)
    if dataclasses.is_dataclass(a):
        return type(a) is type(b) and all(_same(getattr(a, f.name), getattr(b, f.name)) for f in dataclasses.fields(a))
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list | tuple):
        return isinstance(b, list) and len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, float) and np.isnan(a):
        return isinstance(b, float) and np.isnan(b)
    return type(a) is type(b) and a == b


def test_every_message_type_has_an_example():
    assert EXAMPLES.keys() == P.MESSAGES.keys()


@pytest.mark.parametrize("name", sorted(EXAMPLES))
def test_round_trip_of_each_message(name):
    msg = EXAMPLES[name]
    back = decode(encode(msg))
    assert _same(msg, back), (msg, back)
    # Fresh, writable arrays: a policy may change what it was given.
    for f in dataclasses.fields(back):
        v = getattr(back, f.name)
        if isinstance(v, np.ndarray):
            v[...] = 0
            assert not np.shares_memory(v, getattr(msg, f.name))


def test_the_same_message_reaches_the_other_process():
    """Over a real connection of the kind the runner uses, both ways."""
    a, b = mp.Pipe()
    link_a, link_b = P.Link(a), P.Link(b)
    for msg in EXAMPLES.values():
        link_a.send(msg)
        assert _same(msg, link_b.recv())
    link_b.send(P.Ack())
    with pytest.raises(ProtocolError, match="Observe answered by Ack, expected Observed"):
        link_a.ask(P.Observe(cameras=[]), P.Observed)
    assert isinstance(link_b.recv(), P.Observe)
    link_a.close()
    with pytest.raises(EOFError):
        link_b.recv()


def test_numpy_scalars_and_tuples_cross_as_plain_values():
    msg = decode(encode(P.Done(X_Ws_est=np.eye(4), t_detect_s=np.float64(0.1), t_insert_s=np.float32(0.5),
                               attempts=np.int64(3), peak_force_n=1.0, failure=None,
                               extra=dict(flag=np.bool_(True), pair=(1, 2)))))
    assert type(msg.t_detect_s) is float and msg.t_detect_s == 0.1 and type(msg.attempts) is int
    assert msg.extra == dict(flag=True, pair=[1, 2])


class _Sim:
    """Stands in for a simulator object."""


@pytest.mark.parametrize("value,match", [
    (_Sim(), "test_protocol._Sim cannot cross"),
    (np.array([_Sim()], dtype=object), "dtype object cannot cross"),
    ({1: "a"}, "dict key 1 cannot cross"),
    ({"__message__": "Ack"}, "dict key '__message__' cannot cross"),
    (lambda: None, "function cannot cross"),
    (b"bytes", "bytes cannot cross"),
])
def test_anything_but_plain_data_is_refused(value, match):
    with pytest.raises(ProtocolError, match=match):
        encode(P.Done(X_Ws_est=None, t_detect_s=0, t_insert_s=0, attempts=1, peak_force_n=0, failure=None,
                      extra=dict(x=value)))
    with pytest.raises(ProtocolError, match="not a message of the cell protocol"):
        encode(value)


def _frame(header: dict, tail: bytes = b"") -> bytes:
    h = json.dumps(header).encode()
    return len(h).to_bytes(4, "little") + h + tail


@pytest.mark.parametrize("data,match", [
    (_frame({"version": 99, "message": {"__message__": "Ack"}}), "version 99; this side speaks version 1"),
    (_frame({"version": 1, "message": {"__message__": "Pickle"}}), "unknown message type 'Pickle'"),
    (_frame({"version": 1, "message": {"__message__": "Load"}}), r"Load: fields \[\], expected \['path', 'policy'\]"),
    (_frame({"version": 1, "message": {"__message__": "Load", "policy": "x", "env": 1}}), "expected"),
    (_frame({"version": 1, "message": {"policy": "x"}}), "holds no message"),
    (_frame({"version": 1, "message": {"__message__": "Ack"}}, b"\0"), "1 bytes beyond its arrays"),
    (_frame({"version": 1, "message": {"__message__": "Step", "X_WD": {"__array__": [0, "|O", [1]]}}}), "dtype object"),
    (b"\x05\0\0\0{nope", "not a cell-protocol message"),
])
def test_a_frame_of_another_protocol_is_refused(data, match):
    with pytest.raises(ProtocolError, match=match):
        decode(data)
