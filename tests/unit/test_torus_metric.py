# SPDX-License-Identifier: LGPL-2.1-or-later
"""sizing.toroidal_radius_range: the narrowest and widest toroidal circles of a torus
face, which decide whether one scale of its toroidal angle fits it (has_rule_metric)."""
import math
from types import SimpleNamespace

import pytest

from NagataWB.meshing import sizing


def ext(R, r, v0=None, v1=None):
    return {"major_radius": R, "minor_radius": r, "poloidal_v0": v0, "poloidal_v1": v1,
            "toroidal_angle": 1.0}


def test_a_whole_ring_torus_spans_its_inner_to_outer_equator():
    assert sizing.toroidal_radius_range(ext(10.0, 2.0, -math.pi, math.pi)) == pytest.approx((8.0, 12.0))
    assert sizing.toroidal_radius_range(ext(10.0, 2.0)) == (8.0, 12.0)


def test_a_quarter_fillet_spans_its_own_circles_only():
    # from the outer equator (v = 0, radius R + r) up to the top (v = pi / 2, radius R)
    narrow, wide = sizing.toroidal_radius_range(ext(10.0, 2.0, 0.0, math.pi / 2))
    assert (narrow, wide) == pytest.approx((10.0, 12.0))
    # the inner quarter (pi / 2 to pi): R down to R - r, the outer equator not in it
    assert sizing.toroidal_radius_range(ext(10.0, 2.0, math.pi / 2, math.pi)) == pytest.approx((8.0, 10.0))


def test_a_spindle_thread_root_is_narrow_and_a_face_through_the_axis_narrowest_zero():
    # occt_screw.step's thread root: R 8.25, r 54.87, v from -1.91 to -1.745
    narrow, wide = sizing.toroidal_radius_range(ext(8.25, 54.873718663856, -1.9098, -1.7447))
    assert narrow == pytest.approx(1.24, abs=0.01) and wide == pytest.approx(10.0, abs=0.01)
    # circles of R + r cos v from -10 to +10: through the axis
    assert sizing.toroidal_radius_range(ext(8.25, 54.873718663856, -1.9098, -1.3))[0] == 0.0


def test_only_a_torus_of_about_one_width_takes_the_rule_metric():
    face = SimpleNamespace(Surface=type("Toroid", (), {})())
    steps = {"toroidal": 0.2, "poloidal": 0.1}
    ring = SimpleNamespace(kind="torus", extents=ext(10.0, 2.0, 0.0, math.pi / 2))
    root = SimpleNamespace(kind="torus", extents=ext(8.25, 54.873718663856, -1.9098, -1.7447))
    assert sizing.has_rule_metric(face, ring, steps)
    assert not sizing.has_rule_metric(face, root, steps)
