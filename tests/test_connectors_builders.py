import numpy as np
import pytest

from tasks.builders import panel_layout, panel_prims, plug_prims, socket_prims
from vfi.connectors import CONNECTORS, get_spec
from vfi.geometry import inv


def _solid(prims, p):
    for b in prims:
        local = (inv(b.X) @ np.r_[p, 1.0])[:3]
        if np.all(np.abs(local) < np.asarray(b.half) - 1e-9):
            return True
    return False


def test_standard_dimensions_and_clearance():
    hdmi = get_spec("hdmi")
    assert (hdmi.body_w, hdmi.body_h) == pytest.approx((14.0e-3, 4.55e-3))
    assert hdmi.plug_body_wh == pytest.approx((13.9e-3, 4.45e-3))
    assert hdmi.clearance == pytest.approx((0.05e-3, 0.05e-3))
    assert get_spec("usb-a").plug_body_wh == pytest.approx((12.0e-3, 4.5e-3))
    assert get_spec("rj45").body_w == pytest.approx(0.470 * 25.4e-3, abs=0.01e-3)  # rounded to 0.01 mm
    # The whole opening's rectangle: RJ45's latch slot widens it on one side only.
    rj45 = get_spec("rj45")
    assert rj45.opening_wh[1] > rj45.body_h and rj45.opening_centre[1] == pytest.approx(rj45.opening_wh[1] / 2
                                                                                       - rj45.body_h / 2)
    assert hdmi.opening_centre == pytest.approx((0.0, 0.0)) and hdmi.opening_wh == pytest.approx((14e-3, 4.55e-3))


def test_unknown_type_is_a_clear_error():
    with pytest.raises(ValueError, match="unknown socket type 'vga'.*hdmi"):
        get_spec("vga")


@pytest.mark.parametrize("name", list(CONNECTORS))
def test_socket_geometry(name):
    s = CONNECTORS[name]
    prims = socket_prims(s, *s.cell_mm, s.insertion_depth_mm + 2)
    D, c = s.insertion_depth, s.chamfer
    # The plug's cross-section (every box corner and centre) is free of socket
    # material all the way down to the back stop.
    for b in s.plug:
        for fx, fy in ((0, 0), (-0.45, -0.45), (0.45, 0.45), (-0.45, 0.45), (0.45, -0.45)):
            R = np.array([[np.cos(np.radians(b.angle)), -np.sin(np.radians(b.angle))],
                          [np.sin(np.radians(b.angle)), np.cos(np.radians(b.angle))]])
            x, y = (np.array([b.cx, b.cy]) + R @ np.array([fx * b.w, fy * b.h])) * 1e-3
            for z in np.linspace(-0.01e-3, -(D - 0.05e-3), 12):
                if z > -b.z0 * 1e-3:
                    continue
                assert not _solid(prims, np.array([x, y, z])), (name, b, z)
    # The back stop is solid; material just outside the opening and chamfer.
    assert _solid(prims, np.array([0, 0, -D - 0.5e-3]))
    assert _solid(prims, np.array([s.body_w / 2 + c + 0.2e-3, 0, -0.05e-3]))
    # Lead-in chamfer: 45 deg plane through the body edge at depth c.
    e = s.body_w / 2
    assert not _solid(prims, np.array([e + 0.4 * c, 0, -0.5 * c]))
    assert _solid(prims, np.array([e + 0.6 * c, 0, -0.5 * c]))


SYMMETRY = {"rj45": (True, False), "hdmi": (True, False), "usb-a": (True, False), "usb-c": (True, True),
            "displayport": (False, False)}
"""Whether each opening is symmetric under x -> -x and under y -> -y."""


@pytest.mark.parametrize("name", list(SYMMETRY))
def test_each_opening_has_the_symmetry_of_its_drawing(name):
    """RJ45, HDMI and USB-A mirror across their wide side's middle but not
    top to bottom (the asymmetry Zhang et al. rely on); USB-C mirrors both
    ways, so a half turn maps it onto itself; DisplayPort's one bevel (its
    key) breaks both."""
    s = CONNECTORS[name]
    prims = socket_prims(s, *s.cell_mm, s.insertion_depth_mm + 2)
    xs = np.linspace(-s.body_w / 2 - 1e-3, s.body_w / 2 + 1e-3, 41)
    ys = np.linspace(-s.body_h / 2 - 1.2e-3, s.body_h / 2 + 1.2e-3, 41)
    z = -2.0e-3
    occ = np.array([[_solid(prims, np.array([x, y, z])) for x in xs] for y in ys])
    assert (np.array_equal(occ, occ[:, ::-1]), np.array_equal(occ, occ[::-1, :])) == SYMMETRY[name]
    assert np.array_equal(occ, occ[::-1, ::-1]) == (SYMMETRY[name] == (True, True))


def test_panel_has_every_port():
    types = ["rj45", "hdmi", "usb-a", "hdmi", "usb-a"]
    layout = panel_layout(types, CONNECTORS)
    assert len(layout.centres_mm) == 5
    xs = [c[0] for c in layout.centres_mm]
    assert xs == sorted(xs)
    assert len(panel_prims(layout, CONNECTORS)) > 5 * 10
    assert all(len(plug_prims(CONNECTORS[t])) >= 2 for t in CONNECTORS)
