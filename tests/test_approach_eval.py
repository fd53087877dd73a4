"""The two-camera paper's position-test figures from the rig's records (pure functions)."""

import numpy as np
import pytest

from vfi.eval.approach import position_summary

G = np.array([[3100.0, -20.0], [60.0, 3150.0]])  # px per metre, rows: cameras


def records(n=40, acq=3, noise_px=(0.03, 0.08), plug_noise_px=0.02, outlier_px=0.0, seed=0):
    """Positions over +-2 mm; Delta X_i = G E + noise per acquisition, the
    plug's line alone with its own (smaller) noise; one position's samples
    ``outlier_px`` off in camera 1."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        E = rng.uniform(-2e-3, 2e-3, 2)
        dx = G @ E + rng.normal(0, noise_px, (acq, 2)) + [outlier_px * (k == 7), 0.0]
        plug = G @ E + 1.3 + rng.normal(0, plug_noise_px, (acq, 2))
        out.append(dict(true_E_mm=list(E * 1e3), dx_px=dx.tolist(), plug_px=plug.tolist(), E_mm=[[0.0, 0.0]] * acq,
                        pair_ms=[5.0] * acq, failure=None))
    return out


def test_position_figures_are_the_fit_the_repeatability_and_the_worst_sample():
    s = position_summary(records())
    for i, (cam, noise) in enumerate(zip(("camera1", "camera2"), (0.03, 0.08))):
        assert s[cam]["factor_um_per_px"] == pytest.approx(1e6 / np.linalg.norm(G[i]), rel=0.01)
        assert s[cam]["repeatability_px"] == pytest.approx(noise, rel=0.2)
        # The pooled samples' worst distance: about 2.5 sigma / sqrt(3) of 40.
        assert 1.0 * noise / np.sqrt(3) < s[cam]["accuracy_um"] / s[cam]["factor_um_per_px"] < 4.0 * noise / np.sqrt(3)
    assert s["camera2"]["axis_deg"] == pytest.approx(np.degrees(np.arctan2(G[1, 1], G[1, 0])), abs=0.2)
    # The paper's own test, the plug's line alone, with its own noise.
    assert s["plug_only"]["camera1"]["repeatability_px"] == pytest.approx(0.02, rel=0.2)
    assert s["plug_only"]["camera2"]["repeatability_px"] == pytest.approx(0.02, rel=0.2)
    # A position 0.5 px off is the accuracy.
    bad = position_summary(records(outlier_px=0.5))["camera1"]
    assert bad["accuracy_um"] == pytest.approx(0.5 * 1e6 / np.linalg.norm(G[0]), rel=0.15)
    assert bad["accuracy_um"] > 3 * s["camera1"]["accuracy_um"]


def test_position_figures_of_older_records_and_of_too_few():
    old = records()
    for r in old:
        del r["plug_px"]
    assert "plug_only" not in position_summary(old) and "camera1" in position_summary(old)
    few = records(n=3)
    few[0]["failure"] = "no edge: camera 1: plug edges: too few edge points (3 < 8)"
    s = position_summary(few)
    assert s["n_ok"] == 2 and "camera1" not in s and s["failures"][0].startswith("no edge")
