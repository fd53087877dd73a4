"""The socket's yaw from the fixed cameras' rims (vfi.perception.approach_yaw)
and its hand-over (policies.steps)."""

from types import SimpleNamespace

import numpy as np
import pytest

from policies.noise import noise_model
from policies.steps import _look_yaw, fused_yaw
from vfi.config import CellConfig
from vfi.connectors import get_spec
from vfi.geometry import make_pose, rot_z
from vfi.perception.approach_measure import MIN_RIM_SLOPE_ROWS, ViewMeasurement, rim_slope
from vfi.perception.approach_model import nominal_mono_cameras, opening_outline
from vfi.perception.approach_yaw import YawMeasurement, rim_sensitivity, socket_yaw

CAMS = nominal_mono_cameras(CellConfig().panel_xyz)
X_WS = make_pose(rot_z(np.pi / 2 + 0.1), np.array([0.56, 0.01, 0.08]))


def test_a_rims_slope_is_read_through_rows_of_the_chamfers_inner_edge():
    rng = np.random.default_rng(0)
    v = np.arange(100.0, 160.0)
    d = 0.02 * (v - 130) + 0.4 + rng.normal(0, 0.05, len(v))
    d[::5] += 4.3  # the inner edge, one chamfer inside
    m, se, n = rim_slope(np.column_stack([d, v]))
    assert m == pytest.approx(0.02, abs=0.002) and n == len(v) - 12 and 0 < se < 0.002
    short = np.column_stack([d[:MIN_RIM_SLOPE_ROWS - 1], v[:MIN_RIM_SLOPE_ROWS - 1]])
    assert np.isnan(rim_slope(short)[0])


def _views_at(psi_deg: float, se: float = 1e-4) -> list[list[ViewMeasurement]]:
    """What measure_view would report of a socket turned by ``psi_deg``
    against X_WS: each rim's slope against the drawing's at X_WS."""
    X_true = X_WS @ make_pose(rot_z(np.radians(psi_deg)))
    views = []
    for cam in CAMS:
        slopes = []
        for X in (X_true, X_WS):
            o = opening_outline(cam, X, get_spec("hdmi"))
            slopes.append([(hi[0] - lo[0]) / (hi[1] - lo[1]) for lo, hi in (o.seg[o.side == s][0] for s in (-1, 1))])
        m = np.array(slopes[0]) - np.array(slopes[1])
        views.append(ViewMeasurement(0.0, 0.0, 40, 0.1, 0.0, rim_slopes=tuple((float(x), se, 30) for x in m)))
    return [views]


@pytest.mark.parametrize("psi", [-2.5, -0.4, 0.0, 0.7, 3.0])
def test_the_socket_yaw_is_recovered_from_the_rims_slopes(psi):
    y = socket_yaw(_views_at(psi), CAMS, X_WS, get_spec("hdmi"))
    assert y.yaw_deg == pytest.approx(psi, abs=0.02 + 0.02 * abs(psi)) and y.rims >= 2 and y.failure is None


def test_rims_that_barely_turn_with_yaw_are_not_read():
    """A rim running across the view turns by about sin(t) per degree (under
    MIN_SENSITIVITY): a camera sees yaw in the rims that run away from it."""
    sens = np.array([rim_sensitivity(c, X_WS, get_spec("hdmi"))[:, 0] for c in CAMS])
    assert np.abs(sens).max() > 1.5
    none = [[ViewMeasurement(0.0, 0.0, 40, 0.1, 0.0) for _ in CAMS]]
    y = socket_yaw(none, CAMS, X_WS, get_spec("hdmi"))
    assert y.yaw_deg is None and y.failure == "no rim read for yaw"


def test_the_yaw_reading_is_weighed_against_the_wrist_pose_and_gated():
    turn, sig, d2 = fused_yaw(np.radians(1.0), np.radians(0.1), np.radians(0.3))
    assert np.degrees(turn) == pytest.approx(0.9) and np.degrees(sig) == pytest.approx(np.sqrt(0.9) * 0.1)
    assert d2 == pytest.approx(1.0 / 0.1)
    ctx = SimpleNamespace(spec=SimpleNamespace(name="hdmi"))
    sw = np.degrees(noise_model("hdmi").wrist[2])
    good = SimpleNamespace(yaw=YawMeasurement(0.5 * sw, 0.05, 4))
    reading, turn, rec = _look_yaw(ctx, [good])
    assert reading is not None and 0 < np.degrees(turn) < 0.5 * sw and "approach_yaw_reason" not in rec
    far = SimpleNamespace(yaw=YawMeasurement(8 * sw, 0.05, 4))
    reading, turn, rec = _look_yaw(ctx, [far])
    assert reading is None and turn == 0.0 and rec["approach_yaw_reason"] == "implausible_to_the_wrist_pose"
    blind = SimpleNamespace(yaw=YawMeasurement(None, None, 0, "no rim read for yaw"))
    assert _look_yaw(ctx, [blind])[2]["approach_yaw_reason"] == "no rim read for yaw"
