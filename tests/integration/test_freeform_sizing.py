# SPDX-License-Identifier: LGPL-2.1-or-later
"""Free-form faces: size maps from the curvature (NagataWB.meshing.sizing), their local
refinement, and the warm-started verification (NagataWB.verification.verify) against
the search from the start grid alone, on generated B-spline faces."""
import math

import numpy as np
import pytest

from conftest import ROOT
from fc import Part

from core import rules
from core.errors import measure
from NagataWB import models
from NagataWB.cadinput import recognize
from NagataWB.meshing import sizing
from NagataWB.pipeline import Options
from NagataWB.verification import verify


@pytest.fixture(scope="module")
def sheet():
    return models.bspline_sheet().Faces[0]


def structured_model(face, n):
    """2 n^2 Nagata triangles over the face's parameter box, nodes and normals exact (the
    benchmark's own model, bench/freeform_cost.grid_model)."""
    import os
    import sys
    bench = os.path.join(ROOT, "bench")
    if bench not in sys.path:
        sys.path.insert(0, bench)
    from freeform_cost import grid_model
    return grid_model([face], n)


def test_bspline_sheet_is_one_freeform_face(sheet):
    assert type(sheet.Surface).__name__ == "BSplineSurface"
    info = recognize.recognize(sheet)
    assert info.kind == "freeform" and info.surface is None
    box = sheet.BoundBox
    assert box.XLength == pytest.approx(100.0) and box.YLength == pytest.approx(60.0)
    # bumps of about 12 % of the size
    assert 0.08 * 100 < box.ZLength < 0.4 * 100


def test_size_map_follows_the_curvature(sheet):
    info = recognize.recognize(sheet)
    smap = sizing.freeform_size_map(sheet, info, Options())
    assert smap.shape[1] == 4 and len(smap) == sizing.MAP_GRID ** 2      # untrimmed: every grid point
    size = sheet.BoundBox.DiagonalLength
    h = smap[:, 3]
    assert np.all(h >= sizing.MIN_SIZE_FRACTION * size) and np.all(h <= size)
    # smaller where the surface bends: the most curved quarter of the points gets smaller
    # sizes than the flattest quarter
    pts = smap[:, :3]
    uv = sizing.face_parameters(sheet, pts)
    _, k = sizing.face_curvatures(sheet, uv[:, 0], uv[:, 1])
    order = np.argsort(k)
    quarter = len(k) // 4
    assert np.median(h[order[-quarter:]]) < 0.7 * np.median(h[order[:quarter]])
    assert h.max() > 3 * h.min()
    # graded: a size exceeds its neighbours' by at most SIZE_GRADING times their distance
    d = np.linalg.norm(pts[:, None] - pts[None], axis=2)
    near = np.argsort(d, axis=1)[:, 1:9]
    dn = np.take_along_axis(d, near, axis=1)
    assert np.all(h[:, None] <= h[near] + sizing.SIZE_GRADING * dn + 1e-9)
    raw = sizing.freeform_sizes(k, Options(), size)     # without grading nor gradient terms
    assert np.all(h <= raw + 1e-9)


def test_sizes_are_the_circle_law_at_constant_curvature():
    # a sphere as a rational B-spline: curvature 1/r everywhere, no gradient
    face = Part.makeSphere(10.0).toNurbs().Faces[0]
    opts = Options(radial_percent=0.02, normal_deg=0.1)
    h = sizing.freeform_sizes(np.full(3, 0.1), opts, 40.0, gradient=np.zeros(3))
    normal = opts.normal_deg / rules.tri_normal_factor(1.0)
    a = rules.max_half_angle(rules.Tolerance(radial_percent=0.02, normal_deg=normal))
    assert np.allclose(h, 2 * a / 0.1 / sizing.FREE_EDGE_EXCESS)
    # a distance tolerance is the strictest on a large radius: (1 - cos a)^2 / (2 cos a) r = distance
    hd = sizing.freeform_sizes(np.array([0.01]), Options(radial_percent=None, normal_deg=None, distance=1e-4), 1e3)
    ad = hd[0] * sizing.FREE_EDGE_EXCESS * 0.01 / 2
    assert float(rules.circle_radial_fraction(ad)) * 100.0 == pytest.approx(1e-4, rel=1e-9)
    u0, u1, v0, v1 = face.ParameterRange
    _, k = sizing.face_curvatures(face, np.array([0.5 * (u0 + u1)]), np.array([0.3]))
    assert k[0] == pytest.approx(0.1, rel=1e-9)


def test_edge_request_follows_the_map():
    pts = np.column_stack([np.linspace(0.0, 10.0, 41), np.zeros(41), np.zeros(41)])
    # h = 0.5 over the first half of the edge, 2 over the rest: 10 + 2.5 -> 13
    smap = np.array([[x, 0.0, 0.0, 0.5 if x < 5 else 2.0] for x in np.linspace(0.0, 10.0, 201)])
    n = sizing.size_map_edge_request(smap, pts)
    assert 12 <= n <= 14
    assert sizing.size_map_edge_request(np.array([[0, 0, 0, 1.0], [10, 0, 0, 1.0]]), pts) == 10


def test_refine_size_map_shrinks_only_near_failing_patches():
    g = np.linspace(0.0, 100.0, 21)
    x, y = np.meshgrid(g, g, indexing="ij")
    smap = np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size), np.full(x.size, 5.0)])
    centres = np.array([[20.0, 20.0, 0.0], [80.0, 80.0, 0.0], [50.0, 50.0, 0.0]])
    ratio = np.array([8.0, 0.5, 1.0])          # only the first misses (exactly 1 passes)
    out = sizing.refine_size_map(smap, centres, ratio)
    assert len(out) == len(smap) + 1           # the failing centre joins the map
    target = 5.0 / 8.0 ** (1.0 / 3.0)          # 2.5: ratio^(1/3)
    assert out[-1, 3] == pytest.approx(target)
    d = np.linalg.norm(out[:, :2] - [20.0, 20.0], axis=1)
    near = d <= 2.0 * target
    assert near.sum() > 1 and np.allclose(out[near, 3], target)
    assert np.array_equal(out[~near, 3], np.full((~near).sum(), 5.0))
    # the cap of 2 per pass, and nothing failing changes nothing
    assert sizing.refine_size_map(smap, centres[:1], [1000.0])[-1, 3] == pytest.approx(2.5)
    assert np.array_equal(sizing.refine_size_map(smap, centres, [1.0, 0.3, 0.9]), smap)


def test_a_small_size_in_the_map_is_meshed_at_that_size(sheet):
    """gmsh follows a size map whose sizes vary over much less than the face: around a
    spot asking for 0.5 mm on the 100 mm sheet (the rest 4 mm) the triangles are about
    0.5 mm (0.57 measured), away from it about 4 mm (the coarse grid of the size field
    alone, 6 mm cells, gave 0.76 mm at the spot)."""
    from NagataWB.meshing import mesher
    u0, u1, v0, v1 = sheet.ParameterRange
    uu, vv = np.meshgrid(np.linspace(u0, u1, 25), np.linspace(v0, v1, 25), indexing="ij")
    pts = np.array([tuple(sheet.valueAt(a, b)) for a, b in zip(uu.ravel(), vv.ravel())])
    spot = np.array(tuple(sheet.valueAt(0.5 * (u0 + u1), 0.5 * (v0 + v1))))
    h = np.where(np.linalg.norm(pts - spot, axis=1) < 6.0, 0.5, 4.0)
    smap = np.column_stack([pts, h])
    shape = Part.Compound([sheet])
    plans = {1: {"structured": False, "quads": False, "size": None, "size_map": smap.tolist()}}
    counts = {i: max(1, math.ceil(e.Length / 4.0)) for i, e in enumerate(shape.Edges, start=1)}
    r = mesher.mesh_shape(shape, plans, counts, input_name="sheet")
    tri = r.faces[1].tri
    x = r.nodes[tri]
    side = np.linalg.norm(np.roll(x, -1, axis=1) - x, axis=2).mean(axis=1)
    d = np.linalg.norm(x.mean(axis=1) - spot, axis=1)
    assert 0.35 < np.median(side[d < 2.0]) < 0.68
    assert 2.5 < np.median(side[d > 25.0]) < 5.5


def test_patch_ratios_and_centres(sheet):
    model = structured_model(sheet, 6)
    per_kind, maxima = verify.measure_face(model, 1, verify.FaceReference(sheet), freeform=True)
    tol = {"radial_percent": 0.02, "normal_deg": 0.1, "distance": None}
    ratios = verify.patch_ratios(per_kind, tol)["tri"]
    e = per_kind["tri"]
    assert np.allclose(ratios, np.fmax(e.max_abs_radial_percent / 0.02, e.max_normal_deg / 0.1))
    assert ratios.max() == pytest.approx(max(maxima["max_radial_percent"] / 0.02, maxima["max_normal_deg"] / 0.1))
    centres = verify.patch_centres(model, 1)["tri"]
    assert centres.shape == (72, 3)
    corners = model.nodes[model.blocks["tri"]["conn"]]
    # on the patch, near its corners' centroid
    assert np.all(np.linalg.norm(centres - corners.mean(axis=1), axis=1) < 0.5 * 100 / 6)


def test_warm_started_verification_agrees_with_the_grid_started_search(sheet):
    """The same patches measured by measure_face (warm starts, the shorter search, only
    patches near the face's maxima searched) and by the default search with every point
    started from the face's grid."""
    model = structured_model(sheet, 14)
    per_kind, maxima = verify.measure_face(model, 1, verify.FaceReference(sheet), freeform=True)
    cold = measure(model.patches("tri", 1), verify.FaceReference(sheet, remember=False))
    fast = per_kind["tri"]
    for attr, key in (("max_abs_radial_percent", "max_radial_percent"), ("max_abs_distance", "max_distance"),
                      ("max_normal_deg", "max_normal_deg")):
        a, b = getattr(fast, attr), getattr(cold, attr)
        ok = np.isfinite(b) & (b > 1e-3 * np.nanmax(b))
        # (the face's maxima to 0.1 %: 1.42848 against 1.42928 deg on these patches)
        assert maxima[key] == pytest.approx(float(np.nanmax(b)), rel=1e-3)
        # the shorter search finds the maximum of each patch it searches (those near the
        # face's largest, verify.SEARCH_SHARE) to within a few percent; every patch's
        # value is a lower bound
        near = ok & (b >= verify.SEARCH_SHARE * np.nanmax(b) * 1.05)
        assert near.sum() >= 1
        assert np.all(a[near] >= 0.95 * b[near]) and np.all(a[ok] <= b[ok] * (1 + 1e-6))


def test_warm_started_feet_are_the_cold_feet(sheet):
    """Points moved a little between two calls (as the sampler's stencils move) project
    to the feet a fresh projection finds."""
    rng = np.random.default_rng(4)
    u = rng.uniform(0.0, 1.0, (200, 10))
    v = rng.uniform(0.0, 1.0, (200, 10))
    x = np.array([[tuple(sheet.valueAt(a, b) + sheet.normalAt(a, b) * 0.05) for a, b in zip(ru, rv)]
                  for ru, rv in zip(u, v)])
    n = np.zeros_like(x)
    n[..., 2] = 1.0
    warm = verify.FaceReference(sheet)
    warm.deviation(x, n)
    x2 = x + rng.normal(scale=0.3, size=x.shape)
    d1, r1, a1 = warm.deviation(x2, n)
    d2, r2, a2 = verify.FaceReference(sheet, remember=False).deviation(x2, n)
    size = sheet.BoundBox.DiagonalLength
    assert np.abs(d1 - d2).max() <= 1e-9 * size
    assert np.abs(a1 - a2).max() <= 1e-6
    assert np.allclose(r1, r2, rtol=1e-7)


@pytest.mark.parametrize("as_bspline", [False, True])
def test_extrusions_are_grids_graded_along_the_profile(as_bspline):
    """models.bspline_extrusion (a SurfaceOfExtrusion of a wavy B-spline along a slanted
    direction), as it is and as the degree-1 B-spline surface toNurbs makes of it: one
    grid, one element along the sweep (every quad joins the two profile edges), nodes
    along the profile closer where it is more curved, the defaults met (the free mesh of
    the same face took over 150 s; the grid a few seconds)."""
    from NagataWB.pipeline import convert
    shape = models.bspline_extrusion()
    if as_bspline:
        shape = shape.toNurbs()
    face = shape.Faces[0]
    direction = sizing.extrusion_direction(face)
    assert direction is not None
    assert np.allclose(direction, np.array([0.2, 0.1, 1.0]) / math.sqrt(1.05), atol=1e-9)
    result = convert(shape)
    assert result.exit_code == 0, result.report["faces"]
    f = result.report["faces"][0]
    assert f["route"] == "grid" and f["counts"]["sweep"] == 1 and f["rule"].startswith("extrusion")
    m = result.model
    quads = m.blocks["quad"]["conn"]
    assert len(quads) == f["patches"] and len(m.blocks["tri"]["conn"]) == 0
    # the profile lies in z = 0, the other profile edge 20 mm along the sweep: every
    # node on one of the two, every quad across
    z = np.round(m.nodes[:, 2] / (20.0 * direction[2]), 9)
    assert set(np.unique(z)) == {0.0, 1.0}
    assert all(len(set(z[q])) == 2 for q in quads)
    # graded: the profile spacing varies with the curvature
    bottom = m.nodes[z == 0.0]
    bottom = bottom[np.argsort(bottom[:, 0])]
    steps = np.linalg.norm(np.diff(bottom, axis=0), axis=1)
    assert steps.max() > 2.0 * steps.min()


def test_a_curvature_spike_does_not_size_a_whole_sharp_edge():
    """A straight 100 mm B-spline edge with a 0.3 mm bump (curvature 10 there, none
    elsewhere): the spike must not set a uniform count for the whole edge (a bottle's
    thread edge asked for 127 000 elements by its largest sampled curvature, 522 at one
    point); the curvature of a real curved stretch still counts."""
    from FreeCAD import Vector as V
    xs = list(range(0, 50, 5)) + [49.9, 50.0, 50.1] + list(range(55, 101, 5))
    curve = Part.BSplineCurve()
    curve.buildFromPoles([V(x, 0.05 if x == 50.0 else 0.0, 0) for x in xs], False, 3)
    spiky = curve.toShape()
    t = np.linspace(spiky.FirstParameter, spiky.LastParameter, 20001)
    assert max(abs(spiky.curvatureAt(float(x))) for x in t) > 5.0
    assert sizing._largest_curvature(spiky) < 0.1
    options = Options()
    n = sizing.sharp_edge_request(spiky, sizing.edge_points(spiky), [], options)
    assert n < 20
    arc = Part.makeCircle(10.0, V(0, 0, 0), V(0, 0, 1), 0, 90)
    arc_bs = arc.Curve.toBSpline(arc.FirstParameter, arc.LastParameter).toShape()
    assert sizing._largest_curvature(arc_bs) == pytest.approx(0.1, rel=1e-3)


def test_a_free_form_face_whose_error_does_not_fall_as_its_patches_multiply_is_frozen():
    """_Plan.refine on a size-map face: the patch count tells the step each refinement
    took; an error that falls by 13 % while the count doubles, twice (order 0.41 <
    SLOW_ORDER; by more than 10 % a pass, so the rule of an error that stays does not
    apply), stops it.  (models.trimmed_bspline: a free-form face of one curved edge, no
    grid, meshed by its size map.)"""
    from NagataWB.conversion.plan import Plan
    shape = models.trimmed_bspline()
    plan = Plan(shape, [recognize.recognize(f) for f in shape.Faces], Options(), "sheet")
    assert 1 in plan.size_maps and 1 not in plan.tensor
    centres = np.array([tuple(shape.Faces[0].valueAt(0.5, 0.5))])
    for count, ratio in ((1000, 3.0), (2000, 2.6), (4000, 2.25)):
        assert 1 not in plan.frozen
        plan.patch_counts[1] = count
        plan.measured[1] = {"max_normal_deg": 0.1 * ratio}
        plan.patch_errors[1] = (centres, np.array([ratio]))
        plan.refine({1: ratio})
    assert plan.orders[1] == pytest.approx([0.41, 0.42], abs=0.01) and 1 in plan.frozen


@pytest.mark.parametrize("moves", [True, False])
def test_a_free_form_face_whose_worst_patch_moves_is_still_refined(moves):
    """_Plan.refine on a size-map face whose worst ratio falls by less than 10 % a pass
    (1.72, 1.71, 1.70), with as many patches missing each time: remeshed whole, its worst
    patch lands somewhere else each pass (models.bspline_sheet did so), and it is still
    refined; where the worst patch stays in one place it has stalled and is frozen.
    (models.trimmed_bspline: meshed by its size map, no grid.)"""
    from NagataWB.conversion.plan import Plan
    shape = models.trimmed_bspline()
    plan = Plan(shape, [recognize.recognize(f) for f in shape.Faces], Options(), "sheet")
    assert 1 in plan.size_maps
    face = shape.Faces[0]
    places = [(0.1, 0.1), (0.5, 0.9), (0.9, 0.3)] if moves else [(0.1, 0.1)] * 3
    u0, u1, v0, v1 = face.ParameterRange
    for (a, b), ratio in zip(places, (1.72, 1.71, 1.70)):
        assert 1 not in plan.frozen
        worst = np.array([tuple(face.valueAt(u0 + a * (u1 - u0), v0 + b * (v1 - v0)))])
        others = np.array([tuple(face.valueAt(u0 + (0.3 + 0.1 * k) * (u1 - u0), v0 + 0.5 * (v1 - v0)))
                           for k in range(4)])
        plan.patch_counts[1] = 10000
        plan.measured[1] = {"max_normal_deg": 0.1 * ratio}
        plan.patch_errors[1] = (np.vstack([worst, others]), np.array([ratio, 1.1, 1.1, 0.5, 0.5]))
        plan.refine({1: ratio})
    assert (1 in plan.frozen) is not moves


@pytest.mark.parametrize("lift", [0.05, 0.0])
def test_a_face_whose_miss_is_the_file_s_gap_is_frozen_once_refining_does_not_lower_it(lift):
    """_Plan.refine on models.edge_off_face: its edges 0.05 off the surface, the distance
    error the gap's, and a worst ratio that rose after the first refinement (finer
    elements tilt more against a gap): frozen after that pass, where refining would go
    on (gmsh_Block.stp's cylinder: 722 to 111 523 patches, 1.54 to 1.97 deg).  The same
    figures on the face without a gap do not freeze it."""
    from NagataWB.conversion.plan import Plan
    shape = models.edge_off_face(lift=lift)
    plan = Plan(shape, [recognize.recognize(f) for f in shape.Faces], Options(), "gap")
    face = shape.Faces[0]
    u0, u1, v0, v1 = face.ParameterRange
    centres = np.array([tuple(face.valueAt(u0 + (0.2 + 0.15 * k) * (u1 - u0), v0 + 0.5 * (v1 - v0)))
                        for k in range(5)])
    for count, ratio in ((1000, 10.0), (4000, 12.0)):
        assert 1 not in plan.frozen
        plan.patch_counts[1] = count
        plan.measured[1] = {"max_normal_deg": 0.1 * ratio, "max_distance": 0.05}
        plan.patch_errors[1] = (centres, np.array([ratio, 2.0, 2.0, 0.5, 0.5]))
        plan.refine({1: ratio})
    assert (1 in plan.frozen) is (lift > 0)


def test_a_size_map_whose_points_meet_at_a_pole_gives_finite_sizes():
    """map_sizes at a point where all its nearest map points lie (a B-spline face whose
    first row of poles is one point: its samples there coincide) is their mean, not NaN:
    NaN sizes crashed the conversion of such a face (internal error, exit 3)."""
    smap = np.array([[0.0, 0.0, 0.0, 2.0]] * 4 + [[1.0, 0.0, 0.0, 4.0], [0.0, 1.0, 0.0, 4.0]])
    h = sizing.map_sizes(smap, np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.9, 0.1, 0.0]]))
    assert np.all(np.isfinite(h))
    assert h[0] == pytest.approx(2.0, rel=1e-9) and h[1] == pytest.approx(4.0, rel=1e-9)
    assert 2.0 < h[2] < 4.0


def test_a_bspline_face_with_a_side_collapsed_to_a_point_converts():
    """A degree-2 B-spline face whose first row of poles is one point (a triangular
    free-form patch): converted, its one face covered, exit 0 or 1 with a reason."""
    from fc import Vector as V
    from NagataWB.pipeline import convert
    rows = [[V(0, 0, 0)] * 3, [V(10, -10, 3), V(12, 0, 5), V(10, 10, 3)],
            [V(20, -15, 0), V(24, 0, 2), V(20, 15, 0)]]
    s = Part.BSplineSurface()
    s.buildFromPolesMultsKnots(rows, [3, 3], [3, 3], [0.0, 1.0], [0.0, 1.0], False, False, 2, 2)
    face = s.toShape()
    result = convert(face, Options())
    record = result.report["faces"][0]
    assert result.exit_code in (0, 1) and record["patches"] > 0
    assert record["status"] == "ok" or record.get("reason"), record


def _box_sides(face, n=33):
    """(bottom, right, top, left) (u, v) of the sides of a face's parameter box, in the
    transfinite map's directions (sizing.tensor_steps)."""
    u0, u1, v0, v1 = face.ParameterRange
    u, v = np.linspace(u0, u1, n), np.linspace(v0, v1, n)
    return (np.column_stack([u, np.full(n, v0)]), np.column_stack([np.full(n, u1), v]),
            np.column_stack([u, np.full(n, v1)]), np.column_stack([np.full(n, u0), v]))


def test_a_free_form_grid_takes_the_circle_law_round_a_bspline_half_cylinder():
    """sizing.tensor_steps on a half cylinder stored as a rational B-spline (radius 5,
    12 long): the grid's lines round it are as many as the circle law's elements on a
    half circle of that radius (SEED.md 4, rules.arc_elements, the quads' law), and one
    element runs along its straight generators."""
    cyl = Part.Cylinder()
    cyl.Radius = 5.0
    face = cyl.toShape(0.0, math.pi, 0.0, 12.0).toNurbs().Faces[0]
    assert type(face.Surface).__name__ == "BSplineSurface"
    (xi, dxi), (eta, deta) = sizing.tensor_steps(face, _box_sides(face), Options())
    u0, u1, v0, v1 = face.ParameterRange
    along_u = np.linalg.norm(np.array(tuple(face.valueAt(u1, v0))) - np.array(tuple(face.valueAt(u0, v0))))
    arc = rules.arc_elements(5.0, math.pi, radial_percent=0.02, normal_deg=0.1)
    counts = sorted([sizing.tensor_count(xi, dxi), sizing.tensor_count(eta, deta)])
    # (which parameter runs round it depends on toNurbs: u spans the arc here or not)
    assert counts[0] == 1, counts
    assert abs(counts[1] - arc) <= 1, (counts, arc, along_u)


def test_a_free_form_grid_is_finer_where_the_face_is_more_curved(sheet):
    """On models.bspline_sheet (a hump near one corner, a flat strip) the grid's steps
    along each direction vary by several times: the lines crowd over the hump."""
    (xi, dxi), (eta, deta) = sizing.tensor_steps(sheet, _box_sides(sheet), Options())
    assert dxi.max() > 3.0 * dxi.min() and deta.max() > 3.0 * deta.min()
    # the lines are as many as the integral of 1 / step
    assert sizing.tensor_count(xi, dxi) == math.ceil(np.trapz(1.0 / dxi, xi) - 1e-9)
