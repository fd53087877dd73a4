"""Zhang et al.'s socket pose pipeline: stages on synthetic frames with known
truth, the ESPCN checkpoint contract, and one rendered cell frame."""

import cv2
import numpy as np
import pytest
import torch

from tasks import make_env
from vfi.geometry import euler_xyz_to_R, inv, make_pose, pose_error, rot_x, rot_z
from vfi.hardware import WRIST_H, WRIST_K_NOMINAL, WRIST_W
from vfi.perception import socket_pose as sp
from vfi.perception.superres import ESPCN, SuperResError, load_espcn, psnr, save_espcn, upscale

K = WRIST_K_NOMINAL


def plane_depth(X_Cs, K=K, shape=(WRIST_H, WRIST_W)):
    """Depth image of the plane z_s = 0 seen by the camera (ray/plane)."""
    vv, uu = np.mgrid[: shape[0], : shape[1]]
    rays = np.stack([(uu - K[0, 2]) / K[0, 0], (vv - K[1, 2]) / K[1, 1], np.ones(shape)], -1)
    n, p = X_Cs[:3, 2], X_Cs[:3, 3]
    return (n @ p) / (rays @ n)


def project_s(X_Cs, pts_s, K=K):
    p = (X_Cs[:3, :3] @ np.asarray(pts_s, float).T).T + X_Cs[:3, 3]
    uv = p @ K.T
    return uv[:, :2] / uv[:, 2:]


def synthetic_frame(X_Cs, w=0.012, h=0.007, rng=None, noise=True, dark=30):
    """A grey face with a dark w x h opening at the socket origin; depth of
    the face with D435-like noise, 1 mm steps and the opening (plus a rim)
    invalid, as the cell's depth model blanks it."""
    rng = rng or np.random.default_rng(0)
    z = plane_depth(X_Cs)
    rgb = np.full((WRIST_H, WRIST_W, 3), 150, np.uint8)
    corners = [[sx * w / 2, sy * h / 2, 0] for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
    uv = project_s(X_Cs, corners)
    cv2.fillPoly(rgb, [np.round(uv * 16).astype(np.int32)], (dark, dark, dark), lineType=cv2.LINE_AA, shift=4)
    if noise:
        rgb = np.clip(rgb + rng.normal(0, 2, rgb.shape), 0, 255).astype(np.uint8)
        z = np.round((z + rng.normal(0, 4e-4, z.shape)) / 1e-3) * 1e-3
    hole = np.zeros(z.shape, np.uint8)
    cv2.fillPoly(hole, [np.round(uv).astype(np.int32)], 1)
    hole = cv2.dilate(hole, np.ones((11, 11), np.uint8)) > 0
    depth = np.where(hole, 0.0, z).astype(np.float32)
    box = (*uv.min(0), *uv.max(0))
    return rgb, depth, box


def socket_in_camera(abg_deg=(0, 0, 0), p=(0.01, -0.005, 0.3)):
    """X_Cs of a socket facing the camera (z_s towards it), then tilted."""
    return make_pose(rot_x(np.pi) @ euler_xyz_to_R(*np.radians(abg_deg)), np.array(p))


@pytest.mark.parametrize("abg", [(0, 0, 0), (10, -5, 0), (-10, 10, 0)])
def test_plane_fit_recovers_roll_pitch(abg):
    X_Cs = socket_in_camera(abg)
    _, depth, box = synthetic_frame(X_Cs)
    n, n_pts, n_inl = sp.face_normal(depth, K, box, np.random.default_rng(1))
    assert np.degrees(np.arccos(np.clip(n @ X_Cs[:3, 2], -1, 1))) < 0.3
    assert n_inl > 0.9 * n_pts


def test_ransac_rejects_off_plane_points():
    X_Cs = socket_in_camera((5, 5, 0))
    _, depth, box = synthetic_frame(X_Cs)
    u0, v0, u1, v1 = (int(v) for v in box)
    below = depth[v1 + 8:, :]
    below[below > 0] += 0.08  # the table below the panel edge, 8 cm further
    errs = {}
    for ransac in (True, False):
        n, *_ = sp.face_normal(depth, K, box, np.random.default_rng(1), ransac=ransac)
        errs[ransac] = np.degrees(np.arccos(np.clip(n @ X_Cs[:3, 2], -1, 1)))
    assert errs[True] < 0.5 < 3.0 < errs[False]


@pytest.mark.parametrize("angle", [-10.0, 3.0, 37.0, 80.0])
def test_rect_yaw_on_a_drawn_rectangle(angle):
    img = np.full((200, 200), 150, np.uint8)
    pts = cv2.boxPoints(((100, 100), (120, 40), -angle))  # OpenCV: image v down
    cv2.fillPoly(img, [np.round(pts * 16).astype(np.int32)], 30, lineType=cv2.LINE_AA, shift=4)
    gamma, centre, _, _ = sp.rect_yaw(img, 1e-4)
    want = (angle + 90) % 180 - 90
    assert np.degrees(gamma) == pytest.approx(want, abs=0.3)
    assert np.allclose(centre, (100, 100), atol=1.2)
    # The <180 deg prior: a reference near 180 deg picks the other direction.
    assert np.degrees(sp.rect_yaw(img, 1e-4, gamma_ref=np.pi)[0]) == pytest.approx(want + 180, abs=0.3)


def test_yaw_check_flags_a_skewed_outline():
    """The yaw check (issue 24, section 2) on drawn front views: a clean
    rectangle's long sides fit parallel; an outline with one long side turned
    3 deg (a wall seen through the opening bending it) is flagged."""
    opts = sp.PoseOptions()
    for skew in (0.0, 3.0):
        img = np.full((200, 200), 150, np.uint8)
        dy = 60 * np.tan(np.radians(skew))
        quad = np.array([[40, 80], [160, 80], [160, 120 + dy], [40, 120 - dy]], float)
        cv2.fillPoly(img, [np.round(quad * 16).astype(np.int32)], 30, lineType=cv2.LINE_AA, shift=4)
        spread = np.degrees(sp.rect_yaw(img, 1e-4)[3])
        assert spread == pytest.approx(skew, abs=0.3)
        assert (sp.yaw_check(spread, None, opts) > 1.0) == (skew > opts.yaw_max_spread_deg)
    assert sp.yaw_check(0.0, 0.0, opts) == 0.0
    assert sp.yaw_check(0.0, -1.5 * opts.yaw_max_aspect_error, opts) == pytest.approx(1.5)


def test_yaw_check_flags_an_aspect_off_the_drawing():
    """An HDMI-shaped opening measured against its own drawing is reliable
    (its outline grown by about 1 mm on every side: the check takes that
    out), against the USB-A drawing (sides 12.50 x 5.12 vs 14.00 x 4.55 mm)
    it is flagged; without a drawing the aspect is not checked."""
    from vfi.connectors import get_spec

    w, h = get_spec("hdmi").opening_wh
    rgb, depth, box = synthetic_frame(socket_in_camera((5, -5, 0)), w=w, h=h)
    opts = sp.PoseOptions(superres="bicubic")
    own = sp.estimate_socket_pose(rgb, depth, K, box, options=opts, opening_wh=(w, h))
    other = sp.estimate_socket_pose(rgb, depth, K, box, options=opts, opening_wh=get_spec("usb-a").opening_wh)
    none = sp.estimate_socket_pose(rgb, depth, K, box, options=opts)
    assert abs(own.aspect_error) < 0.08 and not own.yaw_unreliable
    assert other.aspect_error > 0.2 and other.yaw_unreliable
    assert none.aspect_error is None and none.yaw_score == own.side_spread_deg / opts.yaw_max_spread_deg


def test_front_warp_maps_face_points_to_their_pixels():
    """Eq. 3-4 round trip: front-view pixel -> face point -> image pixel."""
    X_Cs = socket_in_camera((8, -6, 20))
    R_CF = sp.front_frame(X_Cs[:3, 2])
    res, size = 1e-4, 200
    H = sp.front_warp(K, R_CF, X_Cs[:3, 3], res, size)
    ij = np.array([[0, 0], [199, 0], [57, 133], [100, 180]], float)
    c = (size - 1) / 2
    p_F = np.c_[(ij[:, 0] - c) * res, -(ij[:, 1] - c) * res, np.zeros(4)]
    p_C = p_F @ R_CF.T + X_Cs[:3, 3]
    uv = p_C @ K.T
    uv = uv[:, :2] / uv[:, 2:]
    h = np.c_[ij, np.ones(4)] @ H.T
    assert np.allclose(h[:, :2] / h[:, 2:], uv, atol=1e-6)
    Ku = sp.crop_intrinsics(K, 100, 50, 4)
    assert np.allclose(Ku @ np.r_[(101.0 - K[0, 2]) / K[0, 0], 0, 1], [4 * 1 + 1.5, Ku[1, 2], 1])


@pytest.mark.parametrize("abg", [(0, 0, 0), (10, 5, -10), (-10, -10, 10), (5, -10, 5)])
def test_pipeline_on_a_synthetic_frame(abg):
    X_Cs = socket_in_camera(abg)
    rgb, depth, box = synthetic_frame(X_Cs, rng=np.random.default_rng(abs(hash(abg)) % 1000))
    est = sp.estimate_socket_pose(rgb, depth, K, box, options=sp.PoseOptions(superres="bicubic"))
    assert est.failure is None
    e_pos, e_ori = pose_error(est.X_Cs, X_Cs)
    assert e_pos < 5e-4 and np.degrees(e_ori) < 1.0
    assert set(est.stage_s) == {"position", "plane", "superres", "yaw"}


def test_upscaling_keeps_the_geometry():
    """The x4 upscaler must not move the image: the position from the
    rectified front view (OpenCV pixel centres, ``crop_intrinsics``) is as
    unbiased with the shipped ESPCN as with bicubic (a half-pixel shift of
    the network's training targets once showed as 0.2 mm here)."""
    sr = load_espcn()
    errs = {"bicubic": [], "espcn": []}
    for i in range(4):
        X_Cs = socket_in_camera((0, 0, 0), p=(0.01 + 0.003 * i, -0.005, 0.3))
        rgb, depth, box = synthetic_frame(X_Cs, rng=np.random.default_rng(i), dark=100)
        for mode in errs:
            est = sp.estimate_socket_pose(rgb, depth, K, box, options=sp.PoseOptions(superres=mode), sr_model=sr)
            errs[mode].append((est.X_Cs[:3, 3] - X_Cs[:3, 3])[:2])
    for mode, e in errs.items():
        assert np.all(np.abs(np.mean(e, axis=0)) < 1e-4), (mode, np.mean(e, axis=0))


def test_bad_input_gives_a_failure_reason_not_a_pose():
    X_Cs = socket_in_camera((5, 0, 0))
    rgb, depth, box = synthetic_frame(X_Cs)
    for hf in (True, False):
        est = sp.estimate_socket_pose(rgb, np.zeros_like(depth), K, box, options=sp.PoseOptions(hole_filling=hf))
        assert est.X_Cs is None and est.failure == "position:no_valid_depth"
    est = sp.estimate_socket_pose(rgb, depth, K, (300, 200, 300.5, 260))
    assert est.X_Cs is None and est.failure == "position:empty_box"
    est = sp.estimate_socket_pose(rgb, depth, K, (np.nan, 0, 10, 10))
    assert est.failure == "position:bad_box"
    blank = np.full_like(rgb, 150)
    est = sp.estimate_socket_pose(blank, depth, K, box, options=sp.PoseOptions(superres="none"))
    assert est.X_Cs is None and est.failure == "yaw:no_contour"
    # A few valid pixels by the box: a depth, but too few points for a plane.
    sparse = np.zeros_like(depth)
    sparse[int(box[1]) - 3, int(box[0]):int(box[0]) + 10] = 0.3
    est = sp.estimate_socket_pose(rgb, sparse, K, box, options=sp.PoseOptions(superres="none"))
    assert est.failure == "plane:too_few_depth_points"
    with pytest.raises(sp.PoseEstimationError, match="no_valid_depth"):
        sp.fill_depth_holes(np.zeros((10, 10), np.float32), np.ones((10, 10), bool))


def test_espcn_round_trip_and_checkpoint_errors(tmp_path):
    torch.manual_seed(0)
    m = ESPCN(3)
    img = np.random.default_rng(0).integers(0, 255, (12, 16, 3), dtype=np.uint8)
    path = save_espcn(m, str(tmp_path / "e.pt"), dict(note="test"))
    m2 = load_espcn(path)
    assert np.array_equal(upscale(m, img), upscale(m2, img))
    assert upscale(m2, img).shape == (48, 64, 3)
    assert upscale(None, img, "none") is img
    with pytest.raises(SuperResError, match="does not exist"):
        load_espcn(str(tmp_path / "missing.pt"))
    (tmp_path / "bad.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(SuperResError, match="corrupt"):
        load_espcn(str(tmp_path / "bad.pt"))
    torch.save({"schema": "something-else"}, tmp_path / "other.pt")
    with pytest.raises(SuperResError, match="not an ESPCN"):
        load_espcn(str(tmp_path / "other.pt"))
    sd = {k: v[..., :1] if k.endswith("weight") else v for k, v in m.state_dict().items()}
    torch.save({"schema": "vfi-espcn-v1", "channels": 3, "scale": 4, "state_dict": sd}, tmp_path / "shape.pt")
    with pytest.raises(SuperResError, match="layer shapes"):
        load_espcn(str(tmp_path / "shape.pt"))
    # No model given is the caller's bug, not a bad file: a plain ValueError.
    with pytest.raises(ValueError, match="needs a loaded") as e:
        upscale(None, img, "espcn")
    assert not isinstance(e.value, SuperResError)
    assert psnr(img, img) == float("inf")


@pytest.mark.sim
def test_pose_of_a_rendered_socket_with_a_truth_box():
    """One cell frame at the detection pose, the truth-projected box: the
    estimate (true intrinsics and mount, eq. 5 with forward kinematics)
    against the true socket pose."""

    import tasks  # noqa: F401
    from tasks.interface import CellArm
    from tasks.truth_views import true_socket_boxes
    from vfi.config import CellConfig
    from vfi.control.motion import camera_above_pose, move_linear
    from vfi.control.robot_model import PandaModel
    from vfi.hardware import X_HC_CAD

    env = make_env("hdmi", CellConfig())
    u = env.unwrapped
    env.reset(seed=5, options=dict(panel_pose=dict(dxyz=(0.01, -0.02, 0.0), abg_deg=(5.0, -10.0, 5.0))))
    arm = CellArm(u)
    X_WH = arm.tool_pose() @ inv(arm.X_HT)
    assert move_linear(arm, camera_above_pose(u.cell.panel_xyz, 0.3, X_WH[:3, :3], X_HC_CAD, arm.X_HT)).ok
    obs = arm.observe(("wrist",))
    fr = obs.cameras["wrist"]
    X_WC, K_true = u.true_camera_pose("wrist"), u.true_intrinsics_opencv("wrist")
    X_WH = PandaModel().frame_pose(obs.q, "panda_hand")
    X_HC = inv(X_WH) @ X_WC
    for (t, box), X_Ws in zip(true_socket_boxes(u), u.socket_poses()):
        if t != "hdmi":
            continue
        est = sp.estimate_socket_pose(fr.image, fr.depth, K_true, box, options=sp.PoseOptions(superres="bicubic"))
        assert est.failure is None
        e_pos, e_ori = pose_error(sp.world_pose(X_WH, X_HC, est.X_Cs), X_Ws)
        assert e_pos < 2e-3 and np.degrees(e_ori) < 2.0, (e_pos, np.degrees(e_ori))
    env.close()


def test_yaw_prior_follows_the_reference_direction():
    X_Cs = socket_in_camera((0, 0, 0)) @ make_pose(rot_z(np.pi))
    rgb, depth, box = synthetic_frame(X_Cs)
    opts = sp.PoseOptions(superres="bicubic")
    flipped = sp.estimate_socket_pose(rgb, depth, K, box, options=opts, x_ref_C=np.array([-1.0, 0, 0]))
    plain = sp.estimate_socket_pose(rgb, depth, K, box, options=opts)
    assert np.degrees(pose_error(flipped.X_Cs, X_Cs)[1]) < 1.0
    assert np.degrees(pose_error(plain.X_Cs, X_Cs)[1]) > 179.0


@pytest.mark.sim
def test_vision_only_episode_estimates_and_inserts(tmp_path):
    """One vision-only episode through the runner with the shipped detector,
    ESPCN and calibration: the estimate is within 1 mm / 1 deg of the true
    socket (eq. 8) and the plug lands laterally within the capture range."""
    from vfi.connectors import get_spec
    from vfi.eval.trial import TrialConfig, run_trial
    from vfi.results import read_records

    out = tmp_path / "v.jsonl"
    run_trial(TrialConfig(policy="vision-only", socket="rj45", episodes=1, seed=1003, out=str(out),
                          calib_dir="calibration/data", perturb=["panel_rot_range_deg=0"]), progress=False)
    (rec,) = read_records(str(out))
    assert rec["eps_pos_mm"] is not None and rec["eps_ori_deg"] is not None
    assert rec["eps_pos_mm"] < 1.0 and rec["eps_ori_deg"] < 1.0, rec
    assert np.hypot(*rec["plug_in_target_mm"][:2]) < 1e3 * min(get_spec("rj45").capture_range), rec
    assert rec["t_detect_s"] > 0  # wall-clock: its size is the benchmarks' to report, not a test's


def test_pose_report_tables_and_figures(tmp_path):
    from vfi.eval.pose import write_pose_report

    rng = np.random.default_rng(0)
    recs = []
    for a, b, g in [(a, b, g) for a in (-5.0, 5.0) for b in (-5.0, 5.0) for g in (-5.0, 5.0)]:
        v = dict(espcn=dict(failure=None, t_s=0.05, stage_s={}, eps_pos_mm=0.3, eps_ori_deg=abs(a) / 5 + rng.random()),
                 no_ransac=dict(failure="plane:ransac_no_consensus", t_s=0.01, stage_s={}, eps_pos_mm=None, eps_ori_deg=None))
        recs.append(dict(kind="grid", socket="rj45", abg_deg=[a, b, g], variants=v))
    recs.append(dict(kind="position", socket="rj45", abg_deg=[0.0, 0.0, 0.0], variants=dict(espcn=dict(
        failure=None, t_s=0.05, stage_s={}, eps_pos_mm=0.7, eps_ori_deg=0.2))))
    out = write_pose_report(recs, str(tmp_path), [-5.0, 5.0])
    s = out["summary"]["rj45"]
    assert s["grid_eps_ori_deg"]["n"] == 8 and s["position_eps_pos_mm"]["mean"] == 0.7
    assert out["ablation"]["rj45/no_ransac"]["failures"] == 8
    md = open(out["markdown"]).read()
    assert "| beta \\ alpha, gamma |" in md and md.count("\n| 5 |") + md.count("\n| -5 |") == 2
    for k in ("heatmap", "fig5"):
        assert (tmp_path / out[k].split("/")[-1]).stat().st_size > 5000
    assert "beside Zhang et al." not in md  # not the paper's grid


def test_pose_report_sets_the_paper_table_beside_ours(tmp_path):
    from vfi.eval.pose import write_pose_report

    A = [10.0, 5.0, 0.0, -5.0, -10.0]
    recs = [dict(kind="grid", socket="hdmi", abg_deg=[a, b, g], variants=dict(espcn=dict(
        failure=None, t_s=0.05, stage_s={}, eps_pos_mm=0.3, eps_ori_deg=0.5))) for a in A for b in A for g in A]
    md = open(write_pose_report(recs, str(tmp_path), A)["markdown"]).read()
    # Zhang et al.'s HDMI cell alpha 10, beta 10, gamma 10 is 1.75 deg; its mean 1.60.
    assert "means 0.50 / 1.60" in md and "| 10 | 0.50 / 1.75 |" in md


def test_outline_size_is_read_and_matched_to_the_drawing():
    """The yaw step's rectangle gives the opening's size; the nearest drawing
    re-types a detection (HDMI 14.00 x 4.55, USB-A 12.50 x 5.12 mm)."""
    from vfi.connectors import CONNECTORS, get_spec

    specs = CONNECTORS.values()
    long = {}
    for name in ("hdmi", "usb-a"):
        w, h = get_spec(name).opening_wh
        X_Cs = socket_in_camera((5, -5, 0))
        # A low-contrast opening (35 grey levels, like a lit wall seen
        # through it): the outline then runs close to the edge, as in renders.
        rgb, depth, box = synthetic_frame(X_Cs, w=w, h=h, dark=115)
        est = sp.estimate_socket_pose(rgb, depth, K, box, options=sp.PoseOptions(superres="bicubic"))
        assert est.opening_wh_m == pytest.approx((w, h), abs=1e-3), name
        assert sp.outline_type(est.opening_wh_m, specs) == name
        long[name] = est.opening_wh_m[0]
    assert long["hdmi"] - long["usb-a"] == pytest.approx(1.5e-3, abs=2e-4)
    assert sp.outline_type((0.0137, 0.0044), specs) == "hdmi"
    assert sp.outline_type((0.0130, 0.0049), specs) == "usb-a"


def test_candidates_order_and_the_fixture_check():
    from policies.vision import candidates, off_fixture
    from vfi.config import CellConfig
    from vfi.perception.detector import Detection

    dets = [Detection((300, 0, 330, 10), "hdmi", 0.9), Detection((100, 0, 130, 10), "usb-a", 0.8),
            Detection((200, 0, 230, 10), "hdmi", 0.5), Detection((50, 0, 80, 10), "rj45", 0.4)]
    # The RJ45 is never re-typed by its outline: only the HDMI / USB-A pair.
    assert [d.box[0] for d in candidates(dets, "hdmi")] == [200, 300, 100]
    assert [d.box[0] for d in candidates(dets, "rj45")] == [50]
    cell = CellConfig()
    cad = [make_pose(p=np.array([x, 0.0, 0.0])) for x in (-0.04, 0.0, 0.04)]
    # A port 40 mm out, the panel shifted 20 / 15 / 4 mm and turned 8 deg.
    X = cell.X_W_panel_nominal() @ make_pose(euler_xyz_to_R(*np.radians([8.0, -8.0, 8.0])), np.array([0.02, 0.015, 0.004])) @ cad[2]
    assert off_fixture(X, cell, cad) is None
    assert off_fixture(X @ make_pose(rot_x(np.radians(25.0))), cell, cad) == "off_fixture_tilt"
    assert off_fixture(make_pose(p=np.array([0.0, 0.0, -0.03])) @ X, cell, cad) == "off_fixture_position"
    assert off_fixture(make_pose(p=np.array([0.0, 0.15, 0.0])) @ X, cell, cad) == "off_fixture_position"


@pytest.mark.sim
def test_flagged_yaw_takes_a_second_look():
    """Issue 24, section 2, on a development episode whose first look the
    yaw check flags (USB-A, seed 7007 on the five-type panel, 7008 on the
    three-type one: the long sides' fits over 2 deg apart, the yaw over
    1.5 deg off; how far moves with the arm's path by micrometres): locate looks
    again from above the socket, takes that estimate, which is better, and
    says so in its extra; without the second look the flagged estimate is
    what it returns."""
    from policies.vision import SECOND_LOOK_HEIGHT, VisionOnlyPolicy
    from tasks.interface import CellArm
    from vfi.cell_calibration import CellCalibration
    from vfi.config import CellConfig
    from vfi.eval.trial import episode_context
    from vfi.paths import SHIPPED_CALIBRATION, WRIST_FILE

    cal = CellCalibration.read(SHIPPED_CALIBRATION, (WRIST_FILE,), CellConfig().hardware())
    env = make_env("usb-a", CellConfig())
    yaw_err = {}
    for second in (False, True):
        env.reset(seed=7007)
        arm = CellArm(env)
        X_Ws, _, failure, extra = VisionOnlyPolicy(second_look=second).locate(episode_context(env, arm, None, cal))
        assert failure is None and extra["yaw_flag"] and extra["yaw_spread_deg"] > 2.0
        X_true = min((X for t, X in zip(env.layout.types, env.socket_poses()) if t == "usb-a"),
                     key=lambda X: np.linalg.norm(X[:3, 3] - X_Ws[:3, 3]))
        D = inv(X_true) @ X_Ws
        yaw_err[second] = abs(np.degrees(np.arctan2(D[1, 0], D[0, 0])))
        assert extra["second_look"] == ("taken" if second else None)
    assert extra["yaw_second_deg"] is not None and extra["yaw_score_second"] < 1.0
    X_WC = env.true_camera_pose("wrist")
    assert X_WC[2, 3] - X_true[2, 3] == pytest.approx(SECOND_LOOK_HEIGHT, abs=0.01)
    assert yaw_err[False] > 1.5 and yaw_err[True] < min(1.0, yaw_err[False] / 2), yaw_err
    env.close()
