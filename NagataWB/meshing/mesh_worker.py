# SPDX-License-Identifier: LGPL-2.1-or-later
"""Gmsh side of the mesher: meshes faces one at a time, each in a gmsh model of its own,
in its own /usr/bin/python3 process (see mesher.py).

    /usr/bin/python3 mesh_worker.py WORKDIR

reads WORKDIR/jobs.json and, for each job in turn, writes WORKDIR/current (the job's id,
before it starts) and then WORKDIR/face_ID.npz, or WORKDIR/face_ID.err (one line) when
gmsh refused that face.  Gmsh may abort, crash or hang on a face: the caller sees which
face was current, counts it failed on this route and restarts the worker on the jobs
left.  A job whose result exists already is skipped.

jobs.json: {"scale": model size, "jobs": [job, ...]}, a job being

    route "occ": {"id", "route", "brep" (the face alone), "algorithm", "quads", "size",
                  "grading", "size_map" (optional [[x, y, z, h], ...]: sizes at points on
                  the face), "curves": [{"edge", "count", "first", "last", "second", "mid",
                  "spacing"}]} -- gmsh meshes the CAD face itself; each CAD edge gets
                  count elements (transfinite), so the caller can put its own nodes there
    route "plane": {"id", "route", "loops": [[[x, y], ...], ...] (outer first),
                  "spacing": [[h, ...], ...] per loop point, "algorithm", "quads", "size",
                  "grading"} -- a plane surface bounded by exactly these points (the face's
                  boundary nodes in its scaled parameter plane), meshed in the plane

face_ID.npz: node_xyz (N, 3), tri (T, 3), quad (Q, 4) as rows of node_xyz; route occ:
edge_E, the rows of the nodes on CAD edge E from its first point to its last; route
plane: the first rows are the loop points in the order given.

Test hook: under pytest (PYTEST_CURRENT_TEST set), the environment variable
NAGATA_MESH_WORKER_FAULT = abort | hang | exit makes the worker end by os.abort(), sleep
for ever, or os._exit(7) at the start of every job.
"""
import json
import os
import sys
import time

import numpy as np


class JobError(Exception):
    pass


def _fault():
    fault = os.environ.get("NAGATA_MESH_WORKER_FAULT", "") \
        if os.environ.get("PYTEST_CURRENT_TEST") else ""
    if fault == "abort":
        os.abort()
    elif fault == "hang":
        while True:
            time.sleep(1.0)
    elif fault == "exit":
        os._exit(7)


def _sizes(gmsh, job, curve_groups):
    """Background size: a constant target, and/or sizes growing away from the boundary
    (grading: h = h_edge + grading * distance, per CAD edge, up to the target)."""
    size = job.get("size")
    grading = job.get("grading")
    fields = []
    if grading and curve_groups:
        top = float(size) if size else 1e22
        for curves, h in curve_groups:
            dist = gmsh.model.mesh.field.add("Distance")
            gmsh.model.mesh.field.setNumbers(dist, "CurvesList", curves)
            gmsh.model.mesh.field.setNumber(dist, "NumPointsPerCurve", 40)
            thr = gmsh.model.mesh.field.add("Threshold")
            gmsh.model.mesh.field.setNumber(thr, "InField", dist)
            gmsh.model.mesh.field.setNumber(thr, "SizeMin", h)
            gmsh.model.mesh.field.setNumber(thr, "SizeMax", max(top, h))
            gmsh.model.mesh.field.setNumber(thr, "DistMin", 0.0)
            gmsh.model.mesh.field.setNumber(thr, "DistMax", max(top - h, 0.0) / float(grading) + 1e-30)
            fields.append(thr)
        gmsh.option.setNumber("Mesh.MeshSizeExtendFromBoundary", 0)
        gmsh.option.setNumber("Mesh.MeshSizeFromPoints", 0)
    elif size:
        const = gmsh.model.mesh.field.add("MathEval")
        gmsh.model.mesh.field.setString(const, "F", repr(float(size)))
        fields.append(const)
    size_map = job.get("size_map")
    if size_map:
        pts = np.asarray(size_map, float).reshape(-1, 4)
        coarse, cell = _size_map_field(gmsh, pts)
        fields.append(coarse)
        fine = _fine_size_field(gmsh, pts, cell)
        if fine is not None:
            fields.append(fine)
        gmsh.option.setNumber("Mesh.MeshSizeExtendFromBoundary", 0)
    if fields:
        low = gmsh.model.mesh.field.add("Min")
        gmsh.model.mesh.field.setNumbers(low, "FieldsList", fields)
        gmsh.model.mesh.field.setAsBackgroundMesh(low)


HEX_CORNERS = np.array([(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0),
                        (0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1)], float)


def _map_values(pts, xyz, scale):
    """Inverse-distance mean of the nearest map sizes at points xyz (M, 3)."""
    from scipy.spatial import cKDTree
    k = min(4, len(pts))
    d, i = cKDTree(pts[:, :3]).query(xyz, k=k)
    d, i = d.reshape(len(xyz), -1), i.reshape(len(xyz), -1)
    w = 1.0 / np.maximum(d, 1e-9 * scale)
    return (w * pts[i, 3]).sum(axis=1) / w.sum(axis=1)


def _hex_view_field(gmsh, name, origin, cell, cells, values_at):
    """A PostView field of the hexahedra cells (H, 3) (integer positions) of a grid of
    spacing `cell` from `origin`, each corner given values_at(corner points)."""
    corners = origin + (cells[:, None, :] + HEX_CORNERS[None]) * cell       # (H, 8, 3)
    values = values_at(corners.reshape(-1, 3)).reshape(len(cells), 8)
    # list data of a hexahedron: its 8 x, then 8 y, then 8 z, then 8 values
    data = np.concatenate([corners[..., 0], corners[..., 1], corners[..., 2], values], axis=1)
    view = gmsh.view.add(name)
    gmsh.view.addListData(view, "SH", len(cells), data.ravel().tolist())
    field = gmsh.model.mesh.field.add("PostView")
    gmsh.model.mesh.field.setNumber(field, "ViewTag", view)
    return field


def _size_map_field(gmsh, pts, cells=16):
    """A PostView field over a box of hexahedra around the points, each grid node given
    the inverse-distance mean of the nearest sizes (gmsh interpolates it trilinearly; a
    view of bare points cannot be, and gmsh 4.8's size callback does not work here).
    Returns the field and the grid's largest spacing."""
    lo, hi = pts[:, :3].min(axis=0), pts[:, :3].max(axis=0)
    pad = 0.02 * max(float(np.linalg.norm(hi - lo)), 1e-12)
    lo, hi = lo - pad, hi + pad
    step = (hi - lo) / cells
    ijk = np.stack(np.meshgrid(*[np.arange(cells)] * 3, indexing="ij"), axis=-1).reshape(-1, 3)
    field = _hex_view_field(gmsh, "size map", lo, step, ijk.astype(float),
                            lambda x: _map_values(pts, x, pad))
    return field, float(step.max())


# hexahedra of the fine size grid at most (each point of the map that asks for sizes below
# the coarse grid's spacing gets its neighbourhood; beyond this the fine grid coarsens)
FINE_CELLS = 120_000


def _fine_size_field(gmsh, pts, coarse_cell, reach=2.5):
    """A second PostView field, of hexahedra only around the map points whose sizes are
    below the coarse grid's spacing (within `reach` times their size), at about the
    size they ask: the coarse grid alone smears a small size over its cell (6 mm cells
    on models.bspline_sheet, 100 mm: a spot asking for 0.5 mm got 0.76 mm, with this
    grid 0.57 mm; its first mesh's worst patch fell from 4.4 to 2.5 times the normal
    tolerance).  Outside its hexahedra gmsh's PostView gives no size, so the Min of both
    fields is the coarse one there.  None when no point needs it."""
    fine = pts[pts[:, 3] < coarse_cell]
    if not len(fine):
        return None
    cell = float(np.median(fine[:, 3]))
    scale = float(np.ptp(pts[:, :3], axis=0).max()) or 1.0
    origin = pts[:, :3].min(axis=0) - 2.0 * reach * coarse_cell
    for _ in range(20):
        r = np.ceil(reach * np.maximum(fine[:, 3], cell) / cell).astype(np.int64)
        if ((2 * r + 1) ** 3).sum() <= 8 * FINE_CELLS:
            centre = np.floor((fine[:, :3] - origin) / cell).astype(np.int64)
            blocks = []
            for radius in np.unique(r):
                mine = centre[r == radius]
                span = np.arange(-radius, radius + 1)
                offsets = np.stack(np.meshgrid(span, span, span, indexing="ij"), axis=-1).reshape(-1, 3)
                blocks.append((mine[:, None, :] + offsets[None]).reshape(-1, 3))
            cells = np.unique(np.concatenate(blocks), axis=0)
            if len(cells) <= FINE_CELLS:
                return _hex_view_field(gmsh, "fine size map", origin, cell, cells.astype(float),
                                       lambda x: _map_values(pts, x, scale))
        cell *= 1.5
    return None


def _elements(gmsh, surfaces, row):
    tri, quad = [], []
    for s in surfaces:
        types, _, conn = gmsh.model.mesh.getElements(2, s)
        for t, c in zip(types, conn):
            c = np.asarray(c, dtype=np.int64)
            if t == 2:
                tri.append(row[c].reshape(-1, 3))
            elif t == 3:
                quad.append(row[c].reshape(-1, 4))
            else:
                raise JobError("gmsh made elements of type %d" % t)
    tri = np.concatenate(tri) if tri else np.zeros((0, 3), np.int64)
    quad = np.concatenate(quad) if quad else np.zeros((0, 4), np.int64)
    if len(tri) + len(quad) == 0:
        raise JobError("gmsh made no elements")
    return tri, quad


def _all_nodes(gmsh):
    tags, xyz, _ = gmsh.model.mesh.getNodes()
    tags = np.asarray(tags, dtype=np.int64)
    row = np.full(int(tags.max()) + 1 if len(tags) else 1, -1, dtype=np.int64)
    row[tags] = np.arange(len(tags))
    return tags, np.asarray(xyz, float).reshape(-1, 3), row


def _curve_ends(gmsh, tag):
    """Points of a curve at its first and last parameter, and at the middle one (a closed
    curve has no boundary points in gmsh: its ends are the same point)."""
    lo, hi = gmsh.model.getParametrizationBounds(1, tag)
    xyz = np.asarray(gmsh.model.getValue(1, tag, [lo[0], 0.5 * (lo[0] + hi[0]), hi[0]]), float)
    xyz = xyz.reshape(3, 3)
    return [xyz[0], xyz[2]], xyz[1]


def _ordered_curve_nodes(gmsh, tag, row, xyz):
    """Rows of the nodes on a curve, end points included, in the curve's parameter order."""
    tags, _, par = gmsh.model.mesh.getNodes(1, tag, includeBoundary=False, returnParametricCoord=True)
    tags = np.asarray(tags, dtype=np.int64)
    par = np.asarray(par, float)
    if len(par) != len(tags):
        raise JobError("gmsh gave %d parameters for %d nodes of a curve" % (len(par), len(tags)))
    inner = row[tags[np.argsort(par)]]
    (first, last), _ = _curve_ends(gmsh, tag)
    ends = [int(np.argmin(np.linalg.norm(xyz - p, axis=1))) for p in (first, last)]
    return np.concatenate([[ends[0]], inner, [ends[1]]]).astype(np.int64)


def _occ_job(gmsh, job, workdir, scale):
    gmsh.model.occ.importShapes(os.path.join(workdir, job["brep"]))
    gmsh.model.occ.synchronize()
    surfaces = [t for _, t in gmsh.model.getEntities(2)]
    if not surfaces:
        raise JobError("gmsh imported no surface")
    tol = 1e-5 * scale
    curves = {}
    for _, t in gmsh.model.getEntities(1):
        ends, mid = _curve_ends(gmsh, t)
        if len(ends) == 2 and np.linalg.norm(ends[0] - ends[1]) < tol and np.linalg.norm(ends[0] - mid) < tol:
            continue                          # a degenerate curve (a pole): no nodes to place
        curves[t] = (ends, mid)
    matched = {}
    for c in job["curves"]:
        first, last, mid = (np.asarray(c[k], float) for k in ("first", "last", "mid"))
        best, best_d = None, None
        for t, (ends, m) in curves.items():
            a, b = ends[0], ends[-1]
            d = min(np.linalg.norm(a - first) + np.linalg.norm(b - last),
                    np.linalg.norm(a - last) + np.linalg.norm(b - first)) + np.linalg.norm(m - mid)
            if best_d is None or d < best_d:
                best, best_d = t, d
        if best is None or best_d > 3 * tol:
            raise JobError("no gmsh curve for CAD edge %d" % c["edge"])
        if best in matched.values():
            raise JobError("CAD edges %s share one gmsh curve"
                           % sorted(e for e, t in matched.items() if t == best) + [c["edge"]])
        matched[c["edge"]] = best
    left = set(curves) - set(matched.values())
    if left:
        raise JobError("%d gmsh curves match no CAD edge of the face" % len(left))
    for c in job["curves"]:
        gmsh.model.mesh.setTransfiniteCurve(matched[c["edge"]], int(c["count"]) + 1)
    groups = [([matched[c["edge"]]], float(c["spacing"])) for c in job["curves"]]
    _sizes(gmsh, job, groups)
    if job.get("quads"):
        for s in surfaces:
            gmsh.model.mesh.setRecombine(2, s)
    gmsh.model.mesh.generate(2)
    _, xyz, row = _all_nodes(gmsh)
    tri, quad = _elements(gmsh, surfaces, row)
    # the surface parameters gmsh meshed in, for its nodes inside the face (NaN elsewhere):
    # OpenCASCADE's own (u, v) of the face, which the caller would otherwise project for
    node_uv = np.full((len(xyz), 2), np.nan)
    for s in surfaces:
        tags, _, par = gmsh.model.mesh.getNodes(2, s, includeBoundary=False, returnParametricCoord=True)
        tags, par = np.asarray(tags, dtype=np.int64), np.asarray(par, float)
        if len(par) == 2 * len(tags):
            node_uv[row[tags]] = par.reshape(-1, 2)
    out = {"node_xyz": xyz, "tri": tri, "quad": quad, "node_uv": node_uv}
    for c in job["curves"]:
        nodes = _ordered_curve_nodes(gmsh, matched[c["edge"]], row, xyz)
        if len(nodes) != int(c["count"]) + 1:
            raise JobError("CAD edge %d got %d nodes, %d asked" % (c["edge"], len(nodes), int(c["count"]) + 1))
        head, tail = xyz[nodes[0]], xyz[nodes[-1]]
        first = np.asarray(c["first"], float)
        if len(nodes) > 2 and np.linalg.norm(head - tail) < tol:
            # a closed edge: go the way the CAD edge's parameter goes
            second = np.asarray(c["second"], float)
            if np.linalg.norm(xyz[nodes[-2]] - second) < np.linalg.norm(xyz[nodes[1]] - second):
                nodes = nodes[::-1]
        elif np.linalg.norm(head - first) > np.linalg.norm(tail - first):
            nodes = nodes[::-1]
        out["edge_%d" % c["edge"]] = nodes
    return out


def _plane_job(gmsh, job):
    geo = gmsh.model.geo
    loops = []
    tag = 0
    line_groups = []
    for pts, sizes in zip(job["loops"], job["spacing"]):
        first = tag + 1
        for (x, y), h in zip(pts, sizes):
            tag += 1
            geo.addPoint(float(x), float(y), 0.0, float(h), tag)
        n = len(pts)
        lines = []
        for k in range(n):
            a, b = first + k, first + (k + 1) % n
            lines.append(geo.addLine(a, b))
        loops.append(geo.addCurveLoop(lines))
        # grading fields per run of lines of about one spacing (a CAD edge, or part of a
        # graded one): the size grows from each run's own spacing, not from an average
        run, run_h = [], None
        for ln, h in zip(lines, sizes):
            if run and not (0.8 * run_h <= h <= 1.25 * run_h):
                line_groups.append((run, float(np.median([hh for _, hh in run_sizes]))))
                run = []
            if not run:
                run_h, run_sizes = h, []
            run.append(ln)
            run_sizes.append((ln, h))
        if run:
            line_groups.append((run, float(np.median([hh for _, hh in run_sizes]))))
    surface = geo.addPlaneSurface(loops)
    geo.synchronize()
    for lines, _ in line_groups:
        for ln in lines:
            gmsh.model.mesh.setTransfiniteCurve(ln, 2)
    if len(line_groups) > 200:      # (Distance fields cost time each: merge the shortest)
        h_all = sorted(h for _, h in line_groups)
        cut = h_all[len(h_all) // 2]
        fine = [ln for lines, h in line_groups if h <= cut for ln in lines]
        coarse = [ln for lines, h in line_groups if h > cut for ln in lines]
        line_groups = [(fine, h_all[0])] + ([(coarse, cut)] if coarse else [])
    _sizes(gmsh, job, line_groups)
    if job.get("quads"):
        gmsh.model.mesh.setRecombine(2, surface)
    gmsh.model.mesh.generate(2)
    tags, xyz, row = _all_nodes(gmsh)
    # boundary points first, in the order given (their tags are 1..B)
    b = tag
    order = np.concatenate([np.arange(1, b + 1), np.setdiff1d(tags, np.arange(1, b + 1))])
    if row[1:b + 1].min() < 0:
        raise JobError("gmsh dropped a boundary point")
    new_row = np.full(len(row), -1, np.int64)
    new_row[order] = np.arange(len(order))
    tri, quad = _elements(gmsh, [surface], new_row)
    return {"node_xyz": xyz[row[order]], "tri": tri, "quad": quad}


def run(workdir):
    with open(os.path.join(workdir, "jobs.json")) as fh:
        plan = json.load(fh)
    import gmsh
    gmsh.initialize(readConfigFiles=False)
    gmsh.option.setNumber("General.Terminal", 1)
    gmsh.option.setNumber("General.Verbosity", 2)
    scale = float(plan["scale"])
    for job in plan["jobs"]:
        out_path = os.path.join(workdir, "face_%d.npz" % job["id"])
        err_path = os.path.join(workdir, "face_%d.err" % job["id"])
        if os.path.exists(out_path) or os.path.exists(err_path):
            continue
        with open(os.path.join(workdir, "current"), "w") as fh:
            fh.write("%d\n" % job["id"])
        _fault()
        gmsh.clear()
        gmsh.model.add("face%d" % job["id"])
        gmsh.option.setNumber("Mesh.Algorithm", int(job.get("algorithm", 6)))
        gmsh.option.setNumber("Mesh.RecombineAll", 0)
        gmsh.option.setNumber("Mesh.ElementOrder", 1)
        gmsh.option.setNumber("Mesh.MeshSizeExtendFromBoundary", 1)
        gmsh.option.setNumber("Mesh.MeshSizeFromPoints", 1)
        gmsh.option.setNumber("Mesh.MeshSizeFromCurvature", 0)
        try:
            if job["route"] == "occ":
                out = _occ_job(gmsh, job, workdir, scale)
            else:
                out = _plane_job(gmsh, job)
        except Exception as exc:      # gmsh's own errors come as Exception
            with open(err_path + ".tmp", "w") as fh:
                fh.write(" ".join(str(exc).split())[:300] or type(exc).__name__)
            os.replace(err_path + ".tmp", err_path)
            continue
        np.savez(out_path + ".tmp.npz", **out)
        os.replace(out_path + ".tmp.npz", out_path)
    gmsh.finalize()


def main(argv):
    if len(argv) != 2:
        sys.stderr.write("usage: mesh_worker.py WORKDIR\n")
        return 2
    run(argv[1])
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
