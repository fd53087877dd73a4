"""The paper's "incorrect hole execution" as a cell setting: the target-type
ports' mating cavity off its visible housing (``socket_cavity_err``,
``socket_cavity_yaw_deg``). The collision geometry is the drawn cell's moved
by the cavity's pose, with no gap or extra material; what is drawn is the
housing as before; the seat the plug is scored against is the cavity."""

import numpy as np
import pytest

from tasks.builders import cavity_collision_prims, panel_layout, panel_prims, socket_prims
from vfi.config import parse_perturb
from vfi.connectors import CONNECTORS
from vfi.geometry import inv, make_pose, pose_error, rot_z


def _solid(prims, P: np.ndarray) -> np.ndarray:
    """Which of the points P (n x 3, m) lie inside some box."""
    out = np.zeros(len(P), bool)
    for b in prims:
        local = (P - b.X[:3, 3]) @ b.X[:3, :3]
        out |= np.all(np.abs(local) < np.asarray(b.half) - 1e-9, axis=1)
    return out


@pytest.mark.parametrize("name", list(CONNECTORS))
def test_the_cavity_collides_as_the_drawn_cell_moved(name):
    """On a 0.1 mm grid over the cell, from the face to below the back stop,
    the cavity cell's collision is the drawn cell's at the point taken back by
    the cavity pose (solid face where that falls outside the drawn cell): the
    opening, chamfer and fills moved, the face closed around them, for the
    largest allowed offset in eight directions and both turns."""
    s = CONNECTORS[name]
    cw, ch = s.cell_mm
    depth = s.insertion_depth_mm + 2
    drawn = socket_prims(s, cw, ch, depth)
    xs, ys = np.arange(-cw / 2 + 0.05, cw / 2, 0.1) * 1e-3, np.arange(-ch / 2 + 0.05, ch / 2, 0.1) * 1e-3
    gx, gy = np.meshgrid(xs, ys)
    zs = np.array([0.02, 0.5 * s.chamfer_mm, s.chamfer_mm + 0.1, s.insertion_depth_mm / 2, s.insertion_depth_mm - 0.05,
                   s.insertion_depth_mm + 0.5]) * -1e-3
    for phi in np.radians(np.arange(0, 360, 45)):
        for yaw in (-2.0, 2.0):
            X = make_pose(rot_z(np.radians(yaw)), 5e-4 * np.array([np.cos(phi), np.sin(phi), 0.0]))
            prims = cavity_collision_prims(s, cw, ch, depth, X)
            assert not any(p.visual for p in prims)
            for z in zs:
                P = np.c_[gx.ravel(), gy.ravel(), np.full(gx.size, z)]
                Q = (P - X[:3, 3]) @ X[:3, :3]
                in_cell = (np.abs(Q[:, 0]) < cw / 2e3) & (np.abs(Q[:, 1]) < ch / 2e3)
                want = np.where(in_cell, _solid(drawn, Q), True)
                assert np.array_equal(_solid(prims, P), want), (name, np.degrees(phi), yaw, z)
    # The plug's way in moved: the drawn centre line at mid-depth is open, the moved one only in the cavity.
    X = make_pose(p=np.array([5e-4, 0.0, 0.0]))
    edge = np.array([[s.body_w / 2 + 0.25e-3, 0.0, -s.insertion_depth / 2]])
    assert _solid(drawn, edge)[0] and not _solid(cavity_collision_prims(s, cw, ch, depth, X), edge)[0]


def test_the_panel_is_drawn_as_without_the_cavity():
    layout = panel_layout(["hdmi", "rj45", "usb-a", "hdmi", "rj45"], CONNECTORS)
    plain = panel_prims(layout, CONNECTORS)
    X = make_pose(rot_z(np.radians(2.0)), np.array([3e-4, -4e-4, 0.0]))
    off = panel_prims(layout, CONNECTORS, {0: X, 3: X})
    drawn = [p for p in off if p.visual]
    assert len(drawn) == len(plain) and all(a.visual and a.collide for a in plain)
    assert all(np.array_equal(a.X, b.X) and a.half == b.half and a.rgba == b.rgba for a, b in zip(drawn, plain))
    # The two moved cells' drawn boxes no longer collide; every other box still does.
    _, h, thick = layout.size_mm
    moved = sum(len(socket_prims(CONNECTORS[layout.types[i]], CONNECTORS[layout.types[i]].cell_mm[0], h, thick))
                for i in (0, 3))
    assert sum(p.visual and not p.collide for p in drawn) == moved
    assert sum(p.collide and not p.visual for p in off) > 0


@pytest.mark.parametrize("item,msg", [
    ("socket_cavity_err=-0.0001", "socket_cavity_err=-0.0001: must be within [0.0, 0.0005] m"),
    ("socket_cavity_err=0.5", "socket_cavity_err=0.5: must be within [0.0, 0.0005] m"),
    ("socket_cavity_yaw_deg=2.5", "socket_cavity_yaw_deg=2.5: must be within [0.0, 2.0] degrees"),
    ("socket_cavity_yaw_deg=-1", "socket_cavity_yaw_deg=-1.0: must be within [0.0, 2.0] degrees"),
    ("socket_cavity_err=nan", "socket_cavity_err=nan: must be a finite number"),
])
def test_out_of_range_cavities_are_refused(item, msg):
    with pytest.raises(ValueError, match=msg.replace("[", r"\[").replace("]", r"\]")):
        parse_perturb([item])


@pytest.mark.sim
def test_cameras_see_the_housing_the_seat_is_the_cavity():
    """HDMI, one seed, the largest cavity error (0.5 mm, 2 deg; drawn along
    the long axis here, past the 0.35 mm capture range: a diagonal one the
    yaw-compliant insertion can take up) against the drawn cell: the vision-only policy's socket estimate and the wrist and
    fixed cameras' frames at its detection pose are identical; the true seat
    moved by 0.5 mm and 2 deg from the housing (the drawn cell's seat); the
    oracle seats at the cavity; inserting where the opening is seen does not."""
    from policies.bounds import insert_at
    from policies.vision import VisionOnlyPolicy
    from tasks import make_env
    from tasks.interface import CellArm
    from vfi.cell_calibration import CellCalibration
    from vfi.config import CellConfig
    from vfi.eval.trial import episode_context
    from vfi.paths import SHIPPED_CALIBRATION, STEREO_FILE, WRIST_FILE

    seed, policy, runs = 1007, VisionOnlyPolicy(), {}
    cal = CellCalibration.read(SHIPPED_CALIBRATION, (WRIST_FILE, STEREO_FILE), CellConfig().hardware())
    for key, items in (("drawn", []), ("cavity", ["socket_cavity_err=0.0005", "socket_cavity_yaw_deg=2"])):
        env = make_env("hdmi", parse_perturb(items))
        env.reset(seed=seed)
        ctx = episode_context(env, CellArm(env), policy, cal)
        X_est, _, failure, _ = policy.locate(ctx)
        assert failure is None, (key, failure)
        frames = env.render_cameras(("wrist", "mono1", "mono2"))
        run = dict(est=X_est, frames=frames, seat=env.target_socket_pose, housing=env.housing_poses()[env.target_index])
        run["oracle"] = (insert_at(ctx, env.target_socket_pose), env.seated()[0])
        if key == "cavity":
            env.reset(seed=seed)
            insert_at(episode_context(env, CellArm(env), policy, cal), run["housing"])
            run["at_housing_seated"] = env.seated()[0]
        runs[key] = run
        env.close()
    drawn, cav = runs["drawn"], runs["cavity"]
    assert np.array_equal(drawn["est"], cav["est"])
    for name in ("wrist", "mono1", "mono2"):
        assert np.array_equal(drawn["frames"][name].image, cav["frames"][name].image), name
    assert np.array_equal(drawn["frames"]["wrist"].depth, cav["frames"]["wrist"].depth)
    assert np.array_equal(cav["housing"], drawn["seat"]) and np.array_equal(drawn["housing"], drawn["seat"])
    d = inv(cav["housing"]) @ cav["seat"]
    assert np.linalg.norm(d[:3, 3]) == pytest.approx(5e-4) and abs(d[2, 3]) < 1e-12
    assert abs(np.degrees(np.arctan2(d[1, 0], d[0, 0]))) == pytest.approx(2.0) and d[2, 2] == pytest.approx(1.0)
    assert pose_error(cav["seat"], cav["housing"])[0] == pytest.approx(5e-4)
    assert drawn["oracle"][1] and cav["oracle"][1], (drawn["oracle"], cav["oracle"])
    assert not cav["at_housing_seated"]
