"""The cell protocol: every message's round trip, bit for bit, and what may
not cross (anything but plain values, numeric arrays and its messages)."""

import dataclasses
import json
import multiprocessing as mp

import numpy as np
import pytest

from vfi import protocol as P
from vfi.cell_calibration import CellCalibration, StereoCameras, WristCamera
from vfi.connectors import get_spec, spec_data
from vfi.observation import CameraFrame, Observation
from vfi.protocol import ProtocolError, decode, encode

RNG = np.random.default_rng(0)
STATE = P.ArmState(t=0.42, q=RNG.normal(size=9), X_WT=np.eye(4) + RNG.normal(size=(4, 4)) * 1e-3, R_WF=np.eye(3))
FRAME = CameraFrame(image=RNG.integers(0, 255, (48, 64, 3), dtype=np.uint8), K=np.eye(3) * 600.0,
                depth=RNG.random((48, 64)).astype(np.float32))
WRIST = WristCamera(K=np.eye(3) * 600.0, dist=RNG.normal(size=5) * 1e-3, X_HC=np.eye(4) + RNG.normal(size=(4, 4)) * 1e-3,
                    method="park+refined")
STEREO = StereoCameras(G=RNG.normal(size=(2, 2)) * 1e4, image_shift_px=RNG.normal(size=(2, 2)),
                       zeros={"hdmi": dict(offset_px=RNG.normal(size=(2, 2)), slope_px_per_deg=RNG.normal(size=(2, 2)),
                                           angle_deg=RNG.normal(size=2))})
CALIBRATION = CellCalibration(files={"wrist.json": "ab" * 32, "stereo.json": "cd" * 32}, wrist=WRIST, stereo=STEREO)
GUARD = P.Guard(tare=RNG.normal(size=6), force_limit=40.0, X_kW=np.eye(4), below=-0.0085,
                lag_ref=np.linspace(0.01, 0.0, 5), lag_gap=0.0015, goal=np.eye(4), settle_from=3, pos_tol=5e-5,
                ang_tol=8.7e-4, record=True)
EXAMPLES = {
    "ArmState": STATE,
    "Loaded": P.Loaded(name="vision-only", uses_truth=False),
    "EpisodeStart": P.EpisodeStart(
        episode=3, socket="hdmi", connector=spec_data(get_spec("hdmi")),
        cell=dict(panel_xyz=[0.55, 0.0, 0.08], panel_pos_range=0.03, n_ports=5, approach_cameras=True),
        X_panel_s_cad=[np.eye(4), np.eye(4) * 2], port_types=["hdmi", "rj45"], calibration=CALIBRATION, force_limit=40.0,
        dt=0.02, state=STATE, oracle_X_Ws=np.arange(16.0).reshape(4, 4) / 7),
    "Stepped": P.Stepped(ft=RNG.normal(size=(10, 6)), state=STATE),
    "CameraFrame": FRAME,
    "Observation": Observation(t=1.0 / 3, q=np.zeros(9), dq=np.ones(9), ft=RNG.normal(size=6),
                               cameras={"wrist": FRAME, "mono1": CameraFrame(image=np.zeros((4, 5), np.uint8), K=np.eye(3))}),
    "Ack": P.Ack(),
    "Load": P.Load(policy="my_pkg.mod:MyPolicy", path=["/opt/policies", ""]),
    "Step": P.Step(X_WD=RNG.normal(size=(4, 4)), gripper=0.004),
    "Steps": P.Steps(X_WDs=RNG.normal(size=(3, 4, 4)), gripper=None),
    "SteppedMany": P.SteppedMany(ft=[RNG.normal(size=(10, 6)), RNG.normal(size=(1, 6))], state=STATE),
    "SetStiffness": P.SetStiffness(K=np.array([400.0, 400, 800, 40, 40, 40]), R_Wk=RNG.normal(size=(3, 3))),
    "Observe": P.Observe(cameras=["wrist", "mono2"]),
    "Guard": GUARD,
    "Guarded": P.Guarded(X_WDs=RNG.normal(size=(3, 4, 4)), guard=GUARD),
    "GuardRun": P.GuardRun(ft=[RNG.normal(size=(10, 6))], stop="lag", X_WTs=RNG.normal(size=(1, 4, 4)),
                           R_WFs=np.eye(3)[None]),
    "GuardStopped": P.GuardStopped(run=P.GuardRun(ft=[], stop=None), state=STATE),
    "Done": P.Done(X_Ws_est=None, t_detect_s=0.1, t_insert_s=5.5, attempts=2, peak_force_n=3.25, failure="not_seated",
                   extra=dict(force_steps=[dict(offset=[0.1, -0.2, 1e-300], seated=False, X_WT=np.eye(4).tolist())],
                              nan=float("nan"), nested={"a": [1, "b", None, True]})),
    "Failed": P.Failed(error="Traceback ...\nValueError: boom"),
    "CellCalibration": CALIBRATION,
    "WristCamera": WRIST,
    "StereoCameras": STEREO,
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
    with pytest.raises(ProtocolError, match="Observe answered by Ack, expected Observation"):
        link_a.ask(P.Observe(cameras=[]), Observation)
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
    (_frame({"version": 99, "message": {"__message__": "Ack"}}), f"version 99; this side speaks version {P.VERSION}"),
    (_frame({"version": P.VERSION, "message": {"__message__": "Pickle"}}), "unknown message type 'Pickle'"),
    (_frame({"version": P.VERSION, "message": {"__message__": "Load"}}),
     r"Load: fields \[\], expected \['options', 'path', 'policy'\]"),
    (_frame({"version": P.VERSION, "message": {"__message__": "Load", "policy": "x", "env": 1}}), "expected"),
    (_frame({"version": P.VERSION, "message": {"policy": "x"}}), "holds no message"),
    (_frame({"version": P.VERSION, "message": {"__message__": "Ack"}}, b"\0"), "1 bytes beyond its arrays"),
    (_frame({"version": P.VERSION, "message": {"__message__": "Step", "X_WD": {"__array__": [0, "|O", [1]]}}}), "dtype object"),
    (b"\x05\0\0\0{nope", "not a cell-protocol message"),
])
def test_a_frame_of_another_protocol_is_refused(data, match):
    with pytest.raises(ProtocolError, match=match):
        decode(data)


class StubArm:
    """The cell side without a simulator: records every command it carries out."""

    dt = 0.02

    def __init__(self):
        self.t, self.log = 0.0, []

    def step(self, X_WD, gripper=None):
        self.log.append(("step", X_WD.copy(), gripper))
        self.t += self.dt
        return np.full((10, 6), 0.5)

    def tool_pose(self):
        return np.eye(4) * (1.0 + self.t)

    def tool_R_WF(self):
        return np.eye(3)

    def joint_positions(self):
        return np.arange(9.0)

    def set_stiffness(self, K, R_Wk=None):
        self.log.append(("stiffness", np.asarray(K), R_Wk))

    def observe(self, cameras=()):
        from vfi.observation import CameraFrame, Observation

        self.log.append(("observe", tuple(cameras)))
        return Observation(t=self.t, q=np.zeros(9), dq=np.zeros(9), ft=np.zeros(6),
                           cameras={c: CameraFrame(np.zeros((6, 8, 3), np.uint8), np.eye(3)) for c in cameras})


def _start(arm):
    from vfi.eval.cell import arm_state

    return lambda truth: P.EpisodeStart(
        episode=0, socket="hdmi", connector=spec_data(get_spec("hdmi")),
        cell=dict(panel_xyz=[0.55, 0.0, 0.08], panel_pos_range=0.03, panel_z_range=0.005,
                  panel_rot_range_deg=10.0, n_ports=5, approach_cameras=True),
        X_panel_s_cad=[np.eye(4)], port_types=["hdmi"], calibration=CALIBRATION, force_limit=40.0, dt=arm.dt,
        state=arm_state(arm), oracle_X_Ws=np.eye(4) if truth else None)


def test_the_policy_host_carries_every_command_and_makes_a_fresh_policy_per_episode():
    """A real host process (policies by import path), a stub cell."""
    from vfi.eval.cell import policy_host

    host = policy_host()
    for _ in range(2):
        arm = StubArm()
        done, uses_truth = host.run("policy_spy:EchoPolicy", {}, arm, _start(arm))
        assert done.attempts == 1 and uses_truth is False  # a fresh object each episode
        (kind, X, gripper), (_, X1, g1), (_, X2, _), stiff, obs = arm.log
        assert kind == "step" and X[0, 3] == 0.001 and gripper == 0.003
        assert np.array_equal(X1, X) and np.array_equal(X2, 2 * X) and g1 is None and done.extra["many"] == [10, 10]
        assert stiff[0] == "stiffness" and list(stiff[1]) == [1, 2, 3, 4, 5, 6] and obs == ("observe", ("wrist",))
        e = done.extra
        assert e["ft"] == np.full((10, 6), 0.5).tolist() and e["t"] == 0.06 and e["q"] == list(range(9))
        assert e["image"] == [6, 8, 3] and e["cell_x"] == 0.55 and e["spec"] == "hdmi" and e["oracle"]
        # The calibration the runner read reaches the policy as data, bit for bit.
        assert e["calib_files"] == CALIBRATION.files and e["stereo_zero"] == STEREO.zeros["hdmi"]["offset_px"].tolist()
        assert np.allclose(done.X_Ws_est, np.eye(4) * 1.06, rtol=0, atol=1e-15)


def test_a_policy_that_raises_ends_the_run_with_its_traceback_and_the_host_goes_on():
    from vfi.eval.cell import PolicyError, policy_host

    arm = StubArm()
    with pytest.raises(PolicyError, match=r"(?s)policy_spy:RaisingPolicy raised in its process.*ValueError: boom"):
        policy_host().run("policy_spy:RaisingPolicy", {}, arm, _start(arm))
    arm = StubArm()
    assert policy_host().run("policy_spy:EchoPolicy", {}, arm, _start(arm))[0].attempts == 1


def test_a_host_that_dies_is_a_clear_error_and_the_next_episode_gets_a_new_one():
    from vfi.eval.cell import policy_host

    host = policy_host()
    host.proc.kill()
    host.proc.wait()
    arm = StubArm()
    with pytest.raises(RuntimeError, match=f"the policy process {host.proc.pid} ended"):
        host.run("policy_spy:EchoPolicy", {}, arm, _start(arm))
    assert policy_host() is not host and policy_host().run("policy_spy:EchoPolicy", {}, arm, _start(arm))[0].attempts == 1


def test_a_guarded_insertion_through_the_host_is_the_same_motion_in_few_round_trips():
    """insert_compliant's stall and re-seat, run by a policy in its own
    process against a cell that checks the guards, step for step the run of
    the same primitive on the arm in place; one round trip per press and
    per lift instead of one per period."""
    from test_motion_fake import FakeArm

    from vfi.control.motion import ForceWatch, insert_compliant
    from vfi.eval.cell import policy_host

    class CellFake(FakeArm):
        def __init__(self):
            super().__init__(ghost_z=-0.0003)
            self.targets = []

        def step(self, X_WD, gripper=None):
            self.targets.append(X_WD.copy())
            return super().step(X_WD)

        def joint_positions(self):
            return np.zeros(9)

    here = CellFake()
    watch = ForceWatch(np.zeros(6), 40.0)
    r = insert_compliant(here, np.eye(4), 0.01, 0.009, 0.01, watch, max_repress=2)
    assert r.attempts == 2  # the ghost stalled the first press

    host = policy_host()
    cell = CellFake()
    asked = []
    recv = host._recv
    host._recv = lambda: asked.append(m := recv()) or m
    try:
        done, _ = host.run("policy_spy:InsertPolicy", {}, cell, _start(cell))
    finally:
        del host._recv
    assert (done.attempts, done.peak_force_n, done.extra["t"], done.failure) == (r.attempts, watch.peak, r.t, None)
    assert len(cell.targets) == len(here.targets) and all(np.array_equal(a, b) for a, b in zip(cell.targets, here.targets))
    kinds = [type(m).__name__ for m in asked]
    assert kinds == ["Loaded", "SetStiffness", "Guarded", "Steps", "Guarded", "Done"], kinds
