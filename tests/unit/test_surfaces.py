# SPDX-License-Identifier: LGPL-2.1-or-later
"""Reference surfaces of core.surfaces: hand-computed points, eq. 9 and 10, degenerate points."""
import numpy as np
import pytest

from core.surfaces import SURFACE_KINDS, Cone, Cylinder, Plane, Sphere, Torus, angle_deg, normal_angle_deg

S2 = np.sqrt(0.5)


def close(a, b, tol=1e-14):
    np.testing.assert_allclose(a, b, rtol=0, atol=tol)


def test_plane():
    p = Plane([0, 0, 1.0], [0, 0, 2.0])
    x = np.array([[3.0, 4.0, 2.5], [0, 0, 0]])
    close(p.signed_distance(x), [1.5, -1.0])
    close(p.normal(x), [[0, 0, 1.0]] * 2)
    close(p.foot(x), [[3.0, 4.0, 1.0], [0, 0, 1.0]])
    assert np.all(np.isnan(p.radial_error_percent(x)))      # no radius: undefined
    assert np.all(np.isinf(p.char_radius(x)))


@pytest.mark.parametrize("sense", [1.0, -1.0])
def test_cylinder_hand_points(sense):
    cyl = Cylinder([1.0, 0, 0], [0, 0, 3.0], 2.0, sense)
    x = np.array([[4.0, 0, 5.0], [1.0, 1.5, -2.0], [1.0, 0, 7.0]])   # outside, inside, on the axis
    close(cyl.signed_distance(x), sense * np.array([1.0, -0.5, -2.0]))
    close(cyl.normal(x)[:2], sense * np.array([[1.0, 0, 0], [0, 1.0, 0]]))
    close(cyl.foot(x)[:2], [[3.0, 0, 5.0], [1.0, 2.0, -2.0]])
    close(cyl.radial_error_percent(x), [50.0, -25.0, -100.0])       # outward positive for both senses
    close(cyl.radial_origin(x)[:2], [[1.0, 0, 5.0], [1.0, 0, -2.0]])
    n_axis = cyl.normal(x[2:])
    assert np.all(np.isfinite(n_axis)) and abs(np.linalg.norm(n_axis) - 1) < 1e-15
    assert abs(n_axis[0] @ [0, 0, 1.0]) < 1e-15
    close(cyl.foot(x[2:]), [[1.0, 0, 7.0]] + 2.0 * n_axis * sense)


@pytest.mark.parametrize("sense", [1.0, -1.0])
def test_sphere_hand_points(sense):
    sph = Sphere([0, 1.0, 0], 2.0, sense)
    x = np.array([[0, 1.0, 3.0], [1.0, 1.0, 0], [0, 1.0, 0]])
    close(sph.signed_distance(x), sense * np.array([1.0, -1.0, -2.0]))
    close(sph.normal(x)[:2], sense * np.array([[0, 0, 1.0], [1.0, 0, 0]]))
    close(sph.radial_error_percent(x), [50.0, -50.0, -100.0])
    close(sph.foot(x)[:2], [[0, 1.0, 2.0], [2.0, 1.0, 0]])
    close(sph.radial_origin(x[:2]), [[0, 1.0, 0]] * 2)
    assert np.all(np.isfinite(sph.normal(x[2:])))                    # the centre


@pytest.mark.parametrize("sense", [1.0, -1.0])
def test_torus_hand_points(sense):
    tor = Torus([0, 0, 0.0], [0, 0, 1.0], 3.0, 1.0, sense)
    x = np.array([[5.0, 0, 0], [0, 3.0, 2.0], [1.5, 0, 0], [0, 0, 4.0], [3.0, 0, 0]])
    # outer equator, top of the tube, inner (hyperbolic) side, on the axis, the tube centre
    dist_axis = np.hypot(3.0, 4.0) - 1.0
    close(tor.signed_distance(x), sense * np.array([1.0, 1.0, 0.5, dist_axis, -1.0]))
    close(tor.normal(x)[:3], sense * np.array([[1.0, 0, 0], [0, 0, 1.0], [-1.0, 0, 0]]))
    close(tor.radial_error_percent(x)[:3], [100.0, 100.0, 50.0])
    close(tor.radial_origin(x[:3]), [[3.0, 0, 0], [0, 3.0, 0], [3.0, 0, 0]])
    assert np.all(np.isfinite(tor.normal(x))) and np.all(np.isfinite(tor.radial_error_percent(x)))
    n_axis = tor.normal(x[3:4])[0] * sense
    close(n_axis @ [0, 0, 1.0], 0.8)                    # towards the tube circle, up


@pytest.mark.parametrize("sense", [1.0, -1.0])
def test_cone_hand_points(sense):
    cone = Cone([0, 0, 0.0], [0, 0, 1.0], 1.0, np.pi / 4, sense)
    on = np.array([[2.0, 0, 1.0]])                       # radius 1 + z tan 45
    n_out = np.array([[S2, 0, -S2]])
    close(cone.signed_distance(on), [0.0])
    close(cone.normal(on), sense * n_out)
    # r': from the surface along the normal to the axis
    close(cone.char_radius(on), [2.0 / S2])
    close(cone.radial_origin(on), [[0, 0, 1.0 + 2.0]])
    off = on + 0.1 * n_out
    close(cone.signed_distance(off), sense * np.array([0.1]))
    close(cone.foot(off), on)
    close(cone.radial_error_percent(off), [0.1 / (2.0 / S2) * 100])
    # r' varies along the axis
    z = np.array([0.0, 1.0, 3.0])
    pts = np.stack([1 + z, 0 * z, z], axis=1)
    close(cone.char_radius(pts), (1 + z) / S2)


def test_cone_axis_and_apex_have_no_nan_geometry():
    cone = Cone([0, 0, 0.0], [0, 0, 1.0], 1.0, np.pi / 4)
    axis_pts = np.array([[0, 0, 0.0], [0, 0, 2.0], [0, 0, -1.0], [0, 0, -3.0]])   # -1: the apex
    d = cone.signed_distance(axis_pts)
    n = cone.normal(axis_pts)
    assert np.all(np.isfinite(d)) and np.all(np.isfinite(n))
    close(np.linalg.norm(n, axis=1), 1.0)
    close(d[:2], [-S2, -(S2 + 2 * S2)])
    close(cone.radial_error_percent(axis_pts[:2]), [-100.0, -100.0], 1e-12)
    assert abs(d[2]) < 1e-15
    # at the apex r' is 0 up to rounding; beyond it r' < 0: the radial error is undefined there
    r = cone.radial_error_percent(axis_pts[2:])
    assert not np.isinf(r[0]) and np.isnan(r[1])


def test_negative_semi_angle_cone():
    cone = Cone([0, 0, 0.0], [0, 0, 1.0], 2.0, -np.pi / 6)   # shrinking along the axis
    z = 1.0
    rho = 2.0 - z * np.tan(np.pi / 6)
    x = np.array([[rho, 0, z]])
    close(cone.signed_distance(x), [0.0])
    n = cone.normal(x)[0]
    close(n, [np.cos(np.pi / 6), 0, np.sin(np.pi / 6)])        # outward and up
    close(cone.char_radius(x), [rho / np.cos(np.pi / 6)])


def sample_surface(surface, rng, n):
    """Points of the surface (by its parameters) with their exact outward normals."""
    a, b = rng.uniform(0, 2 * np.pi, n), rng.uniform(-1, 1, n)
    if isinstance(surface, Sphere):
        w = rng.normal(size=(n, 3))
        w /= np.linalg.norm(w, axis=1, keepdims=True)
        return surface.center + surface.radius * w, w
    frame_x = np.cross(surface.axis, [1.0, 0, 0] if abs(surface.axis[0]) < 0.9 else [0, 1.0, 0])
    frame_x /= np.linalg.norm(frame_x)
    frame_y = np.cross(surface.axis, frame_x)
    e = np.cos(a)[:, None] * frame_x + np.sin(a)[:, None] * frame_y
    ax = surface.axis
    if isinstance(surface, Cylinder):
        return surface.center + surface.radius * e + b[:, None] * ax, e
    if isinstance(surface, Cone):
        sa = surface.semi_angle
        rho = surface.radius + b * np.tan(sa)
        n = np.cos(sa) * e - np.sin(sa) * ax
        return surface.center + rho[:, None] * e + b[:, None] * ax, n
    phi = b * np.pi
    n = np.cos(phi)[:, None] * e + np.sin(phi)[:, None] * ax
    return surface.center + surface.major_radius * e + surface.minor_radius * n, n


SURFACES = [Cylinder([0.5, -1, 2], [1.0, 2.0, 2.0], 1.5), Sphere([1.0, 2, 3], 0.7),
            Cone([0, 1.0, 0], [0, 0.6, 0.8], 2.0, 0.4), Cone([0, 0, 0.0], [1.0, 0, 0], 1.0, -0.3),
            Torus([0, 0, 1.0], [0.0, 1.0, 0], 2.0, 0.5), Torus([1.0, 0, 0], [0, 0, 1.0], 1.5, 1.0)]


@pytest.mark.parametrize("surface", SURFACES, ids=lambda s: s.kind)
@pytest.mark.parametrize("sense", [1.0, -1.0])
def test_offsets_along_the_normal_and_seed_equations(surface, sense):
    rng = np.random.default_rng(5)
    surface.sense = sense
    try:
        y, n_out = sample_surface(surface, rng, 300)
        close(surface.signed_distance(y), 0.0, 1e-13)
        close(surface.normal(y), sense * n_out, 1e-13)
        h = rng.uniform(-0.2, 0.2, 300) * (surface.minor_radius if isinstance(surface, Torus) else 0.5)
        x = y + h[:, None] * n_out
        close(surface.signed_distance(x), sense * h, 1e-13)
        close(surface.foot(x), y, 1e-13)
        # eq. 9 written out with the seed's o and r
        o = surface.radial_origin(x)
        r = surface.char_radius(x)
        e9 = (np.sum((x - o) * n_out, axis=1) - r) / r * 100
        close(surface.radial_error_percent(x), e9, 1e-11)
        close(surface.radial_error_percent(x), h / r * 100, 1e-11)
        if isinstance(surface, (Cylinder, Cone)):      # o on the axis
            rel = o - surface.center
            close(np.linalg.norm(np.cross(rel, surface.axis), axis=1), 0.0, 1e-12)
        # eq. 10
        m = n_out + 0.05 * rng.normal(size=n_out.shape)
        m /= np.linalg.norm(m, axis=1, keepdims=True)
        e10 = np.degrees(np.arccos(np.clip(np.sum(m * sense * n_out, axis=1), -1, 1)))
        close(surface.normal_error_deg(x, m), e10, 1e-6)
    finally:
        surface.sense = 1.0


@pytest.mark.parametrize("surface", SURFACES, ids=lambda s: s.kind)
def test_foot_is_the_nearest_point(surface):
    rng = np.random.default_rng(6)
    y, n_out = sample_surface(surface, rng, 20000)
    x = y[:20] + 0.1 * rng.normal(size=(20, 3))
    foot = surface.foot(x)
    nearest = np.linalg.norm(x[:, None] - y[None], axis=-1).min(axis=1)
    dist = np.linalg.norm(x - foot, axis=1)
    assert np.all(dist <= nearest + 1e-12)
    close(dist, np.abs(surface.signed_distance(x)), 1e-13)


def test_angle_deg():
    close(angle_deg(np.array([1.0, 0, 0]), np.array([0, 1.0, 0])), 90.0)
    close(angle_deg(np.array([1.0, 0, 0]), np.array([np.cos(1e-9), np.sin(1e-9), 0])), np.degrees(1e-9), 1e-22)
    assert angle_deg(np.zeros(3), np.array([0, 0, 1.0])) == 0          # unchanged contract
    assert np.isnan(normal_angle_deg(np.zeros(3), np.array([0, 0, 1.0])))  # the error measure's rule
    assert np.isnan(Sphere([0, 0, 0], 1.0).normal_error_deg(np.array([[0, 0, 1.0]]), np.zeros((1, 3))))[0]


def test_kinds_and_params():
    assert set(SURFACE_KINDS) == {"plane", "cylinder", "cone", "sphere", "torus"}
    for s in SURFACES:
        rebuilt = SURFACE_KINDS[s.kind](**s.params())
        x = np.array([[0.3, 0.2, 0.1]])
        close(rebuilt.signed_distance(x), s.signed_distance(x))


def test_nearest_common_point_lands_on_every_surface():
    from core.surfaces import nearest_common_point
    sphere = Sphere([0, 0, 0], 10.0)
    plane = Plane([0, 0, 6.0], [0, 0, 1.0])
    # points near the circle where the plane cuts the sphere (radius 8 at z = 6), moved off
    t = np.linspace(0, 2 * np.pi, 9)
    x = np.stack([8 * np.cos(t), 8 * np.sin(t), 6 + 0 * t], axis=1) + np.array([3e-3, -2e-3, 4e-3])
    y = nearest_common_point(x, [sphere, plane])
    close(sphere.signed_distance(y), 0 * t, 1e-12)
    close(plane.signed_distance(y), 0 * t, 1e-12)
    assert np.linalg.norm(y - x, axis=1).max() < 1e-2
    # one surface: the foot point; tangent surfaces (cylinder touching its tangent plane):
    # the point goes onto both without running along the contact line
    close(nearest_common_point(x, [sphere]), sphere.foot(x), 1e-12)
    cyl = Cylinder([0, 0, 0], [0, 0, 1.0], 5.0)
    touching = Plane([5.0, 0, 0], [1.0, 0, 0])
    p = np.array([[5.0 + 1e-4, 1e-3, 2.0]])
    q = nearest_common_point(p, [cyl, touching])
    assert abs(touching.signed_distance(q)[0]) < 1e-4 and abs(q[0, 2] - 2.0) < 1e-12
    assert np.linalg.norm(q - p) < 2e-3
