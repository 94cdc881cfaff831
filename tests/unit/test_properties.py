# SPDX-License-Identifier: LGPL-2.1-or-later
"""Property tests (hypothesis): finiteness, bounds and equivalences on arbitrary data,
including nearly parallel and antiparallel normals and tiny or huge coordinates."""
import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from core import convert
from core.model import ContactModel, dumps, loads
from core.nagata import C_MAX, C_SIDE, C_TANGENTIAL, C_TILT, PHI_NOISE, QuadPatches, TriPatches, normal_edge_c, tangent_edge_c

SETTINGS = settings(max_examples=75, deadline=None, database=None)   # no .hypothesis folder in the tree

coord = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)
vec = st.tuples(coord, coord, coord).map(np.array)
scale = st.sampled_from([1e-200, 1e-60, 1e-8, 1.0, 1e8, 1e60, 1e200])
# how far n1 is from n0 (or from -n0): exactly 0, tiny, or anything
offset = st.one_of(st.just(0.0), st.floats(1e-15, 1e-3), st.floats(1e-3, 2.0))


def unit(v):
    n = np.linalg.norm(v)
    return v / n if n > 0 else v


@st.composite
def edge(draw):
    x0 = draw(vec)
    x1 = x0 + draw(vec) * draw(st.sampled_from([0.0, 1e-9, 1.0]))
    n0 = unit(draw(vec))
    assume(np.linalg.norm(n0) > 0)
    direction = unit(draw(vec))
    sign = draw(st.sampled_from([1.0, -1.0]))
    n1 = unit(sign * n0 + draw(offset) * direction)
    s = draw(scale)
    return x0 * s, x1 * s, n0, n1


def check_bounds(c, d):
    assert np.all(np.isfinite(c))
    size = np.abs(d).max()
    if size == 0:
        assert np.all(c == 0)
        return
    c, d = c / size, d / size          # compare in the edge's own units (no overflow)
    dd = float(d @ d)
    assert np.linalg.norm(c) <= C_MAX * np.sqrt(dd) * (1 + 1e-12)
    assert abs(float(c @ d)) <= dd * (1 + 1e-12)


@SETTINGS
@given(edge())
def test_normal_c_is_finite_bounded_and_solves_its_equations(e):
    x0, x1, n0, n1 = e
    c = normal_edge_c(x0, x1, n0, n1)
    d = x1 - x0
    check_bounds(c, d)
    size = np.abs(d).max()
    assume(size > 0)
    c, d = c / size, d / size
    length = np.linalg.norm(d)
    # outside the rules (no scaling, c not zeroed) the curve meets the normals at right angles
    # (R5's bracket on unit normals; zero normals are R0, c = 0)
    u0, u1 = (n / max(np.linalg.norm(n), 1e-300) for n in (n0, n1))
    turn = np.linalg.norm(np.cross(u0, u1))
    bend = C_TILT * (abs(u0 @ d) + abs(u1 @ d) + length * turn) + C_MAX * length * min(1.0, (turn / PHI_NOISE) ** 2)
    mean = u0 + u1
    mean = mean / max(np.linalg.norm(mean), 1e-300)
    side = np.linalg.norm(c - (c @ mean) * mean)           # R6's part of c
    w = np.cross(mean, d)
    w = w / max(np.linalg.norm(w), 1e-300)
    free = (np.linalg.norm(c) < min(C_MAX * length, bend) * (1 - 1e-9) and abs(c @ d) < (d @ d) * (1 - 1e-9)
            and side < C_TANGENTIAL * length * (1 - 1e-9)
            and (u0 @ d) * (u1 @ d) <= 0                          # R2
            and abs(c @ w) < C_SIDE * length * turn * (1 - 1e-9))  # R7
    if free and np.any(c != 0):
        tol = 1e-11 * (np.linalg.norm(c) + length)
        assert abs(n0 @ c - n0 @ d) <= tol
        assert abs(n1 @ c + n1 @ d) <= tol
    # the reversed edge is the same curve
    np.testing.assert_allclose(normal_edge_c(x1, x0, n1, n0) / size, c, rtol=0, atol=1e-12 * length)


@SETTINGS
@given(edge())
def test_tangent_c_is_finite_and_bounded(e):
    x0, x1, t0, t1 = e
    c = tangent_edge_c(x0, x1, t0, t1)
    check_bounds(c, x1 - x0)


@st.composite
def patch_set(draw, cls):
    k = len(cls.edges)
    P = draw(st.integers(1, 6))
    seed = draw(st.integers(0, 2 ** 31))
    rng = np.random.default_rng(seed)
    corners = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0.0]])[:k]
    nodes = corners + draw(st.floats(0, 0.5)) * rng.normal(size=(P, k, 3))
    spread = draw(st.sampled_from([0.0, 1e-12, 1e-6, 0.3, 3.0]))
    normals = np.array([0, 0, 1.0]) + spread * rng.normal(size=(P, k, 3))
    if draw(st.booleans()):       # some corners antiparallel or nearly so
        flip = rng.random((P, k)) < 0.3
        normals[flip] = -normals[flip] + 1e-9 * rng.normal(size=(int(flip.sum()), 3))
    normals /= np.linalg.norm(normals, axis=-1, keepdims=True)
    s = draw(scale)
    return cls.from_normals(nodes * s, normals), s, rng


def local_points(kind, rng, shape):
    u, v = rng.random(shape), rng.random(shape)
    return (u, u * v) if kind == "tri" else (u, v)


@SETTINGS
@given(st.sampled_from([QuadPatches, TriPatches]).flatmap(patch_set))
def test_evaluation_is_finite_with_unit_or_zero_normals(data):
    p, s, rng = data
    for shape in ((7,), (len(p), 5)):
        u, v = local_points(p.kind, rng, shape)
        x, xu, xv, n = p.evaluate(u, v, derivatives=True)
        for a in (x, xu, xv, n):
            assert np.all(np.isfinite(a))
        length = np.linalg.norm(n, axis=-1)
        assert np.all((np.abs(length - 1) < 1e-12) | (length == 0))
        # the patch stays within a few chord lengths of its nodes (|c| <= 2 |d|)
        centre = p.nodes.mean(axis=1, keepdims=True)
        size = np.abs(p.nodes - centre).max()
        assert np.abs(x - centre).max() <= 4 * size + 1e-300


@SETTINGS
@given(st.sampled_from([QuadPatches, TriPatches]).flatmap(patch_set))
def test_conversions_are_equivalent(data):
    p, s, rng = data
    u, v = local_points(p.kind, rng, (9,))
    x = p.evaluate(u, v)
    tol = 1e-12 * s * 10
    if p.kind == "quad":
        np.testing.assert_allclose(convert.evaluate_tensor_net(convert.quad_to_bezier_net(p), u, v), x,
                                   rtol=0, atol=tol)
        back = convert.quad8_to_quad(convert.quad_to_quad8(p))
    else:
        np.testing.assert_allclose(convert.evaluate_bezier6(convert.tri_to_bezier6(p), u, v), x, rtol=0, atol=tol)
        net = convert.tri_to_tensor_net(p)
        w = np.where(u > 0, v / np.where(u > 0, u, 1), 0)
        np.testing.assert_allclose(convert.evaluate_tensor_net(net, u, w), x, rtol=0, atol=tol)
        back = convert.tri6_to_tri(convert.tri_to_tri6(p))
    np.testing.assert_allclose(back.evaluate(u, v), x, rtol=0, atol=tol)


finite_or_not = st.one_of(st.floats(allow_nan=True, allow_infinity=True, width=64))


@SETTINGS
@given(st.lists(st.tuples(finite_or_not, finite_or_not, finite_or_not), min_size=4, max_size=8),
       st.lists(finite_or_not, min_size=12, max_size=12))
def test_model_round_trip_on_any_floats(nodes, c):
    m = ContactModel(np.array(nodes, dtype=float))
    m.add_patches("quad", [[0, 1, 2, 3]], np.array(c).reshape(1, 4, 3), np.array(c[::-1]).reshape(1, 4, 3), 1)
    text = dumps(m)
    back = loads(text)
    assert dumps(back) == text
    expected = np.where(np.isfinite(m.nodes), m.nodes, np.nan)
    np.testing.assert_array_equal(back.nodes, expected)


def test_subnormal_chords_are_r0():
    """The example hypothesis found: a chord of a few subnormal units, where the scaled-back
    c rounded past the R3 bound; such chords now give c = 0 (R0), longer ones are kept."""
    from core.nagata import MIN_CHORD, normal_edge_c, tangent_edge_c
    x0 = np.zeros(3)
    tiny = np.array([1.5e-323, 4.4e-323, 0.0])
    t0, t1 = np.array([0.0, 1.0, 0.0]), np.array([0.70710678, -0.70710678, 0.0])
    assert np.all(tangent_edge_c(x0, tiny, t0, t1) == 0.0)
    assert np.all(normal_edge_c(x0, tiny, t0, t1) == 0.0)
    small = np.array([MIN_CHORD, 2 * MIN_CHORD, 0.0]) * 4
    c = tangent_edge_c(x0, small, np.array([1.0, 1.0, 0.0]), np.array([1.0, 3.0, 0.0]))
    assert np.any(c != 0.0)
    check_bounds(c, small)
