"""Motion primitives against a kinematic fake arm (no simulator)."""

import numpy as np

from vfi.control.motion import ForceWatch, insert_compliant, move_linear
from vfi.geometry import make_pose


class FakeArm:
    """Tool follows the target exactly, except that it cannot pass ``ghost_z``
    on the first press (a stuck plug) and never passes ``floor_z``; the F/T
    reads k times the target's lead below the blocked tool."""

    dt = 0.02

    def __init__(self, ghost_z=None, floor_z=-0.009, k=800.0):
        self.X = make_pose(p=np.array([0.0, 0.0, 0.01]))
        self.ghost_z, self.floor_z, self.k = ghost_z, floor_z, k
        self.lifted = False
        self.t = 0.0

    def step(self, X_WD):
        z_cmd = X_WD[2, 3]
        if self.ghost_z is not None and not self.lifted:
            if z_cmd > self.X[2, 3] + 1e-4 and self.X[2, 3] <= self.ghost_z + 1e-9:
                self.lifted = True
        stop = self.floor_z if (self.lifted or self.ghost_z is None) else max(self.ghost_z, self.floor_z)
        self.X = X_WD.copy()
        self.X[2, 3] = max(z_cmd, stop)
        self.t += self.dt
        f = self.k * max(0.0, self.X[2, 3] - z_cmd)
        return np.array([[0.0, 0.0, f, 0.0, 0.0, 0.0]])

    def tool_pose(self):
        return self.X.copy()

    def tool_R_WF(self):
        return np.eye(3)

    def set_stiffness(self, K, R_Wk=None):
        pass


def test_insert_reseats_after_a_stall():
    arm = FakeArm(ghost_z=-0.0003)
    r = insert_compliant(arm, np.eye(4), 0.01, 0.009, 0.01, ForceWatch(np.zeros(6), 40.0), max_repress=2)
    assert r.ok and r.attempts == 2
    assert arm.tool_pose()[2, 3] == -0.009
    arm = FakeArm(ghost_z=-0.0003)
    r = insert_compliant(arm, np.eye(4), 0.01, 0.009, 0.01, ForceWatch(np.zeros(6), 40.0))
    assert r.attempts == 1 and arm.tool_pose()[2, 3] > -0.001


def test_force_bound_stops_the_press():
    arm = FakeArm(floor_z=0.0, k=3000.0)
    r = insert_compliant(arm, np.eye(4), 0.01, 0.009, 0.01, ForceWatch(np.zeros(6), 10.0))
    assert not r.ok and r.reason == "force_limit" and 10.0 < r.peak_force < 10.0 + 3000 * 0.01 * 0.02 + 1e-9


def test_move_linear_converges_on_a_perfect_arm():
    arm = FakeArm()
    goal = make_pose(p=np.array([0.1, 0.0, 0.05]))
    r = move_linear(arm, goal, speed=0.1)
    dist = np.linalg.norm(goal[:3, 3] - np.array([0.0, 0.0, 0.01]))
    assert r.ok and abs(r.t - dist / 0.1) <= arm.dt and np.allclose(arm.tool_pose(), goal)


def test_each_guard_stops_the_trajectory_after_the_period_that_meets_it():
    from vfi.control.motion import Guard, run_guarded

    down = [make_pose(p=np.array([0.0, 0.0, 0.01 - 0.001 * k])) for k in range(1, 31)]
    zs = np.array([X[2, 3] for X in down])
    # The floor at -9 mm: the tool stops there and the F/T reads 800 N/m x lead.
    run = run_guarded(FakeArm(), down, Guard(tare=np.zeros(6), contact=5.0))
    assert run.stop == "contact" and len(run.ft) == 26  # lead 7 mm at -16 mm: 5.6 N
    run = run_guarded(FakeArm(), down, Guard(tare=np.zeros(6), force_limit=2.0, contact=1.0))
    assert run.stop == "contact" and len(run.ft) == 21
    run = run_guarded(FakeArm(), down, Guard(tare=np.zeros(6), force_limit=1.0, contact=2.0))
    assert run.stop == "force_limit" and len(run.ft) == 21
    run = run_guarded(FakeArm(), down, Guard(X_kW=np.eye(4), below=-0.0045))
    assert run.stop == "below" and len(run.ft) == 15
    run = run_guarded(FakeArm(), down, Guard(X_kW=np.eye(4), lag_ref=zs, lag_gap=0.0025, record=True))
    assert run.stop == "lag" and len(run.ft) == 22 and run.X_WTs.shape == (22, 4, 4) and run.R_WFs.shape == (22, 3, 3)
    assert run_guarded(FakeArm(), down, Guard(X_kW=np.eye(4), lag_ref=zs, lag_gap=0.0025, lag_above=0.0)).stop is None
    run = run_guarded(FakeArm(), down[:5] + [down[4]] * 5, Guard(goal=down[4], settle_from=3, pos_tol=1e-6, ang_tol=1e-6))
    assert run.stop == "settled" and len(run.ft) == 5
