# SPDX-License-Identifier: LGPL-2.1-or-later
"""Mesh + exact CAD normals -> Nagata patches (pipeline stages 5 and 6).

Rules, in the order they are applied:
- every patch corner gets the normal of the patch's own CAD face at that node (exact:
  the recognised analytic surface where there is one, else face.normalAt at the node's
  (u, v)); the normal points to the side the face's orientation gives (out of the
  material for solids), or the other way with `flip`;
- at a cone apex the normal is undefined: each patch takes the normal of the generator
  through its own centroid (so no zero vector and no NaN); at a free-form face's pole
  that is a point (apex_poles: a nose where a revolved profile meets its axis at an
  angle), each patch takes the mean of its other corners' normals there, a collapsed
  quad [P, B, C, P] those of B and C;
- along a CAD edge whose two faces meet tangentially (normals closer than
  `smooth_deg`), both faces take the average normal, so they build one edge curve;
- along a sharp CAD edge the mesh edges use the tangent-based c from the exact CAD
  edge tangents, so both faces share one curve (watertight);
- every other edge uses the normal-based c;
- a mesh edge whose two faces' curves still differ (one that does not run along its CAD
  edge's node list) gets their mean c, so the surface is watertight; the report counts
  them (totals averaged_edges) and verification measures the result;
- (split_inverted_quads, on faces without a cusp corner) a quad with an inverted corner,
  where two of its sides run along one curved CAD edge, becomes two triangles cut from
  that corner;
- (straighten_folds, on the model that is written) a patch that still folds because of
  its curves (a corner whose curves cross, a normal turned over inside it) gets those
  mesh edges' c halved, on every patch sharing them, until it no longer folds (totals
  straightened_edges);
- c is computed once per undirected mesh edge and per normal pair, in one canonical
  direction, so two patches sharing an edge get bit-identical curves.
"""
import numpy as np

from core.model import ContactModel
from core.nagata import QUAD_EDGES, TRI_EDGES, normal_edge_c, tangent_edge_c
from core.surfaces import Cone, Plane, angle_deg
from NagataWB.cadinput import faceeval

# a free-form triangle whose plane is this far off its nodes' normals is flipped with its
# neighbour where that lowers the pair's tilt (flip_tilted_triangles); a layout by the
# seed's rules has its facets within half an element's turn, a few degrees
FLIP_TILT_DEG = 10.0


def _unit(v):
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.divide(v, n, out=np.zeros_like(v), where=n > 0)


def face_node_normals(face, info, points, uv, reference=None):
    """Oriented unit normals of one CAD face at points (n, 3), uv (n, 2) its parameters.
    reference: a function giving the face's verify.FaceReference (or None), called if a
    node needs its foot (its numpy path finds the feet of all such nodes at once)."""
    if info.surface is not None:
        return info.surface.normal(points)
    import FreeCAD
    points = np.asarray(points, float).reshape(-1, 3)
    uv = np.array(uv, float).reshape(-1, 2)
    # a node whose (u, v), from the file's p-curves, is elsewhere on the surface than the
    # node itself (p-curves 2.3 mm off their 3D edges in gmsh_mesh_T106_V3.step): the
    # normal at the node's own foot point, which the verification measures against
    back = faceeval.values(face, uv)
    off = np.linalg.norm(back - points, axis=1)
    tol = 1e-7 * max(face.BoundBox.DiagonalLength, 1e-300)
    # ... or whose (u, v) lies beyond the face's parameter box (a p-curve running on
    # into the surface's extension: 0.002 past v = 1 on a B-spline of gmsh_Solid_56.step,
    # whose normal there was 0.11 deg off the face's own at the node's foot)
    u0, u1, v0, v1 = face.ParameterRange
    S = face.Surface
    # (and their feet are searched from (u, v) clamped into the box: the foot is on the face)
    beyond = np.zeros(len(uv), bool)
    start = uv.copy()
    for k, (lo, hi, periodic) in enumerate(((u0, u1, S.isUPeriodic()), (v0, v1, S.isVPeriodic()))):
        if not periodic:
            slack = 1e-9 * max(abs(hi - lo), 1e-300)
            beyond |= (uv[:, k] < lo - slack) | (uv[:, k] > hi + slack)
            start[:, k] = np.clip(start[:, k], min(lo, hi), max(lo, hi))
    away = np.flatnonzero((off > tol) | beyond)
    ref = reference() if reference is not None and len(away) else None
    feet = ref.feet_from(points[away], start[away, 0], start[away, 1]) if ref is not None else None
    if feet is not None:
        # (OCC's Surface.parameter costs some 3.6 ms a node on a B-spline: 136 of
        # occt_linkrods.step's 183 s went there, its faces' edges off their surfaces)
        u, v, foot = feet
        better = (np.linalg.norm(foot - points[away], axis=1) < off[away]) | beyond[away]
        uv[away[better]] = np.stack([u[better], v[better]], axis=1)
        away = away[:0]
    for k in away:
        try:
            u, v = face.Surface.parameter(FreeCAD.Vector(*points[k]))
        except Exception:     # OCC finding no projection: keep the p-curve's
            continue
        if beyond[k] or (face.valueAt(u, v) - FreeCAD.Vector(*points[k])).Length < off[k]:
            uv[k] = (u, v)
    return _unit(faceeval.normals(face, uv, undefined=lambda u, v: _normal_near(face, u, v)))


def _normal_near(face, u, v):
    """face.normalAt(u, v); where OCC defines none (a pole of a free-form face: "normal
    not defined"), the normal's limit, taken a little way towards the middle of the
    face's parameter range."""
    try:
        n = face.normalAt(u, v)
        return (n.x, n.y, n.z)
    except Exception:
        pass
    u0, u1, v0, v1 = face.ParameterRange
    mu, mv = 0.5 * (u0 + u1), 0.5 * (v0 + v1)
    for step in (1e-7, 1e-5, 1e-3):
        try:
            n = face.normalAt(u + step * (mu - u), v + step * (mv - v))
            return (n.x, n.y, n.z)
        except Exception:
            continue
    raise ValueError("no normal at or near (%g, %g) of the face" % (u, v))


# a pole of a free-form face is a point (no tangent plane) when the normals round it
# spread by more than APEX_SPREAD_DEG from their mean and a quarter of the way in they
# still spread by more than APEX_KEEP of that (a smooth pole's spread shrinks with the
# distance to it: a quarter of it there)
APEX_SPREAD_DEG = 10.0
APEX_KEEP = 0.6
# how far from the pole line to the ring node a ruling's normal at the pole is taken
TIP_SHARE = 1e-3


def apex_poles(face, ids, uv, normals, elements, poles):
    """The pole nodes (among `poles`, node ids) of a free-form face where the surface has
    no normal of its own; ids (n,), uv (n, 2), normals (n, 3) the face's nodes in that
    order, elements its tri and quad connectivity.  The normals of the nodes round a pole
    are compared with those a quarter of the way from the pole to each of them, on the
    face's own (u, v) (towards the nearest point of the pole's degenerate edge).

    Returns {pole: {ring node: its ruling's normal at the pole}}: the face's normal
    TIP_SHARE of the way from the pole line to the ring node (the limit along that
    ruling; the ring node's own normal, taken before, missed it by the profile's turn
    over the first ring: 0.31 deg on every tip patch of models.bullet('ogive'))."""
    ids = np.asarray(ids, np.int64)
    if not len(poles) or not len(ids):
        return {}
    order = np.argsort(ids)
    lines = []                                     # the degenerate edges' p-curves in (u, v)
    for e in face.Edges:
        if e.Degenerated:
            try:
                pc = face.curveOnSurface(e)
            except Exception:
                continue
            if pc is None:
                continue
            a, b = pc[0].value(pc[1]), pc[0].value(pc[2])
            lines.append((np.array([a.x, a.y]), np.array([b.x, b.y])))
    out = {}
    known = set(ids.tolist())
    for p in np.asarray(poles, np.int64).tolist():
        ring = set()
        for conn in elements:
            conn = np.asarray(conn, np.int64)
            if len(conn):
                ring.update(conn[(conn == p).any(axis=1)].ravel().tolist())
        ring.discard(p)
        ring = np.array(sorted(ring & known), np.int64)
        if len(ring) < 3 or not lines:
            continue
        rows = order[np.searchsorted(ids[order], ring)]
        spread = _spread_deg(normals[rows])
        if spread <= APEX_SPREAD_DEG:
            continue
        # each ring node's nearest point on a pole line, then a quarter of the way in
        near, feet = [], []
        for q in uv[rows]:
            best = None
            for a, b in lines:
                d = b - a
                t = 0.0 if not d.dot(d) > 0 else float(np.clip((q - a).dot(d) / d.dot(d), 0.0, 1.0))
                foot = a + t * d
                if best is None or np.linalg.norm(q - foot) < np.linalg.norm(q - best):
                    best = foot
            near.append(best + 0.25 * (q - best))
            feet.append(best + TIP_SHARE * (q - best))
        try:
            inner = np.array([tuple(face.normalAt(float(u), float(v))) for u, v in near])
        except Exception:
            continue
        if _spread_deg(inner) > APEX_KEEP * spread:
            try:
                tip = [tuple(face.normalAt(float(u), float(v))) for u, v in feet]
            except Exception:     # (OCC refusing so near the pole: the ring's own normals)
                tip = normals[rows]
            out[p] = {int(r): _unit(np.array(n, float)) for r, n in zip(ring, tip)}
    return out


def _spread_deg(normals):
    """Largest angle (degrees) of unit normals from their mean direction."""
    mean = _unit(np.asarray(normals, float).sum(axis=0))
    return float(np.degrees(np.arccos(np.clip(np.asarray(normals) @ mean, -1.0, 1.0))).max())


def _apex_pole_normals(conn, normals, at_apex, rulings=None):
    """Corner normals at free-form apex poles (at_apex (E, k) per corner): a collapsed
    quad [P, B, C, P] takes the normal of B's ruling at its first P and C's at its last
    (each ruling its own, as on a cone; rulings {ring node: normal} from apex_poles, B's
    own normal where it has none); any other element the mean of its corners off the
    apex."""
    out = normals.copy()
    k = conn.shape[1]
    off = ~at_apex
    mean = _unit((normals * off[..., None]).sum(axis=1))
    for j in range(k):
        fix = at_apex[:, j]
        if not fix.any():
            continue
        out[fix, j] = mean[fix]
        if k == 4:
            nxt, prv = (j + 1) % k, (j - 1) % k
            collapsed = fix & (conn[:, j] == conn[:, nxt if j == 3 else prv])
            side = nxt if j == 0 else prv
            ok = collapsed & off[:, side]
            out[ok, j] = normals[ok, side]
            for row in np.flatnonzero(ok) if rulings else ():
                ruling = rulings.get(int(conn[row, side]))
                if ruling is not None:
                    out[row, j] = ruling
    return out


def turned_node_normals(face, ids, uv, normals, elements):
    """Node normals of a face that oppose those of every element around them, replaced by
    the normal a little way inside one of those elements (in place); returns how many.
    OCC's normal at a degenerate point (a collapsed corner, a pole) can be the opposite
    one (gmsh_U_Joint_2.stp's cusp corners: see verify.FaceReference._limit_normal); a
    node normal against all its neighbours' turns its patches over there.  ids (n,) the
    face's node ids, uv (n, 2) and normals (n, 3) in that order; elements: its tri and
    quad connectivity (node ids)."""
    ids = np.asarray(ids, np.int64)
    order = np.argsort(ids)
    votes, against = np.zeros(len(ids)), np.zeros(len(ids))
    used = []
    for conn in elements:
        conn = np.asarray(conn, np.int64)
        if not len(conn):
            continue
        rows = order[np.searchsorted(ids[order], conn)]
        n = normals[rows]
        others = n.sum(axis=1, keepdims=True) - n
        opposed = np.einsum("ekd,ekd->ek", n, others) < 0
        np.add.at(votes, rows.ravel(), 1.0)
        np.add.at(against, rows.ravel(), opposed.ravel().astype(float))
        used.append(rows)
    turned = np.flatnonzero((votes > 0) & (against == votes))
    if not len(turned):
        return 0
    # an element of each node (the last block's that holds it)
    element_of = np.full(len(ids), -1, np.int64)
    block_of = np.full(len(ids), -1, np.int64)
    for b, rows in enumerate(used):
        element_of[rows.ravel()] = np.repeat(np.arange(len(rows)), rows.shape[1])
        block_of[rows.ravel()] = b
    fixed = 0
    for k in turned.tolist():
        inside = uv[used[block_of[k]][element_of[k]]].mean(axis=0)
        for step in (1e-6, 1e-4, 1e-2):
            try:
                n = face.normalAt(*(uv[k] + step * (inside - uv[k])))
            except Exception:
                continue
            n = np.array((n.x, n.y, n.z))
            if np.dot(n, normals[k]) < 0:
                normals[k] = n / max(np.linalg.norm(n), 1e-300)
                fixed += 1
            break
    return fixed


def _apex_fix(surface, nodes, conn, normals, size):
    """Corner normals at a cone apex, where the cone has none.

    A collapsed quad [P, B, C, P] (how apex elements are built, see pipeline) gives each
    apex corner the normal of its ruling's other end (B, resp. C): the cone normal is
    constant along a generator, so both rulings stay straight and the patch is the exact
    ruled sector up to the arc error.  A triangle at the apex takes the generator normal
    through its centroid (an approximation the verification then measures)."""
    if not isinstance(surface, Cone) or not len(conn):
        return normals
    _, rho, _ = surface._cyl_coords(nodes[conn])
    at_apex = rho < 1e-9 * size
    if not at_apex.any():
        return normals
    out = normals.copy()
    k = conn.shape[1]
    n_centroid = surface.normal(nodes[conn].mean(axis=1))
    for j in range(k):
        fix = at_apex[:, j]
        if not fix.any():
            continue
        if k == 4:
            nxt, prv = (j + 1) % k, (j - 1) % k
            neighbour = np.where(~at_apex[:, nxt], conn[:, nxt], conn[:, prv])
            has = ~at_apex[:, nxt] | ~at_apex[:, prv]
            ruled = surface.normal(nodes[neighbour])
            out[fix & has, j] = ruled[fix & has]
            out[fix & ~has, j] = n_centroid[fix & ~has]
        else:
            out[fix, j] = n_centroid[fix]
    return out


def _mesh_edges(built, n_nodes):
    """Every patch side of the built blocks, grouped by mesh edge: where (U, 3) rows of
    (block, patch, edge slot) and group (U,) the undirected mesh edge of each row, with
    the group count; the collapsed side of an apex quad [P, B, C, P] is a point and left out."""
    codes, where = [], []
    for b, (kind, conn, _, c, _) in enumerate(built):
        pairs = TRI_EDGES if kind == "tri" else QUAD_EDGES
        for e, (i, j) in enumerate(pairs):
            lo, hi = np.minimum(conn[:, i], conn[:, j]), np.maximum(conn[:, i], conn[:, j])
            real = np.flatnonzero(lo != hi)
            codes.append(lo[real].astype(np.int64) * n_nodes + hi[real])
            where.append(np.column_stack([np.full(len(real), b), real, np.full(len(real), e)]))
    if not codes:
        return np.zeros((0, 3), np.int64), np.zeros(0, np.int64), 0
    _, group = np.unique(np.concatenate(codes), return_inverse=True)
    group = group.ravel()
    return np.concatenate(where), group, int(group.max(initial=-1)) + 1


def _average_shared_curves(built, edges, size):
    """Mesh edges whose patches still disagree on their curve get the mean of their c
    (modified in place), so the surface stays watertight; returns how many there were.
    The joins make shared edges identical where a mesh edge runs along its CAD edge's
    nodes; on the housing top three mesh edges between faces did not (gaps up to 1.3 mm
    on a 5 mm chord), and verification measures what the mean does to each face."""
    where, group, n_groups = edges
    if not n_groups:
        return 0
    cs = _gather(built, where)
    counts = np.bincount(group, minlength=n_groups)
    mean = np.zeros((n_groups, 3))
    np.add.at(mean, group, cs)
    mean /= counts[:, None]
    spread = np.zeros(n_groups)
    np.maximum.at(spread, group, np.abs(cs - mean[group]).max(axis=1))
    bad = (counts > 1) & (spread > 1e-12 * size)
    if not bad.any():
        return 0
    rows = np.flatnonzero(bad[group])
    _scatter(built, where[rows], mean[group[rows]])
    return int(bad.sum())


def _gather(built, where):
    """c of the rows (block, patch, edge slot) of where, (U, 3)."""
    out = np.empty((len(where), 3))
    for b in np.unique(where[:, 0]):
        rows = where[:, 0] == b
        out[rows] = built[b][3][where[rows, 1], where[rows, 2]]
    return out


def _scatter(built, where, values):
    for b in np.unique(where[:, 0]):
        rows = where[:, 0] == b
        built[b][3][where[rows, 1], where[rows, 2]] = values[rows]


# halvings of a folding patch's curves before they are made straight
STRAIGHTEN_STEPS = 6


def _straighten_folds(built, edges, nodes, faces=None, fixed=None):
    """Patches that fold because of their curves (core.nagata: a corner whose edge curves
    cross over each other, inverted_corners; or a normal against the corners' inside the
    patch, folded_inside) get the c of those edges (every edge of a patch folded inside)
    halved, on every patch sharing them (so the surface stays watertight), until none
    folds, and 0 (straight edges) after STRAIGHTEN_STEPS halvings.  Each pass checks
    only the patches touching what the last one changed; faces: the faces whose patches
    are checked (None: all; the edges changed are changed on their neighbours too);
    fixed: a mask over the groups of edges that keep their curves.
    Returns the mesh edges changed (a mask over the groups of edges)."""
    from core.nagata import QuadPatches, TriPatches, folded_inside, inverted_corners
    where, group, n_groups = edges
    if not n_groups:
        return np.zeros(0, bool)
    # the mesh edge of each (patch, edge slot) of each block; -1 for a collapsed side;
    # the patches checked; the two edge slots at each corner
    slot_groups, eligible, at_corner = [], [], []
    for b, (kind, conn, _, _, owner) in enumerate(built):
        pairs = TRI_EDGES if kind == "tri" else QUAD_EDGES
        g = np.full((len(conn), len(pairs)), -1, np.int64)
        rows = where[:, 0] == b
        g[where[rows, 1], where[rows, 2]] = group[rows]
        slot_groups.append(g)
        eligible.append(np.ones(len(conn), bool) if faces is None else np.isin(owner, list(faces)))
        at_corner.append(np.array([[e for e, pair in enumerate(pairs) if v in pair]
                                   for v in range(conn.shape[1])], np.int64))
    changed = np.zeros(n_groups, bool)
    touched = None                       # mesh edges changed by the last pass
    for step in range(STRAIGHTEN_STEPS + 1):
        marked = np.zeros(n_groups, bool)
        for b, (kind, conn, normals, c, _) in enumerate(built):
            if not len(conn):
                continue
            g = slot_groups[b]
            look = np.flatnonzero(eligible[b] if touched is None else
                                  eligible[b] & (touched[g] & (g >= 0)).any(axis=1))
            if not len(look):
                continue
            pairs = TRI_EDGES if kind == "tri" else QUAD_EDGES
            x, cl, nl = nodes[conn[look]], c[look], normals[look]
            corner = inverted_corners(x, cl, nl, pairs)
            p, v = np.nonzero(corner)
            for pick in (0, 1):
                gg = g[look[p], at_corner[b][v, pick]]
                marked[gg[gg >= 0]] = True
            cls = TriPatches if kind == "tri" else QuadPatches
            inside = folded_inside(cls(x, cl, nl))
            gg = g[look[inside]].ravel()
            marked[gg[gg >= 0]] = True
        if fixed is not None:
            marked &= ~fixed
        rows = np.flatnonzero(marked[group])
        values = _gather(built, where[rows])
        # (straight edges are left out: nothing to halve)
        curved = np.zeros(n_groups, bool)
        curved[group[rows[np.abs(values).max(axis=1) > 0]]] = True
        keep = curved[group[rows]]
        if not keep.any():
            break
        factor = 0.5 if step < STRAIGHTEN_STEPS else 0.0
        _scatter(built, where[rows[keep]], factor * values[keep])
        changed |= curved
        touched = curved
    return changed


def straighten_cusp_sides(model, cusp_nodes, faces):
    """The sides at P of the collapsed quads [P, B, C, P] of `faces` whose P is a cusp
    corner (cusp_nodes: node numbers) made straight, on every patch sharing them (so the
    surface stays watertight), in place; returns how many mesh edges changed and {kind:
    bool mask over the block's patches} of the patches whose curves changed.  Both sides
    follow their CAD edges, which leave P along one tangent, so the patch has no normal
    at P and turns by tens of degrees near it (65 deg on a cylinder of gmsh_model1.igs);
    straight, they leave P along their chords, and the element there is the flat
    triangle P, B, C (1.1 deg for that 32 mm element, falling with its size)."""
    built = [(kind, b["conn"], b["normals"], b["c"], b["face"]) for kind, b in model.blocks.items()
             if len(b["conn"])]
    where, group, n_groups = _mesh_edges(built, len(model.nodes))
    patches = {kind: np.zeros(len(b["conn"]), bool) for kind, b in model.blocks.items()}
    q = model.blocks["quad"]
    if not len(q["conn"]) or not n_groups:
        return 0, patches
    conn = q["conn"]
    mine = (conn[:, 0] == conn[:, 3]) & np.isin(conn[:, 0], list(cusp_nodes)) & \
        np.isin(q["face"], list(faces))
    if not mine.any():
        return 0, patches
    # the mesh edges of their sides P-B and C-P (slots 0 and 2), and every side on them
    qb = next(b for b, (kind, *_) in enumerate(built) if kind == "quad")
    mine = np.flatnonzero(mine)
    at_p = (where[:, 0] == qb) & np.isin(where[:, 1], mine) & np.isin(where[:, 2], (0, 2))
    hit = np.isin(group, group[at_p])
    values = _gather(built, where[hit])
    curved = np.abs(values).max(axis=1) > 0 if len(values) else np.zeros(0, bool)
    if not curved.any():
        return 0, patches
    rows = where[hit][curved]
    _scatter(built, rows, np.zeros((len(rows), 3)))
    for b, (kind, _, _, _, _) in enumerate(built):
        patches[kind][rows[rows[:, 0] == b, 1]] = True
    return int(len(np.unique(group[np.flatnonzero(hit)[curved]]))), patches


def _facet_tilts(x, tri, normals):
    """Angles (T,) in degrees between each triangle's plane and the mean of its nodes'
    normals (normals (N, 3) at the nodes x), and the planes' normals (T, 3)."""
    p = x[tri]
    facet = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    return angle_deg(facet, normals[tri].sum(axis=1)), facet


def flip_tilted_triangles(x, tri, normals, tilt_deg=FLIP_TILT_DEG, rounds=4):
    """Triangles tri (T, 3) of one face over nodes x (N, 3) whose plane is over tilt_deg
    off their nodes' normals (normals (N, 3)) get their longest side flipped with the
    triangle beside it, where the new side is the shorter, both new triangles turn the
    way the normals do and the larger tilt of the pair falls.  Such a triangle has three
    nodes nearly on a line: a patch on it has no tangent plane of its own, and its
    normal is its quadratic terms' alone (B-spline faces of a part laid out in a skewed
    parameter plane: corners of 152 to 176 deg, patches 26 to 80 deg off the CAD
    normal).  Like boundary.fix_ears's swaps, in 3D.  Returns the new tri (a copy) and
    how many sides were flipped."""
    tri = np.array(tri, np.int64).reshape(-1, 3)
    flips = 0
    for _ in range(rounds):
        if not len(tri):
            break
        tilt, _ = _facet_tilts(x, tri, normals)
        bad = np.flatnonzero(tilt > tilt_deg)
        if not len(bad):
            break
        sides = {}
        for t, (i, j, k) in enumerate(tri.tolist()):
            for a, b in ((i, j), (j, k), (k, i)):
                sides.setdefault((min(a, b), max(a, b)), []).append(t)
        used = set()
        for t in bad[np.argsort(-tilt[bad])].tolist():
            p = x[tri[t]]
            k = int(np.argmax(np.linalg.norm(p[[1, 2, 0]] - p[[2, 0, 1]], axis=1)))
            c, a, b = tri[t, k], tri[t, (k + 1) % 3], tri[t, (k + 2) % 3]   # t is (a, b, c)
            across = [s for s in sides.get((min(a, b), max(a, b)), ()) if s != t]
            if len(across) != 1 or t in used or across[0] in used:
                continue                   # a boundary side, or one changed this round
            s = across[0]
            d = next(int(v) for v in tri[s] if v != a and v != b)
            if d == c or (min(c, d), max(c, d)) in sides:
                continue
            if np.linalg.norm(x[c] - x[d]) >= np.linalg.norm(x[a] - x[b]):
                continue                   # (a longer side spans more of the surface's turn)
            new = np.array([[c, a, d], [d, b, c]], np.int64)
            new_tilt, facet = _facet_tilts(x, new, normals)
            if (np.einsum("ij,ij->i", facet, normals[new].sum(axis=1)) <= 0.0).any():
                continue                   # one turns over: the quad (a, d, b, c) is not convex
            if new_tilt.max() >= max(tilt[t], tilt[s]):
                continue
            tri[t], tri[s] = new
            used.update((t, s))
            flips += 1
        if not used:
            break
    return tri, flips


def split_inverted_quads(model, faces):
    """Quads of `faces` with an inverted corner (core.nagata.inverted_corners: a free
    mesh's quad with two sides along one smooth curved CAD edge, whose curves run
    straight on through the node between them) become two triangles, cut along the
    diagonal from that corner, in place.  The sides keep their curves, so the
    neighbours' patches do not change; the diagonal takes the normal-based curve.
    Returns the rows of the quads split (in the quads' block as it was); their triangles
    are appended to the triangles' block.  (Straightening those sides instead changed the
    cylinders beside a plane of gmsh_model1.igs, and put them out of tolerance.)"""
    from core.nagata import inverted_corners
    q = model.blocks["quad"]
    rows = np.flatnonzero(np.isin(q["face"], list(faces)))
    if not len(rows):
        return rows
    conn, c, normals = q["conn"][rows], q["c"][rows], q["normals"][rows]
    # a collapsed quad [P, B, C, P] is an apex's or a cusp's: left as it is
    open_ = (conn[:, 0] != conn[:, 3]) & (conn[:, 0] != conn[:, 1]) & \
        (conn[:, 1] != conn[:, 2]) & (conn[:, 2] != conn[:, 3])
    corner = inverted_corners(model.nodes[conn], c, normals, QUAD_EDGES) & open_[:, None]
    bad = corner.any(axis=1)
    if not bad.any():
        return rows[:0]
    k = np.argmax(corner[bad], axis=1)
    conn, c, normals, rows = conn[bad], c[bad], normals[bad], rows[bad]
    slot = np.zeros((4, 4), np.int64)          # the quad's c slot of each side
    for e, (i, j) in enumerate(QUAD_EDGES):
        slot[i, j] = slot[j, i] = e
    r = np.arange(len(k))
    tri_conn, tri_c, tri_n = [], [], []
    for offsets in ((0, 1, 2), (0, 2, 3)):
        v = (k[:, None] + np.array(offsets)[None]) % 4          # (S, 3) quad corners
        tc = np.empty((len(k), 3, 3))
        for e, (i, j) in enumerate(TRI_EDGES):
            a, b = v[:, i], v[:, j]
            diagonal = (a - b) % 2 == 0
            tc[:, e] = c[r, slot[a, b]]
            if diagonal.any():
                d = np.flatnonzero(diagonal)
                x = model.nodes[conn[d[:, None], np.stack([a[d], b[d]], axis=1)]]
                tc[d, e] = normal_edge_c(x[:, 0], x[:, 1], normals[d, a[d]], normals[d, b[d]])
        tri_conn.append(conn[r[:, None], v])
        tri_n.append(normals[r[:, None], v])
        tri_c.append(tc)
    face = q["face"][rows]
    keep = np.ones(len(q["conn"]), bool)
    keep[rows] = False
    for key in ("conn", "normals", "c", "face"):
        q[key] = q[key][keep]
    model.add_patches("tri", np.concatenate(tri_conn), np.concatenate(tri_n), np.concatenate(tri_c),
                      np.concatenate([face, face]))
    return rows


def straighten_folds(model, faces=None, keep=()):
    """_straighten_folds on a built model, in place (its c arrays); returns how many mesh
    edges were changed and {kind: bool mask over the block's patches} of the patches
    whose curves changed; faces: the faces whose patches are checked (those measured
    folded: the checks alone also flag sound corners, where a grid's boundary runs
    straight on); keep: faces whose patches keep their curves (neighbours that
    straightening put out of tolerance, see conversion.checking.Checking.straighten).  A
    last resort, run on the model that is written: while passes remain, a face that
    folds is meshed again (another route, finer), which keeps its neighbours' curves;
    straightening changes theirs too (a coarse quarter disc's fold fixed this way cost
    the sphere beside it 1.4 -> 11 deg)."""
    built = [(kind, b["conn"], b["normals"], b["c"], b["face"]) for kind, b in model.blocks.items()
             if len(b["conn"])]
    edges = _mesh_edges(built, len(model.nodes))
    where, group, n_groups = edges
    fixed = None
    if keep:
        fixed = np.zeros(n_groups, bool)
        for b, (_, _, _, _, owner) in enumerate(built):
            rows = where[:, 0] == b
            mine = np.isin(owner[where[rows, 1]], list(keep))
            fixed[group[rows][mine]] = True
    changed = _straighten_folds(built, edges, model.nodes, faces, fixed)
    patches = {kind: np.zeros(len(conn), bool) for kind, conn, _, _, _ in built}
    rows = np.flatnonzero(changed[group]) if len(changed) else np.zeros(0, np.int64)
    for b, (kind, _, _, _, _) in enumerate(built):
        mine = rows[where[rows, 0] == b]
        patches[kind][where[mine, 1]] = True
    return int(changed.sum()), patches


class Assembly:
    """Per-face node normals and elements; resolves shared-edge curves and builds the model."""

    def __init__(self, nodes, size):
        self.nodes = np.asarray(nodes, dtype=float)
        self.size = float(size)
        self.faces = {}          # face index -> dict(ids, normals, tri, quad, surface)
        self.edge_tangents = {}  # (a, b) with a < b -> (t_a, t_b) for mesh edges on sharp CAD edges
        self.straight_edges = set()   # (a, b) with a < b: mesh edges with c = 0

    def add_face(self, face_index, node_ids, normals, tri, quad, surface=None, apex_nodes=()):
        """node_ids (n,) the face's nodes, normals (n, 3) its oriented normals there;
        tri (T, 3) / quad (Q, 4) counter-clockwise about those normals; apex_nodes: the
        free-form face's poles without a normal (apex_poles: with a dict, also its ring
        nodes' ruling normals)."""
        rulings = {}
        for ring in (apex_nodes.values() if isinstance(apex_nodes, dict) else ()):
            rulings.update(ring)
        order = np.argsort(node_ids)
        self.faces[int(face_index)] = {
            "ids": np.asarray(node_ids, np.int64)[order],
            "normals": np.asarray(normals, float)[order],
            "tri": np.asarray(tri, np.int64).reshape(-1, 3),
            "quad": np.asarray(quad, np.int64).reshape(-1, 4),
            "surface": surface,
            "apex": np.array(sorted(apex_nodes), np.int64), "rulings": rulings}

    def _rows(self, face, node_ids):
        f = self.faces[face]
        rows = np.searchsorted(f["ids"], node_ids)
        rows = np.clip(rows, 0, len(f["ids"]) - 1)
        if not np.array_equal(f["ids"][rows], node_ids):
            raise ValueError("face %d lacks some nodes of its own boundary" % face)
        return rows

    def node_normals(self, face, node_ids):
        """The normals (n, 3) a face added gives its nodes node_ids (n,)."""
        return self.faces[face]["normals"][self._rows(face, np.asarray(node_ids, np.int64))]

    def join_smooth_edge(self, node_ids, face_a, face_b, smooth_deg):
        """Average the normals of two faces at the nodes of their common CAD edge when
        they agree within smooth_deg (a tangent edge). Returns the largest angle found;
        the edge is smooth (and averaged) when that is below smooth_deg."""
        node_ids = np.asarray(node_ids, np.int64)
        ra, rb = self._rows(face_a, node_ids), self._rows(face_b, node_ids)
        na, nb = self.faces[face_a]["normals"][ra], self.faces[face_b]["normals"][rb]
        worst = float(angle_deg(na, nb).max(initial=0.0))
        if worst < smooth_deg:
            # a plane keeps its own normal: its interior edges are straight only if all its
            # normals are identical, and a Nagata curve between normals a mere 1e-7 rad
            # apart can bulge by its own length (a file's tangent fillet is rarely exact)
            if isinstance(self.faces[face_a]["surface"], Plane):
                shared = na
            elif isinstance(self.faces[face_b]["surface"], Plane):
                shared = nb
            else:
                shared = _unit(na + nb)
            self.faces[face_a]["normals"][ra] = shared
            self.faces[face_b]["normals"][rb] = shared
        return worst

    def set_sharp_edge(self, a, b, ta, tb):
        if a > b:
            a, b, ta, tb = b, a, tb, ta
        self.edge_tangents[(int(a), int(b))] = (np.asarray(ta, float), np.asarray(tb, float))

    def set_straight_edge(self, a, b):
        """Mesh edge a-b gets c = 0 (a straight curve) on both sides."""
        self.straight_edges.add((int(min(a, b)), int(max(a, b))))

    def corner_normals(self, face, conn):
        f = self.faces[face]
        normals = f["normals"][self._rows(face, conn.ravel())].reshape(conn.shape + (3,))
        if len(f["apex"]):
            return _apex_pole_normals(conn, normals, np.isin(conn, f["apex"]), f["rulings"])
        return _apex_fix(f["surface"], self.nodes, conn, normals, self.size)

    def build(self, source="", tolerance=None, faces=None, flip=False):
        """Compute every c (canonical direction, shared edges identical) and the model.
        flip: normals reversed and node order mirrored, so the patches face the other way."""
        model = ContactModel(self.nodes, source=source, tolerance=tolerance, faces=faces)
        built = []
        for kind in ("tri", "quad"):
            conns, normals, owner = [], [], []
            for index in sorted(self.faces):
                conn = self.faces[index][kind]
                if len(conn):
                    conns.append(conn)
                    normals.append(self.corner_normals(index, conn))
                    owner.append(np.full(len(conn), index))
            if not conns:
                continue
            conn, normals, owner = np.concatenate(conns), np.concatenate(normals), np.concatenate(owner)
            if flip:
                # mirror the cyclic order keeping node 1: (1,2,3) -> (1,3,2), (1,2,3,4) -> (1,4,3,2)
                mirror = [0, 2, 1] if kind == "tri" else [0, 3, 2, 1]
                conn, normals = conn[:, mirror], -normals[:, mirror]
            pairs = TRI_EDGES if kind == "tri" else QUAD_EDGES
            c = np.empty(normals.shape)
            for e, (i, j) in enumerate(pairs):
                c[:, e] = self._edge_c(conn[:, i], conn[:, j], normals[:, i], normals[:, j])
            built.append((kind, conn, normals, c, owner))
        edges = _mesh_edges(built, len(self.nodes))
        self.averaged_edges = _average_shared_curves(built, edges, self.size)
        for kind, conn, normals, c, owner in built:
            model.add_patches(kind, conn, normals, c, owner)
        return model
    def _edge_c(self, a, b, na, nb):
        # canonical direction: lower node id first (the curve's c is direction-independent,
        # computing it one way makes shared edges bit-identical)
        swap = a > b
        lo = np.where(swap, b, a)
        hi = np.where(swap, a, b)
        n_lo = np.where(swap[:, None], nb, na)
        n_hi = np.where(swap[:, None], na, nb)
        x = self.nodes
        c = normal_edge_c(x[lo], x[hi], n_lo, n_hi)
        # mesh edges as one integer each, to look the special ones up without a loop
        code = lo.astype(np.int64) * len(x) + hi
        if self.edge_tangents:
            keys = np.array(list(self.edge_tangents), np.int64).reshape(-1, 2)
            order = np.argsort(keys[:, 0] * len(x) + keys[:, 1])
            sorted_codes = (keys[:, 0] * len(x) + keys[:, 1])[order]
            pos = np.clip(np.searchsorted(sorted_codes, code), 0, len(sorted_codes) - 1)
            idx = np.flatnonzero(sorted_codes[pos] == code)
            if len(idx):
                tangents = np.array(list(self.edge_tangents.values()))[order]     # (m, 2, 3)
                t = tangents[pos[idx]]
                d = x[hi[idx]] - x[lo[idx]]
                t0 = t[:, 0] * np.sign(np.einsum("ij,ij->i", t[:, 0], d))[:, None]
                t1 = t[:, 1] * np.sign(np.einsum("ij,ij->i", t[:, 1], d))[:, None]
                c[idx] = tangent_edge_c(x[lo[idx]], x[hi[idx]], t0, t1)
        if self.straight_edges:
            keys = np.array(list(self.straight_edges), np.int64).reshape(-1, 2)
            c[np.isin(code, keys[:, 0] * len(x) + keys[:, 1])] = 0.0
        return c
