# SPDX-License-Identifier: LGPL-2.1-or-later
"""Conforming mesh of a whole FreeCAD shape, one face at a time.

    result = mesh_shape(shape, face_plans, edge_counts, timeout=120, input_name="part.step")

face_plans  {face (1-based FaceN of shape.Faces): {"structured": bool, "quads": bool,
             "size": optional target size for unstructured faces,
             "grading": optional growth of the size away from the boundary (planes),
             "size_map": optional [[x, y, z, h], ...] target sizes at points on the face
             (free-form faces sized by curvature; gmsh interpolates them),
             "metric": optional (su, sv): the plane route lays the face out in
             (su u, sv v) (a curved face laid out by its rule),
             "plane_size_map": optional [[x, y, 0, h], ...] target sizes at points of
             that plane (the plane route only),
             "counts": optional (n0, n1) minimum counts per direction of a structured face,
             directions as in face_topology(),
             "tensor": optional True: a free-form face's grid of the transfinite map of
             its sides (the grid route refuses one with a sliver cell),
             "flat": optional flat_frame() of the plane a non-plane surface was
             recognised as (the flat route)}}
edge_counts {edge (1-based EdgeN of shape.Edges): minimum number of elements}

The counts are reconciled with meshplan.plan_edge_counts (shared edges get one count,
opposite sides of structured faces agree).  Then every CAD edge is discretised once
(boundary.discretise_edges) and every face is meshed on its own with those boundary
nodes fixed, so shared boundaries conform by construction and no face can take another
down.  Each face goes down a chain of routes until one gives a valid mesh:

    grid    structured faces: a transfinite grid in the face's (u, v) (numpy, here);
            seams and poles are sides of the parameter rectangle, no splitting needed
    occ     gmsh meshes the CAD face itself (its metric), the edge counts transfinite
    occ-alt the same with another gmsh algorithm (Delaunay, then MeshAdapt)
    flat    a recognised plane whose surface is not OCC's plane (face_plans "flat": a
            frame of the plane): gmsh meshes its boundary nodes laid out in the plane
            itself, inner nodes on it; its loops need no p-curve that meets
    plane   gmsh meshes the face's boundary nodes in its scaled (u, v) plane, mapped back
            by the exact surface (robust where gmsh's OCC import of the face fails);
            graded planes start here (their parameter plane is the plane itself)
    plane-tri the same without recombining into quads (recombined quads can fold)
    occ-tri the last resort, without gmsh: OpenCASCADE's own triangulation points of the
            face with the boundary nodes, Delaunay-triangulated in the parameter plane,
            taken only if every boundary segment survives

A face no route can mesh is left out: result.failed says why (every route's reason).
Given a `cache` (a FaceMeshCache kept between calls, as refinement passes do), a face
whose plan and boundary nodes are those of its last mesh takes that mesh again instead
of being meshed anew.
Gmsh runs in `/usr/bin/python3 mesh_worker.py` processes (FreeCAD's GUI has its own
binary as sys.executable), one face after the other; a crash, an exit or a hang on a
face (per-face time limit) costs that face its route and the worker is restarted on the
faces left.
"""
import hashlib
import json
import math
import os
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass, field

import numpy as np

from NagataWB.cadinput import cad, faceeval
from NagataWB.meshing import boundary, meshplan, sizing
from NagataWB import childproc
from NagataWB.errors import InputError, MeshError

POLL_S = 0.2     # how often a running mesher checks for the caller's cancel
WORKER = os.path.join(os.path.dirname(os.path.abspath(__file__)), "mesh_worker.py")
SYSTEM_PYTHON = "/usr/bin/python3"


def worker_python():
    """The interpreter that runs the worker: $NAGATA_PYTHON or /usr/bin/python3 (it must
    import Debian's gmsh, so never FreeCAD's binary or another Python)."""
    path = childproc.python()
    if path is None:
        raise MeshError("mesher: no Python interpreter at %s to run gmsh in (set NAGATA_PYTHON)"
                        % (os.environ.get("NAGATA_PYTHON") or SYSTEM_PYTHON))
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
    route: str = ""             # the route that meshed it (see the module doc)
    seconds: float = 0.0        # time its meshing took (every route tried)
    attempts: list = field(default_factory=list)   # [(route, why it failed)] before that


@dataclass
class MeshResult:
    input_name: str
    nodes: np.ndarray                      # (N, 3)
    faces: dict                            # face index -> FaceMesh
    edges: dict                            # edge index -> node ids in FreeCAD's parameter order
    edge_counts: dict                      # edge index -> elements used (after planning)
    degenerate_edges: dict = field(default_factory=dict)   # edge index -> node id of the pole
    seconds: float = 0.0
    failed: dict = field(default_factory=dict)     # face index -> why no route meshed it

    @property
    def counts(self):
        """Per face: structured or not, element counts, triangles at poles/apexes."""
        out = {}
        for i, f in self.faces.items():
            poles = set(f.pole_nodes.tolist())
            at_pole = int(sum(1 for t in f.tri.tolist() if poles.intersection(t)))
            out[i] = {"structured": f.structured, "quads": f.quads, "tri": len(f.tri),
                      "quad": len(f.quad), "pole_triangles": at_pole, "pieces": f.pieces,
                      "flipped": f.flipped, "route": f.route}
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
            # a seam is no side: the face goes on across it (occt_Ball.brep's sphere, whose
            # hole's curve leaves a seam corner at 18 deg, its corner there 190 deg); it
            # is the edge the wire holds twice (compared within a hash, as edge_index does)
            by_hash = {}
            for e in edges:
                by_hash.setdefault(e.hashCode(), []).append(e)
            edges = [e for e in edges if sum(1 for o in by_hash[e.hashCode()] if o.isSame(e)) == 1]
            if len(edges) < 2:
                continue
            for a, b in zip(edges, edges[1:] + edges[:1]):
                corner = _shared_vertex(a, b)
                if corner is None:
                    continue
                ta, tb = _tangent_away(a, corner), _tangent_away(b, corner)
                if ta is None or tb is None:
                    continue
                if float(np.dot(ta, tb)) > math.cos(math.radians(max_angle_deg)) \
                        and _between_inside(face, a, b, corner):
                    ia, ib = index_of(a), index_of(b)
                    if ia != ib:
                        out.append((fi, ia, ib, corner))
    return out


def _between_inside(face, a, b, corner, share=0.01):
    """Whether the face lies in the narrow angle between edges a and b at `corner` (a
    cusp of the face) rather than round the rest of it (a cusp of a hole or notch, where
    the face's corner is nearly 360 deg: occt_Ball.brep's sphere, whose well-shaped
    elements there were taken for slivers); the midpoint of the edges' points a short
    way from the corner is tested."""
    step = share * min(a.Length, b.Length)
    points = []
    for edge in (a, b):
        t0, t1 = edge.FirstParameter, edge.LastParameter
        at_start = (np.linalg.norm(np.array(tuple(edge.valueAt(t0))) - corner)
                    <= np.linalg.norm(np.array(tuple(edge.valueAt(t1))) - corner))
        try:
            t = edge.getParameterByLength(step if at_start else edge.Length - step)
            points.append(np.array(tuple(edge.valueAt(t))))
        except Exception:        # OCC: no parameter there; keep the corner a cusp
            return True
    mid = 0.5 * (points[0] + points[1])
    if not np.linalg.norm(points[0] - points[1]) > 0:
        return True
    try:
        import FreeCAD
        surface = face.Surface
        u, v = surface.parameter(FreeCAD.Vector(*mid))
        shifts_u = (0.0, surface.UPeriod(), -surface.UPeriod()) if surface.isUPeriodic() else (0.0,)
        shifts_v = (0.0, surface.VPeriod(), -surface.VPeriod()) if surface.isVPeriodic() else (0.0,)
        return any(face.isPartOfDomain(u + du, v + dv) for du in shifts_u for dv in shifts_v)
    except Exception:
        return True


def cusp_pairs(shape, max_angle_deg=CUSP_DEG, corners=None):
    """[(edge a, edge b)] meeting at a cusp corner (see cusp_corners; corners: its result,
    if the caller has it).  The element in such a corner takes its normal's sign from
    (spacing x geodesic curvature) of one side against the other, so both sides need
    about the same spacing or the patch turns over."""
    if corners is None:
        corners = cusp_corners(shape, max_angle_deg)
    return sorted({(min(a, b), max(a, b)) for _, a, b, _ in corners})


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


def face_topology(shape, face_plans=None, base=None):
    """meshplan face descriptions of shape.Faces: index (1-based), edges (1-based, outer
    wire in order, seams twice), structured (asked and possible: one wire of 3 or 4
    sides), degenerate (edge ids), runs (per side 'u', 'v' or None: the parameter the
    side runs along), multiples and split (always (1, 1): the grid route needs no cut).
    base: topology_base(shape), when the caller plans several times."""
    base = base if base is not None else topology_base(shape)
    out = []
    for entry in base:
        plan = (face_plans or {}).get(entry["index"], {})
        e = dict(entry)
        e["structured"] = bool(plan.get("structured", False)) and e.pop("structurable")
        e.pop("structurable", None)
        out.append(e)
    return out


def topology_base(shape):
    """The part of face_topology that depends on the shape alone (structurable: a grid
    is possible there)."""
    index_of = edge_index(shape)
    out = []
    for fi, face in enumerate(shape.Faces, start=1):
        wires = face.Wires
        sides = [index_of(e) for e in face.OuterWire.OrderedEdges]
        edges_by_id = {index_of(e): e for e in face.Edges}
        degenerate = sorted({i for i in sides if edges_by_id[i].Degenerated})
        uc, vc = _closed(face.Surface, face)
        runs = [_runs(face, edges_by_id[i], uc, vc) for i in sides]
        real_sides = [i for i in sides if i not in degenerate]
        # one wire of 3 or 4 sides, not a closed curve alone nor poles only
        structurable = (len(wires) == 1 and len(sides) in (3, 4) and len(set(sides)) >= 2
                        and len(real_sides) >= 2)
        out.append({"index": fi, "edges": sides, "structurable": structurable,
                    "degenerate": degenerate, "runs": runs, "multiples": (1, 1), "split": (1, 1)})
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
    faces = shape.Faces
    for f in topo:
        if not f["structured"] or len(f["edges"]) != 4 or not f["degenerate"]:
            continue
        face = faces[f["index"] - 1]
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


# ---------------------------------------------------------------- the public call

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


def plan_counts(shape, topo, face_plans, edge_counts, name, cusps=None):
    """Edge counts reconciled over the shape (meshplan), with the counts a mesh needs at
    least, poles, and matched spacings at cusps (cusps: cusp_corners(shape), if the
    caller has it: it plans many times per shape)."""
    requested = dict(edge_counts)
    for extra in (_pole_requests(shape, topo, requested, face_plans), _minimum_counts(shape)):
        for e, n in extra.items():
            requested[e] = max(requested.get(e, 1), n)
    face_requests = {i: tuple(p["counts"]) for i, p in face_plans.items() if p.get("counts")}
    on_faces = {e for f in topo for e in f["edges"]}
    cusps = cusp_pairs(shape, corners=cusps)
    lengths = {i: e.Length for i, e in enumerate(shape.Edges, start=1)}
    # counts only grow, so matching the cusps' spacings settles in a few rounds (and
    # stops after two, at most 64 times a count, if a tiny edge keeps asking)
    for _ in range(3):
        try:
            counts = meshplan.plan_edge_counts(
                topo, {e: n for e, n in requested.items() if e in on_faces}, face_requests)
        except meshplan.PlanError as exc:      # our own plan disagrees with itself: a defect
            raise MeshError("%s: %s" % (name, exc)) from None
        raised = {e: n for e, n in match_cusp_spacing(lengths, counts, cusps).items()
                  if n > requested.get(e, 1)}
        if not raised:
            break
        requested.update(raised)
    for e in range(1, len(shape.Edges) + 1):     # free edges (in no face) keep their own
        counts.setdefault(e, requested.get(e, 1))
    return counts


ROUTES_STRUCTURED = ("grid", "occ", "occ-alt", "plane", "plane-tri", "occ-tri")
ROUTES_FREE = ("occ", "occ-alt", "plane", "plane-tri", "occ-tri")
IN_PROCESS = ("grid", "occ-tri")      # routes that need no gmsh
# a free-form face's grid has no cell whose longest side is over this many times its shortest
TENSOR_MAX_SIDE_RATIO = 50.0
# gmsh's other 2D algorithms, tried in turn on the occ-alt route: Delaunay, MeshAdapt
ALT_ALGORITHMS = (5, 1)
FACE_TIMEOUT = 30.0      # seconds one face may take in gmsh before it counts as hung
SLIVER_DEG = 2.0         # a curved face's triangles below this send it to the next route
# ... unless they are no sharper than this and gmsh has spent this many seconds on the
# face already: the next routes cost as much again each and rarely do much better (a cone
# of gmsh_Solid_56.step took 36 s for four meshes with slivers of 1.02, 0.63, 1.73 and 1.7
# deg; a cylinder of gmsh_Top.brep 15 s for three folded ones, then its first, 0.73 deg);
# the face's patches are measured, as every face's
SLIVER_KEEP_DEG, SLIVER_KEEP_SECONDS = 0.5, 3.0


def mesh_shape(shape, face_plans, edge_counts, timeout=120, input_name="<shape>", algorithm=6,
               keep_dir=None, poll=None, workers=None, edge_profiles=None, topology=None,
               progress=None, cusps=None, cache=None, left_out=None):
    """Mesh `shape` conformingly (see the module doc); returns a MeshResult.

    algorithm: gmsh's Mesh.Algorithm for the occ route (6 Frontal-Delaunay, the default);
    timeout: seconds one face may spend in gmsh (at most FACE_TIMEOUT); keep_dir: copy
    the workers' files there, for diagnosis; poll: called about every POLL_S seconds while
    gmsh runs, may raise to stop it (the workers are killed first); workers: gmsh
    processes run side by side (default: up to two, one per core); edge_profiles {edge:
    (arc lengths, target spacings)}: nodes of those edges graded to follow the spacing
    (else equal arc lengths); topology: topology_base(shape), if the caller has it;
    progress(faces done, faces) is called as faces are meshed, at most every 2 s; cusps:
    cusp_corners(shape), if the caller has it; cache: a FaceMeshCache kept between calls
    on the same shape; left_out {face: why}: faces given no route (cad.left_out_faces(shape)
    unless given)."""
    if int(algorithm) not in (1, 2, 5, 6, 7, 8, 9, 11):
        raise InputError("%s: gmsh has no 2D meshing algorithm %r" % (input_name, algorithm))
    t_start = time.time()
    name = input_name
    face_plans = {int(k): dict(v) for k, v in (face_plans or {}).items()}
    edge_counts = {int(k): int(v) for k, v in (edge_counts or {}).items()}
    _check_inputs(shape, face_plans, edge_counts, name)
    try:
        topo = face_topology(shape, face_plans, topology)
    except MeshError as exc:
        raise _named(exc, name) from None
    if cusps is None:
        cusps = cusp_corners(shape)
    counts = plan_counts(shape, topo, face_plans, edge_counts, name, cusps)
    index_of = edge_index(shape)
    nodes, edge_ids, edge_params = boundary.discretise_edges(shape, counts, index_of, edge_profiles)
    build = _FaceBuilder(shape, nodes, name, set(edge_profiles or ()))
    for fi, face in enumerate(shape.Faces, start=1):
        # the face's curved CAD edges, along which an element must not hold two segments
        build.smooth_runs[fi] = [edge_ids[index_of(e)] for e in face.Edges
                                 if not e.Degenerated and type(e.Curve).__name__ != "Line"]
    loops, loop_error = {}, {}
    for fi, face in enumerate(shape.Faces, start=1):
        try:
            loops[fi] = boundary.face_loops(face, index_of, edge_ids, edge_params)
        except (boundary.BoundaryError, MeshError) as exc:
            loop_error[fi] = str(exc)
        except Exception as exc:              # OCC refusing a p-curve
            loop_error[fi] = "OCC: %s" % (str(exc).strip() or type(exc).__name__)

    # recognised planes whose surface is not OCC's plane (a B-spline, its p-curves maybe
    # off its edges): their loops by nodes alone, for the flat route in the plane itself
    flat_loops = {}
    for fi, fp in face_plans.items():
        if fp.get("flat") is not None:
            try:
                flat_loops[fi] = boundary.face_loops(build.faces[fi - 1], index_of, edge_ids,
                                                     edge_params, check_uv=False)
            except Exception:         # (a wire OCC cannot order, no p-curve)
                pass
    # faces with cusp corners: a sliver in the corner is the geometry's, not a route's
    cusp_faces = {fi for fi, _, _, _ in cusps}
    routes = {}
    for f in topo:
        fi = f["index"]
        chain = ROUTES_STRUCTURED if f["structured"] else ROUTES_FREE
        graded = bool(edge_profiles) and any(index_of(e) in edge_profiles for e in build.faces[fi - 1].Edges)
        if graded and not f["structured"] and fi not in cusp_faces:
            # gmsh's own transfinite edges are uniform: it would not follow graded boundary
            # nodes, and moving its nodes onto them makes slivers
            chain = ("plane", "plane-tri", "occ", "occ-alt", "occ-tri")
        if face_plans.get(fi, {}).get("grading") or face_plans.get(fi, {}).get("metric"):
            # a graded plane: its parameter plane is the plane itself, and gmsh's own
            # transfinite edges would not follow graded boundary nodes; a face with its
            # rule's metric: laid out in its (u, v) scaled by it
            chain = ("plane", "plane-tri", "occ", "occ-alt", "occ-tri")
        routes[fi] = [r for r in chain
                      if not (r in ("grid", "plane", "plane-tri", "occ-tri") and fi in loop_error)]
        if fi in flat_loops:
            # before the parameter plane's routes (after gmsh's own, which follow the CAD face)
            at = next((k for k, r in enumerate(routes[fi]) if r in ("plane", "plane-tri", "occ-tri")),
                      len(routes[fi]))
            routes[fi].insert(at, "flat")
        if not face_plans.get(fi, {}).get("quads"):
            routes[fi] = [r for r in routes[fi] if r != "plane-tri"]    # plane is triangles already
    attempts = {fi: [] for fi in routes}
    for fi, (kind, why) in (cad.left_out_faces(shape) if left_out is None else left_out).items():
        # zero-area debris and inner walls beside real faces: nothing to mesh, reported
        routes[fi] = []
        attempts[fi].append((kind, why))
    done = {}
    keys, reused = {}, {}
    if cache is not None:
        graded_edges = set(edge_profiles or ())
        for fi in routes:
            keys[fi] = cache.key(build.faces[fi - 1], face_plans.get(fi, {}), index_of, edge_ids,
                                 nodes, graded_edges, (algorithm, timeout))
            fm = cache.restore(fi, keys[fi], build, edge_ids, index_of)
            if fm is not None:
                done[fi] = reused[fi] = fm
                routes[fi] = []
    candidates = {}      # face -> (smallest angle, FaceMesh) of a route that made slivers
    folded = {}          # face -> (share folded, FaceMesh, folded, elements) of a route
    for f in topo:
        fi = f["index"]
        if fi in loop_error:
            attempts[fi].append(("boundary", loop_error[fi]))
        if routes[fi] and routes[fi][0] == "grid":
            routes[fi].pop(0)
            t_face = time.perf_counter()
            try:
                done[fi] = build.grid(fi, loops[fi], f, counts, face_plans.get(fi, {}))
                done[fi].route = "grid"
                build.seconds[fi] = time.perf_counter() - t_face
            except (boundary.BoundaryError, MeshError) as exc:
                attempts[fi].append(("grid", str(exc)))
                _keep_folded(folded, fi, exc, "grid")
            except Exception as exc:       # a defect of ours on this face: its next route
                attempts[fi].append(("grid", _internal(exc)))

    face_limit = min(float(timeout), FACE_TIMEOUT)
    alt_tried = {fi: 0 for fi in routes}
    total = len(routes)

    def report(extra):
        if progress is not None:
            progress(min(total, len(done) + extra), total)

    def near_plan(fi, fm):
        boundary_count = sum(counts.get(index_of(e), 1) for e in build.faces[fi - 1].Edges
                             if not e.Degenerated)
        return _near_plan(fm, build.faces[fi - 1], face_plans.get(fi, {}), boundary_count)
    runner = None
    try:
        while True:
            jobs = {}
            for fi in routes:
                while fi not in done and routes[fi] and routes[fi][0] == "occ-tri":
                    routes[fi].pop(0)
                    if fi in candidates and near_plan(fi, candidates[fi][1]):
                        # a gmsh mesh near the planned sizes whose only fault is a sliver
                        # beats OCC's triangulation, which ignores them (a cylinder of the
                        # housing top: 1.3 deg slivers, against 1 mm off with occ-tri)
                        done[fi] = candidates[fi][1]
                        attempts[fi].append(("occ-tri", "not tried: the mesh with the "
                                             "least sliver (%.3g deg) taken" % candidates[fi][0]))
                        break
                    try:
                        done[fi] = build.occ_tri(fi, loops[fi], face_plans.get(fi, {}))
                        done[fi].route = "occ-tri"
                    except (boundary.BoundaryError, MeshError) as exc:
                        attempts[fi].append(("occ-tri", str(exc)))
                        _keep_folded(folded, fi, exc, "occ-tri")
                    except Exception as exc:      # OCC refusing to triangulate the face
                        attempts[fi].append(("occ-tri", "OCC: %s" % (str(exc).strip() or type(exc).__name__)))
                if fi in done or not routes[fi]:
                    continue
                route = routes[fi][0]
                fp = face_plans.get(fi, {})
                if route == "occ-alt":
                    alg = ALT_ALGORITHMS[alt_tried[fi]]
                else:
                    alg = int(algorithm)
                try:
                    jobs[fi] = (route, build.job(fi, route, alg, fp, counts, edge_ids,
                                                 flat_loops[fi] if route == "flat" else loops.get(fi)))
                except Exception as exc:   # (a wire with no segments crashed here)
                    attempts[fi].append((route, _internal(exc)))
                    routes[fi].pop(0)
            if not jobs and not any(fi not in done and routes[fi] for fi in routes):
                break
            if not jobs:
                continue
            if runner is None:
                try:
                    runner = _GmshRunner(shape, name, face_limit, poll, keep_dir, workers, report)
                except MeshError as exc:
                    raise _named(exc, name) from None
            outcomes = runner.run({fi: j for fi, (_, j) in jobs.items()})
            for fi, (route, job) in jobs.items():
                ok, data = outcomes[fi]
                named = route if route != "occ-alt" else "occ-alt%d" % job["algorithm"]
                fm, keep = None, False
                if ok:
                    try:
                        if route == "flat":
                            fm = build.from_plane(fi, data, flat_loops[fi], job, face_plans.get(fi, {}))
                        elif route.startswith("plane"):
                            fm = build.from_plane(fi, data, loops[fi], job, face_plans.get(fi, {}))
                        else:
                            fm = build.from_occ(fi, data, edge_ids, face_plans.get(fi, {}), loops.get(fi))
                        fm.route = named
                        if fi not in cusp_faces:
                            # (a graded plan is a plane's: Planning.mesh_plan)
                            build.check_slivers(fi, fm, candidates,
                                                plane=bool(face_plans.get(fi, {}).get("grading")
                                                           or face_plans.get(fi, {}).get("flat")),
                                                metric=face_plans.get(fi, {}).get("metric")
                                                if route.startswith("plane") else None)
                        done[fi] = fm
                        continue
                    except MeshError as exc:
                        data = str(exc)
                        _keep_folded(folded, fi, exc, named)
                        # (SLIVER_KEEP_SECONDS: the other routes not tried)
                        keep = fi in candidates and candidates[fi][1] is fm \
                            and candidates[fi][0] >= SLIVER_KEEP_DEG \
                            and runner.seconds.get(fi, 0.0) >= SLIVER_KEEP_SECONDS and near_plan(fi, fm)
                    except Exception as exc:
                        data = _internal(exc)
                attempts[fi].append((named, data))
                if keep:
                    attempts[fi].append(("next routes", "not tried: this mesh kept after %.1f s "
                                         "in gmsh, its least angle %.3g deg"
                                         % (runner.seconds[fi], candidates[fi][0])))
                    done[fi] = fm
                    continue
                if isinstance(data, str) and "took more than" in data:
                    # gmsh that hangs on a face hangs on its other algorithms too: the
                    # route without gmsh next, not minutes more of the same
                    routes[fi] = [r for r in routes[fi] if r in IN_PROCESS]
                    continue
                if route == "occ-alt" and alt_tried[fi] + 1 < len(ALT_ALGORITHMS):
                    alt_tried[fi] += 1
                else:
                    routes[fi].pop(0)
    finally:
        if runner is not None:
            runner.close()

    for fi, (_, fm) in candidates.items():
        if fi not in done:        # every route made slivers: the least bad one
            done[fi] = fm
    for fi, (share, fm, against, elements) in folded.items():
        if fi not in done and share <= FOLD_CANDIDATE_SHARE:
            # every route folded: the mesh that folds least, reported (its patches miss there)
            done[fi] = fm
            attempts[fi] = [a for a in attempts[fi] if a[0] != fm.route]
            attempts[fi].append(("taken", "the %s mesh, %d of its %d elements folded"
                                 % (fm.route, against, elements)))
    failed = {fi: "; ".join("%s: %s" % a for a in attempts[fi]) or "no route"
              for fi in routes if fi not in done}
    for fi, fm in done.items():
        if fi in reused:
            continue             # (its attempts as when it was meshed, no time now)
        fm.attempts = list(attempts[fi])
        fm.seconds = (runner.seconds if runner else {}).get(fi, build.seconds.get(fi, 0.0))
    if cache is not None:
        cache.keep(done, keys, build)
    result = build.result(done, failed, edge_ids, counts, topo)
    result.seconds = time.time() - t_start
    return result


class FaceMeshCache:
    """The last mesh of each face, kept between mesh_shape calls on one shape: a face
    whose plan, boundary nodes (by their coordinates), graded edges and mesher settings
    are unchanged is not meshed again (a refinement pass changes a few faces; every face
    was meshed again in every pass: 158 of occt_Ball.brep's 193 s).  Meshes are kept in
    the face's own numbering of its nodes, with their coordinates, and put back on the
    nodes of the new call."""

    def __init__(self):
        self.meshes = {}         # face -> (key, dict of arrays and fields)
        self.reused = 0          # faces taken again, over all calls

    @staticmethod
    def key(face, plan, index_of, edge_ids, nodes, graded, settings):
        h = hashlib.sha1()
        h.update(json.dumps(plan, sort_keys=True, default=lambda a: np.asarray(a).tolist()).encode())
        h.update(repr(settings).encode())
        for e in face.Edges:
            ei = index_of(e)
            h.update(b"%d:%d;" % (ei, ei in graded))
            h.update(np.ascontiguousarray(nodes[np.asarray(edge_ids.get(ei, ()), np.int64)],
                                          dtype=float).tobytes())
        return h.hexdigest()

    def keep(self, done, keys, build):
        """Remember this call's meshes (before MeshResult renumbers their nodes)."""
        allp = build.node_xyz(slice(None))
        # (a face this call could not mesh keeps its last mesh: the pipeline meshes it
        # again with its last plan, conversion.meshing.Meshing.restore_lost)
        for fi, fm in done.items():
            if fi not in keys:
                continue
            ids = np.asarray(fm.node_ids, np.int64)
            order = np.argsort(ids)

            def local(a):
                a = np.asarray(a, np.int64)
                return order[np.searchsorted(ids[order], a)]
            self.meshes[fi] = (keys[fi], {
                "xyz": allp[ids].copy(), "node_uv": np.array(fm.node_uv, float),
                "tri": local(fm.tri), "quad": local(fm.quad), "pole_nodes": local(fm.pole_nodes),
                "tri_uv": np.array(fm.tri_uv, float), "quad_uv": np.array(fm.quad_uv, float),
                "fields": {k: getattr(fm, k) for k in ("structured", "quads", "pieces", "uv_error",
                                                       "flipped", "route")},
                "attempts": list(fm.attempts)})

    def restore(self, fi, key, build, edge_ids, index_of):
        """The face's last mesh on this call's nodes, if its key is the same, else None."""
        from scipy.spatial import cKDTree
        entry = self.meshes.get(fi)
        if entry is None or entry[0] != key:
            return None
        m = entry[1]
        boundary_ids = np.unique(np.concatenate(
            [np.asarray(edge_ids.get(index_of(e), ()), np.int64) for e in build.faces[fi - 1].Edges]
            + [np.zeros(0, np.int64)]))
        if not len(boundary_ids):
            return None
        d, k = cKDTree(build.node_xyz(boundary_ids)).query(m["xyz"])
        on_boundary = d <= 1e-12 * build.scale        # the same nodes: the same coordinates
        ids = np.empty(len(m["xyz"]), np.int64)
        ids[on_boundary] = boundary_ids[k[on_boundary]]
        ids[~on_boundary] = build._new_nodes(m["xyz"][~on_boundary])
        fm = FaceMesh(index=fi, tri=ids[m["tri"]], quad=ids[m["quad"]], node_ids=ids,
                      node_uv=m["node_uv"].copy(), tri_uv=m["tri_uv"].copy(), quad_uv=m["quad_uv"].copy(),
                      pole_nodes=ids[m["pole_nodes"]], attempts=list(m["attempts"]), seconds=0.0,
                      **m["fields"])
        self.reused += 1
        return fm


class FoldedMesh(MeshError):
    """A route's mesh with elements against the face's normal: refused, but kept as the
    face's last resort (its FaceMesh, how many of its elements fold, of how many)."""

    def __init__(self, message, mesh, against, elements):
        super().__init__(message)
        self.mesh, self.against, self.elements = mesh, against, elements


# when no route gives a mesh without folded elements, the one with the fewest is taken if
# they are at most this share of its elements (see _keep_folded): a face left out is
# worse than one that misses where a few elements fold (1 to 9 of thousands on cylinders
# of gmsh's SampleCrankshaft4A.stp whose p-curves do not meet; 19 of 771, 2.5 %, on a
# B-spline plane of gmsh_917_fusee.stp whose edges lie off it, OCC's triangulation
# losing boundary segments there)
FOLD_CANDIDATE_SHARE = 0.05


def _keep_folded(candidates, fi, exc, route):
    """Remember a refused folded mesh of face fi (from route) if it has fewer folded
    elements than the one kept (each is a place where the surface turns over), or as
    many in fewer elements.  (By share alone occt_bottle.brep's thread took the plane
    route's 77 596 triangles, 9 folded, over OCC's 8 516, 2 folded.)"""
    if isinstance(exc, FoldedMesh):
        exc.mesh.route = route
        share = exc.against / max(exc.elements, 1)
        if share <= FOLD_CANDIDATE_SHARE and (fi not in candidates
                                              or (exc.against, exc.elements) < candidates[fi][2:]):
            candidates[fi] = (share, exc.mesh, exc.against, exc.elements)


# a sliver mesh is taken before occ-tri only with at most this many times the elements
# its plan asks (gmsh over-refines some faces: 20 x on the housing top's cylinder 229,
# taken; 80 x, 189 158 triangles, on a cone of gmsh_Solid_56.step, left to occ-tri)
CANDIDATE_EXCESS = 25.0


def _near_plan(fm, face, plan, boundary_count):
    """Whether a face's mesh has at most CANDIDATE_EXCESS times the elements its plan
    asks (its boundary segments, or meshplan.free_mesh_elements, as the pipeline
    estimates a free face); a plan with no size (a map, a grading) says nothing against it."""
    size = plan.get("size")
    if not size:
        return True
    planned = max(1.0, boundary_count, meshplan.free_mesh_elements(face.Area, size))
    return len(fm.tri) + len(fm.quad) <= CANDIDATE_EXCESS * planned


def _internal(exc):
    """A route's unexpected exception as its reason (the face goes on to its next route)."""
    return "internal error: %s: %s" % (type(exc).__name__, str(exc).strip())


def _named(exc, name):
    """The MeshError with the input's name in place of the generic 'mesher' prefix."""
    text = str(exc)
    if text.startswith("mesher: "):
        text = text[len("mesher: "):]
    return MeshError("%s: %s" % (name, text))


# ---------------------------------------------------------------- gmsh worker processes

class _GmshRunner:
    """Runs face jobs in mesh_worker.py processes, several side by side; a face on which
    the worker dies or hangs gets that as its outcome and the worker goes on without it."""

    def __init__(self, shape, name, face_limit, poll, keep_dir, workers, progress=None):
        self.shape, self.name, self.face_limit, self.poll = shape, name, face_limit, poll
        self.faces = shape.Faces      # (each access of shape.Faces builds a list)
        self.progress = progress
        self.seconds = {}        # face -> seconds gmsh spent on it (all its routes)
        self.keep_dir = keep_dir
        self.workers = max(1, int(workers or min(2, os.cpu_count() or 1)))
        self.root = tempfile.mkdtemp(prefix="nagata-mesh-")
        self.round = 0
        self.python = worker_python()

    def close(self):
        if self.keep_dir:
            shutil.copytree(self.root, self.keep_dir, dirs_exist_ok=True)
        shutil.rmtree(self.root, ignore_errors=True)

    def run(self, jobs):
        """{face: job} -> {face: (True, npz data) or (False, reason)}."""
        self.round += 1
        order = sorted(jobs, key=lambda fi: -self._weight(jobs[fi]))
        groups = [order[k::self.workers] for k in range(self.workers)]
        groups = [g for g in groups if g]
        dirs = []
        for k, g in enumerate(groups):
            d = os.path.join(self.root, "r%d_w%d" % (self.round, k))
            os.makedirs(d)
            for fi in g:
                if jobs[fi].get("brep"):
                    self.faces[fi - 1].exportBrep(os.path.join(d, jobs[fi]["brep"]))
            with open(os.path.join(d, "jobs.json"), "w") as fh:
                json.dump({"scale": max(self.shape.BoundBox.DiagonalLength, 1e-12),
                           "jobs": [jobs[fi] for fi in g]}, fh)
            dirs.append(d)
        outcomes = {}
        live = {}
        for d, g in zip(dirs, groups):
            live[d] = [self._start(d), g, time.monotonic(), None]
        last_report = time.monotonic()
        while live:
            if self.progress is not None and time.monotonic() - last_report >= 2.0:
                self.progress(len(outcomes))
                last_report = time.monotonic()
            time.sleep(POLL_S if len(live) else 0)
            if self.poll is not None:
                try:
                    self.poll()
                except BaseException:
                    for proc, _, _, _ in live.values():
                        _kill(proc)
                    raise
            for d in list(live):
                proc, g, started, current = live[d]
                now_current = _read_current(d)
                if now_current != current:
                    if current is not None:
                        self.seconds[current] = self.seconds.get(current, 0.0) + time.monotonic() - started
                    started, current = time.monotonic(), now_current
                    live[d][2], live[d][3] = started, current
                rc = proc.poll()
                hung = rc is None and current is not None and time.monotonic() - started > self.face_limit
                if rc is None and not hung:
                    continue
                if hung:
                    _kill(proc)
                    why = "gmsh took more than %g s" % self.face_limit
                elif rc != 0:
                    why = _death(rc, os.path.join(d, "gmsh.log"))
                else:
                    why = None
                for fi in g:
                    if fi in outcomes:
                        continue
                    got = _result(d, fi)
                    if got is not None:
                        outcomes[fi] = got
                if why is not None and current is not None and current not in outcomes:
                    outcomes[current] = (False, why)
                    # the restarted worker must go on after it, not meet it again
                    with open(os.path.join(d, "face_%d.err" % current), "w") as fh:
                        fh.write(why)
                left = [fi for fi in g if fi not in outcomes]
                if current is not None:
                    self.seconds[current] = self.seconds.get(current, 0.0) + time.monotonic() - started
                if not left or why is None:
                    for fi in left:          # ended cleanly without them: should not happen
                        outcomes[fi] = (False, "gmsh worker ended without meshing the face")
                    del live[d]
                    continue
                try:
                    os.remove(os.path.join(d, "current"))
                except FileNotFoundError:    # killed between two faces
                    pass
                live[d] = [self._start(d), g, time.monotonic(), None]
        return outcomes

    @staticmethod
    def _weight(job):
        return sum(c["count"] for c in job.get("curves", ())) + sum(len(p) for p in job.get("loops", ()))

    def _start(self, d):
        env = {k: v for k, v in os.environ.items() if k not in ("PYTHONHOME", "PYTHONPATH")}
        log = open(os.path.join(d, "gmsh.log"), "a")
        try:
            return subprocess.Popen([self.python, WORKER, d], stdout=log, stderr=subprocess.STDOUT,
                                    stdin=subprocess.DEVNULL, cwd=d, env=env, start_new_session=True)
        finally:
            log.close()


def _read_current(d):
    try:
        with open(os.path.join(d, "current")) as fh:
            return int(fh.read().strip())
    except (OSError, ValueError):
        return None


def _result(d, fi):
    npz = os.path.join(d, "face_%d.npz" % fi)
    err = os.path.join(d, "face_%d.err" % fi)
    if os.path.exists(npz):
        with np.load(npz) as data:
            return True, {k: data[k] for k in data.files}
    if os.path.exists(err):
        with open(err, errors="replace") as fh:
            return False, "gmsh: " + fh.read().strip()
    return None


def _death(rc, log_path):
    try:
        with open(log_path, errors="replace") as fh:
            detail = childproc.tail(fh.read(), 300)
    except OSError:
        detail = ""
    how = childproc.Outcome(rc, "").died()
    what = "gmsh " + how if rc < 0 else "gmsh worker " + how
    return what + ((": " + detail) if detail else "")


def _kill(proc):
    childproc.kill(proc)


# ---------------------------------------------------------------- faces from the routes

class _FaceBuilder:
    """Turns each route's output into a FaceMesh on the shared nodes, and checks it."""

    def __init__(self, shape, edge_nodes, name, graded=()):
        self.shape, self.name = shape, name
        self.faces, self.edges = shape.Faces, shape.Edges    # (each access builds a list)
        self.graded = set(graded)     # edges with graded nodes (gmsh's are uniform there)
        self.seconds = {}             # face -> seconds of the in-process grid route
        self.smooth_runs = {}         # face -> node ids of its curved CAD edges
        self.points = [np.asarray(edge_nodes, float).reshape(-1, 3)]
        self.count = len(self.points[0])
        self.scale = max(shape.BoundBox.DiagonalLength, 1e-12)
        self.tol = 1e-7 * self.scale

    def _new_nodes(self, xyz):
        ids = np.arange(self.count, self.count + len(xyz), dtype=np.int64)
        self.points.append(np.asarray(xyz, float).reshape(-1, 3))
        self.count += len(xyz)
        return ids

    def node_xyz(self, ids):
        allp = np.concatenate(self.points) if len(self.points) > 1 else self.points[0]
        self.points = [allp]
        return allp[ids]

    # -- jobs for the worker
    def job(self, fi, route, algorithm, fp, counts, edge_ids, loops):
        face = self.faces[fi - 1]
        size = fp.get("size")
        job = {"id": fi, "route": "occ" if route.startswith("occ") else "plane",
               "algorithm": int(algorithm),
               # (plane-tri: the plane route without recombination, whose quads can fold)
               "quads": bool(fp.get("quads", False)) and route != "plane-tri",
               "size": float(size) if size else None,
               # (a free curved face's "grow": graded like a plane, but on its own route)
               "grading": fp.get("grading") or fp.get("grow")}
        size_map = fp.get("size_map")
        plane_map = fp.get("plane_size_map") if job["route"] != "occ" and route.startswith("plane") else None
        if plane_map is not None:
            # sizes at points of the scaled (u, v) plane itself (a face refined locally in
            # its rule's metric, conversion.refinement.Refining.refine_locally; a
            # free-form face laid out by its curvature, sizing.freeform_metric)
            job["size_map"] = np.asarray(plane_map, float).reshape(-1, 4).tolist()
        elif size_map is not None and len(size_map):
            size_map = np.asarray(size_map, float).reshape(-1, 4)
            if job["route"] == "occ":
                job["size_map"] = size_map.tolist()
        if job["route"] == "occ":
            curves = []
            index_of = edge_index(self.shape)
            seen = set()
            for e in face.Edges:
                if e.Degenerated:
                    continue
                ei = index_of(e)
                if ei in seen:
                    continue
                seen.add(ei)
                t0, t1 = e.FirstParameter, e.LastParameter
                n = int(counts[ei])
                curves.append({"edge": ei, "count": n, "first": list(e.valueAt(t0)),
                               "last": list(e.valueAt(t1)), "mid": list(e.valueAt(0.5 * (t0 + t1))),
                               "second": list(e.valueAt(t0 + (t1 - t0) / (2.0 * n))),
                               "spacing": e.Length / n})
            job["brep"] = "face_%d.brep" % fi
            job["curves"] = curves
            return job
        flat = fp.get("flat") if route == "flat" else None
        metric = fp.get("metric") if flat is None else None
        if metric is not None:
            su, sv = metric      # the rule's layout (sizing.rule_metric): anisotropic
        elif flat is None:
            su, sv = boundary.metric_scales(face, np.concatenate([lp.uv() for lp in loops]))
        else:
            su = sv = 1.0
            job["flat"] = flat
        job["scales"] = [su, sv]
        if flat is None and plane_map is None and size_map is not None and len(size_map):
            # the 3D map at its points' (u, v) in this plane (its finest size all over
            # the face filled a B-spline band of gmsh_wrenchnut.stp with twice the
            # triangles gmsh's own route gave it)
            rows = boundary.plane_size_map(face, size_map, su, sv,
                                           np.concatenate([lp.uv() for lp in loops]))
            if rows:
                job["size_map"] = rows
            else:
                job["size"] = float(size_map[:, 3].min()) if not size else min(float(size), float(size_map[:, 3].min()))
        pts, spacing = [], []
        for lp in loops:
            ids = lp.ids()
            xyz = self.node_xyz(ids)
            # (a plane's own coordinates of its boundary nodes: no p-curve needed)
            xy = _flat_xy(xyz, flat) if flat is not None else lp.uv() * np.array([su, sv])
            seg3 = np.linalg.norm(np.roll(xyz, -1, axis=0) - xyz, axis=1)
            seg2 = np.linalg.norm(np.roll(xy, -1, axis=0) - xy, axis=1)
            # (in the rule's metric the spacing is the plane's own: 3D lengths would
            # grade a one-element axial side as if it were many elements long)
            seg = seg2 if metric is not None else np.where(seg3 > 1e-12 * self.scale, seg3, seg2)
            h = 0.5 * (seg + np.roll(seg, 1))
            pts.append(xy.tolist())
            spacing.append(np.maximum(h, 1e-9 * self.scale).tolist())
        job["loops"], job["spacing"] = pts, spacing
        return job

    # -- the routes' outputs
    def grid(self, fi, loops, topo_face, counts, fp):
        if len(loops) != 1:
            raise boundary.BoundaryError("%d wires" % len(loops))
        loop = loops[0]
        apex = None
        if len(loop.sides) == 3:
            apex = meshplan.choose_apex({"edges": [s.edge for s in loop.sides]}, counts)
            if apex is None:
                raise boundary.BoundaryError("no two sides of the triangle have equal counts")
        ids, uv = boundary.transfinite_grid(loop, apex)
        face = self.faces[fi - 1]
        inner = ids < 0
        xyz = faceeval.values(face, uv[inner])
        if fp.get("tensor"):
            # a free-form face's grid of its sides' transfinite map: no sliver cell (one
            # 0.0008 mm across and 0.65 mm long, on a trimmed blend of gmsh_Solid_56.step,
            # made a patch turn over); such a face is meshed by the routes after this
            pts = np.empty(uv.shape[:2] + (3,))
            pts[~inner] = self.node_xyz(ids[~inner])
            pts[inner] = xyz
            a, b = np.linalg.norm(np.diff(pts, axis=0), axis=2), np.linalg.norm(np.diff(pts, axis=1), axis=2)
            sides = np.stack([a[:, :-1], a[:, 1:], b[:-1, :], b[1:, :]], axis=-1)
            worst = float((sides.max(axis=-1) / np.maximum(sides.min(axis=-1), 1e-300)).max())
            if worst > TENSOR_MAX_SIDE_RATIO:
                raise boundary.BoundaryError("a sliver cell in the grid (sides %.3g times apart)" % worst)
        ids = ids.copy()
        ids[inner] = self._new_nodes(xyz)
        quad = boundary.grid_quads(ids)
        quad_uv = boundary.grid_corner_uv(uv)
        node_uv = {}
        for i, p in zip(ids.ravel().tolist(), uv.reshape(-1, 2)):
            node_uv.setdefault(i, p)
        return self._finish(fi, np.zeros((0, 3), np.int64), quad, np.zeros((0, 3, 2)), quad_uv,
                            node_uv, structured=True, quads=bool(fp.get("quads", True)))

    def occ_tri(self, fi, loops, fp):
        """The last route, without gmsh: OpenCASCADE's own triangulation points of the face
        (face.tessellate) inside its boundary nodes, triangulated together (scipy's
        Delaunay) in the scaled parameter plane; taken only if every boundary segment is a
        triangle edge (the boundary conforms) and nothing folds."""
        import FreeCAD
        from scipy.spatial import Delaunay
        face = self.faces[fi - 1]
        su, sv = boundary.metric_scales(face, np.concatenate([lp.uv() for lp in loops]))
        scale = np.array([su, sv])
        seg = np.concatenate([np.linalg.norm(np.diff(self.node_xyz(lp.ids()), axis=0), axis=1)
                              for lp in loops])
        spacing = float(np.median(seg[seg > 0])) if (seg > 0).any() else 1e-3 * self.scale
        size = float(fp.get("size") or spacing)
        bids, buv, segments, first = [], [], [], 0
        for lp in loops:
            ids, uv = _split_poles(lp.ids(), lp.uv(), scale, 0.5 * size)
            n = len(ids)
            k = np.arange(n)
            bids.append(ids), buv.append(uv)
            segments.append(np.stack([first + k, first + (k + 1) % n], axis=1))
            first += n
        bids, buv, segments = np.concatenate(bids), np.concatenate(buv), np.concatenate(segments)
        bxy = buv * scale
        # (a deflection of a small share of a fine size on a large face asks OpenCASCADE
        # for millions of points: the conversion of a 71-face bottle was killed, out of
        # memory; 1e-4 of the face's size at the least)
        pts, _ = face.tessellate(max(0.05 * size, self.tol, 1e-4 * face.BoundBox.DiagonalLength))
        s = face.Surface
        # the triangulation's own (u, v) (projecting its points one by one onto a
        # free-form surface took minutes on a face of the housing top)
        uv = np.array(face.getUVNodes(), float).reshape(-1, 2)
        if not len(uv):
            pts = np.array([tuple(p) for p in pts]).reshape(-1, 3)
            uv = np.array([s.parameter(FreeCAD.Vector(*p)) for p in pts]).reshape(-1, 2)
        lo, hi = buv.min(axis=0), buv.max(axis=0)
        for axis, periodic, period in ((0, s.isUPeriodic(), s.UPeriod() if s.isUPeriodic() else 0),
                                       (1, s.isVPeriodic(), s.VPeriod() if s.isVPeriodic() else 0)):
            if periodic:     # into the boundary's own range of the periodic parameter
                mid = 0.5 * (lo[axis] + hi[axis])
                uv[:, axis] -= period * np.round((uv[:, axis] - mid) / period)
        xy = uv * scale
        if len(xy):
            # away from the boundary by half of each segment's length (OCC's own boundary
            # points lie on the arcs between ours, just outside their chords; a pole's
            # segment, a whole period long, took all of a sphere's points away before
            # _split_poles cut it)
            keep = _inside(xy, bxy, segments)
            a, b = bxy[segments[:, 0]], bxy[segments[:, 1]]
            seg2 = np.linalg.norm(b - a, axis=1)
            away = 0.5 * seg2
            step = max(1, 1_000_000 // max(len(segments), 1))     # memory: step x segments
            for k in range(0, len(xy), step):
                p = xy[k:k + step, None, :]
                t = np.clip(np.einsum("psk,sk->ps", p - a[None], b - a) / np.maximum(seg2 ** 2, 1e-300), 0, 1)
                d = np.linalg.norm(p - (a[None] + t[..., None] * (b - a)[None]), axis=2)
                keep[k:k + step] &= (d > away[None]).all(axis=1)
            xy, uv = xy[keep], uv[keep]
            if len(xy):       # OCC's points can be dense: no two closer than half the size
                _, first_of = np.unique(np.round(xy / (0.5 * size)).astype(np.int64), axis=0,
                                        return_index=True)
                xy, uv = xy[np.sort(first_of)], uv[np.sort(first_of)]
        allxy = np.concatenate([bxy, xy])
        # four far points, so that no point of ours is on the hull (qhull drops points on
        # a hull edge, the nodes of a straight boundary); their triangles are outside
        lo2, hi2 = allxy.min(axis=0), allxy.max(axis=0)
        ext = 10.0 * max(float((hi2 - lo2).max()), 1e-300)
        frame = np.array([[lo2[0] - ext, lo2[1] - ext], [hi2[0] + ext, lo2[1] - ext],
                          [hi2[0] + ext, hi2[1] + ext], [lo2[0] - ext, hi2[1] + ext]])
        tri = Delaunay(np.concatenate([allxy, frame])).simplices
        tri = tri[(tri < len(allxy)).all(axis=1)]
        centre = allxy[tri].mean(axis=1)
        tri = tri[_inside(centre, bxy, segments)]
        have = {tuple(e) for t in np.sort(tri, axis=1).tolist() for e in ((t[0], t[1]), (t[1], t[2]), (t[0], t[2]))}
        missing = sum(1 for a, b in np.sort(segments, axis=1).tolist() if (a, b) not in have)
        if missing:
            raise MeshError("mesher: face %d: the triangulation lost %d boundary segments" % (fi, missing))
        xyz = faceeval.values(face, uv)
        gid = np.concatenate([bids, self._new_nodes(xyz)])
        alluv = np.concatenate([buv, uv])
        node_uv = {}
        for i, p in zip(gid.tolist(), alluv):
            node_uv.setdefault(i, p)
        return self._finish(fi, gid[tri], np.zeros((0, 4), np.int64), alluv[tri], np.zeros((0, 4, 2)),
                            node_uv, structured=False, quads=False)

    def from_plane(self, fi, data, loops, job, fp):
        face = self.faces[fi - 1]
        su, sv = job["scales"]
        xy = data["node_xyz"][:, :2]
        uv = xy / np.array([su, sv])
        bids = np.concatenate([lp.ids() for lp in loops])
        nb = len(bids)
        if len(xy) < nb:
            raise MeshError("mesher: face %d: the plane mesh lost boundary points" % fi)
        if job.get("flat") is not None:
            # the recognised plane itself: inner nodes on it, every node's (u, v) the
            # face's own at its foot (OCC's projection)
            xyz = _flat_xyz(xy[nb:], job["flat"])
            uv = sizing.face_parameters(face, np.concatenate([self.node_xyz(bids), xyz]), polyline=False)
        else:
            xyz = faceeval.values(face, uv[nb:])
        _check_stretch(fi, np.concatenate([self.node_xyz(bids), xyz]), xy, data["tri"], data["quad"])
        gid = np.concatenate([bids, self._new_nodes(xyz)])
        tri, quad = gid[data["tri"]], gid[data["quad"]]
        tri_uv, quad_uv = uv[data["tri"]], uv[data["quad"]]
        node_uv = {}
        for i, p in zip(gid.tolist(), uv):
            node_uv.setdefault(i, p)
        return self._finish(fi, tri, quad, tri_uv, quad_uv, node_uv, structured=False,
                            quads=bool(job["quads"]))

    def from_occ(self, fi, data, edge_ids, fp, loops=None):
        """loops: the face's boundary.face_loops, whose p-curve (u, v) of the boundary nodes
        are taken where they map back onto the node (else those nodes are projected)."""
        import FreeCAD
        face = self.faces[fi - 1]
        xyz = data["node_xyz"]
        gid = np.full(len(xyz), -1, np.int64)
        for key, rows in data.items():
            if not key.startswith("edge_"):
                continue
            ei = int(key[5:])
            ids = edge_ids[ei]
            mine = self.node_xyz(ids)
            spacing = np.linalg.norm(np.diff(mine, axis=0), axis=1)
            off = np.linalg.norm(xyz[rows] - mine, axis=1)
            limit = 0.5 * np.concatenate([spacing[:1], np.minimum(spacing[1:], spacing[:-1]), spacing[-1:]]) \
                + 10 * self.tol
            if (off > limit).any() and ei not in self.graded:
                raise MeshError("mesher: face %d: gmsh's nodes on edge %d are not where the edge's "
                                "are (off by %.3g)" % (fi, ei, float(off.max())))
            gid[rows] = ids
        used = np.zeros(len(xyz), bool)
        used[data["tri"].ravel()] = True
        used[data["quad"].ravel()] = True
        # gmsh's node at a pole (a degenerate edge has no curve): the pole's own node
        poles = [e.Vertexes[0].Point for e in face.Edges if e.Degenerated]
        for p in poles:
            pid = self._vertex_id(p)
            near = used & (gid < 0) & (np.linalg.norm(xyz - np.array(tuple(p)), axis=1) <= 10 * self.tol)
            if pid is not None:
                gid[near] = pid
        inner = used & (gid < 0)
        gid[inner] = self._new_nodes(xyz[inner])
        tri, quad = gid[data["tri"]], gid[data["quad"]]
        pts_ids = np.unique(np.concatenate([tri.ravel(), quad.ravel()]))
        pts = self.node_xyz(pts_ids)
        s = face.Surface
        # gmsh's own (u, v) of its nodes where it gave them and they map back onto the
        # node; the others (boundary nodes) projected (a projection costs about a
        # millisecond on a B-spline surface: tens of seconds on a face of the housing top)
        uv = np.full((len(pts), 2), np.nan)
        given = data.get("node_uv")
        if given is not None and len(given) == len(xyz):
            rows = np.full(self.count, -1, np.int64)
            rows[gid[used]] = np.flatnonzero(used)
            uv = np.array(given, float)[rows[pts_ids]]
            ok = np.isfinite(uv).all(axis=1)
            back = faceeval.values(face, uv[ok])
            far = np.linalg.norm(back - pts[ok], axis=1) > 10 * self.tol
            uv[np.flatnonzero(ok)[far]] = np.nan
        missing = np.flatnonzero(~np.isfinite(uv).all(axis=1))
        if len(missing) and loops:
            # the boundary nodes' own (u, v) on their p-curves, checked all at once (a
            # projection costs about a millisecond on a B-spline surface: 14 of a
            # crankshaft's 220 s profiled)
            on_loop = {}
            for lp in loops:
                for i, p in zip(lp.ids().tolist(), lp.uv()):
                    on_loop.setdefault(i, p)
            have = np.array([int(pts_ids[k]) in on_loop for k in missing], bool)
            if have.any():
                cand = np.array([on_loop[int(pts_ids[k])] for k in missing[have]], float).reshape(-1, 2)
                back = faceeval.values(face, cand)
                close = np.linalg.norm(back - pts[missing[have]], axis=1) <= 10 * self.tol
                uv[missing[have][close]] = cand[close]
            missing = np.flatnonzero(~np.isfinite(uv).all(axis=1))
        for k in missing:
            uv[k] = s.parameter(FreeCAD.Vector(*pts[k]))
        u0, u1, v0, v1 = face.ParameterRange
        if s.isUPeriodic():
            uv[:, 0] = u0 + np.mod(uv[:, 0] - u0 + 1e-12, s.UPeriod()) - 1e-12
        if s.isVPeriodic():
            uv[:, 1] = v0 + np.mod(uv[:, 1] - v0 + 1e-12, s.VPeriod()) - 1e-12
        local = np.full(self.count, -1, np.int64)
        local[pts_ids] = np.arange(len(pts_ids))
        pole_mask = np.zeros(len(pts_ids), bool)
        for p in poles:
            pole_mask |= np.linalg.norm(pts - np.array(tuple(p)), axis=1) <= 10 * self.tol
        tri_uv = _element_uv(tri, local, uv, pole_mask, s, face)
        quad_uv = _element_uv(quad, local, uv, pole_mask, s, face)
        node_uv = dict(zip(pts_ids.tolist(), uv))
        return self._finish(fi, tri, quad, tri_uv, quad_uv, node_uv, structured=False,
                            quads=bool(fp.get("quads", False)))

    def check_slivers(self, fi, fm, candidates, plane=False, metric=None):
        """A curved face's triangles below SLIVER_DEG have an uncontrolled normal error
        (the Nagata patch of a sliver bulges): try the next route, keeping this mesh in
        case no route does better.  Planes are exact with any element (plane: the face
        is one, also when its surface is a B-spline the caller recognised as a plane).
        metric: the (su, sv) of a face laid out by its rule's metric, whose triangles are
        judged in that plane (long along a cylinder's straight generators by design)."""
        if plane or type(self.faces[fi - 1].Surface).__name__ == "Plane":
            return
        if metric is not None:
            if not len(fm.tri):
                return
            flat = fm.tri_uv * np.asarray(metric, float)
            pts = np.concatenate([flat.reshape(-1, 2), np.zeros((flat.size // 2, 1))], axis=1)
            worst = float(boundary.min_angle_deg(pts, np.arange(len(pts)).reshape(-1, 3)).min())
        else:
            pts = self.node_xyz(slice(None))
            tri = np.concatenate([fm.tri, fm.quad[fm.quad[:, 0] == fm.quad[:, 3]][:, :3]]) \
                if len(fm.quad) else fm.tri
            if not len(tri):
                return
            worst = float(boundary.min_angle_deg(pts, tri).min())
        if worst >= SLIVER_DEG:
            return
        if fi not in candidates or candidates[fi][0] < worst:
            candidates[fi] = (worst, fm)
        raise MeshError("mesher: face %d: a sliver triangle (%.3g deg)" % (fi, worst))

    def _vertex_id(self, point):
        p = np.array(tuple(point))
        base = self.points[0][: len(self.shape.Vertexes) + 8]
        d = np.linalg.norm(base - p, axis=1)
        k = int(np.argmin(d))
        return k if d[k] <= 10 * self.tol else None

    def _finish(self, fi, tri, quad, tri_uv, quad_uv, node_uv, structured, quads):
        """Drop what a pole collapses, put quads in [P, B, C, P] form, split quads when
        triangles are wanted, orient by the face and check the result."""
        face = self.faces[fi - 1]
        tri = np.asarray(tri, np.int64).reshape(-1, 3)
        quad = np.asarray(quad, np.int64).reshape(-1, 4)
        tri_uv = np.asarray(tri_uv, float).reshape(-1, 3, 2)
        quad_uv = np.asarray(quad_uv, float).reshape(-1, 4, 2)
        good = (tri[:, 0] != tri[:, 1]) & (tri[:, 1] != tri[:, 2]) & (tri[:, 2] != tri[:, 0])
        tri, tri_uv = tri[good], tri_uv[good]
        quad, quad_uv, collapsed = boundary.tidy_collapsed(quad, quad_uv)
        if not quads and len(quad):
            # two triangles per quad, one per collapsed quad [P, B, C, P]
            a = np.concatenate([quad[:, [0, 1, 2]], quad[~collapsed][:, [0, 2, 3]]])
            a_uv = np.concatenate([quad_uv[:, [0, 1, 2]], quad_uv[~collapsed][:, [0, 2, 3]]])
            tri, tri_uv = np.concatenate([tri, a]), np.concatenate([tri_uv, a_uv])
            quad, quad_uv = quad[:0], quad_uv[:0]
        if len(tri) + len(quad) == 0:
            raise MeshError("mesher: face %d: no elements" % fi)
        ids = np.unique(np.concatenate([tri.ravel(), quad.ravel()]))
        pts = self.node_xyz(ids)
        # coincident nodes on one face mean a folded or doubled mesh (nodes of a grid near
        # a collapsed corner of a thin face can be close: only true coincidence counts)
        cell = np.round(pts / (0.01 * self.tol)).astype(np.int64)
        _, first, repeats = np.unique(cell, axis=0, return_index=True, return_counts=True)
        if (repeats > 1).any():
            where = pts[first[np.argmax(repeats)]]
            raise MeshError("mesher: face %d: %d nodes on top of others (one at %s)"
                            % (fi, int((repeats - 1).sum()), np.round(where, 6).tolist()))
        crowded = _overused_edges(tri, quad)
        if crowded:
            # a mesh that lies over itself, each layer the right way round (gmsh refined a
            # periodic face of gmsh_periodic_u_cst.step to 30 796 triangles, 4 per edge)
            raise MeshError("mesher: face %d: the mesh overlaps itself (%d mesh edges in more "
                            "than two elements)" % (fi, crowded))
        allp = self.node_xyz(slice(None))
        tri, tri_uv, quad, quad_uv, flipped, against = _orient(tri, tri_uv, quad, quad_uv, allp, face)
        oriented = len(tri) + len(quad)         # (the repairs below change the count)
        # (a flipped [P, B, C, P] is [P, P, C, B]: back to the form the patches expect)
        quad, quad_uv, _ = boundary.tidy_collapsed(quad, quad_uv)
        if not structured and self.smooth_runs.get(fi) and type(face.Surface).__name__ == "Plane":
            # (planes only: measured on loose Bezier faces, the repair made a curved face's
            # free mesh worse, 0.053 -> 0.108 deg)
            tri, tri_uv, quad, quad_uv = boundary.fix_ears(tri, tri_uv, quad, quad_uv, self.smooth_runs[fi])
            # (what still opposes the normal after the repair is what counts as a fold)
            tri, tri_uv, quad, quad_uv, _, against = _orient(tri, tri_uv, quad, quad_uv, allp, face)
        # a free mesh's non-convex (or flat-cornered) quad folds inside its patch: two
        # triangles (a grid's flat quads at a cusp are the geometry's and converge)
        bad, corner = boundary.reflex_quads(allp, quad)
        if bad.any() and not structured:
            k = corner[bad]
            q, quv = quad[bad], quad_uv[bad]
            rows = np.arange(len(q))[:, None]
            first = (k[:, None] + np.array([0, 1, 2])[None]) % 4
            second = (k[:, None] + np.array([0, 2, 3])[None]) % 4
            tri = np.concatenate([tri, q[rows, first], q[rows, second]])
            tri_uv = np.concatenate([tri_uv, quv[rows, first], quv[rows, second]])
            quad, quad_uv = quad[~bad], quad_uv[~bad]
        node_uv_arr = np.array([node_uv[i] for i in ids.tolist()], float).reshape(-1, 2)
        back = faceeval.values(face, node_uv_arr)
        uv_error = float(np.linalg.norm(back - pts, axis=1).max()) if len(pts) else 0.0
        poles = [e.Vertexes[0].Point for e in face.Edges if e.Degenerated]
        pole_ids = []
        for p in poles:
            k = self._vertex_id(p)
            if k is not None and k in set(ids.tolist()):
                pole_ids.append(k)
        fm = FaceMesh(index=fi, structured=structured, quads=quads, tri=tri, quad=quad,
                      node_ids=ids, node_uv=node_uv_arr, tri_uv=tri_uv, quad_uv=quad_uv,
                      pole_nodes=np.array(sorted(set(pole_ids)), np.int64), pieces=1,
                      uv_error=uv_error, flipped=flipped)
        if against:
            # (flipping them alone hid the fold: patches lying over each other, the same
            # way round as their neighbours' normals)
            raise FoldedMesh("mesher: face %d: the mesh is folded (%d of %d elements turn the other "
                             "way)" % (fi, against, oriented), fm, against, oriented)
        return fm

    def result(self, done, failed, edge_ids, counts, topo):
        nodes_all = self.node_xyz(slice(None))
        used = np.zeros(len(nodes_all), bool)
        for fm in done.values():
            used[fm.node_ids] = True
        edges, degenerate = {}, {}
        index_of = edge_index(self.shape)
        on_meshed = {index_of(e) for fi in done for e in self.faces[fi - 1].Edges}
        for ei, ids in edge_ids.items():
            if ei not in on_meshed:
                continue
            edge = self.edges[ei - 1]
            if edge.Degenerated:
                if used[ids[0]]:
                    degenerate[ei] = int(ids[0])
                    edges[ei] = ids[:1].copy()
                continue
            used[ids] = True
            edges[ei] = ids
        compact = np.full(len(nodes_all), -1, np.int64)
        compact[used] = np.arange(int(used.sum()))
        for fm in done.values():
            fm.tri = compact[fm.tri]
            fm.quad = compact[fm.quad]
            fm.node_ids = compact[fm.node_ids]
            fm.pole_nodes = compact[fm.pole_nodes]
        edges = {ei: compact[ids] for ei, ids in edges.items()}
        degenerate = {ei: int(compact[k]) for ei, k in degenerate.items()}
        used_counts = {ei: len(v) - 1 for ei, v in edges.items() if ei not in degenerate}
        return MeshResult(input_name=self.name, nodes=nodes_all[used], faces=done, edges=edges,
                          edge_counts=used_counts, degenerate_edges=degenerate, failed=failed)


def _check_stretch(fi, xyz, xy, tri, quad, most=10.0):
    """A mesh made in the scaled parameter plane keeps its elements' size when mapped to
    the face (the scales are the face's mean metric): an element whose area grows or
    shrinks by more than `most` (beyond the metric's own spread) was laid across a
    period or a pole: the route is not taken."""
    def areas(pts, conn):
        if pts.shape[1] == 2:
            pts = np.column_stack([pts, np.zeros(len(pts))])
        p = pts[conn]
        if conn.shape[1] == 3:
            return 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
        return 0.5 * np.linalg.norm(np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 1]), axis=1)
    ratios = []
    for conn in (np.asarray(tri).reshape(-1, 3), np.asarray(quad).reshape(-1, 4)):
        if len(conn):
            a3, a2 = areas(xyz, conn), areas(xy, conn)
            ok = a2 > 0
            ratios.append(a3[ok] / a2[ok])
    ratios = np.concatenate(ratios) if ratios else np.zeros(0)
    ratios = ratios[ratios > 0]
    if len(ratios) < 2:
        return
    typical = float(np.median(ratios))
    worst = float(np.max(np.maximum(ratios / typical, typical / ratios)))
    if worst > most * most:
        raise MeshError("mesher: face %d: an element of the parameter-plane mesh is %.3g times "
                        "its size on the face (laid across a period or a pole)" % (fi, worst))


def _split_poles(ids, uv, scale, step):
    """A loop's (ids, uv) with each pole segment (one node at both ends, a whole period
    apart in (u, v)) cut into pieces of at most `step` in the scaled plane, all of them
    that node: a Delaunay triangulation keeps short segments, and the triangles on them
    fall away as degenerate, leaving the fan round the pole (occt_Ball.brep's sphere lost
    its two pole segments to the points near them)."""
    ids, uv = np.asarray(ids), np.asarray(uv, float)
    out_ids, out_uv = [], []
    for k in range(len(ids)):
        a, b = uv[k], uv[(k + 1) % len(ids)]
        out_ids.append(ids[k:k + 1]), out_uv.append(uv[k:k + 1])
        pieces = int(np.ceil(np.linalg.norm((b - a) * scale) / step)) if step > 0 else 1
        if ids[k] == ids[(k + 1) % len(ids)] and pieces > 1:
            t = np.arange(1, pieces)[:, None] / pieces
            out_ids.append(np.full(pieces - 1, ids[k])), out_uv.append(a + t * (b - a))
    return np.concatenate(out_ids), np.concatenate(out_uv)


def _inside(points, loop_xy, segments, cells=4_000_000):
    """Even-odd test of points (P, 2) against the polygon(s) of the given segments, in
    chunks of points of at most `cells` point-segment pairs (the whole P x S at once took
    22 GB on a face of a bottle: the process was killed)."""
    a, b = loop_xy[segments[:, 0]], loop_xy[segments[:, 1]]
    points = np.asarray(points, float).reshape(-1, 2)
    out = np.zeros(len(points), bool)
    step = max(1, cells // max(len(segments), 1))
    for k in range(0, len(points), step):
        x, y = points[k:k + step, 0:1], points[k:k + step, 1:2]
        crosses = (a[None, :, 1] > y) != (b[None, :, 1] > y)
        with np.errstate(divide="ignore", invalid="ignore"):
            xs = a[None, :, 0] + (y - a[None, :, 1]) * (b[None, :, 0] - a[None, :, 0]) / (b[None, :, 1] - a[None, :, 1])
        out[k:k + step] = (crosses & (x < xs)).sum(axis=1) % 2 == 1
    return out


# ---------------------------------------------------------------- (u, v) and orientation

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


def flat_frame(origin, normal):
    """{"origin", "e1", "e2"}: an orthonormal frame of the plane through origin."""
    n = np.asarray(normal, float)
    n = n / np.linalg.norm(n)
    a = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(n, a)
    e1 /= np.linalg.norm(e1)
    return {"origin": [float(c) for c in origin], "e1": e1.tolist(), "e2": np.cross(n, e1).tolist()}


def _flat_xy(xyz, frame):
    d = np.asarray(xyz, float) - np.asarray(frame["origin"])
    return np.stack([d @ np.asarray(frame["e1"]), d @ np.asarray(frame["e2"])], axis=1)


def _flat_xyz(xy, frame):
    xy = np.asarray(xy, float).reshape(-1, 2)
    return (np.asarray(frame["origin"])[None] + xy[:, :1] * np.asarray(frame["e1"])[None]
            + xy[:, 1:] * np.asarray(frame["e2"])[None])


def _overused_edges(tri, quad):
    """How many mesh edges more than two elements share (the collapsed side of a quad
    [P, B, C, P] is no edge)."""
    ends = [np.stack([conn[:, j], conn[:, (j + 1) % conn.shape[1]]], axis=1)
            for conn in (tri, quad) if len(conn) for j in range(conn.shape[1])]
    if not ends:
        return 0
    ends = np.sort(np.concatenate(ends), axis=1)
    ends = ends[ends[:, 0] != ends[:, 1]]
    _, uses = np.unique(ends, axis=0, return_counts=True)
    return int((uses > 2).sum())


def _orient(tri, tri_uv, quad, quad_uv, nodes, face):
    """The face's elements (tri, quad) made one consistent orientation along their shared
    edges, that of face.normalAt at their corners by a vote weighted by |normal . n| per
    connected patch of elements; returns tri, tri_uv, quad, quad_uv, the elements flipped
    and those that still oppose the normal at their centre (a fold).
    (Element by element, an element of a folded mesh was turned on its own, hiding the
    fold: 1 083 mesh edges of a fusee cylinder ran the same way in both patches.)"""
    conns = [(tri, tri_uv, [0, 2, 1]), (quad, quad_uv, [0, 3, 2, 1])]
    votes, weights, dirs = [], [], []
    for conn, corner_uv, _ in conns:
        if not len(conn):
            votes.append(np.zeros(0, bool)), weights.append(np.zeros(0))
            continue
        p = nodes[conn]
        if conn.shape[1] == 3:
            g = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
        else:
            g = np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 1])
        # the normals at the corners, summed (an element's mean (u, v) falls on the far
        # side of a seam or of a small tube; a pole corner's normal is outvoted)
        flat = corner_uv.reshape(-1, 2)
        key, inverse = np.unique(np.round(flat, 12), axis=0, return_inverse=True)
        at = faceeval.normals(face, key)
        n = at[inverse.ravel()].reshape(corner_uv.shape[0], corner_uv.shape[1], 3).sum(axis=1)
        gn = np.einsum("ij,ij->i", g, n)
        votes.append(gn < 0)
        weights.append(np.abs(gn))
    wrong = np.concatenate(votes)            # the element's own vote: flip it
    weight = np.concatenate(weights)
    total = len(wrong)
    if total == 0:
        return tri, tri_uv, quad, quad_uv, 0, 0
    # directed element edges: neighbours run a shared edge in opposite directions
    elem, lo, hi, forward = [], [], [], []
    offset = 0
    for conn, _, _ in conns:
        k = conn.shape[1] if len(conn) else 0
        for j in range(k):
            a, b = conn[:, j], conn[:, (j + 1) % k]
            real = a != b                    # (the collapsed side of [P, B, C, P])
            elem.append(offset + np.flatnonzero(real))
            lo.append(np.minimum(a, b)[real])
            hi.append(np.maximum(a, b)[real])
            forward.append((a < b)[real])
        offset += len(conn)
    elem, lo, hi, forward = (np.concatenate(x) for x in (elem, lo, hi, forward))
    order = np.lexsort((hi, lo))
    elem, lo, hi, forward = elem[order], lo[order], hi[order], forward[order]
    pair = np.flatnonzero((lo[1:] == lo[:-1]) & (hi[1:] == hi[:-1]))
    # an edge used exactly twice (a third use is non-manifold: no link through it)
    if len(pair):
        alone = np.ones(len(pair), bool)
        before = pair - 1
        after = pair + 2
        alone &= ~((before >= 0) & (lo[np.maximum(before, 0)] == lo[pair]) & (hi[np.maximum(before, 0)] == hi[pair]))
        alone &= ~((after < len(lo)) & (lo[np.minimum(after, len(lo) - 1)] == lo[pair])
                   & (hi[np.minimum(after, len(lo) - 1)] == hi[pair]))
        pair = pair[alone]
    e1, e2 = elem[pair], elem[pair + 1]
    same = forward[pair] == forward[pair + 1]        # same direction: one of them is flipped
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import breadth_first_order, connected_components
    graph = coo_matrix((np.where(same, 2, 1), (e1, e2)), shape=(total, total)).tocsr()
    graph = graph + graph.T
    n_comp, label = connected_components(graph, directed=False)
    # a spanning tree of each component: every element's parent, and whether the link to
    # it flips the orientation; the root is its own parent
    parent = np.arange(total)
    flips = np.zeros(total, bool)
    _, roots = np.unique(label, return_index=True)
    for root in roots.tolist():
        seq, pred = breadth_first_order(graph, root, directed=False, return_predecessors=True)
        child = seq[1:]
        if not len(child):
            continue                     # an element alone
        parent[child] = pred[child]
        flips[child] = np.asarray(graph[child, pred[child]]).ravel() == 2
    # orientation against the component's root: the parity of flips up the tree, by
    # pointer jumping (log2 of the depth rounds, no loop over elements)
    relative = flips.copy()
    while True:
        up = parent[parent]
        if np.array_equal(up, parent):
            break
        relative ^= relative[parent]       # (a root's own is False)
        parent = up
    # per component: flip the whole if the weighted votes of its root-consistent
    # orientation say so
    against = np.where(wrong ^ relative, -weight, weight)     # root orientation vs normal
    score = np.bincount(label, weights=against, minlength=n_comp)
    flip = relative ^ (score[label] < 0)
    out, start, flipped = [], 0, 0
    for conn, corner_uv, flip_order in conns:
        f = flip[start:start + len(conn)]
        start += len(conn)
        conn, corner_uv = conn.copy(), corner_uv.copy()
        conn[f] = conn[f][:, flip_order]
        corner_uv[f] = corner_uv[f][:, flip_order]
        out += [conn, corner_uv]
        flipped += int(f.sum())
    return out[0], out[1], out[2], out[3], flipped, int((wrong ^ flip).sum())
