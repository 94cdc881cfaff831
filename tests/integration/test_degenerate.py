# SPDX-License-Identifier: LGPL-2.1-or-later
"""Degenerate geometry through the real pipeline (FreeCAD and gmsh, no mocks): poles,
seams, apexes, B-spline spheres, surfaces of revolution and extrusion, Bezier faces, tiny
edges, sliver faces, loose faces that sew and loose faces that cannot (NagataWB.models,
DEGENERATE).  Each result is checked as an independent evaluator would, from the native
JSON and the input shape (tests/modelcheck.py): faces covered (patch area = CAD face
area) unless reported failed with a reason, no NaN, watertight between meshed neighbours,
patch normals agreeing with the stored corner normals, those the CAD face's normals,
outward on solids, and every face status honest against a finer re-measure."""
import math
import os
import time
from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np
import pytest

from fc import FreeCAD, Part  # noqa: F401  (FreeCAD before Part)

import modelcheck
from NagataWB import models
from NagataWB.cadinput.cad import default_sew_tolerance
from NagataWB.pipeline import Options, convert

AREA_RTOL = 1e-3        # patch area against the CAD face's area (Nagata at 0.02 % radial)
ROUTES = {"grid", "occ", "occ-alt5", "occ-alt1", "flat", "plane", "plane-tri", "occ-tri"}


@dataclass
class Case:
    closed: bool                           # every mesh edge shared by two patches
    solid: Optional[Callable] = None       # the material, for outward normals
    exit_code: int = 0                     # expected, measured (see CASES)
    failed: tuple = ()                     # faces expected to be reported failed
    xfail: Optional[str] = None            # a known bug (/tmp/team/mesher_bugs.md)
    # faces whose CAD area reaches past where their neighbour's surface meets them (a gap
    # the patches close), with the share of it they may lack
    gap_area: dict = field(default_factory=dict)
    marks: tuple = field(default_factory=tuple)


def _self(name):
    return lambda: models.DEGENERATE[name]()


# the slowest cases run only with NAGATA_DEGENERATE_SLOW=1 (each takes about a minute or
# more); they assert the correct behaviour, xfail until fixed
OPT_IN = pytest.mark.skipif(not os.environ.get("NAGATA_DEGENERATE_SLOW"),
                            reason="takes minutes; NAGATA_DEGENERATE_SLOW=1 runs it")


# Expectations measured (seconds on the shared, loaded 2-core machine, whole test with its
# checks): sphere 7 s (806 triangles, route occ), hemisphere 6 s, bullet_sphere 12 s,
# tiny_chamfer_box 7 s, sliver_step 4 s, loose_faces_sewable 17 s, loose_faces_gap 1.4 s,
# bezier_faces 12 s: all exit 0.  The builder's docstring says what is degenerate in each.
CASES = {
    "sphere": Case(closed=True, solid=_self("sphere")),
    "hemisphere": Case(closed=True, solid=_self("hemisphere")),
    # a hole across the seam: its crossings were taken for cusps, the sphere refined
    # until gmsh hung and left out (100 s); now about 6 s, gmsh's own route
    "sphere_seam_hole": Case(closed=True, solid=_self("sphere_seam_hole")),
    # the cone's apex on the axis: a grid with collapsed quads at the apex; the base disc
    # had a patch without normal at its circular outline (an ear), repaired in the mesher
    "bullet_cone": Case(closed=True, solid=_self("bullet_cone"), marks=(pytest.mark.slow,)),
    # the nose, a SurfaceOfRevolution meeting its axis at an angle: an apex of a free-form
    # face, meshed as a grid like a cone (collapsed quads at the tip, each ruling with its
    # own normal there, assemble.apex_poles): about 11 s, 1 296 patches, 0.093 deg. As a
    # free mesh it had too few elements round the tip (2.4 deg, 95 s, failed); before
    # that 72.6 deg, the tip taken for the foot of points beside it
    "bullet_ogive": Case(closed=True, solid=_self("bullet_ogive")),
    # measured: exit 0, but the sphere tip's patches cover 0.31 % less area than the CAD
    # face (limit 0.1 %), the cone's 0.016 % more: along the tangent edge between them,
    # a circle of latitude, the curves follow the shared normals, i.e. great-circle arcs,
    # which bow towards the pole. The surface stays within 0.0033 % radial; only the
    # line between the two faces' patches moves. Curves along the edge's own tangents
    # would keep it, but the rows beside them twist: on filleted punches and dies that
    # refinement cost 2.3 to 3 times the patches, so it is not done
    "bullet_sphere": Case(closed=True, solid=_self("bullet_sphere"),
                          xfail="sphere tip: patch area 0.31 % short of the CAD face's, the "
                                "tangent edge's curves being great-circle arcs (see above)"),
    # (was still in pass 4 at 119 s; 11 s now)
    "bspline_sphere": Case(closed=True, solid=_self("bspline_sphere")),
    # a grid graded along the profile, uniform along the parallels, the surface evaluated
    # with numpy (was a free mesh on FreeCAD's evaluation path: 145 s, 9 572 triangles,
    # face 1 still failed at 0.13 deg; now about 4 s and 3 741 quads)
    "bspline_revolution": Case(closed=False),
    # a grid graded along the profile, one element along the sweep (was a free mesh
    # verified for about 50 s a pass, over 150 s in all)
    "bspline_extrusion": Case(closed=False),
    "bezier_faces": Case(closed=False),
    # six turns of a thread's flank: measured against the next turn's foot it failed
    # (b123d's M6 screw: 40 000 patches, 1.7 mm); now exit 0
    "thread_flank": Case(closed=False),
    "tiny_chamfer_box": Case(closed=True, solid=_self("tiny_chamfer_box")),
    "sliver_step": Case(closed=True, solid=_self("sliver_step")),
    # sewing rebuilds the chamfered cylinder (the top moved by 1e-6 of its size)
    "loose_faces_sewable": Case(closed=True, solid=models.chamfered_cylinder),
    "loose_faces_gap": Case(closed=False),
    # a wire OCC cannot order crashed the whole input (exit 3); now that face's
    # parameter-plane routes are skipped and gmsh meshes it
    "slit_plate": Case(closed=False),
    # its edges 0.05 mm off the surface at one corner: the patches follow the edges, the
    # face misses the tolerance there and says the gap is the file's
    "edge_off_face": Case(closed=False, exit_code=0),
    # a wall standing on a floor, their shared edge 0.3 mm off the wall: its edge nodes
    # are put where both surfaces meet, the floor's interior carried along (exit 1
    # before: the wall 16.5 deg off, 1 028 patches; now 334); the floor's patches end at
    # the wall, short of its CAD area by the sliver of the gap (0.78 %)
    "wall_on_gapped_floor": Case(closed=False, exit_code=0, gap_area={2: 0.01}),
}
# converted once more with --elements quad: the faces where quads meet a pole or apex
QUAD_CASES = {
    "sphere": dict(xfail="--elements quad on a full sphere: gmsh's routes fail, OCC's "
                         "triangulation (occ-tri) meshes it with triangles only, 0 quads "
                         "(72 s; measured with --runxfail)",
                   marks=(pytest.mark.slow, OPT_IN)),
    "hemisphere": {},      # measured: passes (the pole of the grid route, quads and triangles)
    "bullet_sphere": dict(xfail="--elements quad: face 2 reported failed (43 s; measured "
                                "with --runxfail)",
                          marks=(pytest.mark.slow, OPT_IN)),
}


def _check(name, case, elements="auto"):
    shape = models.DEGENERATE[name]()
    options = Options(elements=elements)
    t0 = time.perf_counter()
    result = convert(shape, options)
    seconds = time.perf_counter() - t0
    report = result.report
    totals = report["totals"]
    size = shape.BoundBox.DiagonalLength

    # exit code and the faces named failed, each with a reason
    records = {f["index"]: f for f in report["faces"]}
    assert sorted(records) == list(range(1, len(shape.Faces) + 1))
    failed = sorted(i for i, f in records.items() if f["status"] != "ok")
    assert failed == sorted(totals["failed_faces"]) == sorted(case.failed), (failed, records)
    assert result.exit_code == case.exit_code == (1 if failed else 0)
    tolerance = options.tolerance_dict()
    for i in failed:
        f = records[i]
        missed = any(f["measured"].get("max_" + k) is not None and f["measured"]["max_" + k] > t
                     for k, t in tolerance.items() if t is not None)
        # every failed face says why; one that meets the tolerance was not meshed or measured
        assert f.get("reason"), ("face %d failed without a reason" % i, f)
        assert missed or f["reason"].startswith(("not meshed", "not verified")), (i, f)

    model = modelcheck.native_model(result)

    # every face covered by its patches (their area is the CAD face's) unless not meshed
    for i, f in records.items():
        area = modelcheck.patch_area(model, i)
        if f.get("reason", "").startswith("not meshed"):
            assert area == 0.0 and f["route"] is None
            continue
        cad = shape.Faces[i - 1].Area
        assert abs(area - cad) <= AREA_RTOL * cad + case.gap_area.get(i, 0.0) * cad, (i, f["type"], area, cad)
        # the report says how the face was meshed, and counts what was written
        assert f["route"] in ROUTES, f["route"]
        assert isinstance(f["route_attempts"], list) and f["counts_fixed_by"]
        in_model = {k: int((model.blocks[k]["face"] == i).sum()) for k in model.KINDS}
        assert (f["quads"], f["triangles"]) == (in_model["quad"], in_model["tri"]), (i, f)
        if elements == "quad":
            assert f["quads"] > 0, (i, f)

    # watertight: one curve per shared edge; closed shells have no open mesh edge, open
    # ones only on CAD edges no other face comes within the sewing tolerance of
    once = modelcheck.check_watertight(model, size, case.closed and not failed)
    if once:
        modelcheck.check_free_edges(model, shape, once, default_sew_tolerance(shape))

    # normals: patch normal vs stored corner normal, stored normal vs the CAD face's,
    # outward on solids
    modelcheck.check_corner_normals(model)
    flipped = {f["index"] for f in model.faces if f["flipped"]}
    modelcheck.check_node_normals(model, shape, flipped)
    if case.solid is not None:
        modelcheck.check_outward(model, case.solid(), np.random.default_rng(0))

    # the report is honest: statuses agree with a finer re-measure
    modelcheck.check_honest(model, shape, tolerance, flipped)
    return result, seconds


def _params(cases):
    out = []
    for name, case in cases.items():
        xfail = case.xfail if isinstance(case, Case) else case.get("xfail")
        marks = list(case.marks if isinstance(case, Case) else case.get("marks", ()))
        if xfail:
            marks.append(pytest.mark.xfail(strict=True, reason=xfail))
        out.append(pytest.param(name, marks=marks, id=name))
    return out


@pytest.mark.parametrize("name", _params(CASES))
def test_degenerate_model(name):
    _check(name, CASES[name])


def test_a_face_whose_edges_leave_its_surface_gets_its_edge_nodes_on_it():
    """A B-spline face whose edges rise to 0.05 mm off it (within the edge tolerance the
    file gives them): its edge nodes are put on the surface (its own; with neighbours, on
    all of theirs where they meet), the report says how many moved and by how much, and
    the patches then lie on the face.  (They followed the edges before, 0.05 mm off, and
    the face failed by that gap.)  A face whose edges lie on it moves nothing."""
    result, _ = _check("edge_off_face", CASES["edge_off_face"])
    face = result.report["faces"][0]
    moved = face["edge_nodes_moved"]
    assert moved["nodes"] > 0 and moved["largest"] == pytest.approx(0.05, rel=0.05), moved
    assert face["measured"]["max_distance"] < 0.005, face["measured"]
    on = convert(models.edge_off_face(lift=0.0), Options())
    assert on.exit_code == 0 and "reason" not in on.report["faces"][0]
    assert on.report["faces"][0].get("edge_nodes_moved", {"largest": 0.0})["largest"] < 1e-6


def test_an_edge_off_one_of_its_faces_gets_its_nodes_where_both_surfaces_meet():
    """models.wall_on_gapped_floor: the edge between a free-form wall and a plane floor
    lies on the floor and up to 0.3 mm off the wall.  Its nodes are moved onto both
    surfaces (across the floor, whose interior nodes follow them, so that none of its
    elements turns over), and the curves along it take the line where the surfaces meet
    (the edge curve's tangent leans off the wall): both faces meet the tolerance, where
    the wall's patches stood 16.5 deg off it.  (On gmsh_mesh_T106_V3.step, whose blade
    stands 0.73 mm off its end walls: 56 deg, 4 failed faces -> 0.24 deg, 1.)"""
    result, _ = _check("wall_on_gapped_floor", CASES["wall_on_gapped_floor"])
    wall, floor = result.report["faces"]
    assert wall["type"] == "freeform" and floor["type"] == "plane"
    for face in (wall, floor):
        assert face["status"] == "ok", face
        assert face["edge_nodes_moved"]["largest"] == pytest.approx(0.3, rel=0.05), face
    assert wall["measured"]["max_normal_deg"] < 0.1 and wall["measured"]["max_distance"] < 0.005


@pytest.mark.parametrize("name", _params(QUAD_CASES))
def test_degenerate_model_quads(name):
    _check(name, CASES[name], elements="quad")


def test_models_are_what_their_docstrings_say():
    """The degenerate features are really there (not smoothed away by OpenCASCADE)."""
    def kinds(s):
        return sorted(type(f.Surface).__name__ for f in s.Faces)

    def degenerated(s):
        return sum(1 for e in s.Edges if e.Degenerated)

    s = models.sphere()
    assert kinds(s) == ["Sphere"] and degenerated(s) == 2 and s.Solids
    assert kinds(models.hemisphere()) == ["Plane", "Sphere"] and degenerated(models.hemisphere()) == 1
    for tip, k in (("ogive", "SurfaceOfRevolution"), ("sphere", "Sphere"), ("cone", "Cone")):
        b = models.bullet(tip)
        assert k in kinds(b) and degenerated(b) == 1 and b.isClosed()
    b = models.bspline_sphere()
    assert kinds(b) == ["BSplineSurface"] and degenerated(b) == 2 and b.Volume > 0
    assert kinds(models.bspline_revolution()) == ["SurfaceOfRevolution"]
    assert kinds(models.bspline_extrusion()) == ["SurfaceOfExtrusion"]
    z = models.bezier_faces()
    assert kinds(z) == ["BezierSurface"] * 4 and not z.Shells
    for name in ("tiny_chamfer_box", "sliver_step"):
        s = models.DEGENERATE[name]()
        assert s.ShapeType == "Solid" and min(e.Length for e in s.Edges) < 1e-3 * s.BoundBox.DiagonalLength
    sliver = min(models.sliver_step().Faces, key=lambda f: f.Area)
    assert sliver.Area == pytest.approx(0.05 * 30.0)
    for name in ("loose_faces_sewable", "loose_faces_gap"):
        s = models.DEGENERATE[name]()
        assert s.ShapeType == "Compound" and not s.Shells and len(s.Faces) == 5
    assert math.isclose(sum(f.Area for f in models.loose_faces_sewable().Faces),
                        models.chamfered_cylinder().Area, rel_tol=1e-9)


def _pole_fan(face, pole_v, ring_v, count=8):
    """A fan of `count` triangles round a face's pole at v = pole_v, its ring at
    v = ring_v: (ids, uv, normals, tri) as the pipeline hands them to apex_poles (node 0
    the pole, its normal OCC's limit from inside the face)."""
    from NagataWB.patches import assemble
    u0, u1, _, _ = face.ParameterRange
    us = np.linspace(u0, u1, count, endpoint=False)
    uv = np.array([(0.5 * (u0 + u1), pole_v)] + [(u, ring_v) for u in us])
    normals = np.array([assemble._normal_near(face, u, v) for u, v in uv])
    tri = np.array([[0, 1 + k, 1 + (k + 1) % count] for k in range(count)])
    return np.arange(len(uv)), uv, normals, tri


def test_a_revolved_nose_is_an_apex_and_a_sphere_s_pole_is_not():
    """A pole of a free-form face is a point of its own (an apex: wing_fuselage's nose,
    97 deg off) when its ring of normals keeps its spread closer in; a smooth pole's
    spread shrinks with the distance (a B-spline sphere's, as Rhino writes them)."""
    from NagataWB.patches import assemble
    nose = next(f for f in models.bullet("ogive").Faces if type(f.Surface).__name__ == "SurfaceOfRevolution")
    sphere = models.bspline_sphere().Faces[0]
    cases = []
    _, _, v0, v1 = nose.ParameterRange
    cases.append((nose, v1, v1 - 0.02 * (v1 - v0), {0}))
    _, _, w0, w1 = sphere.ParameterRange
    for pole, step in ((w0, 0.15), (w1, -0.15)):     # ring normals spread 27 deg (the nose's: 32)
        cases.append((sphere, pole, pole + step * (w1 - w0), set()))
    for face, pole_v, ring_v, expect in cases:
        ids, uv, normals, tri = _pole_fan(face, pole_v, ring_v)
        assert assemble._spread_deg(normals[1:]) > assemble.APEX_SPREAD_DEG     # both rings spread
        found = assemble.apex_poles(face, ids, uv, normals, (tri, np.zeros((0, 4), np.int64)), [0])
        assert set(found) == expect, (type(face.Surface).__name__, pole_v)
        for ring_id, ruling in found.get(0, {}).items():
            # each ring node's ruling keeps the normal the face has at the tip along it,
            # not the ring node's own (the profile turns between the two)
            u = uv[ring_id, 0]
            tip = np.array(tuple(face.normalAt(u, pole_v - 1e-4 * (pole_v - ring_v))))
            assert np.degrees(np.arccos(min(1.0, float(ruling @ tip)))) < 0.01
            assert np.degrees(np.arccos(min(1.0, float(ruling @ normals[ring_id])))) > 0.1


def test_an_edge_whose_curve_ends_off_its_vertex_is_run_into_it():
    """A vertex 0.1 off the start of its edge's curve (a file's tolerance allows it;
    gmsh_SampleCrankshaft4A.stp has 0.149 mm): the edge's inner nodes, on the curve, are
    shifted by that mismatch at the vertex's end, falling linearly in arc length to none
    at the other end, so that no jump is left beside the vertex.  A mismatch under the
    smooth angle's slope times the spacing (1e-6 at 1 mm) moves nothing."""
    import math
    from NagataWB.conversion.assembly import edges_onto_vertices
    from NagataWB.meshing.sizing import edge_points
    edge = Part.LineSegment(FreeCAD.Vector(0, 0, 0), FreeCAD.Vector(10, 0, 0)).toShape()
    slope = math.tan(math.radians(0.05))
    for lift, moved in ((0.1, True), (1e-6, False)):
        nodes = np.array([[k, 0.0, 0.0] for k in range(11)])
        nodes[0, 2] = lift
        out = edges_onto_vertices(nodes, {1: np.arange(11)}, {1: edge_points(edge)}, slope, 1e-9)
        run = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(nodes, axis=0), axis=1))]
        want = lift * (1.0 - run / run[-1]) if moved else np.r_[lift, np.zeros(10)]
        assert np.allclose(out[:, 2], want, atol=1e-12), out
        assert np.allclose(out[:, :2], nodes[:, :2])
