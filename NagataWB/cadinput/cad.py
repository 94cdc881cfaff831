# SPDX-License-Identifier: LGPL-2.1-or-later
"""Reading CAD input (STEP, IGES, BREP, FreeCAD shapes or picked faces) and preparing it.

Face numbering is the one of `Part.read(path).Faces` (1-based "FaceN"); everything that
rebuilds the shape (sewing, reorienting) returns a map back to those numbers, because the
native JSON and the reports name faces that way.
"""
import os
import re
import sys

import numpy as np

from NagataWB.errors import InputError, InternalError

FREECAD_LIBS = ("/usr/lib/freecad-python3/lib", "/usr/lib/freecad/lib")

FORMATS = {".step": "STEP", ".stp": "STEP", ".iges": "IGES", ".igs": "IGES",
           ".brep": "BREP", ".brp": "BREP"}


def import_freecad():
    """Import FreeCAD and Part (in that order: Part first segfaults) and return both.

    Works inside FreeCAD (modules already loaded) and from the system python3, where
    FreeCAD's library directory has to be put on sys.path first."""
    if "FreeCAD" not in sys.modules:
        for lib in FREECAD_LIBS:
            if os.path.isdir(lib) and lib not in sys.path:
                sys.path.append(lib)
    import FreeCAD
    import Part
    return FreeCAD, Part


def _clean_occ_message(exc):
    text = str(exc).strip() or type(exc).__name__
    m = re.match(r"FreeCAD exception thrown \((.*)\)$", text, re.S)
    if m:
        text = m.group(1)
    return " ".join(text.split())


def read_shape(path):
    """Read a STEP/IGES/BREP file (extension case-insensitive) into a Part.Shape.

    Raises InputError naming the file and the cause for a missing path, a directory, an
    unknown extension, an empty, unreadable or garbage file, a null shape and a shape
    without faces."""
    _, Part = import_freecad()
    path = os.fspath(path)
    ext = os.path.splitext(path)[1].lower()
    if not os.path.exists(path):
        raise InputError(f"{path}: no such file")
    if os.path.isdir(path):
        raise InputError(f"{path}: is a directory, not a CAD file")
    if ext not in FORMATS:
        raise InputError(f"{path}: unknown extension '{ext or '(none)'}' "
                         "(expected .step/.stp, .iges/.igs or .brep/.brp)")
    try:
        with open(path, "rb") as handle:
            head = handle.read(1)
    except OSError as exc:
        raise InputError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    if not head:
        raise InputError(f"{path}: empty file")
    fmt = FORMATS[ext]
    try:
        shape = Part.read(path)
    except Exception as exc:  # FreeCAD raises RuntimeError/Part.OCCError with OCC's text
        cause = _clean_occ_message(exc)
        if "null shape" in cause:
            raise InputError(f"{path}: FreeCAD reads this {fmt} file as a null shape "
                             f"(nothing translatable: {cause})") from None
        raise InputError(f"{path}: not a readable {fmt} file ({cause})") from None
    if shape.isNull():
        raise InputError(f"{path}: no shape could be read from this {fmt} file (null shape)")
    if not shape.Faces:
        raise InputError(f"{path}: the {fmt} file holds no faces "
                         f"({len(shape.Edges)} edges, {len(shape.Vertexes)} vertices)")
    check_faces(shape, path)
    return shape


def zero_area_faces(shape):
    """FaceN of the faces of zero area (CAD debris: no surface to put patches on, their
    normal undefined everywhere; a face a STEP writer broke has its v range 0 to 0)."""
    size = shape.BoundBox.DiagonalLength or 1.0
    return [i for i, f in enumerate(shape.Faces, start=1) if not f.Area > 1e-14 * size * size]


INNER_WALL = "an inner wall between two solids (used by both, from opposite sides): not on " \
    "the outer surface, so no patches"


def left_out_faces(shape):
    """{FaceN: (kind, why)} of the faces no patches go on: "area" (zero area, reported
    failed) and "inner" (inner walls, reported as such: the surface is complete without)."""
    out = {fi: ("inner", INNER_WALL) for fi in inner_faces(shape)}
    out.update({fi: ("area", "the face has zero area (no surface to put patches on)")
                for fi in zero_area_faces(shape)})
    return out


def inner_faces(shape):
    """FaceN of the inner walls: faces two shells use from opposite sides (two solids
    that touch along a face, as a boolean fragment or a multi-body part stores them).
    No blank can reach such a face: the outer surface is the rest, and closed without it
    (its edges have two other faces each).  A face two shells use from the same side (a
    solid stored twice) is not one: `.Faces` lists it once and it is meshed once."""
    sides = {}
    for shell in shape.Shells:
        for face in shell.Faces:
            sides.setdefault(face.hashCode(), []).append(face)
    inner = []
    for i, face in enumerate(shape.Faces, start=1):
        uses = [g.Orientation for g in sides.get(face.hashCode(), ()) if g.isSame(face)]
        if len(set(uses)) > 1:
            inner.append(i)
    return inner


def check_faces(shape, what):
    """Raise InputError (prefixed with `what`, the file or "shape") for shapes no contact
    surface can be made of: no face but faces of zero area or inner walls (such faces
    beside others are left out and reported, see mesher)."""
    faces = shape.Faces
    flat = zero_area_faces(shape)
    if len(flat) == len(faces):
        raise InputError(f"{what}: face(s) {_numbers(flat)} of zero area (no normal defined) "
                         "and no other face: nothing to put patches on")
    inner = inner_faces(shape)
    if len(set(flat) | set(inner)) == len(faces):
        raise InputError(f"{what}: every face is of zero area or an inner wall between two "
                         f"solids (face(s) {_numbers(inner)}): no outer surface to put "
                         "patches on")


def _numbers(indices, limit=10):
    text = ",".join(map(str, indices[:limit]))
    return text + (f",... ({len(indices)} in all)" if len(indices) > limit else "")


def shape_from_faces(faces):
    """A compound of the given faces (e.g. picked in the GUI), numbered in the given order."""
    _, Part = import_freecad()
    faces = list(faces)
    if not faces:
        raise InputError("face selection: no faces given")
    for i, face in enumerate(faces):
        if not isinstance(face, Part.Shape) or face.isNull() or face.ShapeType != "Face":
            kind = face.ShapeType if isinstance(face, Part.Shape) and not face.isNull() \
                else type(face).__name__
            raise InputError(f"face selection: item {i + 1} is a {kind}, not a face")
    return Part.Compound(faces)


def default_sew_tolerance(shape):
    """Sewing tolerance relative to the model size: 1e-5 of the bounding-box diagonal, but
    never below the largest tolerance already stored in the shape's edges and vertices."""
    return max(1e-5 * shape.BoundBox.DiagonalLength, shape.getTolerance(1), 1e-7)


def _free_edges(shape):
    """(face index, edge) of the edges used by one face only (seams and degenerate
    edges are not free)."""
    uses = {}
    for i, face in enumerate(shape.Faces):
        for edge in face.Edges:
            if edge.Degenerated or edge.isSeam(face):
                continue
            uses.setdefault(edge.hashCode(), []).append((i, edge))
    return [use[0] for use in uses.values() if len(use) == 1]


def edge_report(shell):
    """(consistent, n_free_edges, n_nonmanifold_edges) of a set of faces.

    Faces are consistently oriented when every edge shared by two faces is used in
    opposite directions by them (seam edges, used twice by one face, are ignored)."""
    uses = {}
    for i, face in enumerate(shell.Faces):
        for edge in face.Edges:
            if edge.Degenerated or edge.isSeam(face):
                continue
            uses.setdefault(edge.hashCode(), []).append((i, edge.Orientation))
    consistent = True
    free = nonmanifold = 0
    for use in uses.values():
        if len(use) == 1:
            free += 1
            continue
        if len(use) > 2:
            nonmanifold += 1
            continue
        if use[0][1] == use[1][1]:
            consistent = False
    return consistent, free, nonmanifold


def _face_signatures(faces):
    """(F, 10) per face: area, centre of mass, bounding box (min xyz, max xyz)."""
    rows = []
    for face in faces:
        c, b = face.CenterOfMass, face.BoundBox
        rows.append((face.Area, c.x, c.y, c.z, b.XMin, b.YMin, b.ZMin, b.XMax, b.YMax, b.ZMax))
    return np.array(rows, float).reshape(-1, 10)


# candidates kept per face while matching (most faces match one old face at cost ~0)
MATCH_CANDIDATES = 8
# weight of the normals' disagreement (0 to 2) in a match: decides only between faces
# of one geometry, whose costs are otherwise equal to rounding
TIE_COST = 1e-9


def _signature_normals(faces):
    """(F, 3) each face's oriented unit normal at a point of it (zeros where OCC has none)."""
    out = np.zeros((len(faces), 3))
    for k, face in enumerate(faces):
        try:
            out[k] = tuple(_oriented_normal(face)[1])
        except Exception:     # (no normal there: no tie-break for this face)
            pass
    return out


def _match_costs(new, old, size):
    """(N, M) matching costs: centre and box distances over the size, relative area."""
    centre = np.linalg.norm(new[:, None, 1:4] - old[None, :, 1:4], axis=2)
    box = np.abs(new[:, None, 4:] - old[None, :, 4:]).sum(axis=2)
    area = np.abs(new[:, None, 0] - old[None, :, 0]) / np.maximum(
        np.maximum(new[:, None, 0], old[None, :, 0]), 1e-300)
    return (centre + box) / size + area


def _face_map(new_faces, old_faces, size):
    """face_map[k] = 1-based number of the old face that new face k (0-based) is or comes
    from: the very same face where preparation kept it (isSame: its own TShape, whatever
    its orientation now), else by _match_faces among the old faces left.  Identity first:
    two faces of one geometry have one signature (gmsh_ring.brep: a ring solid and the
    ring-shaped cavity of another, face for face, with opposite normals; matched by
    signature, four faces took their twins' numbers and turned inward)."""
    by_hash = {}
    for i, f in enumerate(old_faces, start=1):
        by_hash.setdefault(f.hashCode(), []).append((i, f))
    face_map = [next((i for i, g in by_hash.get(f.hashCode(), ()) if g.isSame(f)), None)
                for f in new_faces]
    rest = [k for k, m in enumerate(face_map) if m is None]
    if rest:
        left = sorted(set(range(1, len(old_faces) + 1)) - set(m for m in face_map if m is not None))
        sub = _match_faces([new_faces[k] for k in rest], [old_faces[i - 1] for i in left], size)
        for k, m in zip(rest, sub):
            face_map[k] = None if m is None else left[m - 1]
    return face_map


def _match_faces(new_faces, old_faces, size):
    """face_map[k] = 1-based number of the old face that new face k (0-based) comes from.

    Sewing and reorienting keep the geometry of each face: match on centre of mass, area
    and bounding box; greedy by cost, one-to-one. (Each face's cheapest candidates first,
    in numpy: a Python loop over all pairs took 4.8 s for the 1 018 faces of
    pyocc_11752.stp.)  Faces of one geometry tie: among them the one whose normal points
    the same way wins (a trace of cost; a face preparation turned still matches a face
    with no twin)."""
    new, old = _face_signatures(new_faces), _face_signatures(old_faces)
    face_map = [None] * len(new)
    if not len(new) or not len(old):
        return face_map
    new_n, old_n = _signature_normals(new_faces), _signature_normals(old_faces)
    used = np.zeros(len(old), bool)
    todo = np.arange(len(new))
    while len(todo):
        free = np.flatnonzero(~used)
        if not len(free):
            break
        k = min(MATCH_CANDIDATES, len(free))
        pairs = []
        step = max(1, 2_000_000 // len(free))       # memory: step x free costs at once
        for start in range(0, len(todo), step):
            rows = todo[start:start + step]
            cost = _match_costs(new[rows], old[free], size) + \
                TIE_COST * (1.0 - new_n[rows] @ old_n[free].T)
            best = np.argpartition(cost, k - 1, axis=1)[:, :k]
            pairs.append(np.stack([np.take_along_axis(cost, best, axis=1).ravel(),
                                   np.repeat(rows, k), free[best].ravel()], axis=1))
        pairs = np.concatenate(pairs)
        for cost, row, j in pairs[np.argsort(pairs[:, 0], kind="stable")].tolist():
            row, j = int(row), int(j)
            if face_map[row] is None and not used[j]:
                face_map[row] = j + 1
                used[j] = True
        # a face whose candidates all went to others: again, against what is left
        todo = np.array([r for r in todo.tolist() if face_map[r] is None], np.int64)
    return face_map


def _oriented_normal(face):
    u0, u1, v0, v1 = face.ParameterRange
    um, vm = 0.5 * (u0 + u1), 0.5 * (v0 + v1)
    # the parameter-box centre may lie outside the face (holes, L shapes): use the nearest
    # point of the face to its centre of mass instead
    try:
        um, vm = face.Surface.parameter(face.CenterOfMass)
        if not face.isPartOfDomain(um, vm):
            um, vm = 0.5 * (u0 + u1), 0.5 * (v0 + v1)
    except Exception:
        pass
    return face.valueAt(um, vm), face.normalAt(um, vm)


def _normal_agrees(old_face, new_face):
    """True when new_face points to the same side as old_face (same geometry assumed)."""
    p, n_old = _oriented_normal(old_face)
    u, v = new_face.Surface.parameter(p)
    return new_face.normalAt(u, v).dot(n_old) > 0


def _edge_points(edge, n=12):
    if edge.Degenerated:
        return []
    try:
        return edge.discretize(Number=n)
    except Exception:
        return [v.Point for v in edge.Vertexes]


def _coincident(edge, other, tol):
    """Edges that run along each other within tol (their lengths and sample points)."""
    if abs(edge.Length - other.Length) > 10.0 * tol + 1e-6 * edge.Length:
        return False
    if (edge.BoundBox.Center - other.BoundBox.Center).Length > edge.Length + 2.0 * tol:
        return False
    _, Part = import_freecad()
    return all(other.distToShape(Part.Vertex(p))[0] <= tol for p in _edge_points(edge))


def _adopt_neighbour_edges(face, donors, tol, free_keys):
    """`face` rebuilt on the donor edges that coincide with its free edges (hash codes in
    free_keys) within tol (their tolerance raised to tol so the wire closes), or `face`
    itself when none does or the rebuilt face is not valid."""
    _, Part = import_freecad()
    wires, changed = [], False
    for wire in face.Wires:
        edges = []
        for edge in wire.OrderedEdges:
            match = None
            if edge.hashCode() in free_keys:
                match = next((d for d in donors if not d.isSame(edge)
                              and _coincident(edge, d, tol)), None)
            edges.append(match if match is not None else edge)
            changed |= match is not None
        if not changed:
            wires.append(wire)
            continue
        try:
            for edge in edges:
                if edge.Tolerance < tol:
                    edge.fixTolerance(tol)
            wires.append(Part.Wire(edges))
        except Exception:  # the edges do not chain: leave the face as it is
            return face
    if not changed:
        return face
    try:
        rebuilt = Part.Face(face.Surface, wires)
        # a rebuilt face that bounds nothing like the original is no use, and validating
        # it can crash OpenCASCADE (SIGSEGV on an extrusion face of gmsh_mesh_T106_V3.step,
        # area 0 before validate()); a reversed wire only turns the sign, validate fixes it
        if not abs(abs(rebuilt.Area) - face.Area) <= 0.5 * face.Area:
            return face
        rebuilt.validate()
    except Exception:
        return face
    if not rebuilt.isValid() or abs(rebuilt.Area - face.Area) > 1e-3 * face.Area:
        return face
    if not _normal_agrees(face, rebuilt):
        rebuilt.reverse()
    return rebuilt


def _compound(faces):
    _, Part = import_freecad()
    return Part.Compound(list(faces))


def _share_edges(faces, tol, order):
    """Make faces whose free edges coincide within tol share those edges.

    FreeCAD 0.20's Shape.sewShape(tolerance) ignores its argument (OpenCASCADE's sewing
    then runs at 1e-6), and even at that tolerance it leaves some IGES faces loose (seen:
    a plane bounded by a circle against a surface of revolution bounded by a B-spline copy
    of that circle).  Each face in turn (in `order`) is rebuilt on the still-free edges
    of the faces before it."""
    free_keys = {e.hashCode() for _, e in _free_edges(_compound(faces))}
    out, uses, n_rebuilt = [None] * len(faces), {}, 0
    for i in order:
        face = faces[i]
        donors = [e for g in out if g is not None for e in g.Edges
                  if uses.get(e.hashCode(), 0) == 1
                  and not e.Degenerated and not e.isSeam(g)]
        new = _adopt_neighbour_edges(face, donors, tol, free_keys) if donors else face
        n_rebuilt += new is not face
        out[i] = new
        for edge in new.Edges:
            if not edge.isSeam(new):
                uses[edge.hashCode()] = uses.get(edge.hashCode(), 0) + 1
    return out, n_rebuilt


def _oriented_shells(faces):
    """Group faces that share edges into shells, each turned to one consistent side
    (propagated from its largest face).  Returns (shells, loose faces, consistent)."""
    _, Part = import_freecad()
    uses = {}
    for i, face in enumerate(faces):
        for edge in face.Edges:
            if edge.Degenerated or edge.isSeam(face):
                continue
            uses.setdefault(edge.hashCode(), []).append((i, edge.Orientation))
    links = {i: [] for i in range(len(faces))}
    for use in uses.values():
        if len(use) == 2 and use[0][0] != use[1][0]:
            (a, oa), (b, ob) = use
            same = oa == ob          # same direction in both: one of them must turn
            links[a].append((b, same))
            links[b].append((a, same))
    flip, consistent, groups = {}, True, []
    for start in sorted(range(len(faces)), key=lambda i: -faces[i].Area):
        if start in flip:
            continue
        flip[start] = False
        group, stack = [start], [start]
        while stack:
            a = stack.pop()
            for b, same in links[a]:
                want = flip[a] ^ same
                if b not in flip:
                    flip[b] = want
                    group.append(b)
                    stack.append(b)
                elif flip[b] != want:
                    consistent = False
        groups.append(sorted(group))
    turned = []
    for i, face in enumerate(faces):
        face = face.copy()
        if flip[i]:
            face.reverse()
        turned.append(face)
    shells = [Part.Shell([turned[i] for i in g]) for g in groups if len(g) > 1]
    loose = [turned[g[0]] for g in groups if len(g) == 1]
    return shells, loose, consistent


def _sew(faces, tol, share=True):
    """Sew faces: OpenCASCADE's sewing first (it also orients), then (share) edge sharing
    within tol for what it left free.  Returns (compound of shells and loose faces, info)."""
    _, Part = import_freecad()
    sewn = Part.Compound([f.copy() for f in faces])
    sewn.sewShape()
    if len(sewn.Faces) != len(faces):
        sewn = Part.Compound([f.copy() for f in faces])
    free = _free_edges(sewn)
    if not free or not share:
        return sewn, {}
    # planes rebuild on any boundary: let them adopt last; else try the other way round
    by_kind = sorted(range(len(sewn.Faces)),
                     key=lambda i: type(sewn.Faces[i].Surface).__name__ == "Plane")
    best, best_free = (sewn, {}), len(free)
    for order in (by_kind, by_kind[::-1]):
        shared, n_rebuilt = _share_edges(sewn.Faces, tol, order)
        shells, loose, consistent = _oriented_shells(shared)
        joined = Part.Compound(shells + loose)
        n_free = len(_free_edges(joined))
        if len(joined.Faces) == len(faces) and n_free < best_free:
            best = joined, {"rebuilt_faces": n_rebuilt, "consistent_propagation": consistent}
            best_free = n_free
        if best_free == 0:
            break
    return best


def _flipped(faces, face_map, old_faces):
    return sorted(face_map[k] for k, f in enumerate(faces)
                  if not _normal_agrees(old_faces[face_map[k] - 1], f))


# Ways of preparing a shape, from the most to the least work done on it; each one is the
# fallback of the one before when that one dies or fails (cadinput/prep_worker.py):
#   sewn      OpenCASCADE's sewing, then free edges rebuilt on their neighbours' edges
#   occ-sewn  OpenCASCADE's sewing only (the edge rebuilding is what crashed OCC on
#             gmsh_mesh_T106_V3.step: Face.validate() of a rebuilt face, SIGSEGV)
#   unsewn    the shells and solids as read, oriented; loose faces stay loose
#   faces     every face on its own, as the file has it: nothing but copies
ROUTES = ("sewn", "occ-sewn", "unsewn", "faces")


def prepare_shape(shape, sew_tolerance=None, route="sewn"):
    """Sew loose faces, orient shells consistently, make closed shells outward solids.

    `shape` is a Part.Shape or a list of faces; `route` one of ROUTES.  Returns (shape,
    face_map, info): face_map[k] is the 1-based number, in the input's `.Faces`, of face
    k (0-based) of the returned shape; info reports what was done: route, sewn,
    sew_tolerance, n_faces, n_shells, n_solids, closed, consistent, n_free_edges,
    n_free_faces, flipped_faces (input numbers whose normal was turned), size
    (bounding-box diagonal).

    This runs in the caller's process: `load` runs it in a child process instead, where
    an OpenCASCADE crash is caught and the next route tried."""
    return prepare_checked(*check_for_prepare(shape, sew_tolerance), route=route)


def check_for_prepare(shape, sew_tolerance=None):
    """(shape, tolerance) checked for preparation; InputError for what no route can
    prepare (null, no faces, only zero-area faces or inner walls, a bad tolerance)."""
    FreeCAD, Part = import_freecad()
    if isinstance(shape, (list, tuple)):
        shape = shape_from_faces(shape)
    if not isinstance(shape, Part.Shape) or shape.isNull():
        raise InputError("shape: null or not a Part.Shape")
    if not shape.Faces:
        raise InputError(f"shape: a {shape.ShapeType} without faces")
    check_faces(shape, "shape")
    tol = float(sew_tolerance) if sew_tolerance is not None else default_sew_tolerance(shape)
    if not tol > 0:
        raise InputError(f"sew tolerance: must be positive, got {sew_tolerance}")
    return shape, tol


def prepare_checked(shape, tol, route="sewn"):
    """prepare_shape of a shape that check_for_prepare accepted."""
    FreeCAD, Part = import_freecad()
    if route not in ROUTES:
        raise ValueError("preparation route %r is not one of %s" % (route, ", ".join(ROUTES)))
    old_faces = shape.Faces
    size = shape.BoundBox.DiagonalLength or 1.0
    info = {"route": route, "sewn": False, "sew_tolerance": tol, "size": size}
    if route == "faces":
        result = Part.Compound([f.copy() for f in old_faces])
        info.update({"n_faces": len(old_faces), "n_shells": 0, "n_solids": 0,
                     "closed": False, "consistent": True,
                     "n_free_edges": len(_free_edges(result)), "n_free_faces": len(old_faces),
                     "flipped_faces": []})
        return result, list(range(1, len(old_faces) + 1)), info

    in_shells = sum(len(sh.Faces) for sh in shape.Shells)
    n_open = sum(1 for sh in shape.Shells if not sh.isClosed())
    shells_ok = all(edge_report(sh)[0] for sh in shape.Shells)
    # loose faces, badly oriented shells or several open shells (which may touch): sew
    needs_sew = in_shells < len(old_faces) or not shells_ok \
        or (n_open > 0 and len(shape.Shells) > 1)

    # (not a copy: the faces kept as they are stay the input's, mapped back by identity)
    work = shape
    if needs_sew and route != "unsewn":
        sewn, extra = _sew(old_faces, tol, share=route == "sewn")
        info.update(extra)
        if len(sewn.Faces) == len(old_faces):
            work = sewn
            info["sewn"] = True
        else:
            info["sew_note"] = (f"sewing changed the face count ({len(old_faces)} -> "
                                f"{len(sewn.Faces)}); kept the faces unsewn")

    parts = []
    for solid in work.Solids:
        # reversed(), not a copy: solids that touch keep sharing their inner wall
        parts.append(solid.reversed() if solid.Volume < 0 else solid)
    in_solids = {sh.hashCode() for so in work.Solids for sh in so.Shells}
    for sh in work.Shells:
        if sh.hashCode() in in_solids:
            continue
        if sh.isClosed():
            solid = Part.Solid(sh)
            if solid.Volume < 0:
                solid.reverse()
            parts.append(solid)
            continue
        if info["sewn"]:
            # sewing picks the side of an open shell itself: keep the side that most of
            # the input's area pointed to
            sh_map = _face_map(sh.Faces, old_faces, size)
            if None not in sh_map:
                flipped_area = sum(old_faces[i - 1].Area
                                   for i in _flipped(sh.Faces, sh_map, old_faces))
                if flipped_area > 0.5 * sum(f.Area for f in sh.Faces):
                    sh = sh.copy()
                    sh.reverse()
        parts.append(sh)
    in_shells = {f.hashCode() for sh in work.Shells for f in sh.Faces}
    for face in work.Faces:
        if face.hashCode() in in_shells:
            continue
        if not _free_edges(face):
            # a face closed on itself (a full torus or sphere): a closed shell
            solid = Part.Solid(Part.Shell([face]))
            if solid.isValid() and solid.Volume < 0:
                solid.reverse()
            parts.append(solid if solid.isValid() else face)
        else:
            parts.append(face)
    result = parts[0] if len(parts) == 1 else Part.Compound(parts)

    new_faces = result.Faces
    face_map = _face_map(new_faces, old_faces, size)
    if None in face_map:
        raise InternalError("shape: preparing it lost faces (cannot map them back)")
    reports = [edge_report(sh) for sh in result.Shells]
    n_free_faces = len(new_faces) - sum(len(sh.Faces) for sh in result.Shells)
    info.update({
        "n_faces": len(new_faces),
        "n_shells": len(result.Shells),
        "n_solids": len(result.Solids),
        "closed": bool(result.Shells) and n_free_faces == 0
        and all(sh.isClosed() for sh in result.Shells),
        "consistent": all(r[0] for r in reports),
        "n_free_edges": sum(r[1] for r in reports),
        "n_free_faces": n_free_faces,
        "flipped_faces": _flipped(new_faces, face_map, old_faces),
    })
    return result, face_map, info


# ---------------------------------------------------------------- in a child process

PREP_TIMEOUT = 300.0   # seconds for one read-and-prepare attempt (a hang tries the next route)
_WORKER = os.path.join(os.path.dirname(os.path.abspath(__file__)), "prep_worker.py")


def load(source, sew_tolerance=None, name=None, poll=None, timeout=PREP_TIMEOUT):
    """read_shape (for a path) and prepare_shape, in a child process.

    OpenCASCADE can kill the process that sews or fixes a shape (no Python handler runs):
    here only the child dies, and the next of ROUTES is tried, down to every face on its
    own.  `source`: a path, a Part.Shape or a list of faces (written to BREP for the
    child, which keeps their order, so face_map numbers the same faces).  poll() is
    called while the child runs and may raise (cancel).  Returns (shape, face_map, info)
    as prepare_shape, info also with "route_attempts" (the routes that died or failed
    before, with how).  Raises InputError for what no route can change, InternalError
    when the child dies while reading or every route fails."""
    import json
    import shutil
    import tempfile
    from NagataWB import childproc
    _, Part = import_freecad()
    is_path = isinstance(source, (str, os.PathLike))
    if is_path:
        source = os.fspath(source)
        name = name or source
    else:
        name = name or "shape"
        if isinstance(source, (list, tuple)):
            source = shape_from_faces(source)
        if not isinstance(source, Part.Shape) or source.isNull():
            raise InputError("shape: null or not a Part.Shape")
    python = childproc.python()
    if python is None:
        raise InternalError("%s: no Python interpreter at %s to prepare the shape in "
                            "(set NAGATA_PYTHON)" % (name, childproc.SYSTEM_PYTHON))
    workdir = tempfile.mkdtemp(prefix="nagata-prep-")
    try:
        request = {"source": os.path.abspath(source) if is_path else
                   os.path.join(workdir, "input.brep"),
                   "brep": not is_path, "sew_tolerance": sew_tolerance}
        if not is_path:
            source.exportBrep(request["source"])
        attempts = []
        for route in ROUTES:
            for leftover in ("result.json", "error.json", "prepared.brep", "stage"):
                if os.path.exists(os.path.join(workdir, leftover)):
                    os.remove(os.path.join(workdir, leftover))
            with open(os.path.join(workdir, "request.json"), "w") as fh:
                json.dump(dict(request, route=route), fh)
            if childproc.can_fork():
                from NagataWB.cadinput import prep_worker
                out = childproc.run_forked(lambda: prep_worker.main(workdir), workdir,
                                           timeout, poll, log_name="prep.log")
            else:
                out = childproc.run([python, _WORKER, workdir], workdir, timeout, poll,
                                    log_name="prep.log")
            result = _read_json(os.path.join(workdir, "result.json"))
            if out.returncode == 0 and result is not None:
                shape = Part.Shape()
                shape.read(os.path.join(workdir, "prepared.brep"))
                face_map, info = result["face_map"], result["info"]
                if len(shape.Faces) != len(face_map):
                    raise InternalError("%s: the prepared shape came back with %d faces, "
                                        "not %d" % (name, len(shape.Faces), len(face_map)))
                info["route_attempts"] = attempts
                return shape, face_map, info
            error = _read_json(os.path.join(workdir, "error.json"))
            if out.returncode == 0 and error is not None:
                if error["final"]:
                    raise InputError(error["message"])
                attempts.append({"route": route, "outcome": "failed: %s: %s" % (
                    error["type"], error["message"])})
                continue
            died = out.died() or "ended without a result"
            detail = childproc.crash_site(out.log)
            stage = _read_text(os.path.join(workdir, "stage"))
            if stage != "preparing":
                # every route reads the same way: nothing to fall back to
                raise InternalError("%s: FreeCAD %s while reading it%s" % (
                    name, died if died != "timed out" else "timed out after %g s" % timeout,
                    (": " + detail) if detail else ""))
            attempts.append({"route": route, "outcome": died + ((": " + detail) if detail else "")})
        raise InternalError("%s: shape preparation failed on every route (%s)" % (
            name, "; ".join("%s %s" % (a["route"], a["outcome"]) for a in attempts)))
    finally:
        shutil.rmtree(workdir, ignore_errors=True)


def _read_json(path):
    import json
    try:
        with open(path) as fh:
            return json.load(fh)
    except (OSError, ValueError):
        return None


def _read_text(path):
    try:
        with open(path) as fh:
            return fh.read().strip()
    except OSError:
        return None
