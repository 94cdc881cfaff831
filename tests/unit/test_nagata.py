# SPDX-License-Identifier: LGPL-2.1-or-later
"""Edge curves (normal- and tangent-based, rules R0-R7) and patch sets of core.nagata."""
import numpy as np
import pytest

from core import errors
from core.nagata import (C_MAX, C_SIDE, C_TANGENTIAL, PARALLEL_TOL, QuadPatches, TriPatches, _limit, edge_points,
                         normal_edge_c, tangent_edge_c)


def unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def dot(a, b):
    return np.sum(a * b, axis=-1)


def textbook_c(x0, x1, n0, n1):
    """SEED.md section 2, written out literally."""
    d = x1 - x0
    a = dot(n0, n1)[..., None]
    n0d, n1d = dot(n0, d)[..., None], dot(n1, d)[..., None]
    return ((n0d + a * n1d) * n0 - (a * n0d + n1d) * n1) / (1 - a * a)


def random_rotation(rng):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def generic_edges(rng, n):
    """Edges whose normals are well apart and tilt towards each other by similar angles
    (no rule applies: R6 would cap the bulge along the chord of a lopsided arc)."""
    x0 = rng.normal(size=(n, 3))
    x1 = x0 + rng.normal(size=(n, 3))
    d = x1 - x0
    base = unit(np.cross(d, rng.normal(size=(n, 3))))
    b = unit(d)
    # normals tilted against / along the chord: a convex arc, n0.d < 0 < n1.d
    t0 = rng.uniform(0.1, 0.6, n)[:, None]
    t1 = t0 * rng.uniform(0.9, 1.1, n)[:, None]
    n0 = unit(base - t0 * b + 0.2 * rng.normal(size=(n, 3)) * 0.1)
    n1 = unit(base + t1 * b + 0.2 * rng.normal(size=(n, 3)) * 0.1)
    # (and whose c has no more than R6's part off the mean normal)
    c = textbook_c(x0, x1, n0, n1)
    mean = unit(n0 + n1)
    side = np.linalg.norm(c - dot(c, mean)[:, None] * mean, axis=1)
    keep = side < 0.9 * C_TANGENTIAL * np.linalg.norm(d, axis=1)
    return x0[keep], x1[keep], n0[keep], n1[keep]


def test_generic_data_match_textbook_formula_and_orthogonality():
    rng = np.random.default_rng(10)
    x0, x1, n0, n1 = generic_edges(rng, 2000)
    c = normal_edge_c(x0, x1, n0, n1)
    ref = textbook_c(x0, x1, n0, n1)
    d = x1 - x0
    # the rules do not fire on these data: the result is the formula
    assert np.all(np.abs(dot(c, d)) <= dot(d, d))
    assert np.all(np.linalg.norm(ref, axis=1) <= C_MAX * np.linalg.norm(d, axis=1))
    np.testing.assert_allclose(c, ref, rtol=0, atol=1e-12 * np.abs(ref).max())
    np.testing.assert_allclose(dot(n0, c), dot(n0, d), atol=1e-13)
    np.testing.assert_allclose(dot(n1, c), -dot(n1, d), atol=1e-13)
    # minimum norm: c lies in the plane of the two normals
    np.testing.assert_allclose(dot(c, unit(np.cross(n0, n1))), 0, atol=1e-13)


def test_curve_is_orthogonal_to_the_end_normals():
    rng = np.random.default_rng(11)
    x0, x1, n0, n1 = generic_edges(rng, 200)
    c = normal_edge_c(x0, x1, n0, n1)
    d = x1 - x0
    np.testing.assert_allclose(dot(d - c, n0), 0, atol=1e-13)    # x'(0)
    np.testing.assert_allclose(dot(d + c, n1), 0, atol=1e-13)    # x'(1)


def test_normals_need_not_be_unit():
    rng = np.random.default_rng(12)
    x0, x1, n0, n1 = generic_edges(rng, 50)
    scale = rng.uniform(0.1, 10, (50, 1))
    np.testing.assert_allclose(normal_edge_c(x0, x1, n0 * scale, n1 / scale),
                               normal_edge_c(x0, x1, n0, n1), atol=1e-13)


def test_reversed_edge_gives_the_same_curve():
    rng = np.random.default_rng(13)
    x0, x1, n0, n1 = generic_edges(rng, 500)
    np.testing.assert_allclose(normal_edge_c(x1, x0, n1, n0), normal_edge_c(x0, x1, n0, n1),
                               rtol=0, atol=1e-14)


def circle_arc(radius, half_angle, rotation=None, centre=None):
    """End points, outward normals and unit tangents of a circular arc, and its exact c."""
    cs, sn = np.cos(half_angle), np.sin(half_angle)
    x0 = radius * np.array([cs, -sn, 0.0])
    x1 = radius * np.array([cs, sn, 0.0])
    n0, n1 = np.array([cs, -sn, 0.0]), np.array([cs, sn, 0.0])
    t0, t1 = np.array([sn, cs, 0.0]), np.array([-sn, cs, 0.0])
    c_exact = np.array([-2 * radius * sn * np.tan(half_angle), 0.0, 0.0])
    if rotation is not None:
        x0, x1, n0, n1, t0, t1, c_exact = (rotation @ v for v in (x0, x1, n0, n1, t0, t1, c_exact))
    if centre is not None:
        x0, x1 = x0 + centre, x1 + centre
    return x0, x1, n0, n1, t0, t1, c_exact


def test_circle_arc_is_reproduced_by_both_constructions():
    rng = np.random.default_rng(14)
    for _ in range(200):
        rot = random_rotation(rng)
        half = rng.uniform(0.01, 0.8)
        radius = rng.uniform(0.1, 10)
        centre = rng.normal(size=3)
        x0, x1, n0, n1, t0, t1, exact = circle_arc(radius, half, rot, centre)
        cn = normal_edge_c(x0, x1, n0, n1)
        ct = tangent_edge_c(x0, x1, t0, t1)
        size = radius + np.abs(centre).max()      # the magnitude of the rounded coordinates
        np.testing.assert_allclose(ct, cn, rtol=0, atol=4e-15 * size)
        np.testing.assert_allclose(cn, exact, rtol=0, atol=5e-15 * size + 1e-15 * radius / half)
        # in the arc's own frame the data are exact to rounding: agreement to 1e-15
        x0, x1, n0, n1, t0, t1, exact = circle_arc(radius, half)
        cn = normal_edge_c(x0, x1, n0, n1)
        np.testing.assert_allclose(tangent_edge_c(x0, x1, t0, t1), cn, rtol=0, atol=1e-15 * radius)
        np.testing.assert_allclose(cn, exact, rtol=0, atol=2e-15 * radius)


def test_tangent_curve_end_derivatives_follow_the_tangents():
    rng = np.random.default_rng(15)
    n = 500
    t0 = unit(rng.normal(size=(n, 3)))
    t1 = unit(t0 + rng.uniform(0.1, 1.5) * unit(rng.normal(size=(n, 3))))
    p, q = rng.uniform(0.1, 2, (n, 1)), rng.uniform(0.1, 2, (n, 1))
    x0 = rng.normal(size=(n, 3))
    x1 = x0 + p * t0 + q * t1          # a chord inside the cone of the tangents
    c = tangent_edge_c(x0, x1, t0, t1)
    d = x1 - x0
    keep = np.abs(dot(c, d)) < dot(d, d)  # R3 not involved
    keep &= np.linalg.norm(c, axis=1) < C_MAX * np.linalg.norm(d, axis=1)
    assert keep.mean() > 0.5
    start, end = (d - c)[keep], (d + c)[keep]
    assert np.all(np.linalg.norm(np.cross(start, t0[keep]), axis=1) <= 1e-12 * np.linalg.norm(start, axis=1))
    assert np.all(np.linalg.norm(np.cross(end, t1[keep]), axis=1) <= 1e-12 * np.linalg.norm(end, axis=1))
    assert np.all(dot(start, t0[keep]) > 0) and np.all(dot(end, t1[keep]) > 0)
    np.testing.assert_allclose(start, 2 * p[keep] * t0[keep], atol=1e-12)


def test_tangent_rules():
    x0, x1 = np.zeros(3), np.array([1.0, 0, 0])
    ex, ey = np.array([1.0, 0, 0]), np.array([0, 1.0, 0])
    assert np.all(tangent_edge_c(x0, x1, ex, ex) == 0)                 # a straight CAD edge
    assert np.all(tangent_edge_c(x0, x1, ex, -ex) == 0)                # antiparallel
    assert np.all(tangent_edge_c(x0, x1, unit(ex + ey), unit(ex + 2 * ey)) == 0)   # S / loop
    assert np.all(tangent_edge_c(x0, x0, ex, ey) == 0)                 # coincident nodes
    c = tangent_edge_c(x0, x1, unit(ex + ey), unit(ex - ey))           # a 90 degree arc
    np.testing.assert_allclose(c, [0, -1.0, 0], atol=1e-15)


@pytest.mark.parametrize("angle", [1e-3, 1e-5, 1e-7, 1e-8, 1e-9, 1e-10, 1e-11, 1e-12])
def test_nearly_parallel_normals(angle):
    """Finite and bounded always; accurate to rounding on exactly represented data, and
    within the problem's own condition (rounding of the data / angle) once rotated."""
    half = angle / 2
    x0, x1, n0, n1, _, _, exact = circle_arc(1.0, half)
    c = normal_edge_c(x0, x1, n0, n1)
    if angle > 1.01 * PARALLEL_TOL:
        np.testing.assert_allclose(c, exact, rtol=1e-14, atol=1e-300)
    elif angle < 0.99 * PARALLEL_TOL:
        assert np.all(c == 0)           # R1: the true c is below 1e-18 here
    else:                               # at the switch: either is right
        assert np.all(c == 0) or np.allclose(c, exact, rtol=1e-14, atol=1e-300)
    rng = np.random.default_rng(16)
    d_len = 2 * np.sin(half)
    for _ in range(20):
        rot = random_rotation(rng)
        x0, x1, n0, n1, _, _, exact = circle_arc(1.0, half, rot, rng.normal(size=3))
        c = normal_edge_c(x0, x1, n0, n1)
        assert np.all(np.isfinite(c))
        assert np.linalg.norm(c) <= 1.01 * d_len
        assert np.linalg.norm(c - exact) <= 1e-15 / angle + 1e-12 * d_len
    # inclined chords: any chord, normals a tiny angle apart
    n = 2000
    x0 = rng.normal(size=(n, 3))
    x1 = x0 + rng.normal(size=(n, 3))
    n0 = unit(rng.normal(size=(n, 3)))
    n1 = unit(n0 + angle * unit(np.cross(n0, rng.normal(size=(n, 3)))))
    c = normal_edge_c(x0, x1, n0, n1)
    d = np.linalg.norm(x1 - x0, axis=1)
    assert np.all(np.isfinite(c))
    assert np.all(np.linalg.norm(c, axis=1) <= 1.01 * d)


def test_degenerate_inputs():
    x0, x1 = np.zeros(3), np.array([1.0, 0, 0])
    ez = np.array([0, 0, 1.0])
    assert np.all(normal_edge_c(x0, x0, ez, unit(np.array([1.0, 0, 1]))) == 0)   # R0
    assert np.all(normal_edge_c(x0, x1, ez, np.zeros(3)) == 0)                   # R0, zero normal
    assert np.all(normal_edge_c(x0, x1, ez, [np.nan, 0, 1]) == 0)                # R0, NaN
    assert np.all(normal_edge_c(x0, x1, ez, ez) == 0)                            # R1, parallel
    assert np.all(normal_edge_c(x0, x1, ez, -ez) == 0)                           # R1, antiparallel


def test_r2_an_s_curve_keeps_the_arc_that_misses_both_tangent_planes_alike():
    """R2: normals tilting the same way along the chord ask for an S; c keeps only its
    part along the mean normal, whose end tangents miss the two tangent planes by the same
    angle (a straight edge, the foam-extend rule, misses one by n0.b)."""
    x0, x1 = np.zeros(3), np.array([1.0, 0, 0])
    n0, n1 = unit(np.array([0.3, 0, 1])), unit(np.array([0.5, 0, 1]))
    c = normal_edge_c(x0, x1, n0, n1)
    mean = unit(n0 + n1)
    np.testing.assert_allclose(c, (c @ mean) * mean, atol=1e-15)
    assert c @ mean == pytest.approx(((n0 - n1) @ (x1 - x0)) / np.linalg.norm(n0 + n1), rel=1e-12)
    d = x1 - x0
    miss0 = n0 @ (d - c)                     # x'(0) = d - c
    miss1 = n1 @ (d + c)                     # x'(1) = d + c
    assert miss0 == pytest.approx(miss1, rel=1e-12)
    assert abs(miss0) < 0.9 * max(abs(n0 @ d), abs(n1 @ d))
    # the reversed edge is the same curve
    np.testing.assert_allclose(normal_edge_c(x1, x0, n1, n0), c, atol=1e-15)


def test_r7_caps_the_sideways_bulge_of_twisted_normals():
    """R7: normals that turn across the chord (a twisted surface) and tilt along it by
    slightly different amounts; the minimum-norm c puts their difference over the small
    turn sideways, here 0.17 |d|, and R7 caps it at C_SIDE |d| sin(phi).  The part along
    the mean normal and the part along the chord are kept."""
    x0, x1 = np.zeros(3), np.array([1.0, 0, 0])
    n0 = unit(np.array([-0.002, 0.0, 1.0]))
    n1 = unit(np.array([0.006, -0.02, 1.0]))
    raw = textbook_c(x0, x1, n0, n1)
    mean = unit(n0 + n1)
    w = unit(np.cross(mean, x1 - x0))
    assert abs(raw @ w) > 0.15
    c = normal_edge_c(x0, x1, n0, n1)
    turn = np.linalg.norm(np.cross(n0, n1))
    assert abs(c @ w) == pytest.approx(C_SIDE * turn, rel=1e-9)
    assert c @ mean == pytest.approx(raw @ mean, rel=1e-9)
    chord = unit(np.cross(w, mean))
    assert c @ chord == pytest.approx(raw @ chord, rel=1e-9)
    # an arc and a helix have no sideways part: untouched
    for pitch in (0.0, 0.4):
        a, b = np.array([np.cos(-0.2), np.sin(-0.2), -pitch]), np.array([np.cos(0.2), np.sin(0.2), pitch])
        na, nb = a * [1, 1, 0], b * [1, 1, 0]
        np.testing.assert_allclose(normal_edge_c(a, b, na, nb), textbook_c(a, b, unit(na), unit(nb)), atol=1e-14)


def _bumps(x, y):
    """Height of two Gaussian humps over 100 x 60 (the pattern of models.bspline_sheet),
    with its first and second derivatives: z, zx, zy, zxx, zxy, zyy."""
    out = np.zeros((6,) + np.shape(x))
    for a, cx, cy, r2 in ((12.0, 25.0, 18.0, 400.0), (-9.6, 75.0, 42.0, 300.0)):
        dx, dy = x - cx, y - cy
        g = a * np.exp(-(dx * dx + dy * dy) / r2)
        out += np.array([g, -2 * dx / r2 * g, -2 * dy / r2 * g, (4 * dx * dx / r2 ** 2 - 2 / r2) * g,
                         4 * dx * dy / r2 ** 2 * g, (4 * dy * dy / r2 ** 2 - 2 / r2) * g])
    return out


class _BumpsReference:
    """core.errors reference for the graph of _bumps: feet by Newton on the squared distance."""

    @staticmethod
    def point_normal(x, y):
        z, zx, zy = _bumps(x, y)[:3]
        n = np.stack([-zx, -zy, np.ones_like(z)], axis=-1)
        return np.stack([x, y, z], axis=-1), unit(n)

    def deviation(self, p, n):
        x, y = p[..., 0].copy(), p[..., 1].copy()
        for _ in range(6):
            z, zx, zy, zxx, zxy, zyy = _bumps(x, y)
            r = p[..., 2] - z
            gx, gy = (x - p[..., 0]) - r * zx, (y - p[..., 1]) - r * zy
            hxx, hxy, hyy = 1 + zx * zx - r * zxx, zx * zy - r * zxy, 1 + zy * zy - r * zyy
            det = hxx * hyy - hxy * hxy
            x, y = x - (hyy * gx - hxy * gy) / det, y - (hxx * gy - hxy * gx) / det
        foot, nf = self.point_normal(x, y)
        cos = np.clip(dot(unit(n), nf), -1.0, 1.0)
        return dot(p - foot, nf), np.full(x.shape, np.nan), np.degrees(np.arccos(cos))


def test_free_form_patches_converge_as_the_square_of_their_size():
    """On a smooth free-form surface (two humps, a saddle between them) the worst patch's
    normal error must fall about four times when the structured grid's spacing halves.
    Before R2 kept the arc and R7 capped the sideways bulge it fell 2.1 times for quads
    (0.76 to 0.37 deg) and 3.1 for triangles (1.10 to 0.36), and on the pipeline's
    unstructured triangles of models.bspline_sheet not at all."""
    ref = _BumpsReference()
    worst = {}
    for n in (40, 80):
        xs, ys = np.meshgrid(np.linspace(0, 100, n + 1), np.linspace(0, 60, int(0.6 * n) + 1), indexing="ij")
        x, normals = ref.point_normal(xs.ravel(), ys.ravel())
        idx = np.arange(xs.size).reshape(xs.shape)
        quads = np.stack([idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]], axis=-1).reshape(-1, 4)
        tris = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
        for cls, conn in ((QuadPatches, quads), (TriPatches, tris)):
            e = errors.measure(cls.from_normals(x[conn], normals[conn]), ref)
            worst[cls.kind, n] = float(e.max_normal_deg.max())
    for kind in ("quad", "tri"):
        assert worst[kind, 40] / worst[kind, 80] > 3.5, worst
    assert worst["quad", 80] < 0.06 and worst["tri", 80] < 0.15, worst


def test_nearly_antiparallel_normals_are_capped():
    rng = np.random.default_rng(17)
    n = 2000
    x0 = rng.normal(size=(n, 3))
    x1 = x0 + rng.normal(size=(n, 3))
    n0 = unit(rng.normal(size=(n, 3)))
    eps = 10.0 ** rng.uniform(-12, -2, (n, 1))
    n1 = unit(-n0 + eps * unit(rng.normal(size=(n, 3))))
    c = normal_edge_c(x0, x1, n0, n1)
    d = x1 - x0
    assert np.all(np.isfinite(c))
    assert np.all(np.linalg.norm(c, axis=1) <= C_MAX * np.linalg.norm(d, axis=1) * (1 + 1e-12))
    assert np.all(np.abs(dot(c, d)) <= dot(d, d) * (1 + 1e-12))


def test_fold_back_is_prevented():
    # the end normal turned past the chord's perpendicular: |c.d| > |d|^2 before the rules
    x0, x1 = np.zeros(3), np.array([1.0, 0, 0])
    n0 = np.array([-np.sin(0.3), 0, np.cos(0.3)])
    n1 = np.array([np.sin(1.9), 0, np.cos(1.9)])
    raw = textbook_c(x0, x1, n0, n1)
    assert abs(raw @ (x1 - x0)) > 1.0
    c = normal_edge_c(x0, x1, n0, n1)
    assert abs(c @ (x1 - x0)) <= 1.0
    assert abs(c[1]) < 1e-15                 # still in the plane of the normals
    t = np.linspace(0, 1, 101)
    deriv = (x1 - x0 - c)[None] + 2 * c[None] * t[:, None]
    assert np.all(deriv @ (x1 - x0) >= -1e-14)


def test_r3_scales_a_fold_back_without_turning_it():
    # R3 alone (R6 caps a fold back of normal-based curves before it)
    d = np.array([[1.0, 0.0, 0.0]])
    c = np.array([[-1.5, 0.7, 0.2]])
    limited = _limit(c, d)
    np.testing.assert_allclose(abs(limited @ d[0]), 1.0, rtol=1e-14)
    np.testing.assert_allclose(unit(limited), unit(c), atol=1e-14)


def test_r6_caps_the_bulge_along_the_chord_of_lopsided_normals():
    """R6: a triangle of gmsh_capot.brep (public gmsh benchmark, Bezier face 5) beside a
    CAD edge that lies 0.04 mm off the face: the node normals turn by 1.1 degrees over
    the 2.6 mm edge (0, 2), but tilt against it 0.0004 rad at one end and 0.018 rad at
    the other.  The minimum-norm c was 0.9 |d|, mostly along the chord, and its end
    tangent 63 degrees off the chord folded the patch at that corner (normal 179 degrees
    off).  R6 keeps c's part along the mean normal and caps the rest at C_TANGENTIAL |d|."""
    nodes = np.array([[-821.6996889359103, -152.5378768116145, 510.33946497025534],
                      [-820.2346445149271, -152.72851414175454, 512.4121660555999],
                      [-821.0677611604912, -150.3998399645076, 511.71379425261875]])
    normals = np.array([[-0.8148096549390315, -0.1237243714640297, 0.5663722328327608],
                        [-0.8064361204472301, -0.1164555575022614, 0.5797403615109596],
                        [-0.8066982378638076, -0.11271735785766014, 0.5801144285957865]])
    x0, x1, n0, n1 = nodes[0], nodes[2], normals[0], normals[2]
    d = x1 - x0
    raw = textbook_c(x0, x1, n0, n1)
    assert np.linalg.norm(raw) > 0.85 * np.linalg.norm(d)
    c = normal_edge_c(x0, x1, n0, n1)
    mean = unit(n0 + n1)
    side = c - (c @ mean) * mean
    assert np.linalg.norm(side) == pytest.approx(C_TANGENTIAL * np.linalg.norm(d), rel=1e-12)
    assert c @ mean == pytest.approx(raw @ mean, rel=1e-9)
    # the patch no longer folds: its normal stays within 2 degrees of the flat triangle's
    p = TriPatches.from_normals(nodes[None], normals[None])
    g = np.linspace(0, 1, 21)
    u, v = (a.ravel() for a in np.meshgrid(g, g))
    keep = v <= u
    _, _, _, n = p.evaluate(u[keep], v[keep], derivatives=True)
    flat = unit(np.cross(nodes[1] - nodes[0], nodes[2] - nodes[0]))
    assert np.degrees(np.arccos(np.clip(n[0] @ flat, -1, 1))).max() < 2.0


def test_edge_points():
    x0, x1 = np.array([[0.0, 0, 0]]), np.array([[2.0, 0, 0]])
    c = np.array([[0.0, -1.0, 0]])
    p = edge_points(x0, x1, c, np.array([0, 0.5, 1]))
    np.testing.assert_allclose(p[0], [[0, 0, 0], [1, 0.25, 0], [2, 0, 0]], atol=1e-15)


# ---------------------------------------------------------------- patches
def cylinder_grid(nc, na, radius=1.0, angle=np.pi / 2, height=2.0):
    th = np.linspace(0, angle, nc + 1)
    z = np.linspace(0, height, na + 1)
    T, Z = np.meshgrid(th, z, indexing="ij")
    pts = np.stack([radius * np.cos(T), radius * np.sin(T), Z], axis=-1)
    nrm = np.stack([np.cos(T), np.sin(T), 0 * T], axis=-1)
    return pts, nrm


def grid_quads(pts, nrm):
    """Quads of a structured grid, nodes counter-clockwise seen from the normal side."""
    i, j = np.meshgrid(np.arange(pts.shape[0] - 1), np.arange(pts.shape[1] - 1), indexing="ij")
    i, j = i.ravel(), j.ravel()
    corners = [(i, j), (i + 1, j), (i + 1, j + 1), (i, j + 1)]
    nodes = np.stack([pts[a, b] for a, b in corners], axis=1)
    normals = np.stack([nrm[a, b] for a, b in corners], axis=1)
    return nodes, normals


def sphere_quads(n, radius=1.0):
    th = np.linspace(0.3, 1.3, n + 1)
    ph = np.linspace(0.1, 1.2, n + 1)
    T, F = np.meshgrid(th, ph, indexing="ij")
    nrm = np.stack([np.sin(T) * np.cos(F), np.sin(T) * np.sin(F), np.cos(T)], axis=-1)
    # (theta, phi) with theta polar: d/dtheta x d/dphi is outward
    return grid_quads(radius * nrm, nrm)


def random_quads(rng, P):
    nodes, normals = sphere_quads(4)
    k = rng.integers(0, len(nodes), P)
    nodes = nodes[k] + 0.02 * rng.normal(size=(P, 4, 3))
    normals = unit(normals[k] + 0.05 * rng.normal(size=(P, 4, 3)))
    return QuadPatches.from_normals(nodes, normals)


def random_tris(rng, P):
    nodes, normals = sphere_quads(4)
    k = rng.integers(0, len(nodes), P)
    nodes = nodes[k][:, :3] + 0.02 * rng.normal(size=(P, 3, 3))
    normals = unit(normals[k][:, :3] + 0.05 * rng.normal(size=(P, 3, 3)))
    return TriPatches.from_normals(nodes, normals)


def power_basis_eval(p, u, v):
    """Direct evaluation of SEED.md's formulas with the coefficient names of the seed."""
    x, c = p.nodes, p.c
    u, v = u[..., None], v[..., None]
    if p.kind == "tri":
        x1, x2, x3 = x[:, None, 0], x[:, None, 1], x[:, None, 2]
        c1, c2, c3 = c[:, None, 0], c[:, None, 1], c[:, None, 2]
        return (x1 + (x2 - x1 - c1) * u + (x3 - x2 + c1 - c3) * v + (c3 - c1 - c2) * u * v
                + c1 * u * u + c2 * v * v)
    x1, x2, x3, x4 = (x[:, None, i] for i in range(4))
    c1, c2, c3, c4 = (c[:, None, i] for i in range(4))
    return (x1 + (x2 - x1 - c1) * u + (x4 - x1 - c4) * v
            + (x1 - x2 + x3 - x4 + c1 - c2 - c3 + c4) * u * v + c1 * u * u + c4 * v * v
            + (c3 - c1) * u * u * v + (c2 - c4) * u * v * v)


def local_points(kind, shape, rng):
    u, v = rng.random(shape), rng.random(shape)
    if kind == "tri":
        v = u * v
    return u, v


@pytest.mark.parametrize("make", [random_quads, random_tris])
def test_evaluate_matches_seed_formula_shared_and_per_patch(make):
    rng = np.random.default_rng(20)
    p = make(rng, 5000)     # more than one evaluation block
    for shape in ((13,), (len(p), 7)):
        u, v = local_points(p.kind, shape, rng)
        if len(shape) == 1:
            ref = power_basis_eval(p, np.broadcast_to(u, (len(p), 13)), np.broadcast_to(v, (len(p), 13)))
        else:
            ref = power_basis_eval(p, u, v)
        x, xu, xv, n = p.evaluate(u, v, derivatives=True)
        assert x.shape == xu.shape == xv.shape == n.shape == ref.shape
        np.testing.assert_allclose(x, ref, atol=1e-14)
        np.testing.assert_allclose(p.evaluate(u, v), ref, atol=1e-14)
        x2, n2 = p.position_normal(u, v)
        np.testing.assert_allclose(x2, ref, atol=1e-14)
        np.testing.assert_allclose(n2, n, atol=1e-15)
        np.testing.assert_allclose(np.linalg.norm(n, axis=-1), 1, atol=1e-14)
        cross = np.cross(xu, xv)
        np.testing.assert_allclose(n, cross / np.linalg.norm(cross, axis=-1, keepdims=True), atol=1e-14)


@pytest.mark.parametrize("make", [random_quads, random_tris])
@pytest.mark.parametrize("block", [1, 7, 40])
def test_blocking_over_patches_and_points(make, block, monkeypatch):
    """Blocks smaller than a patch's points, than all patches, and uneven ones."""
    import core.nagata
    rng = np.random.default_rng(28)
    p = make(rng, 13)
    ref_u, ref_v = local_points(p.kind, (len(p), 11), rng)
    expect = p.evaluate(ref_u, ref_v, derivatives=True)
    expect_shared = p.evaluate(ref_u[0], ref_v[0], derivatives=True)
    monkeypatch.setattr(core.nagata, "BLOCK_POINTS", block)
    for got, want in zip(p.evaluate(ref_u, ref_v, derivatives=True), expect):
        np.testing.assert_allclose(got, want, atol=1e-15)
    for got, want in zip(p.evaluate(ref_u[0], ref_v[0], derivatives=True), expect_shared):
        np.testing.assert_allclose(got, want, atol=1e-15)
    np.testing.assert_allclose(p.position_normal(ref_u, ref_v)[1], expect[3], atol=1e-15)
    np.testing.assert_allclose(p.evaluate(ref_u[0], ref_v[0]), expect_shared[0], atol=1e-15)


@pytest.mark.parametrize("make", [random_quads, random_tris])
def test_derivatives_against_finite_differences(make):
    rng = np.random.default_rng(21)
    p = make(rng, 300)
    u, v = local_points(p.kind, (len(p), 5), rng)
    u, v = 0.1 + 0.8 * u, 0.05 + 0.8 * v * 0.9
    h = 1e-6
    _, xu, xv, _ = p.evaluate(u, v, derivatives=True)
    fu = (p.evaluate(u + h, v) - p.evaluate(u - h, v)) / (2 * h)
    fv = (p.evaluate(u, v + h) - p.evaluate(u, v - h)) / (2 * h)
    np.testing.assert_allclose(xu, fu, atol=1e-8)
    np.testing.assert_allclose(xv, fv, atol=1e-8)


def test_patch_edges_are_the_edge_curves():
    rng = np.random.default_rng(22)
    t = np.linspace(0, 1, 17)
    one, zero = np.ones_like(t), np.zeros_like(t)
    q = random_quads(rng, 200)
    quad_edges = {(0, 1): (t, zero), (1, 2): (one, t), (3, 2): (t, one), (0, 3): (zero, t)}
    for k, (i, j) in enumerate(q.edges):
        u, v = quad_edges[(i, j)]
        np.testing.assert_allclose(q.evaluate(u, v), edge_points(q.nodes[:, i], q.nodes[:, j], q.c[:, k], t),
                                   atol=1e-14)
    tr = random_tris(rng, 200)
    tri_edges = {(0, 1): (t, zero), (1, 2): (one, t), (0, 2): (t, t)}
    for k, (i, j) in enumerate(tr.edges):
        u, v = tri_edges[(i, j)]
        np.testing.assert_allclose(tr.evaluate(u, v),
                                   edge_points(tr.nodes[:, i], tr.nodes[:, j], tr.c[:, k], t), atol=1e-14)


def test_corners_and_flat_patches():
    rng = np.random.default_rng(23)
    q = random_quads(rng, 50)
    x = q.evaluate(np.array([0, 1, 1, 0.0]), np.array([0, 0, 1, 1.0]))
    np.testing.assert_allclose(x, q.nodes, atol=1e-15)
    tr = random_tris(rng, 50)
    x = tr.evaluate(np.array([0, 1, 1.0]), np.array([0, 0, 1.0]))
    np.testing.assert_allclose(x, tr.nodes, atol=1e-15)
    flat = TriPatches(tr.nodes, np.zeros_like(tr.c))
    u, v = local_points("tri", (9,), rng)
    lin = (tr.nodes[:, None, 0] * (1 - u)[:, None] + tr.nodes[:, None, 1] * (u - v)[:, None]
           + tr.nodes[:, None, 2] * v[:, None])
    np.testing.assert_allclose(flat.evaluate(u, v), lin, atol=1e-15)


def test_neighbours_share_their_edges_without_gap():
    """A cylinder quad mesh, its triangle split, and the two side by side: every shared
    edge is the same curve from both sides, whatever direction each side runs it."""
    pts, nrm = cylinder_grid(3, 2)
    nodes, normals = grid_quads(pts, nrm)
    q = QuadPatches.from_normals(nodes, normals)
    t = np.linspace(0, 1, 33)
    one, zero = np.ones_like(t), np.zeros_like(t)
    # quad (i, j) edge 23 is quad (i+1, j) edge 14, both from node (i+1, j) to (i+1, j+1)
    a = q.evaluate(one, t)[:-2]          # quads of i = 0, 1 (ravel order i major, na = 2)
    b = q.evaluate(zero, t)[2:]
    np.testing.assert_allclose(a, b, atol=1e-15)
    # triangles sharing a quad's edge 12 but running it backwards (node 2 -> node 1)
    tri_nodes = np.stack([nodes[:, 1], nodes[:, 0], nodes[:, 0] + [0, 0, -1]], axis=1)
    tri_norm = np.stack([normals[:, 1], normals[:, 0], normals[:, 0]], axis=1)
    tr = TriPatches.from_normals(tri_nodes, tri_norm)
    np.testing.assert_allclose(tr.evaluate(t, zero), q.evaluate(t[::-1], zero), atol=1e-15)
    # a random-normal mesh: gaps only from rounding
    rng = np.random.default_rng(24)
    pts = rng.normal(size=(5, 4, 3)) * 0.1 + np.stack(np.meshgrid(np.arange(5), np.arange(4), [0.0],
                                                                   indexing="ij"), -1)[:, :, 0]
    nrm = unit(rng.normal(size=(5, 4, 3)) * 0.2 + [0, 0, 1])
    nodes, normals = grid_quads(pts, nrm)
    q = QuadPatches.from_normals(nodes, normals)
    a = q.evaluate(one, t)[:-3]
    b = q.evaluate(zero, t)[3:]
    np.testing.assert_allclose(a, b, atol=1e-14)


def test_normal_orientation_follows_counter_clockwise_nodes():
    for nodes, normals in (sphere_quads(5), grid_quads(*cylinder_grid(4, 3))):
        q = QuadPatches.from_normals(nodes, normals)
        u, v = local_points("quad", (25,), np.random.default_rng(25))
        _, n = q.position_normal(u, v)
        corners = q.position_normal(np.array([0, 1, 1, 0.0]), np.array([0, 0, 1, 1.0]))[1]
        assert np.all(np.sum(corners * normals, axis=-1) > 0.999)
        assert np.all(np.sum(n * normals.mean(axis=1, keepdims=True), axis=-1) > 0.9)
        # the two triangles of each quad, (1, 2, 3) and (1, 3, 4), are counter-clockwise too
        for sel in ([0, 1, 2], [0, 2, 3]):
            tr = TriPatches.from_normals(nodes[:, sel], normals[:, sel])
            cn = tr.position_normal(np.array([0, 1, 1.0]), np.array([0, 0, 1.0]))[1]
            assert np.all(np.sum(cn * normals[:, sel], axis=-1) > 0.999)


def test_quad_on_a_circle_matches_the_seed_table():
    # one quad per 90/n degrees: max radial error at mid-element, (1 - cos a)^2 / (2 cos a)
    for n, table in ((2, 3.13587e-3), (4, 1.88219e-4), (10, 4.76611e-6)):
        pts, nrm = cylinder_grid(n, 1)
        q = QuadPatches.from_normals(*grid_quads(pts, nrm))
        x = q.evaluate(np.array([0.5]), np.array([0.5]))
        err = np.hypot(x[..., 0], x[..., 1]) - 1
        alpha = np.pi / 4 / n
        np.testing.assert_allclose(err, (1 - np.cos(alpha)) ** 2 / (2 * np.cos(alpha)), rtol=1e-9)
        np.testing.assert_allclose(err, table, rtol=2e-5)


def test_tiny_and_huge_coordinates_give_unit_normals():
    rng = np.random.default_rng(26)
    base = random_quads(rng, 100)
    u, v = local_points("quad", (6,), rng)
    _, n_ref = base.position_normal(u, v)
    for scale in (1e-150, 1e-80, 1e80, 1e150):
        q = QuadPatches.from_normals(base.nodes * scale, base.normals)
        np.testing.assert_allclose(q.c / scale, base.c, rtol=1e-13, atol=1e-14)
        x, n = q.position_normal(u, v)
        assert np.all(np.isfinite(x)) and np.all(np.isfinite(n))
        np.testing.assert_allclose(n, n_ref, atol=1e-12)


def test_singular_patch_gives_zero_normal_not_nan():
    nodes = np.array([[[0, 0, 0], [1, 0, 0], [1, 0, 0], [0, 0, 0.0]]])   # collapsed quad
    q = QuadPatches(nodes, np.zeros((1, 4, 3)))
    x, xu, xv, n = q.evaluate(np.array([0.3, 0.6]), np.array([0.2, 0.9]), derivatives=True)
    assert np.all(np.isfinite(n)) and np.all(n == 0)


def test_bad_input_is_refused_with_a_message():
    q = QuadPatches(np.zeros((2, 4, 3)), np.zeros((2, 4, 3)))
    with pytest.raises(ValueError, match="QuadPatches"):
        QuadPatches(np.zeros((2, 3, 3)), np.zeros((2, 3, 3)))
    with pytest.raises(ValueError, match="not finite"):
        QuadPatches(np.full((2, 4, 3), np.nan), np.zeros((2, 4, 3)))
    with pytest.raises(ValueError, match=r"\(2, K\)"):
        q.evaluate(np.zeros((3, 4)), np.zeros((3, 4)))
    with pytest.raises(ValueError, match="shape"):
        q.evaluate(np.zeros(4), np.zeros(5))
    with pytest.raises(ValueError, match="from_normals"):
        TriPatches.from_normals(np.zeros((2, 3, 3)), np.zeros((2, 4, 3)))


def test_empty_sets_and_subsets():
    q = QuadPatches(np.zeros((0, 4, 3)), np.zeros((0, 4, 3)))
    x, xu, xv, n = q.evaluate(np.array([0.5]), np.array([0.5]), derivatives=True)
    assert x.shape == (0, 1, 3) and n.shape == (0, 1, 3)
    rng = np.random.default_rng(27)
    p = random_tris(rng, 10)
    sub = p.subset(slice(2, 5))
    # (equal to rounding: BLAS may block a subset's products differently)
    np.testing.assert_allclose(sub.evaluate(np.array([0.5]), np.array([0.25])),
                               p.evaluate(np.array([0.5]), np.array([0.25]))[2:5], rtol=0, atol=1e-13)
    assert sub.normals.shape == (3, 3, 3)


def test_r5_nearly_parallel_normals_with_a_rounding_tilt_stay_straight():
    """R5: a cylinder generator (gmsh_Top.brep face 293) whose end node took the mean
    normal of a tangent blend, 3e-7 rad off along the axis: the minimum-norm c was
    (2.1, 1.8, 1.4) on a 5.3 mm chord, a fold across the patch; capped, |c| is below
    1e-4 of the chord (a bulge of 1e-4 mm on the 1 mm cylinder).  An arc keeps its
    exact c, and so do normals that turn by more than PHI_NOISE."""
    x0 = np.array([-80.33874674, -65.1712977, 4.16172254])
    x1 = np.array([-80.33874638, -59.88248203, 4.16172277])
    n0 = np.array([-5.45241815e-01, 3.18798730e-07, 8.38278810e-01])
    n1 = np.array([-0.54524218, -0.0, 0.83827857])
    c = normal_edge_c(x0, x1, n0, n1)
    assert np.linalg.norm(c) < 1e-4 * np.linalg.norm(x1 - x0)
    for phi in (1e-6, 0.3, 1.5, 2.2):
        a = np.array([np.cos(-phi / 2), np.sin(-phi / 2), 0.0])
        b = np.array([np.cos(phi / 2), np.sin(phi / 2), 0.0])
        assert np.linalg.norm(normal_edge_c(a, b, a, b)) == pytest.approx(
            np.linalg.norm(b - a) * np.tan(phi / 2), rel=1e-12)
