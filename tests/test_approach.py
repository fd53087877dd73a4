"""The two-camera paper approach-phase measurement (vfi.perception.approach_model, vfi.perception.approach_measure)."""

import numpy as np
import pytest

from tasks import make_env
from vfi.cameras import active_set
from vfi.config import CellConfig
from vfi.connectors import get_spec
from vfi.geometry import make_pose, rot_z
from vfi.perception.approach_measure import (
    approach_estimate,
    check_one_plug,
    edge_slope,
    opening_side_points,
    pair_centres,
    plug_centre_points,
    residual_inliers,
    rim_offset,
)
from vfi.perception.approach_model import Outline, nominal_G, nominal_mono_cameras, tilt_from_angles, view_yaw_deg
from vfi.perception.edges import EdgeError

CAMS = nominal_mono_cameras(CellConfig().panel_xyz)
X_WS = make_pose(rot_z(np.pi / 2), np.array([0.55, 0.0, 0.08]))
X_WT = make_pose(rot_z(np.pi / 2), np.array([0.55, 0.0, 0.09]))


def test_tilt_from_image_angles_round_trip():
    # A plug axis tilted about world x and y, seen by both nominal cameras.
    for tilt in ([np.radians(2.0), 0.0], [0.0, np.radians(-3.0)], [np.radians(1.5), np.radians(2.5)]):
        axis = np.array([np.sin(tilt[1]), -np.sin(tilt[0]), 1.0])
        axis /= np.linalg.norm(axis)
        angles = []
        for cam in CAMS:
            p0 = np.array([0.55, 0.0, 0.09])
            uv = cam.project(np.array([p0, p0 + 0.01 * axis]))
            up = cam.project(np.array([p0, p0 + 0.01 * np.array([0, 0, 1.0])]))
            d, dv = uv[1] - uv[0], up[1] - up[0]
            # Line.angle_deg convention: atan(du/dv), against the vertical's.
            angles.append(np.degrees(np.arctan(d[0] / d[1]) - np.arctan(dv[0] / dv[1])))
        assert tilt_from_angles(np.array(angles), CAMS) == pytest.approx(tilt, abs=np.radians(0.1))


def test_nominal_calibration_is_two_perpendicular_axes():
    G = nominal_G(CAMS, X_WT)
    # The data sheet's pixel at 1 m; each camera sees one world axis (azimuths 90 and 180 deg).
    assert 1 / np.linalg.norm(G[0]) == pytest.approx(active_set().cameras[0].mm_per_px * 1e-3, rel=0.05)
    assert abs(G[0, 1]) < 0.05 * abs(G[0, 0]) and abs(G[1, 0]) < 0.05 * abs(G[1, 1])


SENSOR = (active_set().cameras[0].height_px, active_set().cameras[0].width_px)


@pytest.mark.parametrize("img", [np.full(SENSOR, 128, np.uint8), np.full(SENSOR, 255, np.uint8)])
def test_blank_or_saturated_frames_give_a_reason_and_no_correction(img):
    est = approach_estimate([[img, img]], CAMS, X_WT, X_WS, get_spec("hdmi"))
    assert est.E_W is None and not est.correct and est.confidence == 0.0
    assert est.failure.startswith("no edge: camera 1") and ("blank" in est.failure or "saturated" in est.failure)


@pytest.mark.sim
def test_approach_step_catches_a_grasp_error_the_wrist_cannot_see():

    import tasks  # noqa: F401
    from policies.approach import approach_step, nominal_cameras
    from policies.base import EpisodeContext
    from tasks.interface import CellArm

    cell = CellConfig()
    env = make_env("rj45", cell).unwrapped
    env.reset(seed=3, options=dict(panel_pose=dict(dxyz=(0.01, -0.02, 0), abg_deg=(0, 0, 0)),
                                   grasp_error=dict(dxy=(0.0009, -0.0008), rotvec=(0, 0, 0))))
    arm = CellArm(env)
    ctx = EpisodeContext(arm=arm, spec=env.connector, cell=cell, X_panel_s_cad=[], port_types=[])
    X_Ws = env.target_socket_pose  # the coarse pose stand-in: the plug's 1.2 mm offset is the step's to find
    res = approach_step(ctx, X_Ws, nominal_cameras(ctx), None, acquisitions=1)
    assert res.failure is None and res.estimates[0].correct
    E0 = res.estimates[0].E_W
    first_true = (env.X_HP_nominal[:3, :3] @ np.array([0.0009, -0.0008, 0.0]))  # in-hand offset, hand axes
    assert np.linalg.norm(E0) == pytest.approx(np.linalg.norm(first_true), abs=0.25e-3)
    # Where the plug hangs at hand-over, against the true opening (socket frame).
    X_TP = np.linalg.inv(env.X_HP_nominal) @ env.X_HP_true
    r = (np.linalg.inv(X_Ws) @ res.X_WT_final @ X_TP)[:2, 3]
    assert np.all(np.abs(r) < np.array(env.connector.capture_range)), r
    assert len(res.estimates) <= 4
    env.close()


def _vertical_outline(u_left: float, u_right: float, v_top: float, v_bottom: float) -> Outline:
    return Outline(np.array([[[u_left, v_bottom], [u_left, v_top]], [[u_right, v_bottom], [u_right, v_top]]]))


def test_opening_rims_are_the_outermost_edges_not_a_lit_inner_wall():
    """A panel tilt turns one inner wall towards the camera: its bright strip's
    edge lies inside the rim and must not stand in for it."""
    img = np.full((60, 120), 128, np.uint8)
    img[10:50, 40:80] = 20  # dark interior, rims between columns 39|40 and 79|80
    img[10:50, 40:43] = 220  # lit inner wall next to the left rim, inside the window
    rng = np.random.default_rng(0)
    img = np.clip(img + rng.normal(0, 2, img.shape), 0, 255).astype(np.uint8)
    drawn = _vertical_outline(40.5, 80.5, 10, 49)  # the coarse pose puts it 1 px right
    left, right = opening_side_points(img, drawn, 12, 47, 3)
    assert len(left) == len(right) == 36
    assert np.median(left[:, 0]) == pytest.approx(-1.0, abs=0.15)
    assert np.median(right[:, 0]) == pytest.approx(-1.0, abs=0.15)


def test_plug_pairs_take_a_narrower_lit_face_only_when_allowed():
    """A face turned from the lamp merges with the panel: the lit face between
    is narrower than the silhouette. Its centre is the plug's centre only in a
    view across the plug's mirror-symmetric wide side, where it is allowed."""
    img = np.full((60, 120), 128, np.uint8)
    img[5:55, 43:77] = 210  # lit face 34 px; the 40 px silhouette is unseen
    drawn = _vertical_outline(41.5, 81.5, 5, 54)  # drawn 2 px right of where the plug hangs
    pts = plug_centre_points(img, drawn, 8, 50, 7, lit_face=True)
    assert len(pts) == 43 and np.allclose(pts[:, 0], -2.0, atol=0.05)
    assert len(plug_centre_points(img, drawn, 8, 50, 7, lit_face=False)) == 0


def test_a_slanted_slots_ends_are_separate_bounds():
    """Seen slanted, a slot's two ends cover different rows: a row that only
    the left end covers has no right bound (it is not also the right rim)."""
    drawn = Outline(np.array([[[40.0, 30.0], [40.0, 20.0]], [[80.0, 24.0], [80.0, 14.0]]]), np.array([-1, 1]))
    ul, ur = drawn.bounds(np.array([16.0, 22.0, 28.0]))
    assert np.isnan(ul[0]) and ur[0] == pytest.approx(80.0)
    assert ul[1] == pytest.approx(40.0) and ur[1] == pytest.approx(80.0)
    assert ul[2] == pytest.approx(40.0) and np.isnan(ur[2])
    img = np.full((40, 120), 30, np.uint8)
    img[20:31, 41:80] = 200  # the lit slot; its right end one row higher
    img[14:20, 41:81] = 200
    img[20:24, 80] = 200
    left, right = opening_side_points(img, drawn, 15, 29, 3)
    assert np.all(left[:, 1] >= 20) and np.all(right[:, 1] <= 24)
    assert np.median(left[:, 0]) == pytest.approx(0.5, abs=0.2)
    assert np.median(right[:, 0]) == pytest.approx(0.5, abs=0.2)


def test_rim_shift_pools_rows_that_show_the_chamfers_inner_edge():
    """A dark shell hides the rim on some rows, where the chamfer's inner
    edge (1.3 px inside) is found instead: both groups give one rim shift,
    not whichever the trimmed median lands on."""
    rng = np.random.default_rng(1)
    d = np.r_[-0.45 + rng.normal(0, 0.05, 8), 0.85 + rng.normal(0, 0.05, 10)]
    pts = np.column_stack([d, np.arange(len(d))])
    # Without a chamfer to pool across, the trimmed median takes the inner group.
    assert rim_offset(pts, np.zeros(len(d)), 2).b == pytest.approx(0.85, abs=0.05)
    assert rim_offset(pts, np.full(len(d), 1.3), 2).b == pytest.approx(-0.45, abs=0.03)
    # A chamfer within two trims (~1 px, HDMI, USB-A) keeps the trimmed median.
    assert rim_offset(pts, np.full(len(d), 1.0), 2).b == pytest.approx(0.85, abs=0.05)


def test_a_plug_parts_pairs_outvote_a_silhouette_wide_pair_one_bevel_off():
    """HDMI to camera 1: a lit flat end (9 px), its bevel merged with the panel
    (5 px) and a dark feature of the panel beside part of it. There, the dark
    edge and the bevel's start are a silhouette-wide pair 5 px off; the flat
    end's own pairs, against its own drawn edges on every row, outvote it."""
    img = np.full((60, 120), 128, np.uint8)
    img[5:25, 36:41] = 40  # dark panel feature beside the plug's upper part
    img[5:55, 41:50] = 210  # lit flat end, columns 41-49; bevel 50-54 as the panel
    drawn = _vertical_outline(42.5, 56.5, 5, 54)  # the plug hangs 2 px left of the drawing
    flat = _vertical_outline(42.5, 51.5, 5, 54)
    silhouette_only = plug_centre_points(img, drawn, 8, 50, 7, lit_face=False)
    assert np.median(silhouette_only[:, 0]) == pytest.approx(-7.0, abs=0.3)
    pts = plug_centre_points(img, drawn, 8, 50, 7, lit_face=False, parts=[flat])
    assert np.mean(pts[residual_inliers(pts, 8, 0.3), 0]) == pytest.approx(-2.0, abs=0.1)


def test_a_narrow_pairs_shift_is_its_centre_not_one_side():
    """HDMI to camera 2: the found edges stand 0.8 px inside the drawn
    silhouette's width (left +0.3, right -0.5 px on every row). Trimmed as one
    pool, the residuals keep whichever side has the median, and one lost row
    flips the shift by the whole gap; the pairs' centres do not move."""
    v = np.arange(250.0, 270.0)
    shifts = []
    for lost in (0, 1):
        left = np.column_stack([np.full(len(v), 0.3), v, np.zeros(len(v))])
        right = np.column_stack([np.full(len(v) - lost, -0.5), v[lost:], np.ones(len(v) - lost)])
        pts = np.vstack([left, right])
        c = pair_centres(pts)
        assert len(c) == len(v) - lost and np.allclose(c[:, 0], -0.1)
        shifts.append(np.mean(pts[residual_inliers(pts, 8, 0.3), 0]))
    assert abs(shifts[0] - shifts[1]) > 0.7
    # Part pairs (edges 2, 3) are centred among themselves, on their own rows.
    part = np.column_stack([np.r_[1.0, 1.2], [250.0, 250.0], [2, 3]])
    assert pair_centres(part).tolist() == [[1.1, 250.0, 1.0]]


def test_a_much_stronger_width_matched_pair_is_the_silhouette():
    """HDMI's tilted plug to camera 2, its lower rows: a dark band of the
    panel beside the plug and the plug's bevel boundary make a pair of about
    the drawn width, 5.5 px off, nearer the drawn width than the silhouette's
    own pair, whose edges are far stronger; that one is the plug."""
    img = np.full((40, 120), 128, np.uint8)
    img[:, 36:42] = 70  # dark band: edges at 35.5 and 41.5
    img[:, 42:81] = 230  # the plug's lit face, silhouette at 41.5
    img[:, 81:86] = 200  # its bevel: boundary at 80.5 (weak), silhouette at 85.5
    drawn = _vertical_outline(41.2, 85.8, 2, 37)  # width 44.6: the band pair (45.0) is nearer than 44.0
    nearest = pair_centres(plug_centre_points(img, drawn, 5, 34, 7, lit_face=False))
    assert np.allclose(nearest[:, 0], -5.5, atol=0.1)
    strongest = pair_centres(plug_centre_points(img, drawn, 5, 34, 7, lit_face=False, strongest=True))
    assert len(strongest) == len(nearest) and np.allclose(strongest[:, 0], 0.0, atol=0.1)


def test_a_plug_whose_pairs_split_a_part_apart_is_refused():
    """HDMI's tilted plug to camera 2: 9 rows' pairs at 0 px, 6 rows' at
    +5.7 px. Either could be the plug, so there is no measurement; a few
    stray rows that far, or a second group near the first, are not a split."""
    def centres(groups):
        u = np.concatenate([np.full(n, off) for off, n in groups])
        return np.column_stack([u, np.arange(len(u), dtype=float), np.zeros(len(u))])

    split = centres([(0.0, 9), (5.7, 6)])
    with pytest.raises(EdgeError, match=r"two plug edge pair groups \+5.7 px apart \(9 and 6 rows\)"):
        check_one_plug(split, residual_inliers(split, 4, 0.3))
    for fine in (centres([(0.0, 14), (5.6, 3)]), centres([(0.0, 9), (3.1, 6)]), centres([(0.0, 20), (-5.5, 5)])):
        check_one_plug(fine, residual_inliers(fine, 4, 0.3))


def test_view_yaw_is_the_plugs_yaw_against_each_camera():
    """The yaw the taught zero is a line in: 0 for the cell's square panel in
    both cameras (one along the plug's wide side, one across it), and the
    panel's yaw, with its sign, when the plug turns with it."""
    assert [view_yaw_deg(cam, X_WT) for cam in CAMS] == pytest.approx([0.0, 0.0], abs=2.0)
    base = [view_yaw_deg(cam, X_WT) for cam in CAMS]
    X = make_pose(rot_z(np.pi / 2 + np.radians(7.0)), X_WT[:3, 3])
    assert np.array([view_yaw_deg(cam, X) for cam in CAMS]) - base == pytest.approx([7.0, 7.0], abs=1e-6)


def test_plug_tilt_ignores_a_step_on_one_side():
    """One side's found edge steps 1 px on the rows near the tip (a side face
    lit on the upper rows only): a line through all points tilts by ~2 deg,
    the median of within-edge slopes keeps the plug's true 0.5 deg."""
    v = np.arange(255.0, 278.0)
    a = np.tan(np.radians(0.5))
    left = np.column_stack([-0.4 + a * (v - v[0]), v, np.zeros_like(v)])
    right = np.column_stack([np.where(v < 272, -1.35, -0.4) + a * (v - v[0]), v, np.ones_like(v)])
    pts = np.vstack([left, right])
    assert np.degrees(np.arctan(np.polyfit(pts[:, 1], pts[:, 0], 1)[0])) > 1.5
    assert np.degrees(np.arctan(edge_slope(pts))) == pytest.approx(0.5, abs=0.05)
    with pytest.raises(EdgeError, match="different rows"):
        edge_slope(np.array([[0.1, 250.0, 0], [0.2, 251.0, 1]]))


def test_correction_starts_from_where_the_plug_was_seen():
    from policies.approach import corrected_target
    from vfi.control.motion import pre_insertion_pose

    target = make_pose(rot_z(0.3), np.array([0.55, 0.01, 0.08]))
    X_hover = pre_insertion_pose(target, 0.015)
    aim = X_hover[:2, 3] + np.array([-0.8e-3, 0.5e-3])  # over the true opening
    X_WT = X_hover.copy()
    X_WT[:2, 3] += np.array([40e-6, -30e-6])  # move_linear stopped within its tolerance
    E_W = X_WT[:2, 3] - aim  # what the cameras measure of the plug they see
    new = corrected_target(target, X_hover, X_WT, E_W)
    assert pre_insertion_pose(new, 0.015)[:2, 3] == pytest.approx(aim, abs=1e-9)
    assert np.array_equal(new[:3, :3], target[:3, :3]) and new[2, 3] == target[2, 3]
    assert np.array_equal(target[:2, 3], [0.55, 0.01])  # the caller's pose is not changed


def test_acquisitions_pool_each_rim_so_a_lost_rim_does_not_move_the_opening():
    from vfi.perception.approach_measure import ViewMeasurement, pooled_dx

    nan = float("nan")
    # Both rims show inside the drawn ones (1.1 and 1.6 px, HDMI's camera 1);
    # the opening's centre is their mean, -0.25 px.
    both = ViewMeasurement(0.4 + 0.25, 0.0, 20, 0.1, 0.0, 0.4, -0.25, (1.1, -1.6))
    lost = ViewMeasurement(0.4 + 1.6, 0.0, 20, 0.1, 0.0, 0.4, -1.6, (nan, -1.6))
    assert pooled_dx([[both]]) == pytest.approx([both.dx_px])
    assert pooled_dx([[both], [lost], [both]]) == pytest.approx([0.65])
    assert np.mean([v.dx_px for v in (both, lost, both)]) == pytest.approx(1.1)  # the mean of dx: 0.45 px off
    assert pooled_dx([[lost]]) == pytest.approx([2.0])  # one acquisition, one rim: all there is
    assert pooled_dx([[both, lost], [lost, both]]) == pytest.approx([0.65, 0.65])  # per camera
    with pytest.raises(ValueError, match="no acquisitions"):
        pooled_dx([])
    # With each rim's taught zero (the Delta X_i read through it at zero
    # error), the one rim found stands for the opening as both do.
    zero = np.array([[0.4 - 1.1, 0.4 + 1.6]])
    assert pooled_dx([[both]], zero) == pytest.approx([0.0])
    assert pooled_dx([[lost]], zero) == pytest.approx([0.0])
    assert pooled_dx([[lost]], zero) != pytest.approx(pooled_dx([[lost]]) - zero.mean())  # one zero per camera


class _HoverArm:
    """The tool goes exactly where it is commanded; the cameras' frames are
    not looked at (the measurement is faked)."""

    dt = 0.02

    def __init__(self, X):
        self.X = X.copy()

    def step(self, X_WD):
        self.X = X_WD.copy()
        return np.zeros((1, 6))

    def tool_pose(self):
        return self.X.copy()

    def observe(self, names):
        from types import SimpleNamespace

        return SimpleNamespace(cameras={n: SimpleNamespace(image=None, origin=(0, 0)) for n in names})


def test_approach_step_corrects_to_the_mean_of_its_looks(monkeypatch):
    import policies.approach as pa
    from policies.base import EpisodeContext
    from vfi.control.motion import pre_insertion_pose
    from vfi.perception.approach_measure import ApproachEstimate

    spec = get_spec("hdmi")
    X_true = make_pose(rot_z(np.pi / 2), np.array([0.55, 0.0, 0.08]))
    X_coarse = X_true.copy()
    X_coarse[:2, 3] += [0.8e-3, -0.6e-3]
    looks = []

    def fake_estimate(shots, cams, X_WT, X_Ws, spec, G, zero):
        # The plug's true error plus a flip of +-0.45 mm from look to look (a
        # camera-2 pair that changes with the plug's position).
        E = X_WT[:2, 3] - pre_insertion_pose(X_true, pa.APPROACH_DZ)[:2, 3] + [0.0, 0.45e-3 * (-1) ** len(looks)]
        looks.append(E)
        return ApproachEstimate(E, np.zeros(2), bool(np.linalg.norm(E) > spec.chamfer), 1.0, None, [], 0.0)

    monkeypatch.setattr(pa, "approach_estimate", fake_estimate)
    arm = _HoverArm(pre_insertion_pose(X_coarse, 0.03))
    ctx = EpisodeContext(arm=arm, spec=spec, cell=CellConfig(), X_panel_s_cad=[], port_types=[])
    res = pa.approach_step(ctx, X_coarse, CAMS, None, acquisitions=1, max_iters=3)
    err = res.X_WT_final[:2, 3] - pre_insertion_pose(X_true, pa.APPROACH_DZ)[:2, 3]
    # Following the last look alone would leave the plug 0.45 mm off.
    assert len(looks) == 4 and np.linalg.norm(err) < 0.2e-3, err


def test_a_later_look_that_sees_no_edge_keeps_the_earlier_measurement(monkeypatch):
    """The first look measures the error and the plug moves; the check look
    sees no edge. The step reports that look's reason, and the correction the
    first look measured stands (the plug already hovers there); a first look
    without edges leaves the coarse pose."""
    import policies.approach as pa
    from policies.base import EpisodeContext
    from vfi.control.motion import pre_insertion_pose
    from vfi.perception.approach_measure import ApproachEstimate

    spec = get_spec("hdmi")
    X_true = make_pose(rot_z(np.pi / 2), np.array([0.55, 0.0, 0.08]))
    X_coarse = X_true.copy()
    X_coarse[:2, 3] += [0.8e-3, -0.6e-3]
    for first_ok in (True, False):
        looks = []

        def fake_estimate(shots, cams, X_WT, X_Ws, spec, G, zero, looks=looks, first_ok=first_ok):
            looks.append(X_WT)
            if first_ok and len(looks) == 1:
                E = X_WT[:2, 3] - pre_insertion_pose(X_true, pa.APPROACH_DZ)[:2, 3]
                return ApproachEstimate(E, np.zeros(2), True, 1.0, None, [], 0.0)
            return ApproachEstimate(None, None, False, 0.0, "no edge: camera 2: plug edges: two plug edge pair groups")

        monkeypatch.setattr(pa, "approach_estimate", fake_estimate)
        ctx = EpisodeContext(arm=_HoverArm(pre_insertion_pose(X_coarse, 0.03)), spec=spec, cell=CellConfig(),
                             X_panel_s_cad=[], port_types=[])
        res = pa.approach_step(ctx, X_coarse, CAMS, None, acquisitions=1, max_iters=3)
        assert res.failure.startswith("approach: no edge") and len(looks) == (2 if first_ok else 1)
        assert res.measured == first_ok
        expect = X_true if first_ok else X_coarse
        assert res.X_Ws_corrected[:2, 3] == pytest.approx(expect[:2, 3], abs=1e-9)


@pytest.mark.sim
@pytest.mark.parametrize("socket, off_mm", [("hdmi", (2.6, -1.1)), ("rj45", (-1.9, 2.4))])
def test_approach_step_finds_an_opening_the_coarse_pose_misses_by_3_mm(socket, off_mm):
    """A coarse pose ~3 mm off (a wrist camera knocked since its calibration)
    puts the rim windows where no rim is; the first look searches around it,
    measures, and hands the plug over inside the capture range."""
    import tasks  # noqa: F401
    from policies.approach import approach_step, nominal_cameras
    from policies.base import EpisodeContext
    from tasks.interface import CellArm

    cell = CellConfig()
    env = make_env(socket, cell).unwrapped
    env.reset(seed=3, options=dict(panel_pose=dict(dxyz=(0.01, -0.02, 0), abg_deg=(0, 0, 0)),
                                   grasp_error=dict(dxy=(0.0, 0.0), rotvec=(0, 0, 0))))
    arm = CellArm(env)
    ctx = EpisodeContext(arm=arm, spec=env.connector, cell=cell, X_panel_s_cad=[], port_types=[])
    X_coarse = env.target_socket_pose @ make_pose(p=np.array([off_mm[0] * 1e-3, off_mm[1] * 1e-3, 0.0]))
    res = approach_step(ctx, X_coarse, nominal_cameras(ctx), None, acquisitions=1)
    assert res.opening_searched and res.measured, res.failure
    X_TP = np.linalg.inv(env.X_HP_nominal) @ env.X_HP_true
    r = (np.linalg.inv(env.target_socket_pose) @ res.X_WT_final @ X_TP)[:2, 3]
    assert np.all(np.abs(r) < np.array(env.connector.capture_range)), r
    env.close()


def test_no_look_is_taken_where_the_taught_zero_scatters_beyond_the_capture_range():
    """The approach step (policies.steps.approach) cannot correct more surely
    than the zero it measures against: with a zero whose scatter, through the
    cameras' factor, exceeds the type's capture range, the arm does not move
    and the coarse pose stands; a tight zero of the same calibration lets it look."""
    from policies.base import EpisodeContext
    from policies.steps import Estimate, approach
    from vfi.cell_calibration import CellCalibration, StereoCameras

    spec = get_spec("usb-c")
    G = np.array([[3300.0, 0.0], [0.0, 3150.0]])  # ~0.3 mm/px, the cell's cameras

    class NoArm:
        def __getattr__(self, name):
            raise AssertionError(f"the arm was used ({name})")

    def ctx_with(scatter_px, arm):
        zero = dict(offset_px=np.zeros((2, 2)), slope_px_per_deg=np.zeros((2, 2)), angle_deg=np.zeros(2),
                    scatter_px=np.asarray(scatter_px, float))
        cal = CellCalibration(stereo=StereoCameras(G, np.zeros((2, 2)), {"usb-c": zero}))
        return EpisodeContext(arm=arm, spec=spec, cell=CellConfig(), X_panel_s_cad=[], port_types=[], calibration=cal)

    est = Estimate(np.eye(4), 0.5, extra=dict(search_stops=0))
    out = approach(ctx_with([[2.3, 2.3], [1.0, 0.5]], NoArm()), est, yaw=False)  # 0.7 mm against 0.245 mm
    assert out.X_Ws is est.X_Ws and out.source == "coarse" and out.t_detect_s == 0.5
    assert out.extra["approach_failure"] == "zero_scatter_0.70mm" and out.extra["approach_looks"] == 0
    assert out.extra["search_stops"] == 0
    with pytest.raises(AssertionError, match="the arm was used"):
        approach(ctx_with([[0.3, 0.3], [0.2, 0.2]], NoArm()), est, yaw=False)  # 0.09 mm: it looks
    with pytest.raises(AssertionError, match="the arm was used"):
        approach(ctx_with([[2.3, 2.3], [1.0, 0.5]], NoArm()), est)  # one look for the yaw alone


def test_a_first_look_that_finds_one_rim_only_looks_for_the_opening(monkeypatch):
    """At a fine pixel a rim window 2 mm off the opening (a wrist camera
    knocked) still finds an edge inside it: a first look where a camera
    finds one rim only searches around the coarse pose (`find_opening`), and
    measures where the search put the opening; both rims found: no search."""
    import policies.approach as pa
    from policies.base import EpisodeContext
    from vfi.control.motion import pre_insertion_pose
    from vfi.perception.approach_measure import ApproachEstimate, ViewMeasurement

    spec = get_spec("hdmi")
    X_coarse = make_pose(rot_z(np.pi / 2), np.array([0.55, 0.0, 0.08]))
    X_found = X_coarse @ make_pose(p=np.array([1.5e-3, 0.0, 0.0]))
    drawn_at, searched = [], []

    def view(rims):
        return ViewMeasurement(0.0, 0.0, 40, 0.1, 0.0, rim_shifts_px=rims)

    def fake_estimate(shots, cams, X_WT, X_Ws, spec, G, zero):
        drawn_at.append(X_Ws)
        one = np.allclose(X_Ws, X_coarse) and one_rim
        views = [view((0.3, float("nan")) if one else (0.3, -0.2)), view((0.1, 0.2))]
        return ApproachEstimate(np.zeros(2), np.zeros(2), False, 1.0, None, views, 0.0)

    def fake_find(acq, cams, X_WT, X_Ws, spec):
        searched.append(X_Ws)
        return X_found

    monkeypatch.setattr(pa, "approach_estimate", fake_estimate)
    monkeypatch.setattr(pa, "find_opening", fake_find)
    for one_rim, expect in ((True, X_found), (False, X_coarse)):
        drawn_at.clear(), searched.clear()
        arm = _HoverArm(pre_insertion_pose(X_coarse, 0.03))
        ctx = EpisodeContext(arm=arm, spec=spec, cell=CellConfig(), X_panel_s_cad=[], port_types=[])
        res = pa.approach_step(ctx, X_coarse, CAMS, None, acquisitions=1, max_iters=3)
        assert res.opening_searched == one_rim and len(searched) == int(one_rim)
        assert np.allclose(drawn_at[-1], expect)
