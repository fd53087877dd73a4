"""The force stage: dataset files, the network and its checkpoint, the reading
checks, the spiral path; and one press in the cell."""

import json

import numpy as np
import pytest
import torch

from vfi.control.probe import ft_check
from vfi.control.search import spiral_offsets
from vfi.force.dataset import SCHEMA, VERSION, load_force_data, split_by_episode
from vfi.force.network import ForceNetError, fit_baselines, load_force_net, predict, save_force_net, train_force_net
from vfi.results import ResultsError, ResultsWriter
from vfi.sensors import FT_RANGE


def _synthetic(path, n_eps=8, per=40, seed=0, split="train", noise=0.05):
    """Presses whose wrench encodes the offset the way a jam does: the moment
    about the socket axis against yaw, the tilting moments against x, y."""
    rng = np.random.default_rng(seed)
    cfg = dict(schema=SCHEMA, version=VERSION, socket="hdmi", probe="straight",
               seeds=dict(first=0, episodes=n_eps, split=split))
    with ResultsWriter(str(path), cfg, key="key") as w:
        for e in range(n_eps):
            for k in range(per):
                y = rng.uniform([-1.5, -1.5, -2.5], [1.5, 1.5, 2.5])
                f = [0.0, 0.0, 2.3, -0.006 * y[1], 0.008 * y[0], -0.004 * y[2], 0.1 + 0.05 * abs(y[2]), 2.7]
                f = list(np.array(f) + rng.normal(0, noise * 1e-3, 8))
                w.append(dict(key=f"{e}/{k}", episode=e, features=f, seated=False, failure=None,
                              label_vision=list(y + rng.normal(0, 0.03, 3)), label_truth=list(y)))
    return str(path)


def test_dataset_loads_and_refuses_foreign_or_mixed_files(tmp_path):
    p = _synthetic(tmp_path / "a.jsonl")
    d = load_force_data([p])
    assert d.X.shape == (320, 8) and d.Y.shape == (320, 3) and d.labels == "vision"
    assert not np.allclose(d.Y, d.Y_truth) and np.allclose(load_force_data([p], "truth").Y, d.Y_truth)
    tr, va = split_by_episode(d.episode, 0.25, 0)
    assert not set(d.episode[tr]) & set(d.episode[va]) and va.sum() == 80
    with pytest.raises(ValueError, match="--labels 'oracle'"):
        load_force_data([p], "oracle")
    other = tmp_path / "b.jsonl"
    other.write_text(json.dumps(dict(key="0/0", config=dict(schema="vfi.other", version=1))) + "\n")
    with pytest.raises(ResultsError, match="not a vfi.force_dataset v2 file"):
        load_force_data([str(other)])
    bad = tmp_path / "c.jsonl"
    rec = json.loads(open(p).readline())
    rec["features"] = rec["features"][:5]
    bad.write_text(json.dumps(rec) + "\n")
    with pytest.raises(ResultsError, match="features must be 8 finite numbers"):
        load_force_data([str(bad)])


def test_network_learns_the_correction_beats_no_correction_and_round_trips(tmp_path):
    torch.set_num_threads(1)
    d = load_force_data([_synthetic(tmp_path / "a.jsonl")])
    tr, va = split_by_episode(d.episode, 0.25, 0)
    net, log = train_force_net(d.X, d.Y, tr, va, seed=3)
    res = d.Y_truth[va] + predict(net, d.X[va])
    assert np.median(np.abs(res[:, 2])) < 0.3 and np.median(np.hypot(res[:, 0], res[:, 1])) < 0.4, np.median(np.abs(res), 0)
    net2, _ = train_force_net(d.X, d.Y, tr, va, seed=3)
    assert np.array_equal(predict(net, d.X[:5]), predict(net2, d.X[:5]))  # deterministic for a seed
    base = fit_baselines(d.X, d.Y, tr)
    assert np.median(np.abs(d.Y_truth[va] + base["linear"].predict(d.X[va]))) < np.median(np.abs(d.Y_truth[va]))
    ck = save_force_net(net, str(tmp_path / "f.pt"), dict(labels="vision", socket="hdmi"))
    loaded, meta = load_force_net(ck)
    assert meta["socket"] == "hdmi" and np.array_equal(predict(loaded, d.X[:5]), predict(net, d.X[:5]))


def test_bad_checkpoints_are_clear_errors(tmp_path):
    with pytest.raises(ForceNetError, match="does not exist"):
        load_force_net(str(tmp_path / "none.pt"))
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ForceNetError, match="not a readable force-network checkpoint"):
        load_force_net(str(tmp_path / "junk.pt"))
    torch.save(dict(schema="vfi.detector", version=1), tmp_path / "det.pt")
    with pytest.raises(ForceNetError, match="is not a force-network checkpoint"):
        load_force_net(str(tmp_path / "det.pt"))
    torch.save(dict(schema="vfi.force_net", version=1, hidden=8, n_in=5, state_dict={}, meta={}), tmp_path / "n5.pt")
    with pytest.raises(ForceNetError, match="5 inputs"):
        load_force_net(str(tmp_path / "n5.pt"))
    # A straight press's network (8 inputs) labelled as the tilted probe's (36).
    torch.save(dict(schema="vfi.force_net", version=1, hidden=8, n_in=8, state_dict={}, meta=dict(probe="tilted")),
               tmp_path / "t8.pt")
    with pytest.raises(ForceNetError, match="8 inputs, this code's 'tilted' probe has 36"):
        load_force_net(str(tmp_path / "t8.pt"))


def _probe_file(path, probe="all", split="train", n_eps=3, per=4, version=VERSION):
    """A collection of ``probe``'s presses whose features count their columns."""
    from vfi.control.probe import n_features

    cfg = dict(schema=SCHEMA, version=version, socket="hdmi", seeds=dict(first=0, episodes=n_eps, split=split))
    if version > 1:
        cfg["probe"] = probe
    with ResultsWriter(str(path), cfg, key="key") as w:
        for e in range(n_eps):
            for k in range(per):
                w.append(dict(key=f"{e}/{k}", episode=e, features=[float(i) for i in range(n_features(probe))],
                              seated=False, failure=None, label_vision=[0.1, 0.2, 0.3], label_truth=[0.1, 0.2, 0.3]))
    return str(path)


def test_a_probe_design_reads_its_own_presses_from_a_collection_of_all(tmp_path):
    """Each design's features are the straight press's 8 and 7 per tilted
    press, picked from an ``all`` collection by the tilts they name; a design
    a file did not press is a clear error; a v1 file is the straight press."""
    from vfi.control.probe import PROBE_DESIGNS, feature_columns

    p = _probe_file(tmp_path / "all.jsonl")
    for design in ("straight", "tilted", "corner", "all"):
        d = load_force_data([p], probe=design)
        assert d.probe == design and d.X.shape == (12, 8 + 7 * len(PROBE_DESIGNS[design]))
    corner = load_force_data([p], probe="corner").X[0]
    assert list(corner[:8]) == list(range(8)) and list(corner[8:15]) == list(range(8 + 28, 8 + 35))
    assert list(feature_columns("tilted", "tilted")) == list(range(36))
    with pytest.raises(ResultsError, match="probe 'corner' needs presses that probe 'tilted' did not make"):
        load_force_data([_probe_file(tmp_path / "t.jsonl", probe="tilted")], probe="corner")
    with pytest.raises(ValueError, match="--probe 'slanted'"):
        load_force_data([p], probe="slanted")
    assert load_force_data([_probe_file(tmp_path / "v1.jsonl", probe="straight", version=1)]).probe == "straight"


def test_train_and_eval_check_every_files_seeds_and_spare_shipped_checkpoints(tmp_path):
    from vfi.eval.force import EvalForce, TrainForce, run_eval_force, run_train_force
    from vfi.provenance import ROOT

    tr = _synthetic(tmp_path / "train.jsonl")
    dev = _synthetic(tmp_path / "dev.jsonl", split="development")
    with pytest.raises(ValueError, match="dev.jsonl: collected on development seeds; train on training seeds only"):
        run_train_force(TrainForce(data=[tr, dev], out=str(tmp_path / "n.pt")))
    shipped = f"{ROOT}/checkpoints/force_hdmi.pt"
    before = open(shipped, "rb").read()
    with pytest.raises(ValueError, match="a shipped checkpoint; write elsewhere or pass --overwrite"):
        run_train_force(TrainForce(data=[tr], out=shipped))
    assert open(shipped, "rb").read() == before
    ck = str(tmp_path / "n.pt")
    run_train_force(TrainForce(data=[tr], out=ck))
    assert not [f for f in tmp_path.iterdir() if ".tmp" in f.name]  # written atomically, nothing left behind
    with pytest.raises(ValueError, match="train.jsonl: collected on training seeds; evaluate on development or test"):
        run_eval_force(EvalForce(checkpoint=ck, data=[dev, tr], out=str(tmp_path / "ev")))


def test_saturated_or_non_finite_readings_are_refused():
    ok = np.zeros((10, 6))
    assert ft_check(ok) is None
    sat = ok.copy()
    sat[3, 2] = FT_RANGE[2]
    assert ft_check(sat) == "ft_saturated"
    nan = ok.copy()
    nan[0, 4] = np.nan
    assert ft_check(nan) == "ft_implausible"


def test_spiral_covers_the_disc_at_its_pitch():
    p = spiral_offsets(0.5e-3, 2e-3, 0.05e-3)
    r = np.hypot(p[:, 0], p[:, 1])
    assert r.max() <= 2e-3 + 1e-9 and np.all(np.hypot(*np.diff(p, axis=0).T) < 0.06e-3)
    # Every point of the disc lies within half a pitch (+ a step) of the path.
    g = np.stack(np.meshgrid(np.linspace(-1.8e-3, 1.8e-3, 15), np.linspace(-1.8e-3, 1.8e-3, 15)), -1).reshape(-1, 2)
    g = g[np.hypot(*g.T) < 1.8e-3]
    assert np.max(np.min(np.linalg.norm(g[:, None] - p[None], axis=2), axis=1)) < 0.3e-3


def _hdmi_above_its_taught_seat(perturb=()):
    """An HDMI cell (with ``perturb``) whose plug was inserted by the truth,
    the seat taught from there (``X_Ws``), and the plug back 3 mm above it."""
    from tasks import make_env
    from tasks.interface import CellArm
    from tasks.scripted import scripted_insert
    from vfi.config import parse_perturb
    from vfi.control.motion import move_linear
    from vfi.control.probe import probe_pose
    from vfi.geometry import make_pose

    env = make_env("hdmi", parse_perturb(list(perturb)))
    env.reset(seed=1001)
    assert scripted_insert(env).success
    arm = CellArm(env)
    X_Ws = arm.tool_pose() @ make_pose(p=np.array([0.0, 0.0, env.connector.insertion_depth]))
    move_linear(arm, probe_pose(X_Ws, 0, 0, 0, 0.003), speed=0.01)
    return env, arm, X_Ws


@pytest.mark.sim
def test_a_press_seats_an_aligned_plug_and_reads_a_yaw_jam():
    """At the taught seat the press goes in; with 2 degrees of yaw it stalls
    in the chamfer and the moment about the socket axis has the yaw's
    opposite sign (the jam presses two opposite corners)."""
    from vfi.control.probe import press_probe

    env, arm, X_Ws = _hdmi_above_its_taught_seat()
    for yaw in (2.0, -2.0):
        rd = press_probe(arm, X_Ws, 0.0, 0.0, np.radians(yaw), env.connector.insertion_depth, 40.0)
        assert not rd.went_in and rd.failure is None and 0.1e-3 < rd.depth < 0.6e-3, rd
        assert np.sign(rd.wrench_s[5]) == -np.sign(yaw) and abs(rd.wrench_s[5]) > 3e-3, rd.wrench_s
        assert 1.5 < rd.wrench_s[2] < 4.0
    rd = press_probe(arm, X_Ws, 0.0, 0.0, 0.0, env.connector.insertion_depth, 40.0)
    assert rd.went_in and rd.failure is None
    env.close()


def test_a_press_stalled_inside_the_opening_keeps_its_lateral_offset():
    """HDMI past the chamfer: only the yaw is corrected; on the face, or in a
    socket with a recessed feature ahead (USB-A's tongue), the network's
    lateral correction is taken as it is."""
    from policies.force import force_checkpoint, press_correction
    from vfi.connectors import get_spec
    from vfi.control.probe import SET_FORCE_N, ProbeReading

    w = np.array([0.05, -0.1, 2.3, -0.012, 0.015, -0.006])
    for socket, depth_mm, held in (("hdmi", 0.1, False), ("hdmi", 0.45, True), ("hdmi", 1.7, True),
                                   ("usb-a", 0.5, False), ("usb-a", 1.0, False)):
        spec = get_spec(socket)
        net = load_force_net(force_checkpoint(socket))[0]
        rd = ProbeReading(w, depth_mm * 1e-3, False, None, 2.5, 1.0, np.zeros(6))
        raw = predict(net, rd.features(SET_FORCE_N)[None])[0]
        c, was_held = press_correction(net, rd, spec)
        assert was_held == held, (socket, depth_mm)
        assert c[2] == raw[2]
        assert np.array_equal(c[:2], [0.0, 0.0] if held else raw[:2]), (socket, depth_mm, c, raw)
        assert np.hypot(*raw[:2]) > 0.01  # the network did ask for a lateral move


@pytest.mark.sim
def test_the_insertion_turns_a_yawed_plug_into_line_that_the_press_holds():
    """2.5 degrees of yaw: the press (stiff about the socket axis) stalls in
    the chamfer with the yaw it was given; the compliant insertion, soft about
    the axis (``INSERT_YAW_STIFFNESS``), is turned into line by the chamfer
    and seats, and with the press's stiffness it jams as the press did."""
    from vfi.control.motion import INSERT_STIFFNESS, PRESS_STIFFNESS, ForceWatch, insert_compliant, move_linear, tare
    from vfi.control.probe import press_probe, probe_pose
    from vfi.geometry import make_pose, rot_z

    env, arm, X_Ws = _hdmi_above_its_taught_seat()
    yaw = np.radians(2.5)
    rd = press_probe(arm, X_Ws, 0.0, 0.0, yaw, env.connector.insertion_depth, 40.0)
    assert not rd.went_in and rd.failure is None and rd.depth < 0.6e-3, rd
    X_yawed = X_Ws @ make_pose(rot_z(yaw))
    r = insert_compliant(arm, X_yawed, 0.003, env.connector.insertion_depth, 0.01, ForceWatch(rd.tare, 40.0),
                         stiffness=PRESS_STIFFNESS)
    assert r.reason is None and not env.seated()[0], env.seated()
    assert move_linear(arm, probe_pose(X_Ws, 0.0, 0.0, yaw, 0.003), speed=0.01).ok
    r = insert_compliant(arm, X_yawed, 0.003, env.connector.insertion_depth, 0.01, ForceWatch(tare(arm), 40.0),
                         stiffness=INSERT_STIFFNESS)
    assert r.reason is None and env.seated()[0], env.seated()
    env.close()


@pytest.mark.sim
def test_a_second_press_reaches_its_hover_when_the_kinematic_model_is_off():
    """With joint zero offsets the software's model (and its gravity
    compensation) is slightly wrong: after a stalled press the arm, still at
    the soft insertion stiffness, settles near the next hover but not within
    the move's 0.05 mm; the press starts from there instead of failing."""
    from vfi.control.probe import press_probe

    env, arm, X_Ws = _hdmi_above_its_taught_seat(["arm_joint_offset_deg=0.05"])
    for yaw in (2.0, -2.0):
        rd = press_probe(arm, X_Ws, 0.0, 0.0, np.radians(yaw), env.connector.insertion_depth, 40.0)
        assert not rd.went_in and rd.failure is None, rd
    env.close()


@pytest.mark.sim
def test_a_tilted_press_reads_the_size_of_the_offset_where_the_straight_press_reads_none():
    """HDMI 1.0 and 1.5 mm off in -x: the straight press rests flat on the
    face at the same height both times; tilted 5 degrees with its low edge
    over the opening, the plug rests on the far rim, 0.5 mm * tan(5 deg)
    higher at the larger offset; tilted the other way, its low edge is on the
    face, 0.6 mm above it (half HDMI's width times sin 5 deg)."""
    from vfi.control.probe import HOVER_TOL, TILT, TILTED_DEPTH, TILTED_HOVER_DZ, press_probe

    env, arm, X_Ws = _hdmi_above_its_taught_seat()
    z = {}
    for e in (-1.0e-3, -1.5e-3):
        straight = press_probe(arm, X_Ws, e, 0.0, 0.0, env.connector.insertion_depth, 40.0)
        z[e] = [straight.depth]
        for tilt in ((0.0, TILT), (0.0, -TILT)):
            rd = press_probe(arm, X_Ws, e, 0.0, 0.0, TILTED_DEPTH, 40.0, hover_dz=TILTED_HOVER_DZ, tilt=tilt,
                             hover_tol=HOVER_TOL)
            assert not rd.went_in and rd.failure is None, rd
            z[e].append(rd.depth)
    env.close()
    (s1, rim1, face1), (s15, rim15, face15) = (np.array(z[k]) * 1e3 for k in (-1.0e-3, -1.5e-3))
    assert abs(s1 - s15) < 0.01, z
    assert 0.025 < rim1 - rim15 < 0.07 and rim1 > 0.3, z  # depth = minus the height
    assert -0.65 < face1 < -0.45 and abs(face1 - face15) < 0.02, z


def test_a_face_probe_whose_reading_saturates_gives_a_failure_not_a_correction():
    """A straight press that stalls flat on the face is followed by the face
    probe's tilted presses; when one of them reads at the sensor's range the
    stall yields the failure, never a correction (a kinematic fake arm)."""
    from test_motion_fake import FakeArm

    from policies.force import on_face, stall_correction
    from vfi.connectors import get_spec
    from vfi.control.probe import n_features, press_probe
    from vfi.force.network import ForceNet

    class SaturatingWhenTilted(FakeArm):
        def step(self, X_WD):
            r = super().step(X_WD)
            if r[0, 2] > 0 and not np.allclose(X_WD[:3, :3], np.eye(3)):
                r[0, 3] = FT_RANGE[3]  # a moment at its range, the force within the limit
            return r

    spec = get_spec("hdmi")
    arm = SaturatingWhenTilted(floor_z=0.0)
    rd = press_probe(arm, np.eye(4), 0.0, 0.0, 0.0, spec.insertion_depth, 40.0)
    assert not rd.went_in and rd.failure is None and on_face(rd, spec)
    face_net = ForceNet(8, n_features("corner")).eval()
    c, info = stall_correction(arm, np.eye(4), np.zeros(3), rd, spec, 40.0, None, face_net, "corner")
    assert info["failure"] == "ft_saturated" and info["probe"] == "corner" and not np.any(np.isfinite(c))
    assert len(info["tilted_depth_mm"]) == 1  # the probe stopped at the press that saturated


def test_the_demo_strip_marks_each_press_at_its_frame(tmp_path):
    """The filmed strip's captions come from the record: a press that stalled
    (its probe and correction), then one that went in, each at its frame."""
    from vfi.eval.demo import press_marks, write_strip

    rec = dict(force_steps=[
        dict(seated=False, depth_mm=0.05, t_contact_s=0.6, probe="corner", correction=[0.4, -0.8, 1.25]),
        dict(seated=True, depth_mm=8.9, t_contact_s=3.0)])
    marks = press_marks(rec, 0.02)
    assert marks == [(9, "press 1: stall 0.05 mm | corner: +0.40 -0.80 mm +1.25 deg"), (49, "press 2: in")]
    import cv2

    frames = [np.full((40, 60, 3), i, np.uint8) for i in range(60)]
    write_strip(str(tmp_path / "s.png"), frames, marks)
    assert cv2.imread(str(tmp_path / "s.png")).shape == (20, 4 * 30, 3)  # start, two presses, end


def test_slide_designs_count_and_pick_their_columns(tmp_path):
    """A slide's features are ``N_SLIDE`` long; ``slide+`` is read from a
    ``slide`` collection by the slides it names (x+ and y+: the first and
    third of four)."""
    from vfi.control.probe import N_SLIDE, feature_columns, n_features

    assert n_features("slide") == 8 + 4 * N_SLIDE and n_features("slide+") == 8 + 2 * N_SLIDE
    cols = feature_columns("slide", "slide+")
    assert list(cols) == list(range(8 + N_SLIDE)) + list(range(8 + 2 * N_SLIDE, 8 + 3 * N_SLIDE))
    d = load_force_data([_probe_file(tmp_path / "s.jsonl", probe="slide")], probe="slide+")
    assert d.X.shape == (12, 8 + 2 * N_SLIDE) and d.X[0, 8 + N_SLIDE] == 8 + 2 * N_SLIDE
    with pytest.raises(ResultsError, match="probe 'slide' needs presses that probe 'slide\\+' did not make"):
        load_force_data([_probe_file(tmp_path / "p.jsonl", probe="slide+")], probe="slide")


def test_slide_features_resample_the_path_and_locate_the_catch():
    """Along a +x slide from -1.25 mm: the position, height, force and
    moment at the resampling points, held past the stop, and where the
    force against the slide peaked (the catch); a slide whose start press
    entered the chamfer reads its start."""
    from vfi.control.probe import N_SLIDE, SLIDE_SAMPLES, SlideReading, slide_features

    s = np.arange(1, 21) * 0.1e-3  # stopped after 2.0 of the 2.5 mm
    path = np.zeros((20, 10))
    path[:, 0] = s
    path[:, 1] = -1.25e-3 + 0.8 * s  # lagging behind the command
    path[:, 3] = -0.08e-3
    path[:, 4] = -0.2
    path[12, 4] = -0.9  # a catch at the 13th step
    sr = SlideReading(0, 1.0, path, True, None, 3.0, 2.5, 0.07e-3)
    f = slide_features(sr)
    assert f.shape == (N_SLIDE,)
    along = f[:SLIDE_SAMPLES]
    assert along[0] == pytest.approx(-1.25 + 0.08) and along[-1] == pytest.approx(-1.25 + 0.8 * 2.0)  # held
    assert np.allclose(f[SLIDE_SAMPLES:2 * SLIDE_SAMPLES], -0.08)
    assert f[-4] == 1.0 and f[-3] == pytest.approx(-1.25 + 0.8 * 1.3) and f[-2] == pytest.approx(-0.9)
    assert f[-1] == pytest.approx(0.07)
    # The same slide toward -x reads as its mirror: the catch holds it back, negative.
    mirror = path.copy()
    mirror[:, 1] *= -1
    mirror[:, 4] *= -1
    fm = slide_features(SlideReading(0, -1.0, mirror, True, None, 3.0, 2.5, 0.07e-3))
    assert np.allclose(fm, f)
    entered = slide_features(SlideReading(1, 1.0, np.zeros((0, 10)), True, None, 3.0, 1.0, 0.3e-3))
    assert np.allclose(entered[:SLIDE_SAMPLES], -1.25) and entered[-4] == 1.0


def test_a_slide_whose_reading_is_saturated_or_implausible_gives_a_failure_reason():
    """On a kinematic fake arm the slide slides, and a plug caught on a rim
    is a reading; where the moment reads at the sensor's range it fails
    ``ft_saturated``, where the encoders put the tool where no slide could
    take it ``ft_implausible``, never a path to read."""
    from test_motion_fake import FakeArm

    from vfi.control.probe import SLIDE_SWEEP, slide_probe

    sr = slide_probe(FakeArm(floor_z=0.0), np.eye(4), 0.0, 0.0, 0.0, 0, True, 40.0)
    assert sr.failure is None and not sr.dropped and len(sr.path) == 25
    assert sr.path[-1, 1] == pytest.approx(0.5 * SLIDE_SWEEP)

    class Saturating(FakeArm):
        def step(self, X_WD):
            r = super().step(X_WD)
            if X_WD[0, 3] > -1e-3 and r[0, 2] > 0:
                r[0, 4] = FT_RANGE[4]
            return r

    class Wedged(FakeArm):
        """A plug that cannot pass x = -1 mm: caught on a rim, it lags its command."""

        def step(self, X_WD):
            X = X_WD.copy()
            if self.X[2, 3] < 1e-3:
                X[0, 3] = min(X[0, 3], -1.0e-3)
            return super().step(X)

    class Glitching(FakeArm):
        """Encoders that report the tool 3 mm ahead of where any slide could take it."""

        def tool_pose(self):
            X = super().tool_pose()
            if X[0, 3] > -1.0e-3:
                X[0, 3] += 3e-3
            return X

    wedged = slide_probe(Wedged(floor_z=0.0), np.eye(4), 0.0, 0.0, 0.0, 0, True, 40.0)
    assert wedged.failure is None and wedged.path[-1, 1] == pytest.approx(-1.0e-3)  # a reading, not a failure
    assert slide_probe(Saturating(floor_z=0.0), np.eye(4), 0.0, 0.0, 0.0, 0, True, 40.0).failure == "ft_saturated"
    assert slide_probe(Glitching(floor_z=0.0), np.eye(4), 0.0, 0.0, 0.0, 0, True, 40.0).failure == "ft_implausible"



@pytest.mark.sim
def test_a_slide_runs_along_the_face_against_its_friction():
    """HDMI 1 mm off in x, 0.6 or 1.0 mm off in y: the straight presses stall
    flat on the face at the same height; the +y slide from there stays on
    the face (no drop: x is beyond the capture range), moves the plug along
    its command (lagging it under the low lateral stiffness) and reads the
    face's friction against the motion. Where along the path the force
    peaks is not asserted: on the flat face it is the argmin of a friction
    plateau, and a micrometre change of the arm's path moves it by tenths
    of a millimetre (docs/notebook.md)."""
    from vfi.control.probe import SLIDE_SAMPLES, SLIDE_SWEEP, press_probe, slide_features, slide_probe

    env, arm, X_Ws = _hdmi_above_its_taught_seat()
    depth = []
    for dy in (0.6e-3, 1.0e-3):
        rd = press_probe(arm, X_Ws, 1.0e-3, dy, 0.0, env.connector.insertion_depth, 40.0)
        assert not rd.went_in and rd.failure is None
        depth.append(rd.depth)
        sr = slide_probe(arm, X_Ws, 1.0e-3, dy, 0.0, 1, True, 40.0)
        assert sr.failure is None and not sr.dropped, sr
        f = slide_features(sr)
        along = f[:SLIDE_SAMPLES]
        assert along[-1] - along[0] > 0.3 * SLIDE_SWEEP * 1e3, along  # it slid, toward +y
        assert along[-1] < 0.5 * SLIDE_SWEEP * 1e3, along  # behind its command
        assert np.ptp(f[SLIDE_SAMPLES:2 * SLIDE_SAMPLES]) < 0.05  # on the face all along
        assert np.mean(f[2 * SLIDE_SAMPLES:3 * SLIDE_SAMPLES]) < -0.1, f  # friction against the motion
    env.close()
    assert abs(depth[0] - depth[1]) < 0.01e-3, depth
