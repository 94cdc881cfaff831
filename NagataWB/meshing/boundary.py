# SPDX-License-Identifier: LGPL-2.1-or-later
"""The CAD edges discretised once for the whole shape, and each face's boundary as loops
of those nodes in the face's own (u, v).

Every face is then meshed on its own with its boundary nodes fixed (see mesher), so the
shared boundaries conform by construction and one face's trouble stays with that face.

    nodes, edge_ids, edge_params = discretise_edges(shape, counts)
    loops = face_loops(face, edge_slot, edge_ids, edge_params)   # [Loop], outer wire first
"""
import math
from dataclasses import dataclass

import numpy as np


PROFILE_SAMPLES = 513     # arc lengths a spacing profile is resampled at (graded_lengths)


def _density_integral(s, density):
    return np.concatenate([[0.0], np.cumsum(0.5 * (density[1:] + density[:-1]) * np.diff(s))])


def graded_lengths(length, n, profile):
    """n+1 arc lengths from 0 to length whose spacing follows profile = (arc lengths,
    target spacings[, bound]): equal steps of the integral of 1 / spacing.  A profile
    whose spacings are a bound (a graded plane's quality: no coarser than this, and
    bound True) spends the nodes it has over what it asks where it is coarsest: the
    spacing is min(profile, H), H such that the integral is n.  Scaled down all along
    instead, a plane's grading (fine at the corners, as long as the face in the middle)
    left segments of 3.4 on a cylinder of radius 1 beside it, whose 157 nodes asked for
    0.31, and triangles across its whole quarter that missed by 7 deg.  Other profiles
    (the curvature's along a profile or a grid's line) are scaled: a refined face asks
    its grading finer all along."""
    s, h = (np.asarray(a, float) for a in profile[:2])
    bound = len(profile) > 2 and bool(profile[2])
    if len(s) >= 2 and s[-1] > s[0]:
        # (the spacing interpolated linearly and 1 / spacing integrated on a fine grid:
        # a profile's own samples may be coarse.  On them, gmsh_mesh_T106_V3.step's
        # grids took 5 643 patches, worst 0.236 deg, against 5 218 and 0.199)
        t = np.linspace(s[0], s[-1], PROFILE_SAMPLES)
        s, h = t, np.interp(t, s, h)
    h = np.maximum(h, 1e-300)
    cumulative = _density_integral(s, 1.0 / h)
    if not cumulative[-1] > 0:
        return np.linspace(0.0, length, n + 1)
    if bound and n > cumulative[-1] * (1.0 + 1e-9):
        lo, hi = 0.0, float(h.max())          # the integral falls as H grows
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            if mid > 0 and _density_integral(s, 1.0 / np.minimum(h, mid))[-1] > n:
                lo = mid
            else:
                hi = mid
        cumulative = _density_integral(s, 1.0 / np.minimum(h, max(hi, 1e-300)))
    out = np.interp(np.linspace(0.0, cumulative[-1], n + 1), cumulative, s)
    out[0], out[-1] = 0.0, length
    return out


def discretise_edges(shape, counts, index_of, profiles=None):
    """Global nodes of the CAD vertices and edges.

    counts {edge: elements}; index_of(edge) -> its EdgeN.  Returns (nodes (N, 3),
    edge_ids {edge: node ids (n+1) in the edge's parameter order}, edge_params {edge:
    parameters of those nodes}).  Nodes are equally spaced in arc length, or graded as
    profiles {edge: (arc lengths, target spacings[, bound])} asks (graded_lengths); a
    degenerate edge (a pole) is its vertex repeated n+1 times."""
    profiles = profiles or {}
    vertex_ids = {}
    points = []
    for v in shape.Vertexes:
        vertex_ids.setdefault(v.hashCode(), []).append((v, len(points)))
        points.append(tuple(v.Point))

    def vertex_of(vertex):
        for v, k in vertex_ids.get(vertex.hashCode(), ()):
            if v.isSame(vertex):
                return k
        vertex_ids.setdefault(vertex.hashCode(), []).append((vertex, len(points)))
        points.append(tuple(vertex.Point))
        return len(points) - 1

    edge_ids, edge_params = {}, {}
    for ei, edge in enumerate(shape.Edges, start=1):
        n = int(counts.get(ei, 1))
        t0, t1 = edge.FirstParameter, edge.LastParameter
        vs = edge.Vertexes
        first = vertex_of(vs[0])
        last = vertex_of(vs[-1]) if len(vs) > 1 else first
        if edge.Degenerated:
            edge_ids[ei] = np.full(n + 1, first, np.int64)
            edge_params[ei] = np.linspace(t0, t1, n + 1)
            continue
        # (the first vertex of an edge is at its first parameter, also on reversed edges)
        if (np.array(points[first]) - np.array(tuple(edge.valueAt(t0)))).dot(
                np.array(points[first]) - np.array(tuple(edge.valueAt(t0)))) > \
                (np.array(points[last]) - np.array(tuple(edge.valueAt(t0)))).dot(
                np.array(points[last]) - np.array(tuple(edge.valueAt(t0)))):
            first, last = last, first
        length = edge.Length
        at = graded_lengths(length, n, profiles[ei]) if ei in profiles else length * np.arange(n + 1) / n
        params = [t0] + [edge.getParameterByLength(float(a)) for a in at[1:-1]] + [t1]
        ids = [first]
        for t in params[1:-1]:
            ids.append(len(points))
            points.append(tuple(edge.valueAt(t)))
        ids.append(last)
        edge_ids[ei] = np.array(ids, np.int64)
        edge_params[ei] = np.array(params, float)
    return np.array(points, float).reshape(-1, 3), edge_ids, edge_params


@dataclass
class Side:
    edge: int              # EdgeN
    ids: np.ndarray        # global node ids in the wire's direction
    uv: np.ndarray         # (n+1, 2) on this face, same order
    degenerate: bool


@dataclass
class Loop:
    sides: list            # [Side] in the wire's order

    def ids(self):
        """Node ids round the loop, each corner once."""
        return np.concatenate([s.ids[:-1] for s in self.sides])

    def uv(self):
        return np.concatenate([s.uv[:-1] for s in self.sides])


class BoundaryError(ValueError):
    """A face's boundary cannot be laid out in its parameter plane."""


def face_loops(face, index_of, edge_ids, edge_params, check_uv=True):
    """The face's wires (outer first) as Loops of global nodes with their (u, v) from the
    edges' curves on the face (p-curves: a seam's two uses get their two u, a pole its
    segment of the parameter plane).  Raises BoundaryError when a wire does not close in
    (u, v) or OCC gives no p-curve; check_uv=False: only its nodes must close (for a
    caller that lays the loops out by their 3D nodes, mesher's flat route)."""
    outer = face.OuterWire
    wires = [outer] + [w for w in face.Wires if not w.isSame(outer)]
    loops = []
    for w in wires:
        try:
            edges = w.OrderedEdges
        except Exception as exc:        # a wire OCC cannot order
            raise BoundaryError("wire cannot be ordered (%s)" % str(exc).strip()) from None
        if not edges:
            # (a crack: OCC orders none of the wire's edges)
            raise BoundaryError("a wire of %d edges that OCC cannot put in order" % len(w.Edges))
        sides = []
        for e in edges:
            ei = index_of(e)
            ids = edge_ids[ei]
            params = edge_params[ei]
            pc = face.curveOnSurface(e)
            if pc is None:
                raise BoundaryError("edge %d has no curve on the face" % ei)
            curve = pc[0]
            uv = np.array([_xy(curve.value(float(t))) for t in params])
            if e.Orientation == "Reversed":
                ids, uv = ids[::-1], uv[::-1]
            sides.append(Side(ei, ids.copy(), uv, bool(e.Degenerated)))
        _close(sides, face, check_uv)
        loops.append(Loop(sides))
    _same_period(loops, face)
    return loops


def _same_period(loops, face):
    """Inner wires' p-curves of a periodic surface may lie a period away from the outer
    wire's: shift each so that it starts within the outer wire's range."""
    s = face.Surface
    outer = loops[0].uv()
    for axis, periodic in ((0, s.isUPeriodic()), (1, s.isVPeriodic())):
        if not periodic:
            continue
        period = s.UPeriod() if axis == 0 else s.VPeriod()
        lo = outer[:, axis].min()
        for lp in loops[1:]:
            shift = period * np.floor((lp.uv()[:, axis].mean() - lo) / period)
            if shift:
                for side in lp.sides:
                    side.uv[:, axis] -= shift


# consecutive p-curves that miss each other by at most this share of the shorter of
# their sides (in u, v) are joined at the gap's middle, bent to it over BLEND_GAPS gaps
SNAP_SHARE = 0.1
BLEND_GAPS = 5.0


def _arc(side):
    """Arc lengths of the side's (u, v) points from its first."""
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(side.uv, axis=0), axis=1))])


def _uv_length(side):
    return float(_arc(side)[-1])


def _bend(side, end, target, stretch):
    """Move the side's point at `end` (0 or -1) to target, the points beside it by a share
    falling linearly to zero at arc length `stretch` from it (its shape elsewhere kept)."""
    along = _arc(side)
    if end == -1:
        along = along[-1] - along
    weight = np.clip(1.0 - along / max(stretch, 1e-300), 0.0, 1.0)
    side.uv = side.uv + weight[:, None] * (target - side.uv[end])[None, :]


def _close(sides, face, check_uv=True):
    """Check that consecutive sides meet in (u, v), shifting whole periods where a
    periodic surface's p-curves disagree by one and closing gaps small against both sides."""
    s = face.Surface
    periods = (s.UPeriod() if s.isUPeriodic() else 0.0, s.VPeriod() if s.isVPeriodic() else 0.0)
    u0, u1, v0, v1 = face.ParameterRange
    scale = max(abs(u1 - u0), abs(v1 - v0), 1e-300)
    for k in range(1, len(sides)):
        gap = sides[k - 1].uv[-1] - sides[k].uv[0]
        for axis in (0, 1):
            if periods[axis] > 0:
                shift = periods[axis] * round(gap[axis] / periods[axis])
                sides[k].uv[:, axis] += shift
    for k in range(len(sides)):
        a, b = sides[k - 1], sides[k]
        gap = np.abs(a.uv[-1] - b.uv[0]).max()
        if gap > 1e-5 * scale and check_uv:
            # p-curves written to a looser tolerance than their shared vertex (0.0004 on a
            # 0.02-long side of a face of gmsh_917_fusee.stp, which was left unmeshed): a
            # gap small against both sides is closed at its middle, each side bent
            # towards it over a stretch BLEND_GAPS times the gap
            distance = np.linalg.norm(a.uv[-1] - b.uv[0])
            if distance > SNAP_SHARE * min(_uv_length(a), _uv_length(b)):
                raise BoundaryError("edges %d and %d do not meet in the face's parameters "
                                    "(gap %.3g)" % (a.edge, b.edge, gap))
            middle = 0.5 * (a.uv[-1] + b.uv[0])
            _bend(b, 0, middle, BLEND_GAPS * distance)
            _bend(a, -1, middle, BLEND_GAPS * distance)
        if a.ids[-1] != b.ids[0]:
            raise BoundaryError("edges %d and %d do not share their vertex" % (a.edge, b.edge))


def _parameter_speeds(face):
    """speed(u, v) -> (|S_u|, |S_v|) of the face's surface by central differences
    (FreeCAD 0.20's surfaces have no getD1); raises what OCC raises off the surface."""
    s = face.Surface
    u0, u1, v0, v1 = face.ParameterRange
    hu = 1e-6 * max(abs(u1 - u0), 1e-12)
    hv = 1e-6 * max(abs(v1 - v0), 1e-12)

    def speed(u, v):
        pu = np.array(tuple(s.value(u + hu, v))) - np.array(tuple(s.value(u - hu, v)))
        pv = np.array(tuple(s.value(u, v + hv))) - np.array(tuple(s.value(u, v - hv)))
        return float(np.linalg.norm(pu)) / (2 * hu), float(np.linalg.norm(pv)) / (2 * hv)
    return speed


def metric_scales(face, uv):
    """(su, sv): median lengths per unit u and v over the given parameter points, so that
    (su u, sv v) is a plane where the face's elements keep roughly their shape (central
    differences of the surface: FreeCAD 0.20's surfaces have no getD1)."""
    speed = _parameter_speeds(face)
    du, dv = [], []
    for u, v in uv[:: max(1, len(uv) // 24)]:
        try:
            a, b = speed(float(u), float(v))
        except Exception:
            continue
        du.append(a)
        dv.append(b)
    su = float(np.median(du)) if du else 1.0
    sv = float(np.median(dv)) if dv else 1.0
    # a pole or apex has zero length per unit there: keep the plane from collapsing
    big = max(su, sv, 1e-300)
    return max(su, 1e-3 * big), max(sv, 1e-3 * big)


def plane_size_map(face, size_map, su, sv, uv_near):
    """A 3D size map ([x, y, z, h] rows at points of the face) as sizes in the plane
    (su u, sv v): [[su u, sv v, 0, h'], ...] at the points' (u, v), h' the size whose
    image on the face is at most h along both u and v there (the plane's lengths are
    the face's only where its speeds are su and sv).  A periodic parameter is taken in
    the period nearest the median of uv_near (the face's boundary (u, v)).  Points that
    do not project are left out."""
    import FreeCAD
    S = face.Surface
    centre = np.median(np.asarray(uv_near, float), axis=0)
    speed = _parameter_speeds(face)
    periods = (S.UPeriod() if S.isUPeriodic() else None, S.VPeriod() if S.isVPeriodic() else None)
    rows = []
    for x, y, z, h in np.asarray(size_map, float).reshape(-1, 4):
        try:
            u, v = S.parameter(FreeCAD.Vector(x, y, z))
            uv = [u, v]
            for k, period in enumerate(periods):
                if period:
                    uv[k] += period * round((centre[k] - uv[k]) / period)
            u, v = uv
            speed_u, speed_v = speed(u, v)
        except Exception:
            continue
        if not (speed_u > 0 and speed_v > 0):
            continue
        rows.append([su * u, sv * v, 0.0, h * min(su / speed_u, sv / speed_v)])
    return rows


def transfinite_grid(loop, apex=None):
    """A structured grid in (u, v) over a loop of 3 or 4 sides (transfinite interpolation
    of its boundary nodes, which it keeps).  Returns (ids (n0+1, n1+1) with -1 inside,
    uv (n0+1, n1+1, 2)) or raises BoundaryError.  A 3-sided loop collapses the corner
    apex (the corner where sides apex-1 and apex meet) into the fourth side."""
    sides = loop.sides
    if len(sides) == 3:
        k = 0 if apex is None else apex
        s = [sides[(k + j) % 3] for j in range(3)]      # s0 starts at the corner
        a_id, a_uv = s[0].ids[0], s[0].uv[0]
        if len(s[0].ids) != len(s[2].ids):
            raise BoundaryError("the sides at the collapsed corner have %d and %d elements"
                                % (len(s[0].ids) - 1, len(s[2].ids) - 1))
        bottom = (s[0].ids, s[0].uv)
        right = (s[1].ids, s[1].uv)
        top = (s[2].ids[::-1], s[2].uv[::-1])
        m = len(s[1].ids)
        left = (np.full(m, a_id), np.repeat(a_uv[None], m, axis=0))
    elif len(sides) == 4:
        s = sides
        if len(s[0].ids) != len(s[2].ids) or len(s[1].ids) != len(s[3].ids):
            raise BoundaryError("opposite sides have %s elements" % [len(x.ids) - 1 for x in s])
        bottom = (s[0].ids, s[0].uv)
        right = (s[1].ids, s[1].uv)
        top = (s[2].ids[::-1], s[2].uv[::-1])
        left = (s[3].ids[::-1], s[3].uv[::-1])
    else:
        raise BoundaryError("%d sides" % len(sides))
    n0, n1 = len(bottom[0]) - 1, len(right[0]) - 1
    ids = np.full((n0 + 1, n1 + 1), -1, np.int64)
    ids[:, 0], ids[:, -1] = bottom[0], top[0]
    ids[0, :], ids[-1, :] = left[0], right[0]
    uv = coons_uv(bottom[1], top[1], left[1], right[1])
    # the boundary exactly as given
    uv[:, 0], uv[:, -1], uv[0, :], uv[-1, :] = bottom[1], top[1], left[1], right[1]
    return ids, uv


def coons_uv(bottom, top, left, right):
    """(n, m, 2) transfinite (Coons) interpolation of four sides' (u, v): bottom and top
    (n, 2) along xi, left and right (m, 2) along eta, each at equal steps of its own
    index, corners shared (bottom[0] = left[0], bottom[-1] = right[0], ...)."""
    n, m = len(bottom), len(left)
    xi = np.linspace(0.0, 1.0, n)[:, None, None]
    eta = np.linspace(0.0, 1.0, m)[None, :, None]
    B, T = bottom[:, None, :], top[:, None, :]
    L, R = left[None, :, :], right[None, :, :]
    p00, p10, p01, p11 = bottom[0], bottom[-1], top[0], top[-1]
    return ((1 - eta) * B + eta * T + (1 - xi) * L + xi * R
            - ((1 - xi) * (1 - eta) * p00 + xi * (1 - eta) * p10 + (1 - xi) * eta * p01 + xi * eta * p11))


def grid_quads(ids):
    """Quads [(i,j), (i+1,j), (i+1,j+1), (i,j+1)] of a grid of node numbers (same shape as
    ids; the caller numbers the interior)."""
    a = ids[:-1, :-1].ravel()
    b = ids[1:, :-1].ravel()
    c = ids[1:, 1:].ravel()
    d = ids[:-1, 1:].ravel()
    return np.stack([a, b, c, d], axis=1)


def grid_corner_uv(uv):
    """(Q, 4, 2) corner (u, v) of the grid's quads, in grid_quads' order."""
    return np.stack([uv[:-1, :-1].reshape(-1, 2), uv[1:, :-1].reshape(-1, 2),
                     uv[1:, 1:].reshape(-1, 2), uv[:-1, 1:].reshape(-1, 2)], axis=1)


def tidy_collapsed(quad, corner_uv):
    """Quads with two equal neighbouring corners (a pole row or a collapsed corner) as
    [P, B, C, P], the form the patches expect; returns (quads, corner uv, collapsed mask).
    Quads with more than two equal corners are dropped (zero area)."""
    if len(quad) == 0:
        return quad, corner_uv, np.zeros(0, bool)
    distinct = np.array([len(set(q)) for q in quad.tolist()])
    keep = distinct >= 3
    quad, corner_uv = quad[keep], corner_uv[keep]
    same = quad == np.roll(quad, -1, axis=1)          # corner k equals corner k+1
    collapsed = same.any(axis=1)
    # rotate so that the repeated pair sits at positions 3 and 0
    k = np.argmax(same, axis=1)                        # pair (k, k+1) -> (3, 0)
    shift = np.where(collapsed, (k + 1) % 4, 0)
    rows = np.arange(len(quad))[:, None]
    order = (np.arange(4)[None, :] + shift[:, None]) % 4
    return quad[rows, order], corner_uv[rows, order], collapsed


def _unit(v):
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > 0, n, 1.0)


# rounds of ear swaps (a swap can leave a new ear beside it)
EAR_ROUNDS = 8


def fix_ears(tri, tri_uv, quad, quad_uv, runs):
    """Elements that hold two consecutive boundary segments of one smooth CAD edge (an
    "ear" at the node between them) have parallel sides there once both follow the edge's
    tangent: the patch has no normal at that corner.  A quad ear is split from that node,
    a triangle ear swaps its inner edge with the triangle across it.  runs: node-id arrays
    of the face's smooth curved CAD edges, in order.  Returns the four arrays."""
    nxt = {}
    for ids in runs:
        for a, b in zip(ids[:-1].tolist(), ids[1:].tolist()):
            if a != b:
                nxt.setdefault(a, set()).add(b)
                nxt.setdefault(b, set()).add(a)
    if not nxt:
        return tri, tri_uv, quad, quad_uv

    def ear_corner(el):
        n = len(el)
        for k in range(n):
            x, before, after = el[k], el[k - 1], el[(k + 1) % n]
            near = nxt.get(x)
            if near and before in near and after in near and before != after:
                return k
        return None
    tri, tri_uv = [list(map(tuple, tri.tolist())), list(tri_uv)]
    new_tri, new_tri_uv, keep_q = [], [], []
    for q, quv in zip(quad.tolist(), quad_uv):
        k = ear_corner(q) if len(set(q)) == 4 else None
        if k is None:
            keep_q.append(True)
            continue
        keep_q.append(False)
        order = [(k + j) % 4 for j in range(4)]
        new_tri += [(q[order[0]], q[order[1]], q[order[2]]), (q[order[0]], q[order[2]], q[order[3]])]
        new_tri_uv += [quv[[order[0], order[1], order[2]]], quv[[order[0], order[2], order[3]]]]
    tri += new_tri
    tri_uv += new_tri_uv
    keep_q = np.array(keep_q, bool)
    # triangle ears: flip the edge opposite the ear node with the triangle across it, all
    # the ears apart from each other in one round (two rounds of one swap each left ears
    # on a disc triangulated by OpenCASCADE: its patches folded at them)
    for _ in range(EAR_ROUNDS):
        by_edge = {}
        for t, el in enumerate(tri):
            for j in range(3):
                by_edge.setdefault(frozenset((el[j], el[(j + 1) % 3])), []).append(t)
        touched = set()
        for t in range(len(tri)):
            if t in touched:
                continue
            el = tri[t]
            k = ear_corner(el)
            if k is None:
                continue
            x, a, b = el[k], el[(k + 1) % 3], el[(k + 2) % 3]
            other = [o for o in by_edge.get(frozenset((a, b)), ()) if o != t]
            if len(other) != 1 or other[0] in touched:
                continue
            o = other[0]
            y = [v for v in tri[o] if v not in (a, b)][0]
            uv_of = {v: w for v, w in zip(el, tri_uv[t])}
            uv_of.update({v: w for v, w in zip(tri[o], tri_uv[o])})
            # only where the two triangles make a convex quad: else a new one turns over
            # (an ear across a concave chord, measured on gmsh's Block.stp)
            before = _signed_area(uv_of[x], uv_of[a], uv_of[b])
            if min(_signed_area(uv_of[x], uv_of[a], uv_of[y]) * before,
                   _signed_area(uv_of[x], uv_of[y], uv_of[b]) * before) <= 0:
                continue
            tri[t], tri[o] = (x, a, y), (x, y, b)
            tri_uv[t] = np.array([uv_of[x], uv_of[a], uv_of[y]])
            tri_uv[o] = np.array([uv_of[x], uv_of[y], uv_of[b]])
            touched.update((t, o))
        if not touched:
            break
    tri = np.array(tri, np.int64).reshape(-1, 3)
    tri_uv = np.array(tri_uv, float).reshape(-1, 3, 2)
    return tri, tri_uv, quad[keep_q], quad_uv[keep_q]


def _signed_area(p, q, r):
    """Twice the signed area of the (u, v) triangle p, q, r."""
    return float((q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0]))


def reflex_quads(points, quad, flat_deg=175.0):
    """(bad, corner): quads with a reflex corner or one flatter than flat_deg (their
    bilinear map folds or nearly does), and that corner; collapsed quads [P, B, C, P]
    are never bad."""
    if len(quad) == 0:
        return np.zeros(0, bool), np.zeros(0, np.int64)
    p = points[quad]
    normal = np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 1])
    normal = _unit(normal)
    worst = np.full(len(quad), np.inf)
    corner = np.zeros(len(quad), np.int64)
    limit = math.sin(math.radians(180.0 - flat_deg))
    for k in range(4):
        a = _unit(p[:, (k + 1) % 4] - p[:, k])
        b = _unit(p[:, (k + 3) % 4] - p[:, k])
        turn = np.einsum("ij,ij->i", np.cross(a, b), normal)     # sin of the corner angle
        flat = np.einsum("ij,ij->i", a, b) < 0                   # the angle is over 90
        score = np.where(flat, turn, np.inf)
        better = score < worst
        worst = np.where(better, score, worst)
        corner = np.where(better, k, corner)
    collapsed = (quad[:, 0] == quad[:, 3]) | (quad[:, 0] == quad[:, 1]) | \
        (quad[:, 1] == quad[:, 2]) | (quad[:, 2] == quad[:, 3])
    return (worst < limit) & ~collapsed, corner


def min_angle_deg(points, tri):
    """Smallest interior angle of each triangle (degrees)."""
    if len(tri) == 0:
        return np.zeros(0)
    p = points[tri]
    out = np.full(len(tri), 180.0)
    for k in range(3):
        a = _unit(p[:, (k + 1) % 3] - p[:, k])
        b = _unit(p[:, (k + 2) % 3] - p[:, k])
        out = np.minimum(out, np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", a, b), -1, 1))))
    return out


def quad_quality(points, quad):
    """(smallest corner angle, largest corner angle) of each quad, degrees; collapsed
    quads [P, B, C, P] are measured as their triangle."""
    if len(quad) == 0:
        return np.zeros(0), np.zeros(0)
    p = points[quad]
    lo = np.full(len(quad), 180.0)
    hi = np.zeros(len(quad))
    collapsed = quad[:, 0] == quad[:, 3]
    for k in range(4):
        a = p[:, (k + 1) % 4] - p[:, k]
        b = p[:, (k + 3) % 4] - p[:, k]
        ok = (np.linalg.norm(a, axis=1) > 0) & (np.linalg.norm(b, axis=1) > 0)
        ang = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", _unit(a), _unit(b)), -1, 1)))
        lo = np.where(ok, np.minimum(lo, ang), lo)
        hi = np.where(ok, np.maximum(hi, ang), hi)
    if collapsed.any():
        tri_lo = min_angle_deg(points, quad[collapsed][:, :3])
        lo[collapsed] = tri_lo
    return lo, hi


def _xy(p):
    return (p.x, p.y)
