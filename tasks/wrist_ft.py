"""The wrist F/T sensor's simulator side: the ideal wrench the hand exerts on
the flange, and the truths a test compares the sensor with (the payload's
gravity wrench, the contacts' wrench). Shared by vfi's cell and the sensor
wrapper of stock ManiSkill tasks (``tasks.maniskill``); only ``tasks/`` reads
these simulator values.

Frames: F is the sensor frame, the flange link's (``panda_link8``); the sensor
sits in the hand's fixed joint to the flange. A wrench is ``[f; tau]`` with the
torque about F's origin, in F's axes (N, N m).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import sapien
import sapien.physx as physx

from vfi.geometry import inv, make_pose, quat_wxyz_to_R

FT_LINK = "panda_hand"
"""The link below the sensor (the tool side)."""
FLANGE_LINK = "panda_link8"
"""The link above the sensor: its frame is F."""
GRAVITY_W = np.array([0.0, 0.0, -9.81])
"""ManiSkill's default gravity (m/s^2); the truths below use the scene's own."""


def pose_mat(p: sapien.Pose) -> np.ndarray:
    """4x4 of a sapien.Pose."""
    return make_pose(quat_wxyz_to_R(np.asarray(p.q)), np.asarray(p.p))


@dataclass(frozen=True)
class SensorJoint:
    """Where the sensor reads: the PhysX articulation, the index of the tool
    link, and the tool link's joint frame J in F (R_FJ, p_FJ)."""

    articulation: physx.PhysxArticulation
    index: int
    R_FJ: np.ndarray
    p_FJ: tuple[float, float, float]


def sensor_joint(articulation: physx.PhysxArticulation, link: str = FT_LINK) -> SensorJoint:
    """The sensor of ``articulation`` (a CPU PhysX articulation): ``link`` must
    be fixed to the flange, its joint's parent, so X_FJ is that joint's pose in
    its parent."""
    lk = next(x for x in articulation.get_links() if x.name.endswith(link))
    assert lk.joint.parent_link.name.endswith(FLANGE_LINK), lk.joint.parent_link.name
    X_FJ = pose_mat(lk.joint.get_pose_in_parent())
    return SensorJoint(articulation, articulation.get_links().index(lk), X_FJ[:3, :3].copy(), tuple(X_FJ[:3, 3].tolist()))


def wrench_on_sensor(j: SensorJoint) -> np.ndarray:
    """Ideal wrench the tool side exerts on the sensor, in F, from the last
    simulation step's joint forces."""
    w = j.articulation.get_link_incoming_joint_forces()[j.index]
    px, py, pz = j.p_FJ
    f = j.R_FJ @ w[:3]
    # p x f written out in Python floats (the same arithmetic): np.cross
    # costs more than the rest of this function, which runs at the simulation rate.
    fx, fy, fz = f.tolist()
    tau = j.R_FJ @ w[3:] + np.array([py * fz - pz * fy, pz * fx - px * fz, px * fy - py * fx])
    # Joint force is parent -> child; the sensor carries its negative.
    return -np.concatenate([f, tau])


def tool_bodies(articulation: physx.PhysxArticulation, link: str = FT_LINK) -> list:
    """The links below the sensor: ``link`` and every link under it (fingers,
    a wrist camera's mount)."""
    links = articulation.get_links()
    root = next(x for x in links if x.name.endswith(link))
    out, frontier = [root], [root]
    while frontier:
        parent = frontier.pop()
        children = [x for x in links if x.joint.parent_link is parent]
        out += children
        frontier += children
    return out


def _X_WF(articulation: physx.PhysxArticulation) -> np.ndarray:
    lk = next(x for x in articulation.get_links() if x.name.endswith(FLANGE_LINK))
    return pose_mat(lk.entity_pose)


def gravity_wrench_truth(articulation: physx.PhysxArticulation, held: list | None = None,
                         gravity_W: np.ndarray = GRAVITY_W) -> np.ndarray:
    """What a still sensor reads without bias: the gravity wrench, in F, of the
    bodies below it (``tool_bodies`` and the ``held`` rigid bodies) whose
    gravity is on (ManiSkill turns it off for a robot whose controller
    balances passive forces)."""
    X_FW = inv(_X_WF(articulation))
    w = np.zeros(6)
    for b in tool_bodies(articulation) + list(held or []):
        if b.disable_gravity:
            continue
        p_Wc = (pose_mat(b.entity_pose) @ pose_mat(b.cmass_local_pose))[:3, 3]
        f_F = X_FW[:3, :3] @ (b.mass * np.asarray(gravity_W))
        w += np.concatenate([f_F, np.cross((X_FW @ np.r_[p_Wc, 1.0])[:3], f_F)])
    return w


def contact_wrench_truth(scene: sapien.Scene, articulation: physx.PhysxArticulation, held: list | None = None,
                         dt: float = 1.0) -> np.ndarray:
    """The wrench, in F, of the last step's contacts between the bodies below
    the sensor (``tool_bodies`` and ``held``) and everything else (``dt``: the
    step, the impulses' duration)."""
    inside = {id(b) for b in tool_bodies(articulation) + list(held or [])}
    X_FW = inv(_X_WF(articulation))
    w = np.zeros(6)
    for c in scene.get_contacts():
        a, b = (id(x) in inside for x in c.bodies)
        if a == b:
            continue
        sign = 1.0 if a else -1.0  # a point's impulse acts on bodies[0]
        for pt in c.points:
            f_F = X_FW[:3, :3] @ (sign * np.asarray(pt.impulse) / dt)
            w += np.concatenate([f_F, np.cross((X_FW @ np.r_[np.asarray(pt.position), 1.0])[:3], f_F)])
    return w
