import numpy as np
import pytest

from vfi.perception.edges import EdgeError, check_frame, fit_edge, fit_line, fit_linear_factor, pair_centre


def bar_image(x_left, x_right, tilt=0.0, h=120, w=160, dark=60.0, bright=190.0, noise=2.0, seed=0):
    """A dark vertical bar with anti-aliased, slightly tilted edges."""
    rng = np.random.default_rng(seed)
    v = np.arange(h)[:, None]
    u = np.arange(w)[None, :] + 0.5  # pixel centres
    xl = x_left + tilt * v
    xr = x_right + tilt * v
    inside = np.clip(np.minimum(u + 0.5, xr) - np.maximum(u - 0.5, xl), 0, 1)
    img = bright + (dark - bright) * inside + rng.normal(0, noise, (h, w))
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def test_subpixel_line_fit_recovers_edges():
    for x0 in (50.13, 50.5, 50.87):
        img = bar_image(x0, x0 + 40.0, tilt=0.01)
        left = fit_edge(img, (30, 10, 75, 110), polarity=+1)
        right = fit_edge(img, (70, 10, 115, 110), polarity=-1)
        # Pixel index i covers [i, i + 1): the edge at x sits at index x - 0.5.
        expect = x0 - 0.5 + 0.01 * 60
        assert left.u_at(60) == pytest.approx(expect, abs=0.02)
        assert right.u_at(60) == pytest.approx(expect + 40.0, abs=0.02)
        assert left.a == pytest.approx(0.01, abs=0.001)
        assert pair_centre(left, right, 60) == pytest.approx(expect + 20.0, abs=0.02)


def test_line_fit_rejects_outliers_and_needs_points():
    rng = np.random.default_rng(0)
    v = np.arange(50.0)
    u = 10 + 0.02 * v + rng.normal(0, 0.05, 50)
    u[::10] += 5.0
    line = fit_line(np.column_stack([u, v]))
    assert line.b == pytest.approx(10, abs=0.05) and line.n == 45
    with pytest.raises(EdgeError, match="too few"):
        fit_line(np.column_stack([u[:5], v[:5]]))


def test_blank_and_saturated_windows_are_refused():
    with pytest.raises(EdgeError, match="blank"):
        check_frame(np.full((100, 100), 128, np.uint8), (0, 0, 50, 50))
    with pytest.raises(EdgeError, match="saturated"):
        check_frame(np.full((100, 100), 255, np.uint8), (0, 0, 50, 50))
    with pytest.raises(EdgeError, match="too few"):
        fit_edge(np.full((100, 100), 128, np.uint8), (0, 0, 50, 50), polarity=+1)
    with pytest.raises(EdgeError, match="outside"):
        fit_edge(np.full((100, 100), 128, np.uint8), (90, 0, 150, 50), polarity=+1)


def test_linear_factor_fit():
    px = np.linspace(-6, 6, 13)
    m = 3.2e-4 * px + 1e-6 * np.sin(px)
    k, c, acc = fit_linear_factor(px, m)
    assert k == pytest.approx(3.2e-4, rel=1e-3) and acc < 2e-6
    with pytest.raises(ValueError, match="at least 3"):
        fit_linear_factor([1, 1, 1], [0, 0, 0])
