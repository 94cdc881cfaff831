# SPDX-License-Identifier: LGPL-2.1-or-later
"""Conforming mesh of a whole FreeCAD shape with gmsh, run in a separate process.

    result = mesh_shape(shape, face_plans, edge_counts, timeout=120, input_name="part.step")

face_plans  {face (1-based FaceN of shape.Faces): {"structured": bool, "quads": bool,
             "size": optional target size for unstructured faces,
             "counts": optional (n0, n1) minimum counts per direction of a structured face,
             directions as in face_topology()}}
edge_counts {edge (1-based EdgeN of shape.Edges): minimum number of elements}

The counts are reconciled with meshplan.plan_edge_counts (so a caller may pass raw
requests): shared edges get one count, opposite sides of structured faces agree.  Faces
asked to be structured get a transfinite grid if they have one wire of 3 or 4 sides (seams
counted twice, degenerate edges included); otherwise they are meshed unstructured and the
result says so.  Gmsh 4.8 cannot put a transfinite grid on a face whose boundary runs
through a seam, so such faces (full cylinders, cones, spheres, tori) are split in halves
along iso-parameter lines before meshing (see docs/meshing.md) and put back together
afterwards: the result refers to the original faces and edges only.  The split shape goes
to gmsh as B-splines: on the periodic originals gmsh 4.8 folds one half's grid.

Gmsh runs in `/usr/bin/python3 mesh_worker.py` (FreeCAD's GUI has its own binary as
sys.executable); BREP and JSON go in, .npz comes out through a temporary folder.  A crash,
an exit or a hang of gmsh raises errors.MeshError naming the input and the cause.
"""
import json
import math
import os
import shutil
import signal
import subprocess
import tempfile
import time
from dataclasses import dataclass, field

import numpy as np

from NagataWB.meshing import meshplan
from NagataWB.errors import FoldedGrid, InputError, MeshError

POLL_S = 0.2     # how often a running mesher checks for the caller's cancel
WORKER = os.path.join(os.path.dirname(os.path.abspath(__file__)), "mesh_worker.py")
SYSTEM_PYTHON = "/usr/bin/python3"


def worker_python():
    """The interpreter that runs the worker: $NAGATA_PYTHON or /usr/bin/python3 (it must
    import Debian's gmsh, so never FreeCAD's binary or another Python)."""
    path = os.environ.get("NAGATA_PYTHON") or SYSTEM_PYTHON
    if not (os.path.isfile(path) and os.access(path, os.X_OK)):
        raise MeshError("mesher: no Python interpreter at %s to run gmsh in (set NAGATA_PYTHON)"
                        % path)
    return path


@dataclass
class FaceMesh:
    """Mesh of one CAD face.  tri/quad index MeshResult.nodes and turn counter-clockwise
    about face.normalAt; node_ids/node_uv give every node of the face with its (u, v) in
    the face's own parametrisation; tri_uv/quad_uv give (u, v) per element corner, made
    continuous across seams (u may leave the parameter range by less than an element)
    and with the u of a pole or apex corner set to the mean of the element's other
    corners."""
    index: int
    structured: bool
    quads: bool
    tri: np.ndarray
    quad: np.ndarray
    node_ids: np.ndarray
    node_uv: np.ndarray
    tri_uv: np.ndarray
    quad_uv: np.ndarray
    pole_nodes: np.ndarray
    pieces: int = 1
    uv_error: float = 0.0       # largest |face.valueAt(node_uv) - node| (CAD edge tolerances)
    flipped: int = 0            # elements turned to agree with face.normalAt


@dataclass
class MeshResult:
    input_name: str
    nodes: np.ndarray                      # (N, 3)
    faces: dict                            # face index -> FaceMesh
    edges: dict                            # edge index -> node ids in FreeCAD's parameter order
    edge_counts: dict                      # edge index -> elements used (after planning)
    degenerate_edges: dict = field(default_factory=dict)   # edge index -> node id of the pole
    seconds: float = 0.0

    @property
    def counts(self):
        """Per face: structured or not, element counts, triangles at poles/apexes."""
        out = {}
        for i, f in self.faces.items():
            poles = set(f.pole_nodes.tolist())
            at_pole = int(sum(1 for t in f.tri.tolist() if poles.intersection(t)))
            out[i] = {"structured": f.structured, "quads": f.quads, "tri": len(f.tri),
                      "quad": len(f.quad), "pole_triangles": at_pole, "pieces": f.pieces,
                      "flipped": f.flipped}
        return out


# ---------------------------------------------------------------- topology of a shape

def edge_index(shape):
    """index_of(edge) -> its 1-based EdgeN in shape.Edges (by OCC's isSame), the one
    numbering of CAD edges that the mesher, the planner and the pipeline share."""
    by_hash = {}
    for i, e in enumerate(shape.Edges, start=1):
        by_hash.setdefault(e.hashCode(), []).append((i, e))

    def index_of(edge):
        for i, e in by_hash.get(edge.hashCode(), ()):
            if e.isSame(edge):
                return i
        raise MeshError("mesher: an edge of a face is not among the shape's edges")
    return index_of


# corners narrower than this count as cusps (see cusp_pairs)
CUSP_DEG = 20.0
# spacings of a cusp's two edges may differ by this factor at most
CUSP_SPACING_RATIO = 1.1


def cusp_corners(shape, max_angle_deg=CUSP_DEG):
    """[(face, edge a, edge b, corner point)] (1-based FaceN, EdgeN) of the face corners
    where two boundary edges leave at an angle below max_angle_deg, e.g. where a chamfer
    cone meets a hexagon's side tangentially.  An element there has two nearly parallel
    sides, see cusp_pairs and pipeline's collapsed cusp elements."""
    index_of = edge_index(shape)
    out = []
    for fi, face in enumerate(shape.Faces, start=1):
        for wire in face.Wires:
            try:
                edges = [e for e in wire.OrderedEdges if not e.Degenerated]
            except Exception:   # OCC cannot order a broken wire: no corners to look at
                continue
            if len(edges) < 2:
                continue
            for a, b in zip(edges, edges[1:] + edges[:1]):
                corner = _shared_vertex(a, b)
                if corner is None:
                    continue
                ta, tb = _tangent_away(a, corner), _tangent_away(b, corner)
                if ta is None or tb is None:
                    continue
                if float(np.dot(ta, tb)) > math.cos(math.radians(max_angle_deg)):
                    ia, ib = index_of(a), index_of(b)
                    if ia != ib:
                        out.append((fi, ia, ib, corner))
    return out


def cusp_pairs(shape, max_angle_deg=CUSP_DEG):
    """[(edge a, edge b)] meeting at a cusp corner (see cusp_corners).  The element in
    such a corner takes its normal's sign from (spacing x geodesic curvature) of one side
    against the other, so both sides need about the same spacing or the patch turns over."""
    return sorted({(min(a, b), max(a, b)) for _, a, b, _ in cusp_corners(shape, max_angle_deg)})


def _shared_vertex(a, b):
    for va in a.Vertexes:
        for vb in b.Vertexes:
            if va.isSame(vb):
                return np.array(tuple(va.Point))
    return None


def _tangent_away(edge, point):
    """Unit tangent of `edge` at its end at `point`, pointing into the edge."""
    t0, t1 = edge.FirstParameter, edge.LastParameter
    p0, p1 = np.array(tuple(edge.valueAt(t0))), np.array(tuple(edge.valueAt(t1)))
    at_start = np.linalg.norm(p0 - point) <= np.linalg.norm(p1 - point)
    # a little inside the edge: the end itself may be singular
    t = t0 + 1e-6 * (t1 - t0) if at_start else t1 - 1e-6 * (t1 - t0)
    try:
        d = np.array(tuple(edge.tangentAt(t)))
    except Exception:   # OCC: no tangent defined there
        return None
    norm = np.linalg.norm(d)
    if not norm > 0:
        return None
    return d / norm if at_start else -d / norm


def match_cusp_spacing(lengths, counts, pairs, ratio=CUSP_SPACING_RATIO, most=8):
    """{edge: raised minimum} so that the two edges of every cusp pair have spacings
    (length / count) within `ratio` of each other; the coarser one is refined, by at most
    `most` times its count per call (a tiny edge must not fill a long one with elements)."""
    raised = {}
    for a, b in pairs:
        ha, hb = lengths[a] / counts[a], lengths[b] / counts[b]
        coarse, fine = (a, hb) if ha > hb else (b, ha)
        if max(ha, hb) > ratio * min(ha, hb):
            n = min(int(math.ceil(lengths[coarse] / fine - 1e-9)), most * counts[coarse])
            raised[coarse] = max(raised.get(coarse, 1), n)
    return raised


def _closed(surface, face):
    """(u closed, v closed): the face spans a whole period in that parameter."""
    u0, u1, v0, v1 = face.ParameterRange
    uc = surface.isUPeriodic() and abs((u1 - u0) - surface.UPeriod()) <= 1e-9 * surface.UPeriod()
    vc = surface.isVPeriodic() and abs((v1 - v0) - surface.VPeriod()) <= 1e-9 * surface.VPeriod()
    return uc, vc


def _runs(face, edge, uc, vc):
    """'u' if the edge runs along u (constant v), 'v' if along v, None if neither."""
    if edge.Degenerated:
        return "u" if uc else ("v" if vc else None)
    s = face.Surface
    t0, t1 = edge.FirstParameter, edge.LastParameter
    uv = np.array([s.parameter(edge.valueAt(t0 + (t1 - t0) * k / 4.0)) for k in (1, 2, 3)])
    u0, u1, v0, v1 = face.ParameterRange

    def spread(x, periodic, period):
        if periodic:
            x = np.mod(x - x[0] + 0.5 * period, period)
        return float(x.max() - x.min())
    du = spread(uv[:, 0], s.isUPeriodic(), s.UPeriod() if s.isUPeriodic() else 0.0)
    dv = spread(uv[:, 1], s.isVPeriodic(), s.VPeriod() if s.isVPeriodic() else 0.0)
    tol_u = 1e-7 * max(1.0, abs(u1 - u0))
    tol_v = 1e-7 * max(1.0, abs(v1 - v0))
    if du <= tol_u and dv > tol_v:
        return "v"
    if dv <= tol_v and du > tol_u:
        return "u"
    return None


def split_factors(face, sides, degenerate):
    """(ku, kv): how many pieces along u and v a structured face is cut into before gmsh
    sees it.  A face closed in u (its boundary runs through a seam) is halved in u; a
    face closed in u whose other two sides are poles (a sphere) is halved in v too."""
    uc, vc = _closed(face.Surface, face)
    seam = len(set(sides)) < len(sides)
    if not seam:
        return 1, 1
    ku = 2 if uc else 1
    kv = 2 if vc else 1
    if uc and not vc and len(degenerate) >= 2:
        kv = 2
    if vc and not uc and len(degenerate) >= 2:
        ku = 2
    return ku, kv


def face_topology(shape, face_plans=None):
    """meshplan face descriptions of shape.Faces: index (1-based), edges (1-based, outer
    wire in order, seams twice), structured (asked and possible), degenerate (edge ids),
    runs (per side 'u', 'v' or None: the parameter the side runs along), multiples (per
    direction, for the halving of periodic faces), split (ku, kv)."""
    index_of = edge_index(shape)
    out = []
    for fi, face in enumerate(shape.Faces, start=1):
        plan = (face_plans or {}).get(fi, {})
        wires = face.Wires
        sides = [index_of(e) for e in face.OuterWire.OrderedEdges]
        edges_by_id = {index_of(e): e for e in face.Edges}
        degenerate = sorted({i for i in sides if edges_by_id[i].Degenerated})
        structured = bool(plan.get("structured", False)) and len(wires) == 1 and len(sides) in (3, 4)
        uc, vc = _closed(face.Surface, face)
        runs = [_runs(face, edges_by_id[i], uc, vc) for i in sides]
        entry = {"index": fi, "edges": sides, "structured": structured,
                 "degenerate": degenerate, "runs": runs, "multiples": (1, 1), "split": (1, 1)}
        real_sides = [i for i in sides if i not in degenerate]
        if structured and len(sides) == 4:
            ku, kv = split_factors(face, sides, degenerate)
            if (ku, kv) != (1, 1):
                if runs[0] == "u" or runs[1] == "v":
                    entry["multiples"], entry["split"] = (ku, kv), (ku, kv)
                elif runs[0] == "v" or runs[1] == "u":
                    entry["multiples"], entry["split"] = (kv, ku), (ku, kv)
                else:
                    entry["structured"] = False      # cannot tell the directions apart
            elif len(set(sides)) < 4 or len(real_sides) < 3:
                # a seam that halving would not remove, or a lune between two poles
                entry["structured"] = False
        elif structured and (len(set(sides)) < 3 or len(real_sides) < 3):
            entry["structured"] = False
        out.append(entry)
    return out


def _iso_length(face, direction, at=0.5):
    """Length of the iso-curve through the middle of the face running along `direction`."""
    u0, u1, v0, v1 = face.ParameterRange
    s = face.Surface
    if direction == "u":
        curve, a, b = s.vIso(v0 + at * (v1 - v0)), u0, u1
    else:
        curve, a, b = s.uIso(u0 + at * (u1 - u0)), v0, v1
    return _make_edge(curve, a, b).Length


def _make_edge(curve, a, b):
    import Part
    return Part.Edge(curve, a, b)


def _pole_requests(shape, topo, requested, face_plans):
    """Degenerate sides carry the count around a pole, but callers size real edges only:
    give an unrequested all-degenerate direction a count from the other direction and the
    face's aspect ratio (mid iso-curve lengths)."""
    extra = {}
    for f in topo:
        if not f["structured"] or len(f["edges"]) != 4 or not f["degenerate"]:
            continue
        face = shape.Faces[f["index"] - 1]
        e = f["edges"]
        for d, (a, b) in enumerate(((0, 2), (1, 3))):
            pair = [e[a], e[b]]
            if not all(x in f["degenerate"] for x in pair):
                continue
            if any(x in requested for x in pair) or face_plans.get(f["index"], {}).get("counts"):
                continue
            other = [e[1], e[3]] if d == 0 else [e[0], e[2]]
            n_other = max(requested.get(x, 1) for x in other)
            run = f["runs"][a] or ("u" if f["runs"][(a + 1) % 4] == "v" else "v")
            cross = "v" if run == "u" else "u"
            ratio = _iso_length(face, run) / max(_iso_length(face, cross), 1e-300)
            n = max(1, int(math.ceil(n_other * ratio - 1e-9)))
            for x in pair:
                extra[x] = max(extra.get(x, 1), n)
    return extra


def _minimum_counts(shape):
    """Counts below which the mesh is not a mesh: a closed edge needs 3 elements, and two
    edges joining the same two vertices need 2 each (else both become one mesh edge)."""
    out = {}
    by_ends = {}
    for i, e in enumerate(shape.Edges, start=1):
        if e.Degenerated:
            continue
        vs = e.Vertexes
        if len(vs) == 1 or vs[0].isSame(vs[-1]):
            out[i] = 3
            continue
        key = frozenset((vs[0].hashCode(), vs[-1].hashCode()))
        by_ends.setdefault(key, []).append(i)
    for group in by_ends.values():
        if len(group) > 1:
            for i in group:
                out[i] = max(out.get(i, 1), 2)
    return out


# ---------------------------------------------------------------- splitting of periodic faces

def _split_tools(face, ku, kv):
    """Iso-parameter edges cutting the face into ku x kv pieces: [(edge, runs)], trimmed
    to the face (an iso-line over the parameter range may stick out of a trimmed face and
    must not touch the faces around it)."""
    s = face.Surface
    u0, u1, v0, v1 = face.ParameterRange
    lines = []
    for j in range(1, ku):
        lines.append((_make_edge(s.uIso(u0 + (u1 - u0) * j / ku), v0, v1), "v"))
    for j in range(1, kv):
        lines.append((_make_edge(s.vIso(v0 + (v1 - v0) * j / kv), u0, u1), "u"))
    tools = []
    for edge, runs in lines:
        try:
            parts = face.common(edge).Edges
        except Exception:           # OCC's boolean refused: cut with the whole line
            parts = [edge]
        tools.extend((part, runs) for part in (parts or [edge]))
    return tools


def _inner_point(face):
    """A point inside the face (not in a hole): the first (u, v) of a grid that the
    face's domain contains."""
    u0, u1, v0, v1 = face.ParameterRange
    for fu in (0.5, 0.3, 0.7, 0.1, 0.9, 0.2, 0.8, 0.4, 0.6):
        for fv in (0.5, 0.3, 0.7, 0.1, 0.9, 0.2, 0.8, 0.4, 0.6):
            u, v = u0 + fu * (u1 - u0), v0 + fv * (v1 - v0)
            if face.isPartOfDomain(u, v):
                return face.valueAt(u, v)
    return None


def _near(box, p, tol):
    return (box.XMin - tol <= p.x <= box.XMax + tol and box.YMin - tol <= p.y <= box.YMax + tol
            and box.ZMin - tol <= p.z <= box.ZMax + tol)


def _on_curve(edge, p, tol):
    """True if point p lies on the (trimmed) edge."""
    import Part
    return edge.distToShape(Part.Vertex(p))[0] <= tol


def _edge_key(e):
    a, b = e.valueAt(e.FirstParameter), e.valueAt(e.LastParameter)
    m = e.valueAt(0.5 * (e.FirstParameter + e.LastParameter))
    return np.array([e.Length, a.x, a.y, a.z, b.x, b.y, b.z, m.x, m.y, m.z])


def _face_key(f):
    c = f.CenterOfMass
    return np.array([math.sqrt(max(f.Area, 0.0)), c.x, c.y, c.z])


class _Pieces:
    """The shape gmsh meshes (the input, or the input with periodic faces cut) and its
    correspondence to the input's faces and edges."""

    def __init__(self, shape, topo, tol):
        import Part
        self.shape = shape
        tools = []                       # (edge, face index, runs)
        for f in topo:
            if f["structured"] and f["split"] != (1, 1):
                for edge, runs in _split_tools(shape.Faces[f["index"] - 1], *f["split"]):
                    tools.append((edge, f["index"], runs))
        self.tools = tools
        if tools:
            try:
                res, _ = shape.generalFuse([t[0] for t in tools])
            except Exception as exc:
                raise MeshError("mesher: cutting the periodic faces in halves failed (%s)"
                                % str(exc).strip()) from None
            parts = [c for c in res.childShapes() if c.ShapeType not in ("Edge", "Wire", "Vertex")]
            work = parts[0] if len(parts) == 1 else Part.makeCompound(parts)
        else:
            work = shape
        self.work = work
        split_faces = {t[1] for t in tools}

        # faces
        orig_keys = np.array([_face_key(f) for f in shape.Faces])
        self.face_of = []                # piece index -> original face index (1-based)
        if not tools:
            for k, pf in enumerate(work.Faces):
                if np.linalg.norm(orig_keys[k] - _face_key(pf)) > tol:
                    raise MeshError("mesher: face %d changed on the way to gmsh" % (k + 1))
                self.face_of.append(k + 1)
        for k, pf in enumerate(work.Faces if tools else ()):
            d = np.linalg.norm(orig_keys - _face_key(pf), axis=1)
            order = np.argsort(d)
            if d[order[0]] <= tol and (len(d) == 1 or d[order[1]] > tol):
                self.face_of.append(int(order[0]) + 1)
                continue
            # split, or rebuilt by the split (an edge of it was cut): find it by a point
            p = _inner_point(pf)
            hits = []
            for fi, of in enumerate(shape.Faces if p is not None else (), start=1):
                if not _near(of.BoundBox, p, tol):
                    continue
                uv = of.Surface.parameter(p)
                if (of.Surface.value(*uv) - p).Length <= tol and of.isPartOfDomain(*uv):
                    hits.append(fi)
            if len(hits) != 1:
                raise MeshError("mesher: piece %d of the split shape matches %d input faces"
                                % (k + 1, len(hits)))
            self.face_of.append(hits[0])

        # edges
        orig_edges = shape.Edges
        orig_keys = np.array([_edge_key(e) for e in orig_edges])
        split_edges = set()
        for f in topo:
            if f["index"] in split_faces:
                split_edges.update(f["edges"])
        self.edge_of = {}     # piece edge index (0-based) -> original edges (1-based) on it
        self.tool_of = {}     # piece edge index -> tool index
        if not tools:
            # the shape as it is: same edges in the same order (checked)
            for k, pe in enumerate(work.Edges):
                if pe.Degenerated:
                    continue
                if np.linalg.norm(orig_keys[k] - _edge_key(pe)) > tol:
                    raise MeshError("mesher: edge %d changed on the way to gmsh" % (k + 1))
                self.edge_of[k] = [k + 1]
        for k, pe in enumerate(work.Edges if tools else ()):
            if pe.Degenerated:
                continue
            # coincident edges of unsewn faces are fused by the split: all of them map here
            d = np.linalg.norm(orig_keys - _edge_key(pe), axis=1)
            same = [int(i) + 1 for i in np.nonzero(d <= tol)[0]]
            if same:
                self.edge_of[k] = same
                continue
            p = pe.valueAt(0.5 * (pe.FirstParameter + pe.LastParameter))
            hits = [i for i, oe in enumerate(orig_edges, start=1)
                    if not oe.Degenerated and _near(oe.BoundBox, p, tol) and _on_curve(oe, p, tol)]
            if hits:
                self.edge_of[k] = hits
                continue
            thits = [j for j, t in enumerate(tools) if _on_curve(t[0], p, tol)]
            if len(thits) != 1:
                raise MeshError("mesher: edge %d of the split shape matches no input edge and "
                                "%d cuts" % (k + 1, len(thits)))
            self.tool_of[k] = thits[0]
        self.pieces_of = {}   # original edge -> piece edge indices
        for k, origs in self.edge_of.items():
            for o in origs:
                self.pieces_of.setdefault(o, []).append(k)

        if tools:
            self.work = self._as_nurbs(work, tol)

    @staticmethod
    def _as_nurbs(work, tol):
        """The split shape with B-spline faces.  Gmsh 4.8 builds transfinite grids in the
        (u, v) of the surface and gets a seam or a pole of a periodic surface wrong on one
        of the halves (a folded grid, nodes on top of each other); the same geometry as
        non-periodic B-splines meshes right.  Sub-shape order is kept, checked here."""
        conv = work.toNurbs()
        # no finer than OpenCASCADE's own confusion distance (1e-7): a model of a few
        # hundredths of a unit would otherwise fail on rounding alone
        tol = max(tol, 1e-6)
        same = len(conv.Faces) == len(work.Faces) and len(conv.Edges) == len(work.Edges)
        if same:
            for a, b in zip(work.Edges, conv.Edges):
                if a.Degenerated != b.Degenerated:
                    same = False
                elif not a.Degenerated and (abs(a.Length - b.Length) > tol or np.linalg.norm(
                        _edge_key(a)[1:7] - _edge_key(b)[1:7]) > tol):
                    same = False
                if not same:
                    break
        if same:
            # (areas of B-spline faces are integrated less precisely: compare corners)
            for a, b in zip(work.Faces, conv.Faces):
                pa = np.array(sorted(tuple(v.Point) for v in a.Vertexes))
                pb = np.array(sorted(tuple(v.Point) for v in b.Vertexes))
                if pa.shape != pb.shape or np.abs(pa - pb).max() > tol:
                    same = False
                    break
        if not same:
            raise MeshError("mesher: the B-spline copy of the split shape does not keep its "
                            "faces and edges in order")
        return conv


def _corners(face, counts_of, tol):
    """Corner points of a structured piece for gmsh, the collapsed corner first on a
    3-sided piece; raises MeshError if the sides do not allow a transfinite grid."""
    sides = []
    for e in face.OuterWire.OrderedEdges:
        a, b = e.valueAt(e.FirstParameter), e.valueAt(e.LastParameter)
        sides.append([e, a, b])
    # each side's start is the end point it shares with the side before it
    real_sides = [s for s in sides if not s[0].Degenerated]
    for j, s in enumerate(real_sides):
        before = real_sides[j - 1]
        if min((s[2] - before[1]).Length, (s[2] - before[2]).Length) < \
                min((s[1] - before[1]).Length, (s[1] - before[2]).Length):
            s[1], s[2] = s[2], s[1]
    real = [s for s in sides if not s[0].Degenerated]
    apex = [s[0].Vertexes[0].Point for s in sides if s[0].Degenerated]   # no 3D curve there
    counts = [counts_of(s[0]) for s in real]
    if len(real) == 4:
        if counts[0] != counts[2] or counts[1] != counts[3]:
            return None, "opposite sides have %s elements" % counts
        return [s[1] for s in real], None
    if len(real) != 3:
        return None, "%d sides" % len(real)
    if apex:
        k = min(range(3), key=lambda j: (real[j][1] - apex[0]).Length)
    else:
        k = next((j for j in range(3) if counts[j - 1] == counts[j]), None)
        if k is None:
            return None, "no two sides of the triangle have equal counts %s" % counts
    if counts[k - 1] != counts[k]:
        return None, "the sides at the collapsed corner have %d and %d elements" % (
            counts[k - 1], counts[k])
    return [real[(k + j) % 3][1] for j in range(3)], None


# ---------------------------------------------------------------- worker process

def _tail(text, n=400):
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    errors = [ln for ln in lines if "rror" in ln or "xception" in ln or "terminate" in ln]
    pick = errors[-2:] if errors else lines[-1:]
    return " | ".join(pick)[-n:]


def _kill(proc):
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.wait()


def _run_worker(workdir, timeout, name, poll=None):
    """Run the worker on workdir; poll() is called every POLL_S while it runs and may
    raise (the user's cancel), which kills the worker first."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONHOME", "PYTHONPATH")}
    log_path = os.path.join(workdir, "gmsh.log")
    deadline = time.monotonic() + timeout
    with open(log_path, "w") as log:
        proc = subprocess.Popen([worker_python(), WORKER, workdir], stdout=log,
                                stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                cwd=workdir, env=env, start_new_session=True)
        while True:
            try:
                rc = proc.wait(timeout=max(0.0, min(POLL_S, deadline - time.monotonic())))
                break
            except subprocess.TimeoutExpired:
                if time.monotonic() >= deadline:
                    _kill(proc)
                    raise MeshError("%s: gmsh timed out after %g s" % (name, timeout)) from None
            if poll is not None:
                try:
                    poll()
                except BaseException:
                    _kill(proc)
                    raise
    with open(log_path, errors="replace") as fh:
        log_text = fh.read()
    if rc < 0:
        try:
            signame = signal.Signals(-rc).name
        except ValueError:
            signame = "unknown"
        detail = _tail(log_text)
        raise MeshError("%s: gmsh crashed (signal %d, %s)%s" % (
            name, -rc, signame, (": " + detail) if detail else ""))
    err_path = os.path.join(workdir, "error.json")
    if os.path.exists(err_path):
        with open(err_path) as fh:
            raise MeshError("%s: %s" % (name, json.load(fh)["message"]))
    if rc != 0:
        detail = _tail(log_text)
        raise MeshError("%s: gmsh worker exited with status %d%s" % (
            name, rc, (": " + detail) if detail else ""))
    out_path = os.path.join(workdir, "mesh.npz")
    if not os.path.exists(out_path):
        raise MeshError("%s: gmsh worker ended without writing a mesh" % name)
    with np.load(out_path) as data:
        return {k: data[k] for k in data.files}


# ---------------------------------------------------------------- the public call

def _named(exc, name):
    """The MeshError with the input's name in place of the generic 'mesher' prefix."""
    text = str(exc)
    if text.startswith("mesher: "):
        text = text[len("mesher: "):]
    return MeshError("%s: %s" % (name, text))


def _check_inputs(shape, face_plans, edge_counts, name):
    nf, ne = len(shape.Faces), len(shape.Edges)
    if nf == 0:
        raise InputError("%s: the shape has no faces to mesh" % name)
    for i in face_plans:
        if not (isinstance(i, (int, np.integer)) and 1 <= int(i) <= nf):
            raise InputError("%s: face_plans names face %r, the shape has faces 1..%d" % (name, i, nf))
    for i, n in edge_counts.items():
        if not (isinstance(i, (int, np.integer)) and 1 <= int(i) <= ne):
            raise InputError("%s: edge_counts names edge %r, the shape has edges 1..%d" % (name, i, ne))
        if int(n) != n or int(n) < 1:
            raise InputError("%s: edge %d: element count %r is not a whole number >= 1" % (name, i, n))


def mesh_shape(shape, face_plans, edge_counts, timeout=120, input_name="<shape>", algorithm=6,
               keep_dir=None, poll=None):
    """Mesh `shape` conformingly (see the module doc); returns a MeshResult.

    algorithm: gmsh's Mesh.Algorithm for the unstructured faces (6 Frontal-Delaunay, the
    default: it recombines into quads better than 8 along seams); keep_dir: copy the
    worker's files (BREP, plan, log, result) there, for diagnosis; poll: called about every
    POLL_S seconds while gmsh runs, may raise to stop it (the worker is killed first)."""
    if int(algorithm) not in (1, 2, 5, 6, 7, 8, 9, 11):
        raise InputError("%s: gmsh has no 2D meshing algorithm %r" % (input_name, algorithm))
    t_start = time.time()
    name = input_name
    face_plans = {int(k): dict(v) for k, v in (face_plans or {}).items()}
    edge_counts = {int(k): int(v) for k, v in (edge_counts or {}).items()}
    _check_inputs(shape, face_plans, edge_counts, name)
    scale = max(shape.BoundBox.DiagonalLength, 1e-12)
    tol = 1e-7 * scale

    try:
        topo = face_topology(shape, face_plans)
    except MeshError as exc:
        raise _named(exc, name) from None
    requested = dict(edge_counts)
    for extra in (_pole_requests(shape, topo, requested, face_plans), _minimum_counts(shape)):
        for e, n in extra.items():
            requested[e] = max(requested.get(e, 1), n)
    face_requests = {i: tuple(p["counts"]) for i, p in face_plans.items() if p.get("counts")}
    on_faces = {e for f in topo for e in f["edges"]}
    cusps = cusp_pairs(shape)
    lengths = {i: e.Length for i, e in enumerate(shape.Edges, start=1)}
    # counts only grow, so matching the cusps' spacings settles in a few rounds (and
    # stops after two, at most 64 times a count, if a tiny edge keeps asking)
    for _ in range(3):
        try:
            counts = meshplan.plan_edge_counts(
                topo, {e: n for e, n in requested.items() if e in on_faces}, face_requests)
        except meshplan.PlanError as exc:
            raise InputError("%s: %s" % (name, exc)) from None
        raised = {e: n for e, n in match_cusp_spacing(lengths, counts, cusps).items()
                  if n > requested.get(e, 1)}
        if not raised:
            break
        requested.update(raised)
    for e in range(1, len(shape.Edges) + 1):     # free edges (in no face) keep their own
        counts.setdefault(e, requested.get(e, 1))

    try:
        pieces = _Pieces(shape, topo, 10 * tol)
    except MeshError as exc:
        raise _named(exc, name) from None
    work = pieces.work
    topo_by_index = {f["index"]: f for f in topo}

    # element counts of the pieces' edges
    piece_count = {}
    for k, pe in enumerate(work.Edges):
        if pe.Degenerated:
            continue
        if k in pieces.edge_of:
            share = []
            for orig in pieces.edge_of[k]:
                n, parts = counts[orig], len(pieces.pieces_of[orig])
                if n % parts:
                    raise MeshError("%s: edge %d has %d elements, not divisible among the %d "
                                    "pieces it is cut into" % (name, orig, n, parts))
                share.append(n // parts)
            piece_count[k] = max(share)
        else:
            edge, fi, runs = pieces.tools[pieces.tool_of[k]]
            f = topo_by_index[fi]
            ku, kv = f["split"]
            side = next(i for i, r in enumerate(f["runs"]) if r == runs)
            n = counts[f["edges"][side]]
            k_along = ku if runs == "u" else kv
            if n % k_along:
                raise MeshError("%s: face %d: %d elements along %s cannot be halved"
                                % (name, fi, n, runs))
            piece_count[k] = n // k_along

    edge_slot = edge_index(work)

    def count_of(edge):
        return piece_count.get(edge_slot(edge) - 1)

    plan_faces = []
    for k, pf in enumerate(work.Faces):
        fi = pieces.face_of[k]
        fp = face_plans.get(fi, {})
        entry = {"id": k, "area": pf.Area, "center": list(pf.CenterOfMass),
                 "structured": bool(topo_by_index[fi]["structured"]),
                 "quads": bool(fp.get("quads", False)), "size": fp.get("size"), "corners": []}
        if entry["structured"]:
            corners, why = _corners(pf, count_of, tol)
            if corners is None:
                raise MeshError("%s: face %d (structured): %s" % (name, fi, why))
            entry["corners"] = [list(p) for p in corners]
        plan_faces.append(entry)
    faces_of_edge = {}
    for k, pf in enumerate(work.Faces):
        for e in pf.Edges:
            faces_of_edge.setdefault(edge_slot(e) - 1, set()).add(k)
    plan_edges = []
    for k, pe in enumerate(work.Edges):
        if pe.Degenerated or k not in faces_of_edge:      # free edges are not meshed
            continue
        t0, t1 = pe.FirstParameter, pe.LastParameter
        n = piece_count[k]
        plan_edges.append({"id": k, "length": pe.Length, "count": n,
                           "faces": sorted(faces_of_edge.get(k, ())),
                           "first": list(pe.valueAt(t0)), "last": list(pe.valueAt(t1)),
                           "mid": list(pe.valueAt(0.5 * (t0 + t1))),
                           "q1": list(pe.valueAt(0.75 * t0 + 0.25 * t1)),
                           "q3": list(pe.valueAt(0.25 * t0 + 0.75 * t1)),
                           "second": list(pe.valueAt(t0 + (t1 - t0) / (2.0 * n)))})
    plan = {"faces": plan_faces, "edges": plan_edges, "scale": scale,
            "algorithm": int(algorithm), "input": name}

    try:
        worker_python()
    except MeshError as exc:
        raise _named(exc, name) from None
    workdir = tempfile.mkdtemp(prefix="nagata-mesh-")
    try:
        work.exportBrep(os.path.join(workdir, "shape.brep"))
        with open(os.path.join(workdir, "plan.json"), "w") as fh:
            json.dump(plan, fh)
        data = _run_worker(workdir, timeout, name, poll)
    finally:
        if keep_dir:
            shutil.copytree(workdir, keep_dir, dirs_exist_ok=True)
        shutil.rmtree(workdir, ignore_errors=True)

    result = _assemble(shape, topo, pieces, face_plans, counts, data, name, tol, on_faces)
    result.seconds = time.time() - t_start
    return result


# ---------------------------------------------------------------- back to the input's faces

def _element_uv(conn, local, uv, pole_mask, surface, face):
    if len(conn) == 0:
        return np.zeros((0, conn.shape[1], 2))
    corner = uv[local[conn]]                       # (E, k, 2)
    poles = pole_mask[local[conn]]                 # (E, k)
    u0, u1, v0, v1 = face.ParameterRange
    for axis, periodic, period, lo in (
            (0, surface.isUPeriodic(), surface.UPeriod() if surface.isUPeriodic() else 0, u0),
            (1, surface.isVPeriodic(), surface.VPeriod() if surface.isVPeriodic() else 0, v0)):
        if not periodic:
            continue
        vals = corner[:, :, axis].copy()
        # unwrap against a corner that is not a pole
        first_real = np.argmax(~poles, axis=1)
        ref = vals[np.arange(len(vals)), first_real][:, None]
        vals = vals + period * np.round((ref - vals) / period)
        real = ~poles
        mean = np.where(real.any(axis=1), (vals * real).sum(axis=1) / np.maximum(real.sum(axis=1), 1),
                        vals.mean(axis=1))
        vals = vals - period * np.floor((mean - lo) / period)[:, None]
        corner[:, :, axis] = vals
    # a pole's u (the parameter running round it) is the mean of the other corners'
    if poles.any():
        real = ~poles
        axis = 0 if surface.isUPeriodic() or not surface.isVPeriodic() else 1
        mean = (corner[:, :, axis] * real).sum(axis=1) / np.maximum(real.sum(axis=1), 1)
        corner[:, :, axis] = np.where(poles, mean[:, None], corner[:, :, axis])
    return corner


def _orient(conn, corner_uv, nodes, face):
    """Flip the elements whose geometric normal opposes face.normalAt at their centre."""
    if len(conn) == 0:
        return conn, corner_uv, 0
    p = nodes[conn]
    if conn.shape[1] == 3:
        g = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
        flip_order = [0, 2, 1]
    else:
        g = np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 1])
        flip_order = [0, 3, 2, 1]
    centre = corner_uv.mean(axis=1)
    n = np.array([tuple(face.normalAt(float(u), float(v))) for u, v in centre])
    flip = np.einsum("ij,ij->i", g, n) < 0
    conn = conn.copy()
    corner_uv = corner_uv.copy()
    conn[flip] = conn[flip][:, flip_order]
    corner_uv[flip] = corner_uv[flip][:, flip_order]
    return conn, corner_uv, int(flip.sum())


def _chain(pieces_nodes, first_node, second_point, nodes):
    """Join the node lists of an edge's pieces into one list starting at first_node."""
    remaining = [list(p) for p in pieces_nodes]
    order = [first_node]
    cur = first_node
    while remaining:
        cands = []
        for i, p in enumerate(remaining):
            if p[0] == cur:
                cands.append((i, p))
            elif p[-1] == cur:
                cands.append((i, p[::-1]))
        if not cands:
            return None
        if len(cands) > 1 and len(order) == 1:
            cands.sort(key=lambda c: np.linalg.norm(nodes[c[1][1]] - second_point))
        i, p = cands[0]
        order.extend(p[1:])
        cur = p[-1]
        remaining.pop(i)
    return order


def _assemble(shape, topo, pieces, face_plans, counts, data, name, tol, on_faces):
    import FreeCAD
    tags = data["node_tags"]
    xyz = data["node_xyz"]
    lookup = np.full(int(tags.max()) + 1, -1, dtype=np.int64)
    lookup[tags] = np.arange(len(tags))
    used = np.zeros(len(tags), dtype=bool)
    for key, arr in data.items():
        if key.startswith(("tri_", "quad_", "edge_")) and arr.size:
            used[lookup[arr.ravel()]] = True
    compact = np.full(len(tags), -1, dtype=np.int64)
    compact[used] = np.arange(int(used.sum()))
    nodes = xyz[used]

    def ids(arr):
        return compact[lookup[np.asarray(arr, dtype=np.int64)]]

    def t_struct(fi):
        return bool(topo[fi - 1]["structured"])

    work = pieces.work
    faces = {}
    for fi, face in enumerate(shape.Faces, start=1):
        ks = [k for k, o in enumerate(pieces.face_of) if o == fi]
        tri = np.concatenate([ids(data["tri_%d" % k]).reshape(-1, 3) for k in ks])
        quad = np.concatenate([ids(data["quad_%d" % k]).reshape(-1, 4) for k in ks])
        node_ids = np.unique(np.concatenate([tri.ravel(), quad.ravel()]))
        if len(node_ids) == 0:
            raise MeshError("%s: gmsh made no elements on face %d" % (name, fi))
        surface = face.Surface
        pts = nodes[node_ids]
        # coincident nodes on one face mean a folded grid
        cell = np.round(pts / (100.0 * tol)).astype(np.int64)
        _, first, repeats = np.unique(cell, axis=0, return_index=True, return_counts=True)
        if (repeats > 1).any():
            where = pts[first[np.argmax(repeats)]]
            raise MeshError("%s: face %d: gmsh put %d nodes on top of others (one at %s)"
                            % (name, fi, int((repeats - 1).sum()), np.round(where, 6).tolist()))
        uv = np.array([surface.parameter(FreeCAD.Vector(*p)) for p in pts])
        u0, u1, v0, v1 = face.ParameterRange
        if surface.isUPeriodic():
            uv[:, 0] = u0 + np.mod(uv[:, 0] - u0 + 1e-12, surface.UPeriod()) - 1e-12
        if surface.isVPeriodic():
            uv[:, 1] = v0 + np.mod(uv[:, 1] - v0 + 1e-12, surface.VPeriod()) - 1e-12
        back = np.array([tuple(face.valueAt(float(u), float(v))) for u, v in uv])
        uv_error = float(np.linalg.norm(back - pts, axis=1).max())
        pole_points = [e.Vertexes[0].Point for e in face.Edges if e.Degenerated]
        pole_mask = np.zeros(len(node_ids), dtype=bool)
        for pp in pole_points:
            pole_mask |= np.linalg.norm(pts - np.array(tuple(pp)), axis=1) <= 10 * tol
        local = np.full(len(nodes), -1, dtype=np.int64)
        local[node_ids] = np.arange(len(node_ids))
        tri_uv = _element_uv(tri, local, uv, pole_mask, surface, face)
        quad_uv = _element_uv(quad, local, uv, pole_mask, surface, face)
        tri, tri_uv, flipped_tri = _orient(tri, tri_uv, nodes, face)
        quad, quad_uv, flipped_quad = _orient(quad, quad_uv, nodes, face)
        flipped = flipped_tri + flipped_quad
        if t_struct(fi) and 0 < flipped < len(tri) + len(quad):
            # a transfinite grid turns all one way: some elements against the rest is a fold
            raise FoldedGrid("%s: face %d: gmsh's structured grid is folded (%d of %d elements "
                             "turn the other way)" % (name, fi, flipped, len(tri) + len(quad)), fi)
        t = topo[fi - 1]
        faces[fi] = FaceMesh(index=fi, structured=bool(t["structured"]),
                             quads=bool(face_plans.get(fi, {}).get("quads", False)),
                             tri=tri, quad=quad, node_ids=node_ids, node_uv=uv,
                             tri_uv=tri_uv, quad_uv=quad_uv, pole_nodes=node_ids[pole_mask],
                             pieces=len(ks), uv_error=uv_error, flipped=flipped)

    edges, degenerate = {}, {}
    for ei, edge in enumerate(shape.Edges, start=1):
        if edge.Degenerated:
            p = np.array(tuple(edge.Vertexes[0].Point))
            d = np.linalg.norm(nodes - p, axis=1)
            k = int(np.argmin(d))
            if d[k] <= 10 * tol:
                degenerate[ei] = k
                edges[ei] = np.array([k], dtype=np.int64)
            continue
        ks = [k for k in pieces.pieces_of.get(ei, []) if "edge_%d" % k in data]
        if not ks and ei not in on_faces:
            continue                                   # a free edge: not meshed
        if not ks:
            raise MeshError("%s: edge %d has no counterpart in the meshed shape" % (name, ei))
        parts = [ids(data["edge_%d" % k]) for k in ks]
        if len(parts) == 1:
            edges[ei] = parts[0]
            continue
        t0, t1 = edge.FirstParameter, edge.LastParameter
        start = np.array(tuple(edge.valueAt(t0)))
        first = int(np.argmin(np.linalg.norm(nodes - start, axis=1)))
        second = np.array(tuple(edge.valueAt(t0 + (t1 - t0) / (2.0 * counts[ei]))))
        chained = _chain(parts, first, second, nodes)
        if chained is None:
            raise MeshError("%s: the pieces of edge %d do not join up" % (name, ei))
        edges[ei] = np.array(chained, dtype=np.int64)

    used_counts = {ei: len(v) - 1 for ei, v in edges.items() if ei not in degenerate}
    return MeshResult(input_name=name, nodes=nodes, faces=faces, edges=edges,
                      edge_counts=used_counts, degenerate_edges=degenerate)
