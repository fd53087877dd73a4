"""The belief over the socket (vfi.belief): fusion against the truth, gating,
contact likelihoods, and the capture decision."""

import numpy as np
import pytest

from vfi.belief import GridBelief

MM, DEG = 1e-3, np.radians(1.0)


def prior():
    return GridBelief.gaussian((0.5 * MM, 0.5 * MM, 1.0 * DEG))


def test_prior_moments_match_its_sigmas():
    b = prior()
    np.testing.assert_allclose(b.mean(), 0.0, atol=1e-9)
    np.testing.assert_allclose(b.std(), [0.5 * MM, 0.5 * MM, 1.0 * DEG], rtol=0.01)


def test_gaussian_fusion_is_the_kalman_update():
    """Prior sigma 0.5 mm, reading 0.2 mm at 0.6 mm: the posterior is the
    product of the two Gaussians (mean 0.6 * 0.25 / 0.29, sigma 0.186 mm)."""
    b = prior()
    r = b.fuse_gaussian("look", (0, 1), [0.6 * MM, -0.3 * MM], [0.2 * MM, 0.2 * MM])
    assert r.accepted and r.reason is None
    w = 0.5 ** 2 / (0.5 ** 2 + 0.2 ** 2)
    np.testing.assert_allclose(b.mean()[:2], [0.6 * MM * w, -0.3 * MM * w], atol=2e-6)
    np.testing.assert_allclose(b.std()[:2], np.sqrt(w) * 0.2 * MM, rtol=0.02)
    np.testing.assert_allclose(b.std()[2], DEG, rtol=0.01)


def test_an_implausible_reading_is_rejected_and_moves_nothing():
    """A look 4 mm off a prior of 0.5 mm (8 sigmas) is refused, with its reason."""
    b = prior()
    p0 = b.p.copy()
    r = b.fuse_gaussian("look", (0, 1), [4.0 * MM, 0.0], [0.1 * MM, 0.1 * MM])
    assert not r.accepted and r.reason == "implausible" and r.d2 > 50
    assert np.array_equal(b.p, p0)


def test_a_non_finite_reading_adds_nothing():
    b = prior()
    p0 = b.p.copy()
    r = b.fuse_gaussian("network", (0, 1, 2), [np.nan, 0.0, 0.0], [MM, MM, DEG])
    assert not r.accepted and r.reason == "non_finite"
    assert np.array_equal(b.p, p0)
    assert r.to_record()["z"] is None


def test_an_outlier_share_lets_a_contact_overrule_a_wrong_look():
    """A look that saw no error (0 mm) where the truth was off, then a stall
    at the look's target (yaw known to 0.2 deg, so the lateral must explain
    it): with the looks' outlier share the belief falls back to the prior's
    spread beyond the capture box; with none it stays squeezed at the box's
    edge, a few hundredths of a mm out."""
    cap = (0.3 * MM, 0.3 * MM, 1.5 * DEG)
    spread = {}
    for share in (0.05, 0.0):
        b = GridBelief.gaussian((0.5 * MM, 0.5 * MM, 0.2 * DEG))
        b.fuse_gaussian("look", (0, 1), [0.0, 0.0], [0.08 * MM, 0.08 * MM], outlier=share)
        assert b.best_target(cap)[1] > 0.95
        b.fuse_stall(np.zeros(3), cap)
        spread[share] = (b.std()[0], b.mass_at(np.zeros(3), (0.25 * MM, 0.25 * MM, cap[2])))
    assert spread[0.05][0] > 0.25 * MM > 0.1 * MM > spread[0.0][0]
    assert spread[0.05][1] < 0.6 < 0.9 < spread[0.0][1]


def test_stall_removes_the_capture_box_and_inside_keeps_only_the_clearance():
    b = prior()
    b.fuse_stall(np.zeros(3), (0.4 * MM, 0.4 * MM, 10 * DEG))
    assert b.mass_at(np.zeros(3), (0.3 * MM, 0.3 * MM, 10 * DEG)) < 0.05
    b = prior()
    b.fuse_inside(np.array([0.2 * MM, 0.0, 0.0]), (0.1 * MM, 0.1 * MM))
    assert b.mass_at(np.array([0.2 * MM, 0.0, 0.0]), (0.16 * MM, 0.16 * MM, 10 * DEG)) > 0.9


def test_best_target_finds_the_truth_from_readings():
    """Noisy readings of a truth at (0.7, -0.4 mm, 1.2 deg) fused one by one:
    the estimate converges and its 95 % capture box covers the truth."""
    rng = np.random.default_rng(3)
    truth = np.array([0.7 * MM, -0.4 * MM, 1.2 * DEG])
    sig = np.array([0.3 * MM, 0.3 * MM, 0.8 * DEG])
    b = GridBelief.gaussian((1.0 * MM, 1.0 * MM, 2.0 * DEG))
    for _ in range(6):
        assert b.fuse_gaussian("network", (0, 1, 2), truth + rng.normal(0, sig), sig).accepted
    t, pm = b.best_target((0.4 * MM, 0.4 * MM, 1.5 * DEG))
    assert np.abs(t - truth)[:2].max() < 0.25 * MM and abs(t[2] - truth[2]) < 0.8 * DEG
    assert pm > 0.95


def test_summary_is_in_record_units():
    s = prior().summary((0.3 * MM, 0.3 * MM, 1.5 * DEG))
    assert s["sigma"][0] == pytest.approx(0.5, rel=0.02) and s["sigma"][2] == pytest.approx(1.0, rel=0.02)
    assert 0 < s["p_capture"] < 1


def test_bad_prior_is_refused():
    with pytest.raises(ValueError, match="positive"):
        GridBelief.gaussian((0.0, 1e-3, 1e-2))


def test_noise_measurement_takes_each_readings_error_against_the_truth():
    """vfi.eval.noise: a look that read 0.3 mm where the truth was at - r =
    0.1 - (-0.15) = 0.25 mm errs by 0.05 mm; a network that asked for -0.6
    at a press whose residual was +0.5 errs by -0.1; wrist-force's first
    press at g = 0 gives the prior's error -r."""
    from vfi.eval.noise import errors

    look = dict(config=dict(policy="vision-force"), approach_residual_mm=[-0.15, 0.0],
                policy_record=dict(readings=[dict(kind="look", z=[0.3, 0.0], at=[0.1, 0.0])]),
                force_residuals=[[0.5, 0.0, 1.0]],
                force_steps=[dict(correction=[-0.6, 0.0, -1.0], probe="corner", lateral_held=False)])
    wrist = dict(config=dict(policy="wrist-force"), force_residuals=[[0.2, -0.1, 0.5]], force_steps=[{}])
    e = errors([look, wrist])
    np.testing.assert_allclose(e["look"], [[0.05, 0.0]])
    np.testing.assert_allclose(e["face"], [[-0.1, 0.0, 0.0]])
    np.testing.assert_allclose(e["wrist"], [[-0.2, 0.1, -0.5]])
    assert e["straight"] == []


def test_a_prior_with_a_tail_lets_a_far_look_through():
    """A look 1 mm off a 0.3 mm prior (3.3 sigmas): a Gaussian prior pulls
    the estimate 0.3 mm back; with a tenth of it three times broader the
    estimate follows the look further, and the yaw, which the look does not
    measure, keeps its spread."""
    est = {}
    for tail in (0.0, 0.1):
        b = GridBelief.gaussian((0.3 * MM, 0.3 * MM, DEG), tail=tail)
        assert b.fuse_gaussian("look", (0, 1), [1.0 * MM, 0.0], [0.2 * MM, 0.2 * MM]).accepted
        est[tail] = b.best_target((0.35 * MM, 0.35 * MM, 2 * DEG))[0][0], b.std()[2]
    assert est[0.0][0] < 0.72 * MM < 0.78 * MM < est[0.1][0]
    assert est[0.1][1] == pytest.approx(GridBelief.gaussian((0.3 * MM, 0.3 * MM, DEG), tail=0.1).std()[2])
    with pytest.raises(ValueError, match="tail"):
        GridBelief.gaussian((MM, MM, DEG), tail=1.0)


def test_the_95_region_covers_draws_from_the_belief_95_times_in_100():
    """A belief's region is calibrated against its own draws: truths drawn
    from the prior, a reading fused, the truth inside the 95 % region
    92-98 % of the time."""
    rng = np.random.default_rng(11)
    sig, r = np.array([0.3 * MM, 0.3 * MM, DEG]), np.array([0.15 * MM, 0.15 * MM])
    hits = []
    for _ in range(200):
        truth = rng.normal(0, sig)
        b = GridBelief.gaussian(tuple(sig), n=(41, 41, 21))
        b.fuse_gaussian("look", (0, 1), truth[:2] + rng.normal(0, r), r)
        hits.append(b.covers(truth))
    assert 0.92 <= np.mean(hits) <= 0.98
    assert not GridBelief.gaussian(tuple(sig)).covers(3.5 * sig)


def test_a_jam_tells_the_side_of_the_yaw_not_its_size():
    """A yaw jam's moment says the plug must turn positive: the belief's
    yaw mass moves to the positive side, its lateral spread is untouched."""
    b = prior()
    lat = b.std()[:2]
    r = b.fuse_side(2, 0.0, +1.0, 0.95, "yaw_jam")
    assert r.accepted
    yaw = b.axes[2]
    p_yaw = b.p.sum(axis=(0, 1))
    assert p_yaw[yaw > 0].sum() / p_yaw[yaw < 0].sum() == pytest.approx(0.95 / 0.05, rel=0.02)
    np.testing.assert_allclose(b.std()[:2], lat, rtol=1e-6)


def test_a_prior_floor_weighs_a_look_the_measured_prior_rules_out():
    """HDMI's measured prior (0.15 mm, a tenth three times broader) and a
    look 1.5 mm or 2.25 mm off (a plug off in the hand, a knocked wrist
    camera): without a floor the look is gated out and the belief stays at
    the wrist pose; with a tenth of the prior spread over +-2.5 mm and the
    mass gate the look is accepted and the best target follows it; the
    floor's grid reaches 2.5 mm, the plain one 1.8 mm."""
    half = (0.4 * MM, 0.4 * MM, 2.5 * DEG)
    plain = GridBelief.gaussian((0.15 * MM, 0.15 * MM, 0.35 * DEG), tail=0.1)
    assert not plain.fuse_gaussian("look", (0, 1), [1.5 * MM, 0.0], [0.15 * MM, 0.1 * MM], 0.07).accepted
    assert abs(plain.best_target(half)[0][0]) < 0.05 * MM and plain.axes[0][-1] == pytest.approx(1.8 * MM)
    floored = GridBelief.gaussian((0.15 * MM, 0.15 * MM, 0.35 * DEG), tail=0.1, floor=0.1,
                                  floor_half=(2.5 * MM, 2.5 * MM, 3 * DEG))
    assert floored.axes[0][-1] == pytest.approx(2.5 * MM) and floored.axes[2][-1] == pytest.approx(4.2 * DEG)
    # Its moments put 2.25 mm (a knocked camera) past the chi-square gate;
    # the mass about the look is the floor's, which is enough.
    far = GridBelief.gaussian((0.15 * MM, 0.15 * MM, 0.35 * DEG), tail=0.1, floor=0.1,
                              floor_half=(2.5 * MM, 2.5 * MM, 3 * DEG))
    assert not far.fuse_gaussian("look", (0, 1), [2.25 * MM, 0.0], [0.15 * MM, 0.1 * MM], 0.07).accepted
    assert far.fuse_gaussian("look", (0, 1), [2.25 * MM, 0.0], [0.15 * MM, 0.1 * MM], 0.07, gate="mass").accepted
    assert far.best_target(half)[0][0] == pytest.approx(2.25 * MM, abs=0.2 * MM)  # its box holds the look
    # Outside the grid there is no mass: rejected by either gate.
    assert not floored.fuse_gaussian("look", (0, 1), [4.0 * MM, 0.0], [0.15 * MM, 0.1 * MM], 0.07, gate="mass").accepted
    assert floored.fuse_gaussian("look", (0, 1), [1.5 * MM, 0.0], [0.15 * MM, 0.1 * MM], 0.07, gate="mass").accepted
    assert floored.best_target(half)[0][0] == pytest.approx(1.5 * MM, abs=0.1 * MM)
    with pytest.raises(ValueError, match="floor"):
        GridBelief.gaussian((MM, MM, DEG), floor=1.0)
