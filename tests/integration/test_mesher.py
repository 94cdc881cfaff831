# SPDX-License-Identifier: LGPL-2.1-or-later
"""Real gmsh (in its worker process) and real FreeCAD: conformity, counts, orientation and
(u, v) of NagataWB.meshing.mesher on generated solids and on files of shared/cad."""
import math
import os
import time

import numpy as np
import pytest

from conftest import ROOT, SHARED_CAD

FreeCAD = pytest.importorskip("FreeCAD")
import Part  # noqa: E402  (FreeCAD must come first)

from NagataWB import models  # noqa: E402
from NagataWB.meshing import mesher, meshplan  # noqa: E402
from NagataWB.errors import InputError, MeshError  # noqa: E402


def edge_faces(shape, faces=None):
    """{edge index: [face indices]} (1-based), from the faces' edge lists (only the faces
    in `faces` if given)."""
    out = {}
    for fi, face in enumerate(shape.Faces, start=1):
        if faces is not None and fi not in faces:
            continue
        for e in face.Edges:
            for ei, E in enumerate(shape.Edges, start=1):
                if E.isSame(e):
                    out.setdefault(ei, []).append(fi)
    return out


def mesh_edge_uses(result):
    """{(a, b) a < b: [face of each use]} over all elements."""
    uses = {}
    for fi, f in result.faces.items():
        for conn in (f.tri, f.quad):
            k = conn.shape[1]
            for j in range(k):
                a, b = conn[:, j], conn[:, (j + 1) % k]
                for x, y in zip(np.minimum(a, b).tolist(), np.maximum(a, b).tolist()):
                    if x != y:          # the collapsed side of a quad [P, B, C, P] at a pole
                        uses.setdefault((x, y), []).append(fi)
    return uses


ROUTES = {"grid", "occ", "occ-alt5", "occ-alt1", "plane", "plane-tri", "occ-tri"}


def check_mesh(shape, result, closed=True, uv_tol=None):
    """Asserts the properties mesh_shape promises; returns a few measured figures.  Faces
    in result.failed are left out of the mesh: the meshed rest must still conform, open
    only along the CAD edges of the failed faces."""
    size = shape.BoundBox.DiagonalLength
    nodes = result.nodes
    assert set(result.faces) | set(result.failed) == set(range(1, len(shape.Faces) + 1))
    assert not set(result.faces) & set(result.failed)
    assert all(result.failed[fi] for fi in result.failed)       # a reason for each
    for fi, f in result.faces.items():
        assert f.route in ROUTES and f.pieces == 1, (fi, f.route, f.pieces)
        assert f.structured == (f.route == "grid"), (fi, f.route)
        assert all(r != f.route and why for r, why in f.attempts), (fi, f.attempts)
        # collapsed quads (poles, apexes, collapsed corners) are [P, B, C, P]: exactly one
        # repeated corner, at positions 3 and 0
        q = f.quad
        distinct = np.array([len(set(row)) for row in q.tolist()], int).reshape(-1)
        assert (distinct >= 3).all(), fi
        assert ((distinct == 4) | (q[:, 0] == q[:, 3])).all(), \
            (fi, "collapsed quads not [P, B, C, P]", q[(distinct == 3) & (q[:, 0] != q[:, 3])][:3].tolist())
    uses = mesh_edge_uses(result)
    # conformity: on a closed solid every mesh edge is used twice (no hanging node, no gap),
    # but once along a CAD edge of a face left out
    if closed:
        open_edges = set()
        for ei, ff in edge_faces(shape, result.failed).items():
            ids = result.edges.get(ei)
            if ids is not None:
                open_edges.update(zip(np.minimum(ids[:-1], ids[1:]).tolist(), np.maximum(ids[:-1], ids[1:]).tolist()))
        bad = {e: u for e, u in uses.items() if len(u) != (1 if e in open_edges else 2)}
        assert not bad, "mesh edges not used exactly twice: %s" % list(bad.items())[:5]
    # along each CAD edge: consecutive nodes are mesh edges used by exactly its meshed faces
    ef = edge_faces(shape, result.faces)
    ef_all = edge_faces(shape)
    for ei, ids in result.edges.items():
        if ei in result.degenerate_edges:
            continue
        edge = shape.Edges[ei - 1]
        assert len(ids) == result.edge_counts[ei] + 1
        ends = [np.array(tuple(edge.valueAt(t))) for t in (edge.FirstParameter, edge.LastParameter)]
        assert np.linalg.norm(nodes[ids[0]] - ends[0]) < 1e-6 * size
        assert np.linalg.norm(nodes[ids[-1]] - ends[1]) < 1e-6 * size
        # the nodes run the way the edge's parameter runs
        t0, t1 = edge.FirstParameter, edge.LastParameter
        t = np.array([edge.Curve.parameter(FreeCAD.Vector(*nodes[i])) for i in ids])
        if edge.Curve.isPeriodic():
            period = edge.Curve.period()
            t = t0 + np.mod(t - t0 + 1e-9 * period, period) - 1e-9 * period
        if ids[0] == ids[-1]:            # closed edge: its vertex is at both ends
            t[0], t[-1] = t0, t1
        assert (np.diff(t) > 0).all(), (ei, t)
        for a, b in zip(ids[:-1], ids[1:]):
            faces_here = sorted(uses[(min(a, b), max(a, b))])
            want = sorted(ef[ei]) if len(ef_all[ei]) > 1 or not closed else sorted(ef[ei] * 2)
            assert faces_here == want, (ei, faces_here, want)
    # a node on a CAD edge is on the edge's curve, which may stand off the face's surface
    # by the edge's tolerance (STEP files): allow that there, 1e-7 of the size elsewhere
    node_tol = np.full(len(nodes), uv_tol if uv_tol is not None else 1e-7 * size)
    for ei, ids in result.edges.items():
        edge = shape.Edges[ei - 1]
        slack = edge.Tolerance + max(v.Tolerance for v in edge.Vertexes)
        node_tol[ids] = np.maximum(node_tol[ids], slack)
    worst_uv = 0.0
    for fi, f in result.faces.items():
        face = shape.Faces[fi - 1]
        # (u, v) of the nodes and of the element corners map back to the nodes
        back = np.array([tuple(face.valueAt(float(u), float(v))) for u, v in f.node_uv])
        err = np.linalg.norm(back - nodes[f.node_ids], axis=1)
        tol = node_tol[f.node_ids]
        assert (err <= tol).all(), (fi, err.max(), tol[np.argmax(err - tol)])
        worst_uv = max(worst_uv, float(err.max()))
        for conn, cuv in ((f.tri, f.tri_uv), (f.quad, f.quad_uv)):
            if len(conn) == 0:
                continue
            flat = cuv.reshape(-1, 2)
            back = np.array([tuple(face.valueAt(float(u), float(v))) for u, v in flat])
            err = np.linalg.norm(back - nodes[conn.ravel()], axis=1)
            assert (err <= node_tol[conn.ravel()]).all(), (fi, "corner uv", err.max())
            # continuity across seams: the element's mean (u, v) maps near the element
            # (a corner left on the far side of a seam would put it a diameter away)
            p = nodes[conn]
            diameter = np.linalg.norm(p - np.roll(p, 1, axis=1), axis=2).max(axis=1)
            mid = cuv.mean(axis=1)
            at_mid = np.array([tuple(face.valueAt(float(u), float(v))) for u, v in mid])
            assert (np.linalg.norm(at_mid - p.mean(axis=1), axis=1) <= diameter).all(), fi
            s = face.Surface
            # orientation against face.normalAt, averaged over the corners (each corner
            # projected on its own: an element's centre can project to the far side of a
            # small tube)
            p = nodes[conn]
            if conn.shape[1] == 3:
                g = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
            else:
                g = np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 1])
            node_normal = {}
            for i in np.unique(conn).tolist():
                u, v = s.parameter(FreeCAD.Vector(*nodes[i]))
                node_normal[i] = tuple(face.normalAt(u, v))
            n = np.array([[node_normal[i] for i in row] for row in conn.tolist()]).sum(axis=1)
            dots = np.einsum("ij,ij->i", g / np.linalg.norm(g, axis=1)[:, None], np.array(n))
            assert dots.min() > 0.0, (fi, dots.min())
    return {"uv": worst_uv, "nodes": len(nodes)}


def all_faces(shape, structured=True, quads=True):
    return {i: {"structured": structured, "quads": quads} for i in range(1, len(shape.Faces) + 1)}


def counts_by_length(shape, h):
    return {i: max(1, math.ceil(e.Length / h)) for i, e in enumerate(shape.Edges, start=1)
            if not e.Degenerated}


def planned(shape, plans, requested):
    """The counts mesh_shape plans (meshplan through mesher.plan_counts), degenerate edges
    (poles) included."""
    topo = mesher.face_topology(shape, plans)
    return topo, mesher.plan_counts(shape, topo, plans, requested, "test")


def collapsed(quad):
    """Mask of the collapsed quads [P, B, C, P]."""
    return quad[:, 0] == quad[:, 3]


def structured_counts_hold(shape, result, requested, plans=None):
    """Every face the plan structures is meshed by the grid route with the planned counts
    (>= the request; opposite sides equal), and has exactly the elements a transfinite grid
    of those counts has: quads, with one row of collapsed quads [P, B, C, P] along each pole
    side and at the collapsed corner of a 3-sided face (two triangles per quad and one per
    collapsed quad when triangles are asked)."""
    plans = plans or all_faces(shape)
    topo, counts = planned(shape, plans, requested)
    for ei, n in result.edge_counts.items():
        assert n == counts[ei] >= requested.get(ei, 1), (ei, n, counts[ei])
    for t in topo:
        fi = t["index"]
        if not t["structured"] or fi not in result.faces:
            continue
        f = result.faces[fi]
        assert f.route == "grid" and f.structured, (fi, f.route, f.attempts)
        sides = t["edges"]
        n = [counts[e] for e in sides]
        if len(sides) == 4:
            assert n[0] == n[2] and n[1] == n[3], (fi, n)
            cells = n[0] * n[1]
            rows = sum(n[k] for k, e in enumerate(sides) if e in t["degenerate"])
        else:
            k = meshplan.choose_apex({"edges": sides}, counts)
            cells, rows = n[k] * n[(k + 1) % 3], n[(k + 1) % 3]
        if f.quads:
            assert len(f.tri) == 0 and len(f.quad) == cells, (fi, len(f.tri), len(f.quad), cells)
            assert collapsed(f.quad).sum() == rows, (fi, collapsed(f.quad).sum(), rows)
        else:
            assert len(f.quad) == 0
            assert len(f.tri) == 2 * cells - rows, (fi, len(f.tri), cells, rows)


def test_box_structured_quads_with_counts_per_direction():
    box = Part.makeBox(10, 20, 30)
    requested = {}
    for i, e in enumerate(box.Edges, start=1):
        d = e.valueAt(e.LastParameter) - e.valueAt(e.FirstParameter)
        requested[i] = 3 if abs(d.x) > 1e-9 else (4 if abs(d.y) > 1e-9 else 5)
    r = mesher.mesh_shape(box, all_faces(box), requested, input_name="box")
    check_mesh(box, r)
    assert r.edge_counts == requested
    structured_counts_hold(box, r, requested)
    assert sum(len(f.quad) for f in r.faces.values()) == 2 * (3 * 4 + 4 * 5 + 3 * 5)
    assert all(len(f.tri) == 0 and f.structured for f in r.faces.values())
    assert len(r.nodes) == 2 * (3 * 4 + 4 * 5 + 3 * 5) + 2   # Euler: V = E - F + 2 on quads


def test_raw_requests_are_reconciled_across_chains():
    # one edge asks for 7: its whole class of parallel edges follows, neighbours share it
    box = Part.makeBox(10, 10, 10)
    requested = {i: 2 for i in range(1, 13)}
    requested[1] = 7
    r = mesher.mesh_shape(box, all_faces(box), requested, input_name="box")
    check_mesh(box, r)
    sevens = [i for i, n in r.edge_counts.items() if n == 7]
    assert len(sevens) == 4 and 1 in sevens
    structured_counts_hold(box, r, requested)


def test_filleted_box():
    box = Part.makeBox(10, 10, 10)
    shape = box.makeFillet(2, box.Edges)
    req = counts_by_length(shape, 1.0)
    r = mesher.mesh_shape(shape, all_faces(shape), req, input_name="filleted box")
    check_mesh(shape, r)
    structured_counts_hold(shape, r, req)
    assert all(f.structured and f.route == "grid" for f in r.faces.values())
    # the 8 corner blends each collapse one corner: a row of collapsed quads there
    corner_faces = [i for i, f in r.faces.items() if collapsed(f.quad).any()]
    assert len(corner_faces) == 8
    topo = {t["index"]: t for t in mesher.face_topology(shape, all_faces(shape))}
    assert all(len(topo[i]["edges"]) == 3 or topo[i]["degenerate"] for i in corner_faces)
    tri = mesher.mesh_shape(shape, all_faces(shape, quads=False), req, input_name="filleted box")
    check_mesh(shape, tri)
    structured_counts_hold(shape, tri, req, all_faces(shape, quads=False))
    assert sorted(i for i, c in tri.counts.items() if c["pole_triangles"]) == sorted(corner_faces)


@pytest.mark.parametrize("quads", [True, False])
def test_cylinder_periodic_face_with_seam(quads):
    cyl = Part.makeCylinder(5, 10)
    lateral = next(i for i, f in enumerate(cyl.Faces, start=1) if type(f.Surface).__name__ == "Cylinder")
    seam = next(i for i, e in enumerate(cyl.Edges, start=1) if type(e.Curve).__name__ == "Line")
    circles = [i for i in range(1, len(cyl.Edges) + 1) if i != seam]
    req = {seam: 5, circles[0]: 15, circles[1]: 12}
    r = mesher.mesh_shape(cyl, all_faces(cyl, quads=quads), req, input_name="cylinder")
    check_mesh(cyl, r)
    # the seam is a side of the parameter rectangle, nothing is halved: the circles are
    # opposite sides and take the larger request, odd as it is
    assert r.edge_counts[circles[0]] == r.edge_counts[circles[1]] == 15
    assert r.edge_counts[seam] == 5
    f = r.faces[lateral]
    assert f.structured and f.route == "grid" and f.pieces == 1 and f.attempts == []
    if quads:
        assert len(f.quad) == 15 * 5 and len(f.tri) == 0
    else:
        assert len(f.tri) == 2 * 15 * 5 and len(f.quad) == 0
    # the seam's nodes appear once and the circle's node list closes on itself
    assert r.edges[circles[0]][0] == r.edges[circles[0]][-1]
    assert len(set(r.edges[circles[0]].tolist())) == 15
    assert len(f.node_ids) == 15 * 6
    # the two columns of elements at the seam take its two u (0 and 2 pi): every element's
    # corners span less than an element in u
    cuv = f.quad_uv if quads else f.tri_uv
    assert (np.ptp(cuv[:, :, 0], axis=1) < 2 * math.pi / 15 + 1e-9).all()
    assert np.isclose(cuv[:, :, 0].min(), 0.0) and np.isclose(cuv[:, :, 0].max(), 2 * math.pi)


def test_sphere_grid_with_collapsed_pole_quads():
    sph = Part.makeSphere(5)
    seam = next(i for i, e in enumerate(sph.Edges, start=1) if not e.Degenerated)
    r = mesher.mesh_shape(sph, {1: {"structured": True, "quads": True}}, {seam: 8},
                          input_name="sphere")
    check_mesh(sph, r)
    structured_counts_hold(sph, r, {seam: 8}, {1: {"structured": True, "quads": True}})
    f = r.faces[1]
    assert f.pieces == 1 and f.structured and f.route == "grid"
    assert len(r.degenerate_edges) == 2 and len(f.pole_nodes) == 2
    assert sorted(f.pole_nodes.tolist()) == sorted(r.degenerate_edges.values())
    # one grid of 16 (round, from the aspect ratio equator / meridian = 2) x 8 quads; the
    # rows at the poles are 16 collapsed quads [P, B, C, P] each, no triangles
    assert len(f.quad) == 16 * 8 and len(f.tri) == 0
    at_pole = f.quad[collapsed(f.quad)]
    assert len(at_pole) == 2 * 16
    assert sorted(np.unique(at_pole[:, 0], return_counts=True)[1].tolist()) == [16, 16]
    assert set(at_pole[:, 0].tolist()) == set(f.pole_nodes.tolist())
    assert not np.isin(f.quad[~collapsed(f.quad)], f.pole_nodes).any()
    # nodes: 7 rings of 16 between the poles, and the two poles
    assert len(r.nodes) == 7 * 16 + 2
    tri = mesher.mesh_shape(sph, {1: {"structured": True, "quads": False}}, {seam: 8},
                            input_name="sphere")
    check_mesh(sph, tri)
    t = tri.faces[1]
    assert len(t.quad) == 0 and len(t.tri) == 2 * 16 * 8 - 2 * 16
    assert tri.counts[1]["pole_triangles"] == 2 * 16


def test_cone_frustum_and_apex():
    frustum = Part.makeCone(5, 2, 10)
    r = mesher.mesh_shape(frustum, all_faces(frustum), counts_by_length(frustum, 1.0),
                          input_name="frustum")
    check_mesh(frustum, r)
    lateral = next(i for i, f in enumerate(frustum.Faces, start=1) if type(f.Surface).__name__ == "Cone")
    assert r.faces[lateral].structured and len(r.faces[lateral].tri) == 0
    cone = Part.makeCone(5, 0, 10)
    r = mesher.mesh_shape(cone, all_faces(cone), counts_by_length(cone, 1.0), input_name="cone")
    check_mesh(cone, r)
    lateral = next(i for i, f in enumerate(cone.Faces, start=1) if type(f.Surface).__name__ == "Cone")
    structured_counts_hold(cone, r, counts_by_length(cone, 1.0))
    f = r.faces[lateral]
    base = next(i for i, e in enumerate(cone.Edges, start=1) if type(e.Curve).__name__ == "Circle"
                and not e.Degenerated)
    # the apex row: one collapsed quad [apex, B, C, apex] per base element
    assert f.structured and len(f.tri) == 0 and len(f.pole_nodes) == 1
    assert collapsed(f.quad).sum() == r.edge_counts[base]
    assert set(f.quad[collapsed(f.quad)][:, 0].tolist()) == set(f.pole_nodes.tolist())
    tri = mesher.mesh_shape(cone, all_faces(cone, quads=False), counts_by_length(cone, 1.0),
                            input_name="cone")
    check_mesh(cone, tri)
    c = tri.counts[lateral]
    assert c["structured"] and c["quad"] == 0 and c["pole_triangles"] == r.edge_counts[base]


def test_torus_doubly_periodic():
    torus = Part.makeTorus(10, 3)
    req = {1: 24, 2: 8}
    r = mesher.mesh_shape(torus, {1: {"structured": True, "quads": True}}, req, input_name="torus")
    check_mesh(torus, r)
    assert r.faces[1].pieces == 1 and r.faces[1].route == "grid"
    assert len(r.faces[1].quad) == 24 * 8
    assert len(r.nodes) == 24 * 8


def partial_shapes():
    V = FreeCAD.Vector
    z = V(0, 0, 1)
    return {"lune": Part.makeSphere(5, V(), z, -90, 90, 180),
            "hemisphere": Part.makeSphere(5, V(), z, 0, 90, 360),
            "sphere band": Part.makeSphere(5, V(), z, -30, 45, 360),
            "cone sector": Part.makeCone(5, 0, 10, V(), z, 90),
            "torus sector": Part.makeTorus(10, 3, V(), z, 0, 360, 90),
            "torus half tube": Part.makeTorus(10, 3, V(), z, -90, 90, 360)}


@pytest.mark.parametrize("name", sorted(partial_shapes()))
def test_partial_periodic_faces(name):
    shape = partial_shapes()[name]
    req = counts_by_length(shape, shape.BoundBox.DiagonalLength / 12)
    r = mesher.mesh_shape(shape, all_faces(shape), req, input_name=name)
    check_mesh(shape, r)
    structured_counts_hold(shape, r, req)
    curved = [i for i, f in enumerate(shape.Faces, start=1) if type(f.Surface).__name__ != "Plane"]
    # every curved face is one grid, the lune too (its poles are two sides of its
    # parameter rectangle)
    assert all(r.faces[i].structured and r.faces[i].route == "grid" for i in curved)


def test_cut_cylinders():
    V = FreeCAD.Vector
    # cylinder cut by an inclined plane: the seamed face is one grid, the cut lines trimmed
    cutter = Part.makeBox(40, 40, 40, V(-20, -20, 12))
    cutter.rotate(V(0, 0, 12), V(1, 0, 0), 20)
    oblique = Part.makeCylinder(5, 20).cut(cutter)
    # cylinder drilled across: the bore (one wire: two closed intersection curves and a
    # seam) is one grid; the cut touches the outer face's edges, which must stay its own
    drilled = Part.makeCylinder(5, 20).cut(Part.makeCylinder(1.5, 20, V(0, -10, 10), V(0, 1, 0)))
    for name, shape in (("oblique", oblique), ("drilled", drilled)):
        req = counts_by_length(shape, shape.BoundBox.DiagonalLength / 25)
        r = mesher.mesh_shape(shape, all_faces(shape), req, input_name=name)
        check_mesh(shape, r)
        structured_counts_hold(shape, r, req)
        for i, f in enumerate(shape.Faces, start=1):
            if type(f.Surface).__name__ == "Cylinder" and len(f.Wires) == 1:
                assert r.faces[i].structured and r.faces[i].route == "grid", (name, i)
            elif len(f.Wires) > 1:
                assert not r.faces[i].structured


def test_plate_with_hole_unstructured_with_size():
    plate = Part.makeBox(40, 30, 2).cut(Part.makeCylinder(5, 2, FreeCAD.Vector(20, 15, 0)))
    fp = all_faces(plate)
    holed = [i for i, f in enumerate(plate.Faces, start=1) if len(f.Wires) > 1]
    assert len(holed) == 2
    for i in holed:
        fp[i]["size"] = 1.5
    r = mesher.mesh_shape(plate, fp, counts_by_length(plate, 2.0), input_name="plate")
    check_mesh(plate, r)
    for i in holed:
        assert not r.faces[i].structured
        assert len(r.faces[i].quad) > 100           # recombined, sized
    coarse = mesher.mesh_shape(plate, {i: dict(fp[i], size=6.0) for i in fp},
                               counts_by_length(plate, 2.0), input_name="plate")
    check_mesh(plate, coarse)
    assert sum(len(coarse.faces[i].quad) + len(coarse.faces[i].tri) for i in holed) < \
        sum(len(r.faces[i].quad) + len(r.faces[i].tri) for i in holed)


@pytest.mark.parametrize("name", ["occt_screw.step", "caxif_xr2-ct-214_l-bracket.stp",
                                  "gmsh_cube_filet.stp", "gmsh_Kurbelwelle.stp"])
def test_shared_cad_files(name):
    shape = Part.Shape()
    shape.read(os.path.join(SHARED_CAD, name))
    req = counts_by_length(shape, shape.BoundBox.DiagonalLength / 25)
    r = mesher.mesh_shape(shape, all_faces(shape), req, input_name=name)
    check_mesh(shape, r, closed=bool(shape.Solids) and shape.isClosed())
    structured_counts_hold(shape, r, req)
    assert sum(c["structured"] for c in r.counts.values()) > 0
    assert r.seconds < 30


def deadline(seconds):
    """A poll for mesh_shape that stops it after `seconds` (a mesher that loops must fail
    the test, not hang the suite)."""
    end = time.monotonic() + seconds

    def poll():
        if time.monotonic() > end:
            raise RuntimeError("mesh_shape still running after %g s" % seconds)
    return poll


@pytest.mark.parametrize("algorithm,cause", [(8, "gmsh crashed (signal 11, SIGSEGV)"),
                                             (7, "gmsh crashed (signal 6, SIGABRT): Error   : BAMG failed")])
def test_real_gmsh_crash_costs_a_route_and_the_face_falls_back(algorithm, cause):
    # on this CATIA cone gmsh 4.8's algorithm 8 segfaults and BAMG (7) aborts (seen here):
    # each face it kills goes on to the next route (gmsh's Delaunay) and is meshed there
    shape = Part.read(os.path.join(SHARED_CAD, "occt_OCC8842_cone_CATIA.igs"))
    req = counts_by_length(shape, shape.BoundBox.DiagonalLength / 10)
    r = mesher.mesh_shape(shape, all_faces(shape, structured=False), req,
                          input_name="occt_OCC8842_cone_CATIA.igs", algorithm=algorithm, poll=deadline(90))
    check_mesh(shape, r, closed=False)
    assert r.failed == {} and sorted(r.faces) == [1, 2, 3]
    fell = {fi: f for fi, f in r.faces.items() if f.attempts}
    assert fell, "gmsh did not crash here any more: find another input"
    for fi, f in fell.items():
        assert f.route == "occ-alt5", (fi, f.route)
        assert [a[0] for a in f.attempts] == ["occ"] and f.attempts[0][1].startswith(cause), f.attempts
    for fi, f in r.faces.items():
        if not f.attempts:
            assert f.route == "occ"


def gmsh_routes(chain):
    """The gmsh routes of a route chain in the order tried (occ-alt once per algorithm)."""
    out = []
    for r in chain:
        if r == "occ-alt":
            out += ["occ-alt%d" % a for a in mesher.ALT_ALGORITHMS]
        elif r not in getattr(mesher, "IN_PROCESS", ("grid",)):
            out.append(r)
    return out


def attempts_of(result, fi):
    """[(route, why)] tried on face fi: its FaceMesh's attempts, or parsed from failed."""
    if fi in result.faces:
        return list(result.faces[fi].attempts)
    return [tuple(part.split(": ", 1)) for part in result.failed[fi].split("; ")
            if part.split(": ", 1)[0] in ROUTES]


def check_gmsh_deaths(result, faces, why):
    """On each face: every gmsh route of its chain was tried and died with `why` (after a
    hang, only the first); the face is then either meshed by a route without gmsh or left
    out."""
    want = gmsh_routes(mesher.ROUTES_FREE)
    if "took more than" in why:
        # a face gmsh hangs on is not given to gmsh again: the route without gmsh next
        want = want[:1]
    for fi in faces:
        tried = attempts_of(result, fi)
        died = [(r, w) for r, w in tried if r in want]
        assert died == [(r, why) for r in want], (fi, tried)
        if fi in result.faces:
            assert result.faces[fi].route in getattr(mesher, "IN_PROCESS", ()), result.faces[fi].route


def holed_plate():
    """A plate with a hole: its two holed faces need gmsh, the rest are grids."""
    plate = Part.makeBox(40, 30, 2).cut(Part.makeCylinder(5, 2, FreeCAD.Vector(20, 15, 0)))
    holed = [i for i, f in enumerate(plate.Faces, start=1) if len(f.Wires) > 1]
    assert len(holed) == 2
    return plate, holed


@pytest.mark.parametrize("fault,expect,workers", [("abort", "gmsh crashed (signal 6, SIGABRT)", 1),
                                                  ("exit", "gmsh worker exited with status 7", 2)])
def test_forced_crash_leaves_out_only_the_faces_gmsh_must_mesh(monkeypatch, fault, expect, workers):
    # every gmsh run dies: the structured faces still mesh by the grid route, the holed
    # faces end in result.failed with each route's death named; the rest conforms, open
    # only along the holed faces' edges (workers=1: both faces in one worker, which must
    # go on after a death on the first)
    monkeypatch.setenv("NAGATA_MESH_WORKER_FAULT", fault)
    plate, holed = holed_plate()
    req = counts_by_length(plate, 4.0)
    r = mesher.mesh_shape(plate, all_faces(plate), req, input_name="plate.brep", workers=workers,
                          poll=deadline(60))
    check_mesh(plate, r)
    structured_counts_hold(plate, r, req)
    assert set(r.failed) <= set(holed)
    assert all(f.route == "grid" and f.attempts == [] for fi, f in r.faces.items() if fi not in holed)
    check_gmsh_deaths(r, holed, expect)


def test_forced_hang_is_cut_by_the_face_limit(monkeypatch):
    monkeypatch.setenv("NAGATA_MESH_WORKER_FAULT", "hang")
    plate, holed = holed_plate()
    t0 = time.time()
    r = mesher.mesh_shape(plate, all_faces(plate), counts_by_length(plate, 4.0), input_name="plate.brep",
                          timeout=0.5, poll=deadline(60))
    check_mesh(plate, r)
    assert set(r.failed) <= set(holed)
    check_gmsh_deaths(r, holed, "gmsh took more than 0.5 s")
    # half a second per gmsh route and face, not FACE_TIMEOUT
    assert time.time() - t0 < mesher.FACE_TIMEOUT / 2


def test_face_limit_is_capped(monkeypatch):
    # a caller's longer timeout does not lift the per-face limit above FACE_TIMEOUT
    monkeypatch.setenv("NAGATA_MESH_WORKER_FAULT", "hang")
    monkeypatch.setattr(mesher, "FACE_TIMEOUT", 0.5)
    plate, holed = holed_plate()
    r = mesher.mesh_shape(plate, all_faces(plate), counts_by_length(plate, 4.0), input_name="plate.brep",
                          timeout=600, poll=deadline(60))
    check_gmsh_deaths(r, holed, "gmsh took more than 0.5 s")


def test_collapsed_quads_keep_their_form_when_flipped():
    # reversed shapes: every grid element is flipped to agree with face.normalAt, and the
    # pole/apex quads must come out [P, C, B, P], not [P, P, C, B]
    for name, shape in (("cone", Part.makeCone(5, 0, 10).reversed()),
                        ("sphere", Part.makeSphere(5).reversed())):
        req = counts_by_length(shape, 2.0)
        r = mesher.mesh_shape(shape, all_faces(shape), req, input_name=name)
        check_mesh(shape, r)
        structured_counts_hold(shape, r, req)
        curved = next(f for f in r.faces.values() if len(f.pole_nodes))
        assert curved.flipped == len(curved.quad) and collapsed(curved.quad).any()


def test_grid_faces_need_no_gmsh(monkeypatch):
    # a shape of structured faces only never starts gmsh: no interpreter is looked for
    monkeypatch.setenv("NAGATA_PYTHON", "/nonexistent/python3")
    box = Part.makeBox(1, 2, 3)
    r = mesher.mesh_shape(box, all_faces(box), {}, input_name="box")
    check_mesh(box, r)
    assert {f.route for f in r.faces.values()} == {"grid"}


def test_bad_inputs_are_input_errors(monkeypatch):
    box = Part.makeBox(1, 1, 1)
    with pytest.raises(InputError, match="face_plans names face 7"):
        mesher.mesh_shape(box, {7: {}}, {}, input_name="box")
    with pytest.raises(InputError, match="edge 2: element count 0"):
        mesher.mesh_shape(box, {}, {2: 0}, input_name="box")
    monkeypatch.setenv("NAGATA_PYTHON", "/nonexistent/python3")
    with pytest.raises(MeshError, match="^box: no Python interpreter at /nonexistent/python3"):
        mesher.mesh_shape(box, {}, {}, input_name="box")     # unstructured: gmsh needed


def test_worker_interpreter_is_the_system_python():
    assert mesher.worker_python() == "/usr/bin/python3"


IN_FREECAD_SCRIPT = r'''
import os, sys
sys.path.insert(0, os.environ["NAGATA_ROOT"])
out = open(os.environ["NAGATA_OUT"], "w")
rc = 1
try:
    import FreeCAD, Part
    from NagataWB.meshing import mesher
    from NagataWB.errors import MeshError
    box = Part.makeBox(1, 2, 3)
    r = mesher.mesh_shape(box, {i: {"structured": True, "quads": True} for i in range(1, 7)},
                          {i: 2 for i in range(1, 13)}, input_name="box")
    out.write("MESHED %d %s %d\n" % (len(r.nodes), sys.executable, FreeCAD.GuiUp))
    os.environ["NAGATA_MESH_WORKER_FAULT"] = "abort"
    plans = {i: {"structured": i > 2, "quads": True} for i in range(1, 7)}
    r = mesher.mesh_shape(box, plans, {i: 2 for i in range(1, 13)}, input_name="box")
    first = (r.faces[1].attempts[0][1] if 1 in r.faces and r.faces[1].attempts
             else r.failed.get(1, ": ").split("; ")[0].split(": ", 1)[1])
    out.write("FACES %s %s\n" % (sorted(set(r.faces) | set(r.failed)), all(
        fi in r.failed or r.faces[fi].route in mesher.IN_PROCESS for fi in (1, 2))))
    out.write("FIRST %s\n" % first)
    rc = 0
except Exception as e:
    out.write("FAILED %s %s\n" % (type(e).__name__, e))
out.close()
os._exit(rc)
'''

# the Start page's web engine aborts when FreeCAD runs as root: start in Part instead
GUI_USER_CFG = """<?xml version="1.0" encoding="UTF-8" standalone="no" ?>
<FCParameters><FCParamGroup Name="Root"><FCParamGroup Name="BaseApp">
<FCParamGroup Name="Preferences"><FCParamGroup Name="General">
<FCText Name="AutoloadModule">PartWorkbench</FCText>
</FCParamGroup></FCParamGroup></FCParamGroup></FCParamGroup></FCParameters>
"""


@pytest.mark.parametrize("front", ["freecadcmd", "gui"])
def test_caller_inside_freecad_survives_a_crash(tmp_path, front):
    # inside FreeCAD sys.executable is FreeCAD's binary: the worker must still run
    # under /usr/bin/python3, and its abort must not end FreeCAD (nor its GUI)
    import shutil
    import subprocess
    need = ["freecadcmd"] if front == "freecadcmd" else ["freecad", "xvfb-run"]
    if any(shutil.which(p) is None for p in need):
        pytest.skip("not installed: %s" % " ".join(need))
    script = tmp_path / "mesh_in_freecad.py"
    script.write_text(IN_FREECAD_SCRIPT)
    out_file = tmp_path / "out.txt"
    env = dict(os.environ, NAGATA_ROOT=ROOT,
               NAGATA_OUT=str(out_file))
    env.pop("NAGATA_MESH_WORKER_FAULT", None)
    if front == "freecadcmd":
        cmd = ["freecadcmd", str(script)]
    else:
        cfg = tmp_path / "user.cfg"
        cfg.write_text(GUI_USER_CFG)
        cmd = ["xvfb-run", "-a", "freecad", "-u", str(cfg), str(script)]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=180,
                          cwd=str(tmp_path))
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    lines = out_file.read_text().splitlines()
    binary, gui_up = lines[0].split()[2:4]
    assert lines[0].startswith("MESHED 26 ") and "freecad" in os.path.basename(binary).lower()
    assert gui_up == ("1" if front == "gui" else "0")
    # faces 1 and 2 need gmsh, whose every run aborts: they are left out, FreeCAD goes on
    # faces 1 and 2 need gmsh, whose every run aborts: they lose their gmsh routes (left
    # out, or meshed by a route without gmsh), FreeCAD goes on
    assert lines[1] == "FACES [1, 2, 3, 4, 5, 6] True", lines
    assert lines[2] == "FIRST gmsh crashed (signal 6, SIGABRT)", lines


def test_worker_reports_a_job_it_cannot_match_and_goes_on(tmp_path):
    # the worker matches gmsh's curves of the face to the job's CAD edges by geometry: a
    # job that does not match gets face_ID.err (one line), the next job is still meshed
    import json
    import shutil
    import subprocess
    box = Part.makeBox(10, 20, 30)
    face = box.Faces[0]
    face.exportBrep(str(tmp_path / "face_1.brep"))
    shutil.copy(str(tmp_path / "face_1.brep"), str(tmp_path / "face_2.brep"))

    def curves(shift):
        out = []
        for k, e in enumerate(face.Edges, start=1):
            t0, t1 = e.FirstParameter, e.LastParameter
            mid = list(e.valueAt(0.5 * (t0 + t1)))
            mid[0] += shift if k == 2 else 0.0
            out.append({"edge": k, "count": 3, "first": list(e.valueAt(t0)), "last": list(e.valueAt(t1)),
                        "mid": mid, "second": list(e.valueAt(t0 + (t1 - t0) / 6.0)), "spacing": e.Length / 3})
        return out

    job = {"route": "occ", "algorithm": 6, "quads": False, "size": None, "grading": None}
    jobs = [dict(job, id=1, brep="face_1.brep", curves=curves(1.0)),
            dict(job, id=2, brep="face_2.brep", curves=curves(0.0))]
    (tmp_path / "jobs.json").write_text(json.dumps({"scale": box.BoundBox.DiagonalLength, "jobs": jobs}))
    env = {k: v for k, v in os.environ.items() if k != "NAGATA_MESH_WORKER_FAULT"}

    def run():
        return subprocess.run([mesher.worker_python(), mesher.WORKER, str(tmp_path)], env=env,
                              capture_output=True, text=True, timeout=60).returncode
    assert run() == 0
    assert (tmp_path / "face_1.err").read_text() == "no gmsh curve for CAD edge 2"
    assert not (tmp_path / "face_1.npz").exists()
    with np.load(tmp_path / "face_2.npz") as data:
        xyz = data["node_xyz"]
        for k, e in enumerate(face.Edges, start=1):
            rows = data["edge_%d" % k]
            assert len(rows) == 4          # count 3: both ends and two inside
            t = [e.Curve.parameter(FreeCAD.Vector(*xyz[i])) for i in rows]
            assert np.allclose(xyz[rows[0]], tuple(e.valueAt(e.FirstParameter)))
            assert (np.diff(t) > 0).all()  # in the CAD edge's parameter order
        assert len(data["tri"]) > 0 and len(data["quad"]) == 0
    # a restart skips the jobs that have their result (the runner's restart after a death)
    before = {f: (tmp_path / f).stat().st_mtime_ns for f in ("face_1.err", "face_2.npz")}
    assert run() == 0
    assert {f: (tmp_path / f).stat().st_mtime_ns for f in before} == before


def test_fault_hook_is_ignored_outside_pytest(monkeypatch):
    monkeypatch.setenv("NAGATA_MESH_WORKER_FAULT", "abort")
    monkeypatch.delenv("PYTEST_CURRENT_TEST", raising=False)
    box = Part.makeBox(1, 1, 1)
    # unstructured: gmsh meshes every face (grids would never start it)
    r = mesher.mesh_shape(box, all_faces(box, structured=False), {}, input_name="box", poll=deadline(60))
    check_mesh(box, r)
    assert r.failed == {} and {f.route for f in r.faces.values()} == {"occ"}


def test_free_edges_are_left_alone():
    # a compound with an edge on no face (IGES files bring such): the faces are meshed,
    # the free edge is not, and its count request is no error
    shape = Part.makeCompound([Part.makeBox(1, 1, 1), Part.makeLine((3, 0, 0), (4, 0, 0))])
    free = len(shape.Edges)
    r = mesher.mesh_shape(shape, all_faces(shape), {free: 4, 1: 3}, input_name="compound")
    check_mesh(shape, r)
    assert free not in r.edges and r.edge_counts[1] == 3


def test_cusp_corners_are_found_and_their_spacings_matched():
    """gmsh_t20_data.step: a hexagonal prism chamfered by a cone; each of the 6 lune faces
    has two corners where its arc and its side leave tangentially."""
    from NagataWB.cadinput import cad
    shape = cad.prepare_shape(cad.read_shape(os.path.join(SHARED_CAD, "gmsh_t20_data.step")))[0]
    corners = mesher.cusp_corners(shape)
    assert len(corners) == 12
    assert len({fi for fi, _, _, _ in corners}) == 6
    pairs = mesher.cusp_pairs(shape)
    assert len(pairs) == 12
    # a box has none
    assert mesher.cusp_corners(Part.makeBox(1, 2, 3)) == []
    # spacing match: the coarser edge of a pair is refined to the finer spacing
    lengths = {1: 10.0, 2: 20.0, 3: 5.0}
    raised = mesher.match_cusp_spacing(lengths, {1: 2, 2: 2, 3: 1}, [(1, 2), (1, 3)])
    assert raised == {2: 4}
    assert mesher.match_cusp_spacing(lengths, {1: 2, 2: 4, 3: 1}, [(1, 2)]) == {}


def _lens(a, b, c):
    """The closed wire of two circular arcs from a to b, one through c and one through c
    mirrored about the chord: a lens (a, b, c: (x, y))."""
    V = FreeCAD.Vector
    m = ((a[0] + b[0]) / 2, (a[1] + b[1]) / 2)
    d = (c[0] - m[0], c[1] - m[1])
    mirror = (m[0] - d[0], m[1] - d[1])
    return Part.Wire([Part.Arc(V(*a, 0), V(*c, 0), V(*b, 0)).toShape(),
                      Part.Arc(V(*b, 0), V(*mirror, 0), V(*a, 0)).toShape()])


def test_a_cusp_is_the_face_s_only_where_the_face_lies_between_its_edges():
    """A lens face has two cusps (its corners are 9 deg wide); a plate with a lens-shaped
    hole has none (its corners there are 351 deg); nor has a sphere whose hole's outline
    crosses the seam 18 deg off it (models.sphere_seam_hole: its seam is no side). Taken
    for cusps, the hole's corners straightened the elements round them (3.5 deg on
    occt_Ball.brep's sphere) and drove its refinement until gmsh hung."""
    lens = _lens((0, 0), (10, 0), (5, 0.2))
    face = Part.Face(lens)
    assert len(mesher.cusp_corners(face)) == 2
    plate = Part.Face([Part.makePolygon([FreeCAD.Vector(x, y, 0) for x, y in
                                         ((-5, -5), (15, -5), (15, 5), (-5, 5), (-5, -5))]), lens])
    assert plate.isValid() and plate.Area < 200.0
    assert mesher.cusp_corners(plate) == []
    assert mesher.cusp_corners(models.sphere_seam_hole()) == []


def test_occ_tri_covers_a_sphere_between_its_poles(monkeypatch):
    """OCC's triangulation route on a full sphere, whose two poles are one segment each,
    a whole period long in (u, v): each is cut into short segments of the pole node, so
    the Delaunay triangulation keeps them and OCC's points near them (half a period off
    the pole line took all of them away: two thirds of the triangles folded)."""
    sphere = models.sphere(10.0)
    monkeypatch.setattr(mesher, "ROUTES_FREE", ("occ-tri",))
    for h in (4.0, 1.0):
        r = mesher.mesh_shape(sphere, all_faces(sphere, structured=False, quads=False),
                              counts_by_length(sphere, h), input_name="sphere")
        assert not r.failed and r.faces[1].route == "occ-tri", r.failed
        check_mesh(sphere, r)


def test_a_face_whose_every_route_folds_takes_the_least_folded_mesh(monkeypatch):
    """Every route's mesh of one cylinder is made to fold one element (the verdict of
    mesher._orient, faked here; gmsh and the grid run for real): the face is not left
    out but takes the mesh with the fewest folded elements, and says so."""
    cyl = Part.makeCylinder(5, 10)
    real = mesher._orient
    side = next(i for i, f in enumerate(cyl.Faces, start=1) if type(f.Surface).__name__ == "Cylinder")

    def one_against(tri, tri_uv, quad, quad_uv, nodes, face):
        out = real(tri, tri_uv, quad, quad_uv, nodes, face)
        if face.isSame(cyl.Faces[side - 1]):
            return out[:5] + (1,)
        return out
    monkeypatch.setattr(mesher, "_orient", one_against)
    r = mesher.mesh_shape(cyl, all_faces(cyl), counts_by_length(cyl, 2.0), input_name="cylinder")
    assert side in r.faces and side not in r.failed
    fm = r.faces[side]
    assert fm.attempts[-1][0] == "taken" and "1 of its" in fm.attempts[-1][1], fm.attempts
    assert all("folded" in why for route, why in fm.attempts[:-1]), fm.attempts
    check_mesh(cyl, r)


def test_a_free_face_grows_from_a_fine_boundary_when_asked():
    """A free cylinder side of 2 mm elements whose one rim is cut into 600 (0.1 mm):
    gmsh spreads that spacing over the face (about 12 000 triangles here); with "grow"
    (conversion.settings.GROW_RATIO) the elements grow from the rim to 2 mm (about 2 200), as
    they should have on a cylinder of occt_Ball.brep beside narrow B-spline strips."""
    cyl = Part.makeCylinder(10, 20)
    side = next(i for i, f in enumerate(cyl.Faces, start=1) if type(f.Surface).__name__ == "Cylinder")
    index_of = mesher.edge_index(cyl)
    rim = next(index_of(e) for e in cyl.Faces[side - 1].Edges if type(e.Curve).__name__ == "Circle")
    counts = counts_by_length(cyl, 2.0)
    counts[rim] = 600
    sizes = {}
    for grow in (None, 1.0):
        plans = all_faces(cyl, structured=False, quads=False)
        for plan in plans.values():
            plan["size"] = 2.0
        plans[side]["grow"] = grow
        r = mesher.mesh_shape(cyl, plans, counts, input_name="cylinder")
        check_mesh(cyl, r)
        sizes[grow] = len(r.faces[side].tri)
    assert sizes[1.0] < 0.4 * sizes[None], sizes


def test_a_face_whose_plan_and_boundary_are_unchanged_keeps_its_mesh():
    """FaceMeshCache between two calls (refinement passes): faces whose plan and boundary
    nodes are the same take their last mesh again, on the new call's nodes; a face given
    a finer size is meshed anew, and so is the neighbour whose shared edge got more nodes."""
    shape = models.plate_with_holes()
    plans = {i: {"structured": False, "quads": True, "size": 6.0} for i in range(1, len(shape.Faces) + 1)}
    req = counts_by_length(shape, 6.0)
    cache = mesher.FaceMeshCache()
    first = mesher.mesh_shape(shape, plans, req, input_name="plate", cache=cache)
    assert cache.reused == 0
    again = mesher.mesh_shape(shape, plans, req, input_name="plate", cache=cache)
    assert cache.reused == len(shape.Faces)
    check_mesh(shape, again)
    for fi, fm in first.faces.items():
        fm2 = again.faces[fi]
        assert fm2.route == fm.route and fm2.attempts == fm.attempts and fm2.seconds == 0.0
        assert np.array_equal(again.nodes[fm2.tri], first.nodes[fm.tri])
        assert np.array_equal(again.nodes[fm2.quad], first.nodes[fm.quad])
        assert np.array_equal(fm2.node_uv, fm.node_uv)
    # the top face finer, and one of its edges with more nodes: it and the side face on
    # that edge are meshed again, the others are not
    top = max(range(1, len(shape.Faces) + 1), key=lambda i: shape.Faces[i - 1].Area)
    edge = next(i for i, e in enumerate(shape.Edges, start=1)
                if e.isSame(shape.Faces[top - 1].OuterWire.Edges[0]))
    plans[top] = dict(plans[top], size=3.0)
    req[edge] *= 2
    sides = {fi for fi, f in enumerate(shape.Faces, start=1)
             if fi != top and any(e.isSame(shape.Edges[edge - 1]) for e in f.Edges)}
    before = cache.reused
    finer = mesher.mesh_shape(shape, plans, req, input_name="plate", cache=cache)
    check_mesh(shape, finer)
    assert cache.reused - before == len(shape.Faces) - 1 - len(sides)
    assert len(finer.faces[top].tri) + len(finer.faces[top].quad) > \
        len(first.faces[top].tri) + len(first.faces[top].quad)


@pytest.mark.parametrize("gap_share, closes", [(0.02, True), (0.5, False)])
def test_p_curves_that_miss_their_shared_vertex_are_joined_when_the_gap_is_small(gap_share, closes):
    """A file's p-curves may miss their shared vertex in (u, v) by their own looser
    tolerance (0.0004 on a face of gmsh_917_fusee.stp, left unmeshed): a gap small
    against both sides is closed at its middle with both sides bent to it over a few gaps,
    a gap like a side's own length is still refused."""
    from NagataWB.meshing import boundary
    shape = Part.makeCylinder(5.0, 20.0)
    index_of = mesher.edge_index(shape)
    counts = {e: 8 for e in range(1, len(shape.Edges) + 1)}
    nodes, edge_ids, edge_params = boundary.discretise_edges(shape, counts, index_of)
    face = next(f for f in shape.Faces if type(f.Surface).__name__ == "Cylinder")
    loop = boundary.face_loops(face, index_of, edge_ids, edge_params)[0]
    sides = loop.sides
    before = [s.uv.copy() for s in sides]
    a, b = sides[0], sides[1]
    shortest = min(boundary._uv_length(a), boundary._uv_length(b))
    offset = np.array([0.6, 0.8]) * gap_share * shortest      # b's p-curve starts off a's end
    b.uv = b.uv + offset * np.clip(1.0 - np.arange(len(b.uv)) / 2.0, 0.0, 1.0)[:, None]
    if not closes:
        with pytest.raises(boundary.BoundaryError, match="do not meet"):
            boundary._close(sides, face)
        return
    boundary._close(sides, face)
    for k in range(len(sides)):
        assert np.allclose(sides[k - 1].uv[-1], sides[k].uv[0], atol=1e-12)
    middle = before[0][-1] + 0.5 * offset
    assert np.allclose(a.uv[-1], middle) and np.allclose(b.uv[0], middle)
    stretch = boundary.BLEND_GAPS * np.linalg.norm(offset)
    along_a = np.linalg.norm(before[0] - before[0][-1], axis=1)
    assert np.allclose(a.uv[along_a >= stretch], before[0][along_a >= stretch])   # bent only near the gap
    assert all(np.array_equal(s.uv, u) for s, u in zip(sides[2:], before[2:]))


def test_a_mesh_lying_over_itself_is_refused():
    """Each layer of a doubled mesh can be the right way round (gmsh refined a periodic
    face to four triangles per edge): an edge of more than two elements refuses it."""
    square = np.array([[0, 1, 2], [0, 2, 3]])
    assert mesher._overused_edges(square, np.zeros((0, 4), np.int64)) == 0
    # two more layers over the square, fans about nodes 4 and 5: its four sides in three
    fans = [[k, (k + 1) % 4, centre] for centre in (4, 5) for k in range(4)]
    layered = np.concatenate([square, fans])
    assert mesher._overused_edges(layered, np.zeros((0, 4), np.int64)) == 4
    collapsed = np.array([[0, 1, 2, 0], [0, 2, 3, 0]])     # [P, B, C, P] round a pole
    assert mesher._overused_edges(np.zeros((0, 3), np.int64), collapsed) == 0


def test_a_bspline_plane_whose_p_curves_miss_its_edges_is_laid_out_in_the_plane():
    """Face 74 of gmsh_917_fusee.stp: a B-spline the pipeline recognises as a plane, its
    CAD edges up to 0.005 off it and its p-curves up to 4e-4 off their vertices, folded
    on every gmsh route (by 2 to 5 % of its elements) and lost boundary segments in OCC's
    triangulation: the flat route meshes it by its boundary nodes in the plane itself."""
    from NagataWB.cadinput import cad
    from NagataWB.pipeline import Options, convert
    face = cad.read_shape(os.path.join(SHARED_CAD, "gmsh_917_fusee.stp")).Faces[73]
    assert type(face.Surface).__name__ == "BSplineSurface" and len(face.Edges) > 40
    result = convert(Part.makeCompound([face]), Options())
    (row,) = result.report["faces"]
    assert row["type"] == "plane" and row["route"] == "flat", (row["route"], row["route_attempts"])
    assert row["patches"] > 0
    import modelcheck
    # covered: the area its 3D edges bound in their plane (OCC's face.Area follows the
    # p-curves: 7 558 mm2 against 7 568)
    outer = face.OuterWire
    bound = Part.makeFace([outer] + [w for w in face.Wires if not w.isSame(outer)],
                          "Part::FaceMakerBullseye").Area
    assert abs(modelcheck.patch_area(result.model, 1) - bound) <= 1e-3 * bound
    frame = mesher.flat_frame([1.0, 2.0, 3.0], [0.3, -0.4, 0.5])
    xyz = np.array([[0.5, 1.0, 2.0], [4.0, -1.0, 0.0]])
    flat = mesher._flat_xyz(mesher._flat_xy(xyz, frame), frame)
    n = np.cross(frame["e1"], frame["e2"])
    assert np.allclose(flat - xyz, np.outer((flat - xyz) @ n, n))     # moved along the normal only
