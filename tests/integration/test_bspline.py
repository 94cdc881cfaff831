# SPDX-License-Identifier: LGPL-2.1-or-later
"""The numpy B-spline/NURBS evaluator (NagataWB.verification.bspline) against FreeCAD's own
Surface.value/getDN/normal/curvature, and the vectorised FaceReference against the
FreeCAD path and against exact distances: on the U-channel's B-spline faces (rational
and not), exact rational periodic surfaces (sphere, torus from toNurbs), a random
non-uniform NURBS, a periodic B-spline and a rational Bezier surface."""
import math
import os

import numpy as np
import pytest

from conftest import SHARED_CAD
from fc import Part, Vector

from NagataWB.verification import bspline
from NagataWB.verification.verify import FaceReference

RTOL = 1e-9
UCHANNEL = os.path.join(SHARED_CAD, "uchannel1_default.step")
DERIVATIVES = ((1, 0), (0, 1), (2, 0), (1, 1), (0, 2))


@pytest.fixture(scope="module")
def uchannel_faces():
    if not os.path.exists(UCHANNEL):
        pytest.skip("uchannel1_default.step not in shared/cad")
    faces = [f for f in Part.read(UCHANNEL).Faces if bspline.supports(f.Surface)]
    assert len(faces) == 9          # all B-splines; recognition finds a plane and 2 cylinders
    return faces


def random_nurbs(seed=3):
    """Degree (3, 2), non-uniform knots with a double interior knot, random weights."""
    rng = np.random.default_rng(seed)
    nu, nv = 7, 5
    poles = [[Vector(10.0 * i + rng.uniform(-2, 2), 8.0 * j + rng.uniform(-2, 2), rng.uniform(-5, 5))
              for j in range(nv)] for i in range(nu)]
    weights = [[float(rng.uniform(0.5, 2.0)) for _ in range(nv)] for _ in range(nu)]
    s = Part.BSplineSurface()
    s.buildFromPolesMultsKnots(poles, [4, 1, 2, 4], [3, 1, 1, 3], [0.0, 1.3, 2.0, 5.0], [-1.0, 0.2, 0.9, 2.0],
                               False, False, 3, 2, weights)
    return s


def periodic_bspline():
    """A closed tube-like surface, periodic in u (degree 3), open in v (degree 2)."""
    nu, nv = 6, 4
    poles = [[Vector((5 + j) * math.cos(2 * math.pi * i / nu), (4 + 0.5 * j) * math.sin(2 * math.pi * i / nu),
                     3.0 * j + math.sin(i)) for j in range(nv)] for i in range(nu)]
    s = Part.BSplineSurface()
    s.buildFromPolesMultsKnots(poles, [1] * (nu + 1), [3, 1, 3], [0.0, 0.5, 1.0, 2.0, 2.5, 3.0, 4.0],
                               [0.0, 1.0, 2.0], True, False, 3, 2)
    assert s.isUPeriodic() and not s.isVPeriodic()
    return s


def rational_bezier():
    rng = np.random.default_rng(5)
    b = Part.BezierSurface()
    b.increase(3, 2)
    for i in range(4):
        for j in range(3):
            b.setPole(i + 1, j + 1, Vector(4.0 * i, 3.0 * j, float(rng.uniform(-1, 1))))
            b.setWeight(i + 1, j + 1, float(rng.uniform(0.6, 1.8)))
    return b


def fc_derivatives(surface, u, v):
    value = np.array([tuple(surface.value(a, b)) for a, b in zip(u, v)])
    ders = [np.array([tuple(surface.getDN(a, b, du, dv)) for a, b in zip(u, v)]) for du, dv in DERIVATIVES]
    return [value] + ders


def sample(surface, n, rng, outside=0.0):
    u0, u1, v0, v1 = surface.bounds()
    u = rng.uniform(u0 - outside * (u1 - u0), u1 + outside * (u1 - u0), n)
    v = rng.uniform(v0, v1, n)
    return u, v


def assert_agrees(ours, theirs):
    """Each derivative order within RTOL of the largest value of that order."""
    for order, idx in ((0, [0]), (1, [1, 2]), (2, [3, 4, 5])):
        scale = max(np.abs(theirs[i]).max() for i in idx)
        for i in idx:
            err = np.abs(ours[i] - theirs[i]).max()
            assert err <= RTOL * scale, (order, i, err, scale)


def check_surface(surface, rng, n=60, outside=0.0):
    ev = bspline.NurbsSurface.from_freecad(surface)
    u, v = sample(surface, n, rng, outside)
    ours = ev.evaluate(u, v, 2)
    assert_agrees(ours, fc_derivatives(surface, u, v))
    # the unit normal and the principal curvatures, signed against Surface.normal
    normal, degenerate = bspline.unit_normals(ours[1], ours[2], np.median(np.linalg.norm(np.cross(ours[1], ours[2]), axis=1)))
    assert not degenerate.any()
    fc_normal = np.array([tuple(surface.normal(a, b)) for a, b in zip(u, v)])
    assert np.abs(normal - fc_normal).max() <= RTOL
    kmax, kmin = bspline.principal_curvatures(*ours[1:], normal)
    fc_max = np.array([surface.curvature(a, b, "Max") for a, b in zip(u, v)])
    fc_min = np.array([surface.curvature(a, b, "Min") for a, b in zip(u, v)])
    scale = max(np.abs(fc_max).max(), np.abs(fc_min).max(), 1e-300)
    assert np.abs(kmax - fc_max).max() <= 1e-8 * scale
    assert np.abs(kmin - fc_min).max() <= 1e-8 * scale
    return ev


def test_uchannel_faces_evaluate_as_freecad(uchannel_faces):
    rng = np.random.default_rng(1)
    rational = 0
    for face in uchannel_faces:
        ev = check_surface(face.Surface, rng)
        rational += ev.rational
    assert rational == 4        # the four bend faces are rational of degree (2, 5)


def test_random_rational_nurbs_evaluates_as_freecad():
    s = random_nurbs()
    ev = check_surface(s, np.random.default_rng(2), n=100)
    assert ev.rational and ev.periods == (None, None)


def test_sphere_and_torus_nurbs_rational_periodic():
    rng = np.random.default_rng(4)
    sphere = Part.makeSphere(10).toNurbs().Faces[0].Surface
    torus = Part.makeTorus(10, 2).toNurbs().Faces[0].Surface
    for s, periods in ((sphere, (True, False)), (torus, (True, True))):
        ev = bspline.NurbsSurface.from_freecad(s)
        assert ev.rational
        assert tuple(p is not None for p in ev.periods) == periods
        # away from the sphere's poles (no normal there); u outside one period too
        u0, u1, v0, v1 = s.bounds()
        u = rng.uniform(u0 - 3 * (u1 - u0), u1 + 2 * (u1 - u0), 80)
        v = rng.uniform(v0, v1, 80) if periods[1] else rng.uniform(v0 + 0.05, v1 - 0.05, 80)
        assert_agrees(ev.evaluate(u, v, 2), fc_derivatives(s, u, v))


def test_periodic_bspline_wraps_like_freecad():
    s = periodic_bspline()
    ev = check_surface(s, np.random.default_rng(6), outside=1.5)
    assert ev.periods[0] == pytest.approx(s.UPeriod()) and ev.periods[1] is None


def test_rational_bezier_read_from_its_own_poles():
    b = rational_bezier()
    ev = check_surface(b, np.random.default_rng(7))
    assert ev.rational and ev.degrees == (3, 2)


def test_copy_check_catches_a_wrong_reading():
    s = random_nurbs()
    ev = bspline.NurbsSurface.from_freecad(s)
    ev.check_against(s)
    bad = bspline.NurbsSurface(ev.poles, ev.weights, ev.knots[0] * 1.01, ev.knots[1], *ev.degrees)
    with pytest.raises(bspline.BSplineError, match="differs from FreeCAD"):
        bad.check_against(s)


def test_bad_arrays_are_refused_with_a_message():
    with pytest.raises(bspline.BSplineError, match="u knots: 5 knots for 3 poles of degree 2"):
        bspline.NurbsSurface(np.zeros((3, 2, 3)), None, [0, 0, 0, 1, 1], [0, 0, 1, 1], 2, 1)
    with pytest.raises(bspline.BSplineError, match="poles"):
        bspline.NurbsSurface(np.zeros((3, 2)), None, [0, 0, 0, 1, 1, 1], [0, 0, 1, 1], 2, 1)


# ---------------------------------------------------------------- FaceReference

def off_surface_points(face, rng, rows=12, per_row=9, offset=0.3):
    u0, u1, v0, v1 = face.ParameterRange
    u = rng.uniform(u0, u1, (rows, per_row))
    v = rng.uniform(v0, v1, (rows, per_row))
    x = np.array([[tuple(face.valueAt(a, b) + face.normalAt(a, b) * float(rng.uniform(-offset, offset)))
                   for a, b in zip(ru, rv)] for ru, rv in zip(u, v)])
    n = rng.normal(size=x.shape)
    return x, n / np.linalg.norm(n, axis=2)[..., None]


def test_face_reference_fast_path_agrees_with_freecad_path(uchannel_faces):
    rng = np.random.default_rng(8)
    for face in uchannel_faces:
        size = face.BoundBox.DiagonalLength
        x, n = off_surface_points(face, rng)
        for flip in (False, True):
            fast = FaceReference(face, flip=flip)
            slow = FaceReference(face, flip=flip, vectorise=False)
            assert fast.vectorised and not slow.vectorised
            d1, r1, a1 = fast.deviation(x, n)
            d2, r2, a2 = slow.deviation(x, n)
            assert np.abs(d1 - d2).max() <= RTOL * size
            assert np.abs(a1 - a2).max() <= 1e-6          # degrees
            # the FreeCAD path takes each row's radius at its first point: compare there
            both = np.isfinite(r2[:, 0])
            assert np.array_equal(np.isfinite(r1[:, 0]), both)
            assert np.allclose(r1[both, 0], r2[both, 0], rtol=1e-7, atol=1e-12)
            # the sign follows face orientation and flip
            assert np.sign(d1[np.abs(d1) > 1e-6]).tolist() == np.sign(d2[np.abs(d1) > 1e-6]).tolist()


def test_face_reference_radius_per_point_is_freecads_at_the_foot(uchannel_faces):
    rng = np.random.default_rng(9)
    bend = [f for f in uchannel_faces if bspline.NurbsSurface.from_freecad(f.Surface).rational][0]
    ref = FaceReference(bend)
    x, _ = off_surface_points(bend, rng, rows=1, per_row=40)
    u, v, foot, normal, rmin = ref.foot(x[0])
    S = bend.Surface
    fc_r = np.array([1.0 / max(abs(S.curvature(a, b, "Max")), abs(S.curvature(a, b, "Min"))) for a, b in zip(u, v)])
    assert np.allclose(rmin, fc_r, rtol=1e-8)
    fc_n = np.array([tuple(bend.normalAt(a, b)) for a, b in zip(u, v)])   # orientation applied
    assert np.abs(normal - fc_n).max() <= RTOL


@pytest.mark.parametrize("vectorise", [True, False], ids=["numpy", "freecad"])
def test_face_reference_finds_the_foot_on_the_right_turn_of_a_thread(vectorise):
    """A thread's flank is long and narrow, its turns a pitch apart: a square start grid
    sent points to the next turn's foot (1.7 mm off patches lying on the face of an M6
    screw); the grid is spread by the face's lengths on the surface instead."""
    from NagataWB import models
    face = models.thread_flank()
    rng = np.random.default_rng(11)
    u0, u1, v0, v1 = face.ParameterRange
    u = rng.uniform(u0, u1, (30, 6))
    v = rng.uniform(v0, v1, (30, 6))
    offset = rng.uniform(-0.02, 0.02, u.shape)
    x = np.array([[tuple(face.valueAt(a, b) + face.normalAt(a, b) * float(o)) for a, b, o in zip(ru, rv, ro)]
                  for ru, rv, ro in zip(u, v, offset)])
    ref = FaceReference(face, vectorise=vectorise)
    assert ref.vectorised == vectorise
    nu, nv = ref.grid_shape
    assert nu > 10 * nv
    d, _, _ = ref.deviation(x, np.zeros_like(x))
    assert np.abs(d - offset).max() <= 1e-7


def exact_distance_cases():
    sphere = Part.makeSphere(10).toNurbs().Faces[0]
    torus = Part.makeTorus(10, 2).toNurbs().Faces[0]
    return [("sphere", sphere, lambda x: np.linalg.norm(x, axis=-1) - 10.0, 10.0),
            ("torus", torus, lambda x: np.hypot(np.hypot(x[..., 0], x[..., 1]) - 10.0, x[..., 2]) - 2.0, 2.0)]


@pytest.mark.parametrize("name,face,distance,radius", exact_distance_cases(), ids=["sphere", "torus"])
def test_face_reference_exact_across_seams_and_poles(name, face, distance, radius):
    """Closed periodic faces: points on both sides of the seam and near the sphere's poles
    have their exact distance (the seam is no boundary; no start on a pole)."""
    rng = np.random.default_rng(10)
    x, n = off_surface_points(face, rng, rows=40, per_row=10, offset=0.5)
    ref = FaceReference(face)
    assert ref.vectorised
    d, r, _ = ref.deviation(x, n)
    assert np.abs(d - distance(x)).max() <= 1e-9 * radius
    # smallest radius of curvature: the sphere's, the torus' minor one
    assert np.allclose(d / r * 100.0, radius, rtol=1e-7)


def test_sphere_pole_foot_has_freecads_normal_and_no_radius():
    face = Part.makeSphere(10).toNurbs().Faces[0]
    ref = FaceReference(face)
    pts = np.array([[0.0, 0.0, 10.2], [0.0, 0.0, -9.9]])
    _, v, foot, normal, rmin = ref.foot(pts)
    assert np.allclose(np.abs(v), math.pi / 2)
    assert np.allclose(normal, [[0, 0, 1], [0, 0, -1]], atol=1e-12)
    assert np.all(np.isinf(rmin))
    d, radial, _ = ref.deviation(pts[:, None, :], normal[:, None, :])
    assert np.allclose(d[:, 0], [0.2, -0.1])
    assert np.all(np.isnan(radial))


def test_a_degenerate_foot_takes_the_normal_from_inside_the_face():
    """At a pole the normal is the limit of S_u x S_v from inside the face, not OCC's
    normal there, which at the collapsed cusp corners of gmsh's U_Joint_2.stp was the
    opposite one (patches that did not fold measured at 180 deg): OCC's is turned over
    here, and the foot's normal is still the outward one."""
    face = Part.makeSphere(10).toNurbs().Faces[0]
    ref = FaceReference(face)

    class Reversed:
        """The surface, its normal turned over (as OCC's at that cusp corner)."""
        def __init__(self, surface):
            self._surface = surface

        def normal(self, u, v):
            return -self._surface.normal(u, v)

        def __getattr__(self, name):
            return getattr(self._surface, name)
    ref.surface = Reversed(ref.surface)
    pts = np.array([[0.0, 0.0, 10.2], [0.0, 0.0, -9.9]])
    _, v, _, normal, _ = ref.foot(pts)
    assert np.allclose(np.abs(v), math.pi / 2)
    assert np.allclose(normal, [[0, 0, 1], [0, 0, -1]], atol=1e-5)


def test_a_patch_point_without_normal_is_not_measured_at_180_degrees():
    """A patch normal that is zero (the collapsed side of a quad [P, B, C, P]) has no
    error to judge: NaN, which the measures skip, on both paths; with a -0.0 among its
    components atan2 made it 180 deg (gmsh's U_Joint_2.stp, faces that did not fold)."""
    face = Part.makeSphere(10).toNurbs().Faces[0]
    x = np.array([[[6.0, 0.0, 8.0], [0.0, 6.0, 8.0]]])
    n = np.array([[[0.0, -0.0, 0.0], [0.0, 0.6, 0.8]]])
    for vectorise in (True, False):
        _, _, normal = FaceReference(face, vectorise=vectorise).deviation(x, n)
        assert np.isnan(normal[0, 0]) and normal[0, 1] < 1e-6, (vectorise, normal)


def numpy_path_distances_are_exact(face, seed):
    """Points off the face (10 rows of 6) and their deviation on the numpy path, whose
    distances are checked against OCC's exact ones: (x, n, (d, radial, normal))."""
    ref = FaceReference(face)
    assert ref.vectorised
    x, n = off_surface_points(face, np.random.default_rng(seed), rows=10, per_row=6, offset=0.2)
    deviation = ref.deviation(x, n)
    exact = np.array([face.distToShape(Part.Vertex(Vector(*p)))[0] for p in x.reshape(-1, 3)])
    assert np.abs(np.abs(deviation[0].ravel()) - exact).max() <= RTOL * face.BoundBox.DiagonalLength
    return x, n, deviation


def revolutions():
    """Faces of revolution of each kind of profile that takes the numpy path, about a
    tilted axis off the origin, over part of a turn and a whole one."""
    bs = Part.BSplineCurve()
    bs.interpolate([Vector(5, 0, 0), Vector(6, 1, 3), Vector(5.5, 0, 6), Vector(7, -1, 9)])
    periodic = Part.BSplineCurve()
    periodic.interpolate([Vector(8 + 2 * math.cos(a), 0.5 * math.sin(2 * a), 2 * math.sin(a))
                          for a in np.linspace(0, 2 * math.pi, 7)[:-1]], PeriodicFlag=True)
    arc = Part.ArcOfCircle(Part.Circle(Vector(3, 0, 2), Vector(0.2, 1, 0.1), 4.0), 0.3, 2.0)
    ellipse = Part.Ellipse(Vector(12, 0, 0), Vector(9, 0, 1.5), Vector(9, 0, 0))   # in the xz plane
    line = Part.LineSegment(Vector(4, 0, -2), Vector(7, 1, 5))
    location, axis = Vector(0.5, -0.3, 0.2), Vector(0.1, 0.05, 1).normalize()
    out = []
    for curve, turn in ((bs, math.pi), (periodic, 2 * math.pi), (arc, 1.5), (ellipse, 2 * math.pi),
                        (line, 2 * math.pi)):
        surface = Part.SurfaceOfRevolution(curve, location, axis)
        out.append(surface.toShape(0.2, 0.2 + turn, curve.FirstParameter, curve.LastParameter))
    return out


@pytest.mark.parametrize("k", range(5))
def test_revolutions_evaluate_as_freecad_and_take_the_numpy_path(k):
    """A SurfaceOfRevolution of a B-spline (open, periodic), arc, ellipse or line: its
    profile evaluated with numpy and turned in closed form gives FreeCAD's point and
    derivatives to second order, and the feet of points off it FreeCAD's distances
    (the FreeCAD path cost 0.1 to 0.25 ms a point, this one some 15 us)."""
    face = revolutions()[k]
    surface = face.Surface
    assert type(surface).__name__ == "SurfaceOfRevolution" and bspline.supports(surface)
    ev = bspline.from_freecad(surface, box=face.ParameterRange)
    rng = np.random.default_rng(20 + k)
    u0, u1, v0, v1 = face.ParameterRange
    u, v = rng.uniform(u0, u1, 60), rng.uniform(v0, v1, 60)
    assert_agrees(ev.evaluate(u, v, 2), fc_derivatives(surface, u, v))
    x, n, (d1, r1, a1) = numpy_path_distances_are_exact(face, 13)
    # (the FreeCAD path stops after fewer Gauss-Newton steps: 3e-5 deg apart on the ellipse)
    d2, r2, a2 = FaceReference(face, vectorise=False).deviation(x, n)
    assert np.abs(a1 - a2).max() <= 1e-4
    both = np.isfinite(r2[:, 0])
    assert np.allclose(r1[both, 0], r2[both, 0], rtol=1e-5)


def test_other_surfaces_keep_the_freecad_path():
    curve = Part.BSplineCurve()
    curve.interpolate([Vector(5, 0, 0), Vector(6, 0, 3), Vector(5.5, 0, 6)])
    base = Part.SurfaceOfExtrusion(curve, Vector(0, 1, 0))
    face = Part.OffsetSurface(base, 0.5).toShape(0.0, 1.0, 0.0, 4.0)
    assert type(face.Surface).__name__ == "OffsetSurface"
    ref = FaceReference(face)
    assert not ref.vectorised
    x, n = off_surface_points(face, np.random.default_rng(11), rows=3, per_row=4, offset=0.1)
    d, r, a = ref.deviation(x, n)
    assert d.shape == (3, 4) and np.all(np.abs(d) <= 0.1 + 1e-9)


def torus_quad_model(face, n=6):
    """Quads over part of the torus face, nodes and normals exact, as ContactModel face 1."""
    from core.model import ContactModel
    from core.nagata import QuadPatches
    us = np.linspace(0.3, 1.5, n + 1)
    vs = np.linspace(0.2, 1.4, n + 1)
    nodes = np.array([[tuple(face.valueAt(a, b)) for b in vs] for a in us])
    normals = np.array([[tuple(face.normalAt(a, b)) for b in vs] for a in us])
    quads = [[(i, j), (i + 1, j), (i + 1, j + 1), (i, j + 1)] for i in range(n) for j in range(n)]
    qn = np.array([[nodes[a] for a in q] for q in quads])
    qnormals = np.array([[normals[a] for a in q] for q in quads])
    patches = QuadPatches.from_normals(qn, qnormals)
    model = ContactModel(nodes.reshape(-1, 3))
    conn = [[a * (n + 1) + b for a, b in q] for q in quads]
    model.add_patches("quad", conn, qnormals, patches.c, 1)
    return model


def test_measure_face_takes_the_vector_search_on_vectorised_faces():
    from core.errors import measure
    from NagataWB.verification import verify
    face = Part.makeTorus(10, 2).toNurbs().Faces[0]
    model = torus_quad_model(face)
    fast = FaceReference(face)
    per_kind, maxima = verify.measure_face(model, 1, fast, freeform=True)
    # the shorter search with warm starts finds the default search's maxima (started cold)
    default = measure(model.patches("quad", 1), FaceReference(face, remember=False))
    assert maxima["max_normal_deg"] == pytest.approx(float(default.max_normal_deg.max()), rel=1e-4)
    assert np.all(per_kind["quad"].max_normal_deg >= 0.95 * default.max_normal_deg)
    assert np.all(per_kind["quad"].max_normal_deg <= default.max_normal_deg * (1 + 1e-6))
    # and what verify.VECTOR_SEARCH asks for, cold (the search path may differ in a last digit)
    short = measure(model.patches("quad", 1), FaceReference(face, remember=False), **verify.VECTOR_SEARCH)
    assert np.allclose(per_kind["quad"].max_normal_deg, short.max_normal_deg, rtol=1e-3, atol=1e-12)
    # the FreeCAD path keeps the coarse search; on exact nodes and normals of a torus both
    # find the same error field, so the coarse maximum is no larger
    slow = FaceReference(face, vectorise=False)
    _, slow_maxima = verify.measure_face(model, 1, slow, freeform=True)
    coarse = measure(model.patches("quad", 1), fast, grid=verify.FREEFORM_GRID,
                     iterations=verify.FREEFORM_ITERATIONS, starts=verify.FREEFORM_STARTS)
    assert slow_maxima["max_normal_deg"] == pytest.approx(float(coarse.max_normal_deg.max()), rel=1e-6)
    assert slow_maxima["max_normal_deg"] <= maxima["max_normal_deg"] * (1 + 1e-9)


def test_extrusion_of_a_bspline_curve_takes_the_numpy_path():
    """SurfaceOfExtrusion C(u) + v d of a (periodic or open) B-spline curve: read as a
    B-spline surface of degree 1 in v over the face's v range, FreeCAD's answers."""
    open_curve = Part.BSplineCurve()
    open_curve.interpolate([Vector(0, 0, 0), Vector(10, 4, 1), Vector(20, -3, 0), Vector(30, 2, -1)])
    closed = Part.BSplineCurve()
    closed.interpolate([Vector(10 * math.cos(a), 6 * math.sin(a), math.sin(3 * a))
                        for a in np.linspace(0, 2 * math.pi, 9)[:-1]], PeriodicFlag=True)
    assert closed.isPeriodic()
    for curve, direction in ((open_curve, Vector(0.2, 0.1, 1).normalize()), (closed, Vector(0, 0, 1))):
        surface = Part.SurfaceOfExtrusion(curve, direction)
        face = surface.toShape(curve.FirstParameter, curve.LastParameter, -2.0, 7.0)
        # the exact distance, across the seam of the closed one too (where the FreeCAD
        # path, clamped to the box, stops at the seam: 1.4e-3 off on one of these points)
        x, n, (d1, r1, a1) = numpy_path_distances_are_exact(face, 12)
        size = face.BoundBox.DiagonalLength
        if not curve.isPeriodic():
            d2, r2, a2 = FaceReference(face, vectorise=False).deviation(x, n)
            assert np.abs(d1 - d2).max() <= RTOL * size
            assert np.abs(a1 - a2).max() <= 1e-6
            both = np.isfinite(r2[:, 0])
            assert np.allclose(r1[both, 0], r2[both, 0], rtol=1e-7)
    # without the face's box an extrusion has no v range to read
    with pytest.raises(bspline.BSplineError):
        bspline.NurbsSurface.from_freecad(Part.SurfaceOfExtrusion(open_curve, Vector(0, 0, 1)))


def test_a_node_normal_against_all_its_neighbours_is_taken_from_inside():
    """assemble.turned_node_normals: a node whose normal opposes those of every element
    around it (OCC's at a degenerate corner can be the opposite one) gets the normal a
    little way inside one of them; sound nodes are left as they are."""
    from NagataWB import models
    from NagataWB.patches.assemble import turned_node_normals
    face = models.bspline_sheet().Faces[0]
    u0, u1, v0, v1 = face.ParameterRange
    us, vs = np.meshgrid(np.linspace(u0, u1, 5), np.linspace(v0, v1, 5), indexing="ij")
    uv = np.stack([us.ravel(), vs.ravel()], axis=1)
    normals = np.array([tuple(face.normalAt(a, b)) for a, b in uv])
    ids = np.arange(len(uv)) + 100
    quad = np.array([[5 * i + j, 5 * (i + 1) + j, 5 * (i + 1) + j + 1, 5 * i + j + 1]
                     for i in range(4) for j in range(4)]) + 100
    right = normals.copy()
    normals[12] *= -1.0                  # the middle node
    normals[0] *= -1.0                   # a corner node, in one element only
    assert turned_node_normals(face, ids, uv, normals, (np.zeros((0, 3), int), quad)) == 2
    assert np.allclose(normals, right, atol=1e-4)
    assert turned_node_normals(face, ids, uv, normals, (np.zeros((0, 3), int), quad)) == 0


@pytest.mark.parametrize("vectorise", [False, True])
def test_both_paths_cross_the_seam_and_start_off_the_tip(vectorise):
    """A revolved nose (models.bullet('ogive'): a SurfaceOfRevolution of an arc):
    points just before the seam whose nearest start lies just after it, and points
    beside the tip whose nearest start is on the pole row, get their exact distance.
    (Clamped at the seam, patches lying on the face measured 3.1 deg and 0.012 mm; stopped
    on the pole row, 62 deg and 0.285 mm, the tip taken for the foot.)"""
    from NagataWB import models
    face = next(f for f in models.bullet("ogive").Faces if type(f.Surface).__name__ == "SurfaceOfRevolution")
    ref = FaceReference(face, vectorise=vectorise)
    assert ref.vectorised == vectorise
    u0, u1, v0, v1 = face.ParameterRange
    rng = np.random.default_rng(12)
    seam_u = np.concatenate([rng.uniform(u1 - 0.05, u1, 20), rng.uniform(u0, u0 + 0.05, 20)])
    tip_v = rng.uniform(v1 - 0.04 * (v1 - v0), v1 - 0.015 * (v1 - v0), 40)
    uv = np.concatenate([np.stack([seam_u, rng.uniform(v0, 0.1 * v1, 40)], axis=1),
                         np.stack([rng.uniform(u0, u1, 40), tip_v], axis=1)])
    offset = rng.choice([-0.003, 0.003], len(uv))
    x = np.array([tuple(face.valueAt(a, b) + face.normalAt(a, b) * float(o))
                  for (a, b), o in zip(uv, offset)])
    d, _, _ = ref.deviation(x[:, None, :], np.zeros((len(x), 1, 3)))
    assert np.abs(d[:, 0] - offset).max() <= 1e-7


def test_node_normals_at_the_feet_of_nodes_off_their_parameters_agree_on_both_paths():
    """assemble.face_node_normals: nodes whose (u, v) lies elsewhere than the node (a
    p-curve off its edge) take the normal at their own foot, found by the face's numpy
    FaceReference all at once or by OCC's Surface.parameter node by node (3.6 ms a node
    on a B-spline: 136 of occt_linkrods.step's 183 s); both give the same normals."""
    from NagataWB import models
    from NagataWB.cadinput import recognize
    from NagataWB.patches import assemble
    face = models.bspline_sheet().Faces[0]
    info = recognize.recognize(face)
    assert info.surface is None
    u0, u1, v0, v1 = face.ParameterRange
    rng = np.random.default_rng(4)
    uv = np.stack([rng.uniform(u0, u1, 200), rng.uniform(v0, v1, 200)], axis=1)
    # the nodes lie on the face a little way from where their (u, v) points
    shifted = uv + rng.normal(scale=0.01 * (u1 - u0), size=uv.shape)
    shifted = np.clip(shifted, [u0, v0], [u1, v1])
    points = np.array([tuple(face.valueAt(a, b)) for a, b in shifted])
    occ = assemble.face_node_normals(face, info, points, uv)
    fast = assemble.face_node_normals(face, info, points, uv, reference=lambda: FaceReference(face))
    exact = np.array([tuple(face.normalAt(a, b)) for a, b in shifted])
    assert np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", fast, exact), -1, 1))).max() < 1e-5
    assert np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", occ, exact), -1, 1))).max() < 1e-4
