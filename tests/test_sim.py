"""Simulation tests: the physics and sensors of the cell (slower)."""

import numpy as np
import pytest

import tasks  # noqa: F401
from tasks import make_env
from tasks.interface import CellArm
from tasks.scripted import measure_press, scripted_insert
from vfi.config import CellConfig
from vfi.connectors import CONNECTORS
from vfi.control.motion import move_linear, pre_insertion_pose
from vfi.geometry import inv, project, sapien_cam_to_cv
from vfi.hardware import mono_K

pytestmark = pytest.mark.sim


def make(socket="hdmi", **cell):
    return make_env(socket, CellConfig(**cell))


@pytest.fixture(scope="module")
def hdmi_env():
    env = make("hdmi")
    yield env
    env.close()


def test_physx_settings_took_effect(hdmi_env):
    import sapien.physx as physx

    env = hdmi_env
    env.reset(seed=0)
    u = env.unwrapped
    shape = u.panel._objs[0].find_component_by_type(physx.PhysxRigidBaseComponent).collision_shapes[0]
    assert shape.contact_offset == pytest.approx(1e-4)
    assert shape.rest_offset == 0.0
    body = u.plug._objs[0].find_component_by_type(physx.PhysxRigidDynamicComponent)
    assert body.max_linear_velocity == pytest.approx(10.0)


def test_same_seed_same_episode():
    a, b = make("rj45"), make("rj45")
    out = []
    for env in (a, b):
        env.reset(seed=123)
        u = env.unwrapped
        frames = u.render_cameras(("wrist",))
        out.append((u.layout.types, u.target_socket_pose, u.grasp_error, frames["wrist"].depth, u.read_ft()))
    assert out[0][0] == out[1][0]
    assert np.array_equal(out[0][1], out[1][1])
    assert out[0][2] == out[1][2]
    assert np.array_equal(out[0][3], out[1][3])
    assert np.array_equal(out[0][4], out[1][4])
    a.reset(seed=124)
    assert not np.array_equal(a.unwrapped.target_socket_pose, out[0][1])


def test_bad_input_is_a_clear_error(hdmi_env):
    with pytest.raises(ValueError, match="unknown socket type"):
        make("vga")
    with pytest.raises(ValueError, match="panel_pos_range"):
        make("hdmi", panel_pos_range=0.5)
    with pytest.raises(ValueError, match="panel_pose"):
        hdmi_env.reset(seed=0, options=dict(panel_pose=dict(abg_deg=(0, 0, 45))))
    with pytest.raises(ValueError, match="panel_pose"):
        hdmi_env.reset(seed=0, options=dict(panel_pose=dict(tilt=3)))
    with pytest.raises(ValueError, match="grasp_error"):
        hdmi_env.reset(seed=0, options=dict(grasp_error=dict(dxy=(0.01, 0))))


def test_reset_option_sets_panel_pose_exactly(hdmi_env):
    hdmi_env.reset(seed=5, options=dict(panel_pose=dict(dxyz=(0.01, -0.02, 0.0), abg_deg=(5, -10, 0))))
    u = hdmi_env.unwrapped
    assert u.panel_offset["abg_deg"] == [5.0, -10.0, 0.0]
    from vfi.geometry import R_to_euler_xyz

    R = u._X_W_panel[:3, :3] @ u.cell.X_W_panel_nominal()[:3, :3].T
    assert np.allclose(np.degrees(R_to_euler_xyz(R)), [5, -10, 0], atol=1e-6)


def test_wrist_pixels_reproject_with_K_and_extrinsics(hdmi_env):
    """Frame conventions, tested once: a rendered 3-D point (from SAPIEN's own
    camera model matrix) projects with K and the OpenCV extrinsics onto its
    pixel."""
    env = hdmi_env
    env.reset(seed=2)
    u = env.unwrapped
    arm = CellArm(u)
    move_linear(arm, pre_insertion_pose(u.target_socket_pose, 0.2))
    u.render_cameras(("wrist",))
    cam = u.scene.sensors["wrist"].camera._render_cameras[0]
    pos = cam.get_picture("Position")
    model = cam.get_model_matrix()
    vs, us = np.mgrid[40:440:80, 60:600:90]
    p_gl = pos[vs, us, :3].reshape(-1, 3)
    p_W = p_gl @ model[:3, :3].T + model[:3, 3]
    X_WC = sapien_cam_to_cv(np.asarray(cam.get_global_pose().to_transformation_matrix()))
    uv = project(u.true_intrinsics("wrist"), inv(X_WC), p_W)
    assert np.allclose(uv, np.column_stack([us.ravel(), vs.ravel()]) + 0.5, atol=0.05)
    assert np.allclose(X_WC, u.true_camera_pose("wrist"), atol=1e-6)


def test_a_fixed_camera_reads_out_the_window_around_the_tool(hdmi_env):
    """`mono1` is the region-of-interest readout: the window around the
    tool, its top-left pixel on the sensor as the frame's origin, which is
    where the whole-sensor readout `mono1_full` (binned where the sensor is
    large) shows the same scene; the rest of the sensor is rendered there."""
    import cv2

    u = hdmi_env.unwrapped
    hdmi_env.reset(seed=2)
    fr = u.render_cameras(("mono1", "mono1_full"))
    roi, full = fr["mono1"].image.astype(np.float32), fr["mono1_full"].image.astype(np.float32)
    c = u.cameras.cameras[0]
    assert roi.shape == (c.window_px, c.window_px) and tuple(fr["mono1"].origin) == u._readout_window(0)
    b = c.width_px // full.shape[1]
    assert full.shape == (c.height_px // b, c.width_px // b) and fr["mono1_full"].origin == (0, 0)
    (u0, v0), w = fr["mono1"].origin, c.window_px // b
    seen = full[v0 // b:v0 // b + w, u0 // b:u0 // b + w]
    roi_b = cv2.resize(roi, (w, w), interpolation=cv2.INTER_AREA)
    assert np.abs(roi_b - seen)[3:-3, 3:-3].mean() < 4.0 and seen.mean() > 20.0  # two draws of noise: ~2.4
    rest = np.ones(full.shape, bool)
    rest[v0 // b:v0 // b + w, u0 // b:u0 // b + w] = False
    assert full[rest].mean() > 20.0


def test_mono_pixels_reproject_with_the_nominal_K_convention(hdmi_env):
    """The mono cameras' nominal K (what perception draws with) is in the
    image's own pixel convention: a rendered point projects with the true K
    in OpenCV's convention onto its pixel centre, and that K's principal point
    is the nominal one (a half-pixel slip here shifts every drawn outline)."""
    u = hdmi_env.unwrapped
    hdmi_env.reset(seed=2)
    fr = u.render_cameras(("mono2_full",))["mono2_full"]
    cam = u.scene.sensors["mono2"].camera._render_cameras[0]
    pos, model = cam.get_picture("Position"), cam.get_model_matrix()
    h, w = fr.image.shape
    vs, us = np.mgrid[h // 2 - 40:h // 2 + 40:20, w // 2 - 80:w // 2 + 80:40]
    p_W = pos[vs, us, :3].reshape(-1, 3) @ model[:3, :3].T + model[:3, 3]
    K = u.true_intrinsics_opencv("mono2")
    # The whole-sensor readout's pixels are binned: its frame's K says so.
    uv = project(K, inv(u.true_camera_pose("mono2")), p_W)
    b = u.cameras.cameras[1].width_px // w
    assert np.allclose((uv + 0.5) / b - 0.5, np.column_stack([us.ravel(), vs.ravel()]), atol=0.05)
    assert np.allclose(K[:2, 2], mono_K(1)[:2, 2])
    # The frame's K is the nominal one binned the same way.
    R = np.array([[0, 0, 0.5], [0, 0, 0.5], [0, 0, 0]])
    assert np.allclose(fr.K, np.diag([1 / b, 1 / b, 1.0]) @ (mono_K(1) + R) - R)


@pytest.mark.parametrize("name", list(CONNECTORS))
def test_aligned_plug_seats_and_offset_plug_never_does(name):
    env = make(name)
    spec = CONNECTORS[name]
    for seed in range(3):
        env.reset(seed=seed)
        r = scripted_insert(env.unwrapped)
        assert r.success, (name, seed, r)
        assert r.seat_depth == pytest.approx(spec.insertion_depth, abs=spec.seat_tolerance)
    cx, cy = spec.capture_range
    for seed, off in ((10, (cx + 1e-3, 0.0)), (11, (0.0, -cy - 1e-3))):
        env.reset(seed=seed)
        r = scripted_insert(env.unwrapped, off)
        assert not r.success and r.seat_depth < 0.5e-3, (name, off, r)
    env.close()


@pytest.mark.parametrize("name,seats", [("usb-c", True), ("displayport", False), ("usb-a", False)])
def test_a_half_turned_plug_seats_only_in_a_symmetric_opening(name, seats):
    """USB-C's opening and plug are both symmetric under a half turn, so a plug
    held the other way up seats; DisplayPort's bevel (the key) and USB-A's
    tongue stop it at the face or at the tongue."""
    env = make(name)
    env.reset(seed=0, options=dict(plug_turned=True))
    r = scripted_insert(env.unwrapped)
    env.close()
    if seats:
        assert r.success, r
    else:
        assert not r.success and r.seat_depth <= (CONNECTORS[name].inner_stop or 0.0) + 1e-4, r


def test_ft_press_reads_commanded_force_and_friction(hdmi_env):
    env = hdmi_env
    env.reset(seed=3, options=dict(panel_pose=dict(dxyz=(0, 0, 0), abg_deg=(0, 0, 0))))
    r = measure_press(env.unwrapped)
    assert r["commanded_n"] == pytest.approx(10.0, abs=0.05)
    assert r["read_normal_n"] == pytest.approx(r["commanded_n"], abs=0.3)
    # Sliding while pressing: friction shows up tangentially, opposing motion,
    # at the cell's dynamic friction coefficient.
    assert r["slide_tangential_n"] < -0.5
    assert abs(r["slide_tangential_n"]) / r["slide_normal_n"] == pytest.approx(0.15, abs=0.06)


def test_the_control_period_is_env_step_without_its_return(hdmi_env):
    """CellArm's control period (the controllers, the substeps; the fingers'
    target only when their command changes) moves the arm exactly as
    ManiSkill's env.step with the same actions, a change of the fingers'
    command included, and counts the same time."""
    from tasks.controller import CartesianImpedanceController
    from tasks.interface import GRIPPER_CMD

    env = hdmi_env

    def run(period):
        env.reset(seed=5)
        X = CellArm(env).tool_pose()
        out = []
        for k in range(12):
            X_k = X.copy()
            X_k[2, 3] -= 2e-4 * k
            a = np.r_[CartesianImpedanceController.action_from_pose(X_k), GRIPPER_CMD if k < 6 else 0.006]
            period(a)
            out.append(np.r_[env.agent.robot.get_qpos().numpy()[0], env._sim_time()])
        return np.array(out)

    stepped, periods = run(env.step), run(env.control_period)
    assert np.array_equal(stepped, periods)
    assert not np.allclose(periods[6, 7:9], periods[11, 7:9])  # the fingers did open
