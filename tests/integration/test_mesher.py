# SPDX-License-Identifier: LGPL-2.1-or-later
"""Real gmsh (in its worker process) and real FreeCAD: conformity, counts, orientation and
(u, v) of NagataWB.meshing.mesher on generated solids and on files of shared/cad."""
import math
import os
import time

import numpy as np
import pytest

from conftest import SHARED_CAD

FreeCAD = pytest.importorskip("FreeCAD")
import Part  # noqa: E402  (FreeCAD must come first)

from NagataWB.meshing import mesher  # noqa: E402
from NagataWB.errors import InputError, MeshError  # noqa: E402


def edge_faces(shape):
    """{edge index: [face indices]} (1-based), from the faces' edge lists."""
    out = {}
    for fi, face in enumerate(shape.Faces, start=1):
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


def check_mesh(shape, result, closed=True, uv_tol=None):
    """Asserts the properties mesh_shape promises; returns a few measured figures."""
    size = shape.BoundBox.DiagonalLength
    nodes = result.nodes
    uses = mesh_edge_uses(result)
    # conformity: on a closed solid every mesh edge is used twice (no hanging node, no gap)
    if closed:
        bad = {e: u for e, u in uses.items() if len(u) != 2}
        assert not bad, "mesh edges not used exactly twice: %s" % list(bad.items())[:5]
    # along each CAD edge: consecutive nodes are mesh edges used by exactly its faces
    ef = edge_faces(shape)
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
            want = sorted(ef[ei]) if len(ef[ei]) > 1 or not closed else sorted(ef[ei] * 2)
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


def structured_counts_hold(shape, result, requested):
    """On every structured face each side has the planned count (>= the request) and the
    face has the element total a transfinite grid of those counts has."""
    topo = {t["index"]: t for t in mesher.face_topology(shape, all_faces(shape))}
    for fi, f in result.faces.items():
        if not f.structured:
            continue
        sides = topo[fi]["edges"]
        n = [result.edge_counts.get(e) for e in sides]
        for e in sides:
            if e in requested:
                assert result.edge_counts[e] >= requested[e]
        real = [x for x, e in zip(n, sides) if e not in result.degenerate_edges]
        if len(sides) == 4 and len(real) == 4:
            assert n[0] == n[2] and n[1] == n[3], (fi, n)
            along, across, collapsed = n[0], n[1], False
        else:
            # one collapsed corner (pole, apex or the first corner of a triangle): its two
            # sides are equal and its first row of cells are triangles
            if len(sides) == 4:
                pole = next(k for k, e in enumerate(sides) if e in result.degenerate_edges)
                along, across = n[(pole + 2) % 4], n[(pole + 1) % 4]
                assert n[(pole + 1) % 4] == n[(pole + 3) % 4], (fi, n)
            else:
                k = next(j for j in range(3) if n[j - 1] == n[j])
                along, across = n[(k + 1) % 3], n[k]
            collapsed = True
        cells = along * across
        if f.quads:
            assert len(f.quad) + len(f.tri) == cells, (fi, len(f.quad), len(f.tri), cells)
            assert len(f.tri) == (along if collapsed else 0), (fi, len(f.tri))
        else:
            assert len(f.quad) == 0
            assert len(f.tri) == 2 * cells - (along if collapsed else 0), (fi, len(f.tri), cells)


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
    assert all(f.structured for f in r.faces.values())
    # the 8 corner blends each collapse one corner: triangles there, reported
    corner_faces = [i for i, c in r.counts.items() if c["pole_triangles"]]
    assert len(corner_faces) == 8


@pytest.mark.parametrize("quads", [True, False])
def test_cylinder_periodic_face_with_seam(quads):
    cyl = Part.makeCylinder(5, 10)
    lateral = next(i for i, f in enumerate(cyl.Faces, start=1) if type(f.Surface).__name__ == "Cylinder")
    seam = next(i for i, e in enumerate(cyl.Edges, start=1) if type(e.Curve).__name__ == "Line")
    circles = [i for i in range(1, len(cyl.Edges) + 1) if i != seam]
    req = {seam: 5, circles[0]: 15, circles[1]: 12}
    r = mesher.mesh_shape(cyl, all_faces(cyl, quads=quads), req, input_name="cylinder")
    check_mesh(cyl, r)
    # 15 is odd: the face is halved at the opposite meridian, so both circles get 16
    assert r.edge_counts[circles[0]] == r.edge_counts[circles[1]] == 16
    assert r.edge_counts[seam] == 5
    f = r.faces[lateral]
    assert f.structured and f.pieces == 2
    if quads:
        assert len(f.quad) == 16 * 5 and len(f.tri) == 0
    else:
        assert len(f.tri) == 2 * 16 * 5
    # the seam's nodes appear once and the circle's node list closes on itself
    assert r.edges[circles[0]][0] == r.edges[circles[0]][-1]
    assert len(set(r.edges[circles[0]].tolist())) == 16


def test_sphere_poles_triangles_reported():
    sph = Part.makeSphere(5)
    seam = next(i for i, e in enumerate(sph.Edges, start=1) if not e.Degenerated)
    r = mesher.mesh_shape(sph, {1: {"structured": True, "quads": True}}, {seam: 8},
                          input_name="sphere")
    check_mesh(sph, r)
    f = r.faces[1]
    assert f.pieces == 4 and f.structured
    assert len(r.degenerate_edges) == 2 and len(f.pole_nodes) == 2
    # around each pole: u count from the aspect ratio (equator / meridian = 2): 16
    n_u = r.counts[1]["pole_triangles"] // 2
    assert n_u == 16
    assert len(f.quad) == 16 * 8 - 2 * 16
    tri = mesher.mesh_shape(sph, {1: {"structured": True, "quads": False}}, {seam: 8},
                            input_name="sphere")
    check_mesh(sph, tri)
    assert len(tri.faces[1].quad) == 0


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
    c = r.counts[lateral]
    assert c["structured"] and c["pole_triangles"] == c["tri"] > 0


def test_torus_doubly_periodic():
    torus = Part.makeTorus(10, 3)
    req = {1: 24, 2: 8}
    r = mesher.mesh_shape(torus, {1: {"structured": True, "quads": True}}, req, input_name="torus")
    check_mesh(torus, r)
    assert r.faces[1].pieces == 4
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
    # a lune has only two corners (its poles): no transfinite grid, meshed unstructured
    assert all(r.faces[i].structured == (name != "lune") for i in curved)


def test_cut_cylinders():
    V = FreeCAD.Vector
    # cylinder cut by an inclined plane: the seamed face is halved, the cut lines trimmed
    cutter = Part.makeBox(40, 40, 40, V(-20, -20, 12))
    cutter.rotate(V(0, 0, 12), V(1, 0, 0), 20)
    oblique = Part.makeCylinder(5, 20).cut(cutter)
    # cylinder drilled across: the bore (one wire: two closed intersection curves and a
    # seam) is halved; the cut touches the outer face's edges, which must stay its own
    drilled = Part.makeCylinder(5, 20).cut(Part.makeCylinder(1.5, 20, V(0, -10, 10), V(0, 1, 0)))
    for name, shape in (("oblique", oblique), ("drilled", drilled)):
        req = counts_by_length(shape, shape.BoundBox.DiagonalLength / 25)
        r = mesher.mesh_shape(shape, all_faces(shape), req, input_name=name)
        check_mesh(shape, r)
        structured_counts_hold(shape, r, req)
        for i, f in enumerate(shape.Faces, start=1):
            if type(f.Surface).__name__ == "Cylinder" and len(f.Wires) == 1:
                assert r.faces[i].structured and r.faces[i].pieces == 2, (name, i)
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


@pytest.mark.parametrize("algorithm,cause", [(8, "gmsh crashed (signal 11, SIGSEGV)"),
                                             (7, "gmsh crashed (signal 6, SIGABRT): Error   : BAMG failed")])
def test_real_gmsh_crash_is_a_mesh_error(algorithm, cause):
    # on this CATIA cone gmsh 4.8's algorithm 8 segfaults and BAMG (7) aborts (seen here)
    shape = Part.read(os.path.join(SHARED_CAD, "occt_OCC8842_cone_CATIA.igs"))
    with pytest.raises(MeshError) as info:
        mesher.mesh_shape(shape, all_faces(shape, structured=False),
                          counts_by_length(shape, shape.BoundBox.DiagonalLength / 10),
                          input_name="occt_OCC8842_cone_CATIA.igs", algorithm=algorithm)
    msg = str(info.value)
    assert msg.startswith("occt_OCC8842_cone_CATIA.igs: " + cause)
    # the same input with the default algorithm meshes: the caller survived and goes on
    r = mesher.mesh_shape(shape, all_faces(shape, structured=False),
                          counts_by_length(shape, shape.BoundBox.DiagonalLength / 10),
                          input_name="occt_OCC8842_cone_CATIA.igs")
    check_mesh(shape, r, closed=False)


@pytest.mark.parametrize("fault,expect", [("abort", "gmsh crashed (signal 6, SIGABRT)"),
                                          ("exit", "gmsh worker exited with status 7")])
def test_forced_crash_is_a_mesh_error(monkeypatch, fault, expect):
    monkeypatch.setenv("NAGATA_MESH_WORKER_FAULT", fault)
    box = Part.makeBox(1, 1, 1)
    with pytest.raises(MeshError) as info:
        mesher.mesh_shape(box, all_faces(box), {}, input_name="box.brep")
    assert str(info.value).startswith("box.brep: " + expect)


def test_forced_hang_times_out(monkeypatch):
    monkeypatch.setenv("NAGATA_MESH_WORKER_FAULT", "hang")
    box = Part.makeBox(1, 1, 1)
    t0 = time.time()
    with pytest.raises(MeshError) as info:
        mesher.mesh_shape(box, all_faces(box), {}, input_name="box.brep", timeout=2)
    assert str(info.value) == "box.brep: gmsh timed out after 2 s"
    assert time.time() - t0 < 10


def test_bad_inputs_are_input_errors(monkeypatch):
    box = Part.makeBox(1, 1, 1)
    with pytest.raises(InputError, match="face_plans names face 7"):
        mesher.mesh_shape(box, {7: {}}, {}, input_name="box")
    with pytest.raises(InputError, match="edge 2: element count 0"):
        mesher.mesh_shape(box, {}, {2: 0}, input_name="box")
    monkeypatch.setenv("NAGATA_PYTHON", "/nonexistent/python3")
    with pytest.raises(MeshError, match="^box: no Python interpreter at /nonexistent/python3"):
        mesher.mesh_shape(box, {}, {}, input_name="box")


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
    try:
        mesher.mesh_shape(box, {}, {}, input_name="box")
    except MeshError as e:
        out.write("CAUGHT %s\n" % e)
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
    env = dict(os.environ, NAGATA_ROOT=os.path.dirname(os.path.dirname(mesher.__file__)),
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
    assert lines[1] == "CAUGHT box: gmsh crashed (signal 6, SIGABRT)"


def test_worker_refuses_a_plan_that_does_not_match_the_shape(tmp_path):
    # the worker matches gmsh's entities to the plan by geometry and says so when it cannot
    import json
    import subprocess
    box = Part.makeBox(10, 20, 30)
    box.exportBrep(str(tmp_path / "shape.brep"))

    def plan(shift):
        faces = [{"id": k, "area": f.Area, "center": list(f.CenterOfMass + shift),
                  "structured": False, "quads": False, "size": None, "corners": []}
                 for k, f in enumerate(box.Faces)]
        edges = []
        for k, e in enumerate(box.Edges):
            t0, t1 = e.FirstParameter, e.LastParameter
            edges.append({"id": k, "length": e.Length, "count": 2, "faces": [
                j for j, f in enumerate(box.Faces) if any(x.isSame(e) for x in f.Edges)],
                "first": list(e.valueAt(t0)), "last": list(e.valueAt(t1)),
                "mid": list(e.valueAt(0.5 * (t0 + t1))), "second": list(e.valueAt(t0 + 0.25 * (t1 - t0))),
                "q1": list(e.valueAt(0.75 * t0 + 0.25 * t1)), "q3": list(e.valueAt(0.25 * t0 + 0.75 * t1))})
        return {"faces": faces, "edges": edges, "scale": box.BoundBox.DiagonalLength}

    def run(p):
        (tmp_path / "plan.json").write_text(json.dumps(p))
        for f in ("error.json", "mesh.npz"):
            if (tmp_path / f).exists():
                (tmp_path / f).unlink()
        env = {k: v for k, v in os.environ.items() if k != "NAGATA_MESH_WORKER_FAULT"}
        return subprocess.run([mesher.worker_python(), mesher.WORKER, str(tmp_path)], env=env,
                              capture_output=True, text=True, timeout=60).returncode

    assert run(plan(FreeCAD.Vector())) == 0
    with np.load(tmp_path / "mesh.npz") as data:
        assert len(data["node_tags"]) >= 8 + 12       # corners and edge midpoints at least
        assert all(len(data["edge_%d" % k]) == 3 for k in range(12))
    assert run(plan(FreeCAD.Vector(0.5, 0, 0))) == 3
    msg = json.loads((tmp_path / "error.json").read_text())["message"]
    assert msg.startswith("cannot match gmsh entities to FreeCAD's: no gmsh face matches plan face")
    p = plan(FreeCAD.Vector())
    p["edges"][4]["mid"][0] += 1.0
    assert run(p) == 3
    msg = json.loads((tmp_path / "error.json").read_text())["message"]
    assert "plan edge 4" in msg


def test_fault_hook_is_ignored_outside_pytest(monkeypatch):
    monkeypatch.setenv("NAGATA_MESH_WORKER_FAULT", "abort")
    monkeypatch.delenv("PYTEST_CURRENT_TEST", raising=False)
    box = Part.makeBox(1, 1, 1)
    r = mesher.mesh_shape(box, all_faces(box), {}, input_name="box")
    check_mesh(box, r)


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
