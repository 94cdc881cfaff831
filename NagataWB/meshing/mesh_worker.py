# SPDX-License-Identifier: LGPL-2.1-or-later
"""Gmsh side of the mesher; runs in its own /usr/bin/python3 process (see mesher.py).

    /usr/bin/python3 mesh_worker.py WORKDIR

reads WORKDIR/shape.brep and WORKDIR/plan.json, writes WORKDIR/mesh.npz, or
WORKDIR/error.json ({"message": ...}) and exits 3 when the plan cannot be applied.  Gmsh
may abort or hang on some inputs: that is why this runs apart from the caller.

plan.json:
    faces: [{id, area, center, structured, quads, size, corners: [[x, y, z], ...]}]
    edges: [{id, length, first, last, second, mid, q1, q3, count, faces: [face ids]}]
           (non-degenerate edges only; points at the edge's first, last, middle and quarter
           parameters; second is half an element from first)
    scale: model size used for the matching tolerance
mesh.npz:
    node_tags (N,), node_xyz (N, 3), for each plan face id k: tri_k (T, 3), quad_k (Q, 4)
    as gmsh node tags, and for each plan edge id k: edge_k, the node tags in order from the
    edge's first point to its last.

Gmsh entities are matched to the plan by geometry (area and centre of faces; points along
edges), never by tag order.

Test hook: under pytest (PYTEST_CURRENT_TEST set), the environment variable
NAGATA_MESH_WORKER_FAULT = abort | hang | exit makes the worker end by os.abort(), sleep
for ever, or os._exit(7) after importing the shape.
"""
import json
import os
import sys
import time

import numpy as np

EXIT_PLAN_ERROR = 3


class PlanMismatch(Exception):
    pass


def _fail(workdir, message):
    with open(os.path.join(workdir, "error.json"), "w") as fh:
        json.dump({"message": message}, fh)
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(EXIT_PLAN_ERROR)


def _match(kind, wanted, candidates, tol, wanted_group=None, candidate_group=None):
    """{wanted id: candidate tag}: each wanted item's nearest candidate by descriptor
    distance, which must be below tol and unique.  With groups, only candidates of the
    wanted item's group compete (edges of unsewn faces lie on top of each other: their
    faces tell them apart)."""
    tags = list(candidates)
    if not tags:
        raise PlanMismatch("gmsh has no %s entities" % kind)
    desc = np.array([candidates[t] for t in tags], dtype=float)
    out, used = {}, {}
    for wid, vec in wanted.items():
        d = np.linalg.norm(desc - np.asarray(vec, dtype=float), axis=1)
        if wanted_group is not None:
            g = wanted_group[wid]
            d = np.where([candidate_group.get(t) == g for t in tags], d, np.inf)
        order = np.argsort(d)
        best = order[0]
        if d[best] > tol:
            raise PlanMismatch("no gmsh %s matches plan %s %s (nearest differs by %.3g)"
                               % (kind, kind, wid, d[best]))
        if len(order) > 1 and d[order[1]] <= tol:
            raise PlanMismatch("plan %s %s matches gmsh %ss %d and %d alike"
                               % (kind, wid, kind, tags[best], tags[order[1]]))
        tag = tags[best]
        if tag in used:
            raise PlanMismatch("gmsh %s %d matches plan %ss %s and %s"
                               % (kind, tag, kind, used[tag], wid))
        used[tag] = wid
        out[wid] = tag
    return out


def _face_descriptors(gmsh):
    out = {}
    for _, tag in gmsh.model.getEntities(2):
        area = gmsh.model.occ.getMass(2, tag)
        c = gmsh.model.occ.getCenterOfMass(2, tag)
        out[tag] = [area, c[0], c[1], c[2]]
    return out


def _edge_vector(length, first, last, mid, q1, q3):
    """Descriptor of an edge that does not depend on its direction: middle of the chord,
    points at the middle parameter and (averaged) at the quarters, chord lengths, and the
    length with a small weight (gmsh integrates the length of a rational B-spline to only
    about 1e-3)."""
    first, last, q1, q3 = (np.asarray(x, dtype=float) for x in (first, last, q1, q3))
    return [1e-3 * length, *(0.5 * (first + last)), *np.asarray(mid, dtype=float),
            *(0.5 * (q1 + q3)), float(np.linalg.norm(last - first)),
            float(np.linalg.norm(q3 - q1))]


def _edge_descriptors(gmsh, tol):
    out, degenerate = {}, []
    for _, tag in gmsh.model.getEntities(1):
        length = gmsh.model.occ.getMass(1, tag)
        lo, hi = gmsh.model.getParametrizationBounds(1, tag)
        a, b = lo[0], hi[0]
        pts = np.array(gmsh.model.getValue(1, tag, [a, 0.5 * (a + b), b, 0.75 * a + 0.25 * b,
                                                    0.25 * a + 0.75 * b])).reshape(5, 3)
        if length <= tol:
            degenerate.append(tag)
            continue
        out[tag] = _edge_vector(length, pts[0], pts[2], pts[1], pts[3], pts[4])
    return out, degenerate


def _point_tags(gmsh):
    tags, xyz = [], []
    for _, tag in gmsh.model.getEntities(0):
        tags.append(tag)
        xyz.append(gmsh.model.getValue(0, tag, []))
    return np.array(tags, dtype=int), np.array(xyz, dtype=float).reshape(-1, 3)


def _nearest_point(tags, xyz, p, tol, what):
    d = np.linalg.norm(xyz - np.asarray(p, dtype=float), axis=1)
    k = int(np.argmin(d))
    if d[k] > tol:
        raise PlanMismatch("no gmsh point at %s %s" % (what, list(p)))
    return int(tags[k])


def _ordered_curve_nodes(gmsh, tag):
    """Node tags along a gmsh curve from its first to its last point."""
    types, _, conn = gmsh.model.mesh.getElements(1, tag)
    segs = None
    for t, c in zip(types, conn):
        if t == 1:
            segs = np.asarray(c, dtype=np.int64).reshape(-1, 2)
    if segs is None or len(segs) == 0:
        raise PlanMismatch("gmsh curve %d has no line elements" % tag)
    bnd = gmsh.model.getBoundary([(1, tag)], combined=False, oriented=True)
    start = None
    if bnd:
        start = int(gmsh.model.mesh.getNodes(0, abs(bnd[0][1]))[0][0])
    if start is None:
        start = int(segs[0][0])
    # chain the segments: independent of the order gmsh lists them in
    adjacent = {}
    for i, (a, b) in enumerate(segs.tolist()):
        adjacent.setdefault(a, []).append((b, i))
        adjacent.setdefault(b, []).append((a, i))
    used, order, cur = set(), [start], start
    while len(used) < len(segs):
        step = [(n, i) for n, i in adjacent.get(cur, ()) if i not in used]
        if not step:
            break
        cur, i = step[0]
        used.add(i)
        order.append(cur)
    if len(used) != len(segs):
        raise PlanMismatch("gmsh curve %d: line elements do not form one chain" % tag)
    return np.array(order, dtype=np.int64)


def run(workdir):
    with open(os.path.join(workdir, "plan.json")) as fh:
        plan = json.load(fh)
    import gmsh
    gmsh.initialize(readConfigFiles=False)
    gmsh.option.setNumber("General.Terminal", 1)
    gmsh.option.setNumber("General.Verbosity", 2)
    gmsh.model.add("nagata")
    gmsh.model.occ.importShapes(os.path.join(workdir, "shape.brep"))
    gmsh.model.occ.synchronize()

    # test hook, honoured only under pytest (which sets PYTEST_CURRENT_TEST)
    fault = os.environ.get("NAGATA_MESH_WORKER_FAULT", "") \
        if os.environ.get("PYTEST_CURRENT_TEST") else ""
    if fault == "abort":
        os.abort()
    elif fault == "hang":
        while True:
            time.sleep(1.0)
    elif fault == "exit":
        os._exit(7)

    scale = float(plan["scale"])
    tol = 1e-6 * scale
    try:
        fdesc = _face_descriptors(gmsh)
        if len(fdesc) != len(plan["faces"]):
            raise PlanMismatch("gmsh imported %d faces, the plan has %d"
                               % (len(fdesc), len(plan["faces"])))
        # areas are compared in length units (sqrt) so one tolerance fits both
        cand = {t: [np.sqrt(max(v[0], 0.0)), *v[1:]] for t, v in fdesc.items()}
        wanted = {f["id"]: [np.sqrt(max(f["area"], 0.0)), *f["center"]] for f in plan["faces"]}
        face_tag = _match("face", wanted, cand, 1e-5 * scale)
        edesc, degenerate = _edge_descriptors(gmsh, 1e-9 * scale)
        # curves on no surface (free edges of a compound) are not meshed for the plan
        edesc = {t: v for t, v in edesc.items() if len(gmsh.model.getAdjacencies(1, t)[0])}
        if len(edesc) != len(plan["edges"]):
            raise PlanMismatch("gmsh imported %d non-degenerate curves, the plan has %d"
                               % (len(edesc), len(plan["edges"])))
        wanted = {}
        for e in plan["edges"]:
            wanted[e["id"]] = _edge_vector(e["length"], e["first"], e["last"], e["mid"],
                                           e["q1"], e["q3"])
        plan_of_face = {t: fid for fid, t in face_tag.items()}
        curve_faces = {}
        for t in edesc:
            up, _ = gmsh.model.getAdjacencies(1, t)
            curve_faces[t] = frozenset(plan_of_face[int(x)] for x in up if int(x) in plan_of_face)
        edge_faces = {e["id"]: frozenset(e["faces"]) for e in plan["edges"]}
        edge_tag = _match("edge", wanted, edesc, 1e-5 * scale, edge_faces, curve_faces)
        ptags, pxyz = _point_tags(gmsh)
    except PlanMismatch as exc:
        _fail(workdir, "cannot match gmsh entities to FreeCAD's: %s" % exc)

    gmsh.option.setNumber("Mesh.Algorithm", int(plan.get("algorithm", 6)))
    gmsh.option.setNumber("Mesh.RecombineAll", 0)
    gmsh.option.setNumber("Mesh.ElementOrder", 1)
    for e in plan["edges"]:
        gmsh.model.mesh.setTransfiniteCurve(edge_tag[e["id"]], int(e["count"]) + 1)

    sized = []
    for f in plan["faces"]:
        tag = face_tag[f["id"]]
        if f["structured"]:
            # only the face's own points: unsewn faces have coincident points
            own = {abs(int(t)) for d, t in gmsh.model.getBoundary(
                [(2, tag)], combined=False, oriented=False, recursive=True) if d == 0}
            mask = np.array([int(t) in own for t in ptags], dtype=bool)
            try:
                corners = [_nearest_point(ptags[mask], pxyz[mask], p, 1e-5 * scale,
                                          "corner of face %s" % f["id"]) for p in f["corners"]]
            except PlanMismatch as exc:
                _fail(workdir, str(exc))
            gmsh.model.mesh.setTransfiniteSurface(tag, "Left", corners)
        elif f.get("size"):
            sized.append((tag, float(f["size"])))
        if f["quads"]:
            gmsh.model.mesh.setRecombine(2, tag)
    if sized:
        fields = []
        for tag, size in sized:
            const = gmsh.model.mesh.field.add("MathEval")
            gmsh.model.mesh.field.setString(const, "F", repr(size))
            restrict = gmsh.model.mesh.field.add("Restrict")
            gmsh.model.mesh.field.setNumber(restrict, "InField", const)
            gmsh.model.mesh.field.setNumbers(restrict, "SurfacesList", [tag])
            fields.append(restrict)
        low = gmsh.model.mesh.field.add("Min")
        gmsh.model.mesh.field.setNumbers(low, "FieldsList", fields)
        gmsh.model.mesh.field.setAsBackgroundMesh(low)

    gmsh.model.mesh.generate(2)

    node_tags, node_xyz, _ = gmsh.model.mesh.getNodes()
    out = {"node_tags": np.asarray(node_tags, dtype=np.int64),
           "node_xyz": np.asarray(node_xyz, dtype=float).reshape(-1, 3)}
    try:
        for f in plan["faces"]:
            types, _, conn = gmsh.model.mesh.getElements(2, face_tag[f["id"]])
            tri = np.zeros((0, 3), dtype=np.int64)
            quad = np.zeros((0, 4), dtype=np.int64)
            for t, c in zip(types, conn):
                if t == 2:
                    tri = np.asarray(c, dtype=np.int64).reshape(-1, 3)
                elif t == 3:
                    quad = np.asarray(c, dtype=np.int64).reshape(-1, 4)
                else:
                    raise PlanMismatch("gmsh made elements of type %d on face %s" % (t, f["id"]))
            out["tri_%d" % f["id"]] = tri
            out["quad_%d" % f["id"]] = quad
        xyz = dict(zip(out["node_tags"].tolist(), out["node_xyz"]))
        for e in plan["edges"]:
            nodes = _ordered_curve_nodes(gmsh, edge_tag[e["id"]])
            head, tail = xyz[int(nodes[0])], xyz[int(nodes[-1])]
            if len(nodes) > 2 and np.linalg.norm(head - tail) < tol:
                # closed edge: go the way FreeCAD's parameter goes
                if np.linalg.norm(xyz[int(nodes[-2])] - e["second"]) < \
                        np.linalg.norm(xyz[int(nodes[1])] - e["second"]):
                    nodes = nodes[::-1]
            elif np.linalg.norm(head - e["first"]) > np.linalg.norm(tail - e["first"]):
                nodes = nodes[::-1]
            out["edge_%d" % e["id"]] = nodes
    except PlanMismatch as exc:
        _fail(workdir, str(exc))
    np.savez(os.path.join(workdir, "mesh.npz"), **out)
    gmsh.finalize()


def main(argv):
    if len(argv) != 2 or not os.path.isdir(argv[1]):
        sys.stderr.write("usage: mesh_worker.py WORKDIR\n")
        return 2
    run(argv[1])
    return 0


if __name__ == "__main__":
    rc = main(sys.argv)
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(rc)
