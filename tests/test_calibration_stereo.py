"""The two-camera paper vision calibration: the linear fit, its file, bad files."""

import json

import numpy as np
import pytest

from calibration.stereo import StereoCalibration, calibration_displacements, fit_stereo, taught_zero
from vfi.calib_io import CalibrationError
from vfi.perception.approach_measure import TaughtZero


def synthetic(noise_px=0.02, seed=0):
    rng = np.random.default_rng(seed)
    G = np.array([[3200.0, -30.0], [-55.0, 3180.0]])
    d = calibration_displacements(0.002, 5)
    dx = d @ G.T + np.array([0.4, -0.2]) + rng.normal(0, noise_px, d.shape)
    return G, d, dx


def test_fit_recovers_factor_direction_and_offset():
    G, d, dx = synthetic()
    ang = np.array([0.3, -2.9]) + np.random.default_rng(1).normal(0, 0.1, dx.shape)
    cal = fit_stereo(d, dx, "rj45", ang)
    assert cal.G == pytest.approx(G, abs=10.0)  # 0.3 % of the diagonal
    assert cal.factor_m_per_px == pytest.approx(1 / np.linalg.norm(G, axis=1), rel=3e-3)
    assert cal.zero("rj45").offset_px == pytest.approx(np.array([[0.4, 0.4], [-0.2, -0.2]]), abs=0.02)  # both rims
    assert cal.zero("rj45").angle_deg == pytest.approx([0.3, -2.9], abs=0.06)
    assert np.all(cal.residual_px < 0.1) and np.all(cal.rms_px < 0.04)
    assert cal.axis_deg[1] == pytest.approx(np.degrees(np.arctan2(3180, -55)), abs=0.1)


def test_fit_refuses_degenerate_displacements():
    with pytest.raises(ValueError, match="both horizontal axes"):
        fit_stereo(np.column_stack([np.linspace(-1e-3, 1e-3, 9), np.zeros(9)]), np.zeros((9, 2)), "rj45")
    with pytest.raises(ValueError, match=r"\(N, 2\)"):
        fit_stereo(np.zeros((5, 3)), np.zeros((5, 2)), "rj45")
    G, d, dx = synthetic()
    with pytest.raises(ValueError, match="angles"):
        fit_stereo(d, dx, "rj45", np.zeros((len(d), 3)))


def test_file_round_trip_and_bad_files(tmp_path):
    G, d, dx = synthetic()
    cal = fit_stereo(d, dx, "hdmi", np.full(dx.shape, 1.5))
    path = cal.save(str(tmp_path / "stereo.json"))
    back = StereoCalibration.load(path)
    assert np.array_equal(back.G, cal.G) and np.array_equal(back.zero("hdmi").offset_px, cal.zero("hdmi").offset_px)
    assert np.array_equal(back.zero("hdmi").angle_deg, [1.5, 1.5])
    assert back.socket_type == "hdmi"
    # The yaw slopes round-trip; a file taught before them has none (zero).
    z = cal.zero("hdmi")
    cal.zeros["hdmi"] = TaughtZero(z.offset_px + [[0.0, 1.2], [-0.3, 0.0]], np.array([[0.01, 0.02], [0.07, 0.05]]),
                                   z.angle_deg)
    back = StereoCalibration.load(cal.save(str(tmp_path / "sloped.json")))
    assert back.zero("hdmi").offset_at([10.0, -10.0]) == pytest.approx(
        z.offset_px + np.array([[0.1, 1.4], [-1.0, -0.5]]))
    assert back.zero("usb-a") is None
    data = json.loads(open(path).read())
    assert "offset_slopes_px_per_deg" in data
    del data["offset_slopes_px_per_deg"]
    (tmp_path / "unsloped.json").write_text(json.dumps(data))
    assert np.array_equal(StereoCalibration.load(str(tmp_path / "unsloped.json")).zero("hdmi").slope_px_per_deg,
                          np.zeros((2, 2)))
    data["offset_slopes_px_per_deg"] = {"hdmi": [0.1]}
    (tmp_path / "badslope.json").write_text(json.dumps(data))
    with pytest.raises(CalibrationError, match="offset_slopes_px_per_deg"):
        StereoCalibration.load(str(tmp_path / "badslope.json"))
    with pytest.raises(CalibrationError, match="does not exist"):
        StereoCalibration.load(str(tmp_path / "missing.json"))
    (tmp_path / "torn.json").write_text(open(path).read()[:50])
    with pytest.raises(CalibrationError, match="corrupt"):
        StereoCalibration.load(str(tmp_path / "torn.json"))
    data = json.loads(open(path).read())
    data["G"] = [1.0, 2.0, 2.0, 4.0]
    (tmp_path / "singular.json").write_text(json.dumps(data))
    with pytest.raises(CalibrationError, match="singular"):
        StereoCalibration.load(str(tmp_path / "singular.json"))
    data["G"] = [1.0, 2.0, "x", 4.0]
    (tmp_path / "bad.json").write_text(json.dumps(data))
    with pytest.raises(CalibrationError, match="'G'"):
        StereoCalibration.load(str(tmp_path / "bad.json"))
    data = json.loads(open(path).read())
    data["offsets_px"] = {"hdmi": [0.1, float("nan")]}
    (tmp_path / "nan.json").write_text(json.dumps(data).replace("NaN", "null"))
    with pytest.raises(CalibrationError, match="offsets_px"):
        StereoCalibration.load(str(tmp_path / "nan.json"))
    data["offsets_px"] = {"hdmi": [[0.1, 0.2, 0.3], [0.1, 0.2, 0.3]]}
    (tmp_path / "threerims.json").write_text(json.dumps(data))
    with pytest.raises(CalibrationError, match="offsets_px"):
        StereoCalibration.load(str(tmp_path / "threerims.json"))
    # A file taught before the rims had their own zeros: one per camera, for both rims.
    data["offsets_px"] = {"hdmi": [0.1, -0.3]}
    (tmp_path / "percamera.json").write_text(json.dumps(data))
    assert StereoCalibration.load(str(tmp_path / "percamera.json")).zero("hdmi").offset_px == pytest.approx(
        np.array([[0.1, 0.1], [-0.3, -0.3]]))
    data = json.loads(open(path).read())
    del data["angle_offsets_deg"]
    (tmp_path / "old.json").write_text(json.dumps(data))
    with pytest.raises(CalibrationError, match="angle_offsets_deg"):
        StereoCalibration.load(str(tmp_path / "old.json"))


def test_the_image_shift_round_trips_moves_the_cameras_and_bad_values_are_refused(tmp_path):
    import dataclasses

    from vfi.perception.approach_model import nominal_mono_cameras


    G, d, dx = synthetic()
    cal = dataclasses.replace(fit_stereo(d, dx, "hdmi", np.full(dx.shape, 1.5)),
                              image_shift_px=np.array([[12.5, -3.0], [-40.0, 7.25]]))
    path = cal.save(str(tmp_path / "stereo.json"))
    back = StereoCalibration.load(path)
    assert np.array_equal(back.image_shift_px, cal.image_shift_px)
    cams = nominal_mono_cameras((0.55, 0.0, 0.08))
    p = np.array([[0.55, 0.01, 0.1]])
    for c0, c1, s in zip(cams, back.cameras(cams), cal.image_shift_px):
        assert c1.project(p)[0] - c0.project(p)[0] == pytest.approx(s)
    data = json.loads(open(path).read())
    del data["image_shift_px"]  # a file taught before the shift was: no shift
    (tmp_path / "old.json").write_text(json.dumps(data))
    assert np.array_equal(StereoCalibration.load(str(tmp_path / "old.json")).image_shift_px, np.zeros((2, 2)))
    for bad, msg in (([[1.0, 2.0]], "2 x 2"), ([[1.0, 2.0], [3.0, 500.0]], "not within"), ([[1.0, "x"], [3.0, 4.0]], "2 x 2")):
        data["image_shift_px"] = bad
        (tmp_path / "bad.json").write_text(json.dumps(data))
        with pytest.raises(CalibrationError, match=msg):
            StereoCalibration.load(str(tmp_path / "bad.json"))


@pytest.mark.sim
def test_a_camera_mounted_off_the_drawing_is_found_where_it_sees_the_taught_hover():
    """2 mm and 0.25 deg off the drawing move the image by 2-6 mm at the
    tool, more than the edge windows' slack; the taught shift is the true one
    (the tool point projected by the true and the drawn camera) within
    0.6 mm, and near zero in the drawing's cell."""
    from calibration.stereo import teach_image_shift
    from vfi.config import parse_perturb
    from vfi.eval.calibrate import _taught_hover
    from vfi.perception.approach_measure import PLUG_VISIBLE_MM
    from vfi.perception.approach_model import MonoCamera, fixed_views, nominal_mono_cameras

    cams = nominal_mono_cameras(parse_perturb([]).panel_xyz)
    px = 1 / cams[0].mm_per_px  # pixels per mm
    for perturb in (("mono_mount_err=0.002", "mono_mount_rot_err_deg=0.25"), ()):
        env, arm, X_Ws, _ = _taught_hover("rj45", 0, perturb=perturb)
        X_WT = arm.tool_pose()
        imgs, cams_w = fixed_views(arm.observe(("mono1", "mono2")).cameras, cams)
        for i, (name, cam) in enumerate(zip(("mono1", "mono2"), cams)):
            true_cam = MonoCamera(env.hw["K_mono"][i], env.true_camera_pose(name))
            truth = true_cam.project(X_WT[:3, 3])[0] - cam.project(X_WT[:3, 3])[0]
            taught = teach_image_shift(imgs[i], cams_w[i], X_WT, X_Ws, env.connector, PLUG_VISIBLE_MM[i])
            assert np.abs(taught - truth).max() < 0.6 * px, (perturb, name, taught, truth)
            assert (np.abs(truth).max() > 1.3 * px) == bool(perturb), truth
        env.close()


def test_taught_zero_follows_the_view_yaw_and_ignores_an_odd_episode():
    """Twenty episodes on panels yawed +-10 deg: camera 2's zero moves 0.07
    px per degree, camera 1's not; one episode's lighting moves an edge by
    2 px. The line is recovered; a mean would keep the yaw in the spread.
    The rims have their own zeros (camera 1's 0.5 px apart), and an episode
    that lost a rim still teaches the other."""
    rng = np.random.default_rng(3)
    yaw = np.repeat(rng.uniform(-10, 10, 20)[:, None], 2, axis=1)
    cam = np.column_stack([0.1 + rng.normal(0, 0.05, 20), -0.3 + 0.07 * yaw[:, 1] + rng.normal(0, 0.05, 20)])
    dx = cam[:, :, None] + np.array([[-0.25, 0.25], [0.0, 0.0]]) + rng.normal(0, 0.02, (20, 2, 2))
    dx[4, 1] += 2.0
    dx[[2, 9], 0, 1] = np.nan
    ang = np.column_stack([np.full(20, 0.4), np.r_[np.full(17, -0.1), np.full(3, 2.5)]])
    z = taught_zero(dx, yaw, ang)
    assert z.offset_px == pytest.approx(np.array([[-0.15, 0.35], [-0.3, -0.3]]), abs=0.05)
    assert z.slope_px_per_deg == pytest.approx(np.array([[0.0, 0.0], [0.07, 0.07]]), abs=0.01)
    assert z.angle_deg == pytest.approx([0.4, -0.1])
    assert z.offset_at([5.0, 5.0]) == pytest.approx(z.offset_px + 5 * z.slope_px_per_deg)
    # Panels held square (one yaw): no slope is fitted, the offset is the median.
    flat = taught_zero(dx, np.zeros_like(yaw), ang)
    assert np.array_equal(flat.slope_px_per_deg, np.zeros((2, 2)))
    assert flat.offset_px == pytest.approx(np.nanmedian(dx, axis=0))
    # A rim no episode found takes its camera's other rim's zero.
    dx[:, 1, 0] = np.nan
    assert taught_zero(dx, yaw, ang).offset_px[1] == pytest.approx([z.offset_px[1, 1]] * 2, abs=0.02)
    dx[:, 1, 1] = np.nan
    with pytest.raises(ValueError, match="camera 2 found neither rim"):
        taught_zero(dx, yaw, ang)
    with pytest.raises(ValueError, match="episodes, 2, 2"):
        taught_zero(dx[:, :, 0], yaw, ang)


def test_calibrate_stereo_needs_an_offset_episode():
    from vfi.eval.calibrate import CalibrateStereo, run_calibrate_stereo

    with pytest.raises(ValueError, match="--offset-episodes 0: must be within"):
        run_calibrate_stereo(CalibrateStereo(offset_episodes=0))


@pytest.mark.sim
def test_an_offset_is_taught_where_the_robot_seated_the_plug_on_a_randomized_panel():
    from tasks.builders import socket_pose_in_panel
    from vfi.eval.calibrate import _taught_hover

    env, arm, X_Ws, X0 = _taught_hover("hdmi", 3, drawing_pose=False)
    u = env
    X_true = u.target_socket_pose
    X_drawing = u.cell.X_W_panel_nominal() @ socket_pose_in_panel(u.layout, u.target_index)
    # The panel is where the episode put it, not at its drawing pose...
    assert np.linalg.norm(X_drawing[:3, 3] - X_true[:3, 3]) > 2e-3
    # ...and the taught socket is the seat's, within the in-hand error (0.15 mm,
    # 0.3 deg over the plug) the robot cannot see.
    assert np.linalg.norm(X_Ws[:3, 3] - X_true[:3, 3]) < 0.4e-3
    assert np.degrees(np.arccos(np.clip(X_Ws[:3, 2] @ X_true[:3, 2], -1, 1))) < 1.0
    # The hover is straight above the seat at the approach height.
    assert np.linalg.norm(arm.tool_pose()[:3, 3] - X0[:3, 3]) < 5e-5
    env.close()


def test_the_shift_search_takes_the_placement_nearest_the_drawing_among_the_nearly_best():
    """A neighbouring port a port away can hold more edge points than the
    taught hover itself: the coarse search prefers the drawing's placement
    when it holds at least SHIFT_NEAR_FRAC of the most."""
    from calibration.stereo import SHIFT_NEAR_FRAC
    from vfi.perception.approach_measure import most_edge_points
    from vfi.perception.edges import EdgeError

    def measure(node):
        if np.allclose(node, (36.0, 0.0)):
            return 50, "neighbour"
        if np.allclose(node, (0.0, 6.0)):
            return 45, "hover"
        raise EdgeError("nothing")

    assert most_edge_points(90.0, 6.0, measure)[1] == "neighbour"
    node, what = most_edge_points(90.0, 6.0, measure, near_frac=SHIFT_NEAR_FRAC)
    assert what == "hover" and np.allclose(node, (0.0, 6.0))
    # Too few points near the drawing: the far placement (a mount that is off) stands.
    assert most_edge_points(90.0, 6.0, lambda n: (30, "hover") if np.allclose(n, (0.0, 6.0)) else measure(n),
                            near_frac=SHIFT_NEAR_FRAC)[1] == "neighbour"


def test_the_zeros_scatter_round_trips_and_gives_its_size_in_the_panel_plane(tmp_path):
    G, d, dx = synthetic()
    cal = fit_stereo(d, dx, "hdmi")
    assert cal.zero("hdmi").scatter_px is None and cal.zero("hdmi").scatter_mm(cal.G) is None
    z = cal.zero("hdmi")
    cal.zeros["hdmi"] = TaughtZero(z.offset_px, z.slope_px_per_deg, z.angle_deg, np.array([[0.5, np.nan], [2.0, 1.0]]))
    path = cal.save(str(tmp_path / "stereo.json"))
    back = StereoCalibration.load(path).zero("hdmi")
    assert np.array_equal(back.scatter_px, [[0.5, np.nan], [2.0, 1.0]], equal_nan=True)
    # The largest rim's scatter through its camera's factor: 2 px at 1 / |G row 2|.
    assert back.scatter_mm(cal.G) == pytest.approx(2.0e3 / np.linalg.norm(cal.G[1]))
    data = json.loads(open(path).read())
    data["offset_scatter_px"] = {"hdmi": [[0.5, -1.0], [2.0, 1.0]]}
    (tmp_path / "negative.json").write_text(json.dumps(data))
    with pytest.raises(CalibrationError, match="offset_scatter_px"):
        StereoCalibration.load(str(tmp_path / "negative.json"))
    del data["offset_scatter_px"]
    (tmp_path / "before.json").write_text(json.dumps(data))
    assert StereoCalibration.load(str(tmp_path / "before.json")).zero("hdmi").scatter_px is None
