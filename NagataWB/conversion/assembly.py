# SPDX-License-Identifier: LGPL-2.1-or-later
"""Patches from a pass's mesh (stage 5): edge nodes put on their faces' exact
surfaces, gaps ramped across the faces, node normals, shared edges joined, cusp
and apex elements."""
import functools
import math

import numpy as np

from NagataWB.cadinput import faceeval
from NagataWB.conversion.settings import COMMON_POINT_REACH, COMMON_POINT_SPACING, RAMP_MIN_GAP


class Assembling:
    """A stage of conversion.plan.Plan, on its state (see the module)."""

    # ------------------------------------------------------------ patches
    def assemble(self, mesh, assemble):
        from NagataWB.verification import bspline
        nodes = self._nodes_on_faces(mesh)
        self.turned_normals = 0
        self.flipped_triangles = 0
        extra_nodes = []
        asm_faces = []
        for fi, info in enumerate(self.infos, start=1):
            if fi not in mesh.faces:
                continue                  # no route meshed it: left out, reported failed
            fm = mesh.faces[fi]
            face = self.faces[fi - 1]
            tri = np.asarray(fm.tri, np.int64).reshape(-1, 3)
            quad = np.asarray(fm.quad, np.int64).reshape(-1, 4)
            ids = np.asarray(fm.node_ids, np.int64)
            uv = np.asarray(fm.node_uv, float).reshape(-1, 2)
            quad_uv = np.asarray(fm.quad_uv, float).reshape(-1, 4, 2)
            if info.kind == "cone" and len(tri):
                tri, quad, quad_uv = _apex_quads(info.surface, nodes, tri, quad, quad_uv,
                                                 np.asarray(fm.tri_uv, float).reshape(-1, 3, 2), self.size)
            if self.sizings[fi].element == "tri" and info.kind != "sphere" and len(quad):
                centres, centre_uv = self._quad_centres(face, info, nodes, quad, quad_uv)
                first = len(nodes) + sum(len(e) for e in extra_nodes)
                cid = np.arange(first, first + len(quad))
                extra_nodes.append(centres)
                # four triangles around the centre, counter-clockwise like the quad
                tri = np.concatenate([tri] + [np.stack([quad[:, k], quad[:, (k + 1) % 4], cid], axis=1)
                                              for k in range(4)])
                tri = tri[(tri[:, 0] != tri[:, 1])]   # the collapsed side of an apex quad
                quad = quad[:0]
                ids = np.concatenate([ids, cid])
                uv = np.concatenate([uv, centre_uv])
            if fi in self.cusps:
                at_cusp = np.zeros(len(nodes) + sum(len(e) for e in extra_nodes), bool)
                corner_nodes = nodes[ids[ids < len(nodes)]]
                for point in self.cusps[fi]:
                    near = np.linalg.norm(corner_nodes - point, axis=1) <= 1e-7 * self.size
                    at_cusp[ids[ids < len(nodes)][near]] = True
                tri, quad = _collapse_corners(tri, quad, at_cusp)
            asm_faces.append((fi, info, face, ids, uv, tri, quad))
        if extra_nodes:
            nodes = np.concatenate([nodes] + extra_nodes)
        nodes = self._ramp_gaps(nodes, mesh, asm_faces)
        asm = assemble.Assembly(nodes, self.size)
        for fi, info, face, ids, uv, tri, quad in asm_faces:
            # (made only if some node needs its foot: see face_node_normals)
            reference = functools.partial(self._numpy_reference, fi) \
                if info.surface is None and bspline.supports(face.Surface) else None
            normals = assemble.face_node_normals(face, info, nodes[ids], uv, reference=reference)
            apex = set()
            if info.surface is None:
                # (recognised surfaces give their own normals, defined everywhere they are)
                self.turned_normals += assemble.turned_node_normals(face, ids, uv, normals, (tri, quad))
                poles = mesh.faces[fi].pole_nodes
                if len(poles):
                    # a nose: a pole without a tangent plane (wing_fuselage's, 97 deg off);
                    # its elements become collapsed quads [P, B, C, P], so that each ruling
                    # keeps its own normal at P (one normal per patch there missed by half
                    # the patch's turn about the axis: 18 deg at a 0.05 mm ring)
                    apex = assemble.apex_poles(face, ids, uv, normals, (tri, quad), poles)
                    if apex:
                        at_apex = np.zeros(int(ids.max()) + 1, bool)
                        at_apex[sorted(apex)] = True
                        tri, quad = _collapse_corners(tri, quad, at_apex)
            if info.surface is None and len(tri) and fi not in self.cusps and not apex:
                # (a free-form face's mesh, laid out in its parameter plane; an analytic
                # face's long triangles along its generators are its rule's, and a cusp's
                # slivers the geometry's)
                order = np.argsort(ids)
                local = order[np.searchsorted(ids[order], tri)]      # rows of ids
                local, flips = assemble.flip_tilted_triangles(nodes[ids], local, normals)
                tri = ids[local]
                self.flipped_triangles += flips
            asm.add_face(fi, ids, normals, tri, quad, info.surface, apex_nodes=apex)
            if fi in self.cusps and len(quad):
                # the side across a collapsed cusp element is straight: its c would be the
                # only first-order term of the normal along the collapsed side (see
                # _collapse_corners); it is as short as the face is narrow there
                collapsed = quad[quad[:, 0] == quad[:, 3]]
                for b, c in collapsed[:, 1:3]:
                    asm.set_straight_edge(b, c)
        self._join_edges(asm, mesh)
        model = asm.build(source=self.name, tolerance=self.options.tolerance_dict(), flip=self.options.flip)
        self.averaged_edges = asm.averaged_edges
        # a quad with two sides along one curved CAD edge (a free mesh's, a grid's squashed
        # corner) folds at the node between them: two triangles instead (not beside a
        # cusp, whose flat elements are the geometry's and converge)
        self.split_quads = len(assemble.split_inverted_quads(
            model, {fi for fi in mesh.faces if fi not in self.cusps}))
        return model

    def _nodes_on_faces(self, mesh):
        """Mesh nodes, those on CAD edges run into their vertices (edges_onto_vertices)
        and moved onto all their faces' exact surfaces, and the faces' interior nodes
        carried along with them (_carry_interiors).

        The mesher puts edge nodes on the CAD edge curve, which a file may store up to
        its edge tolerance off the faces (4e-3 mm in gmsh_t20_data.step); a node off its
        surface tilts every patch around it, and refining only makes that worse.  Moved
        are nodes whose faces are all analytic or evaluated with numpy (B-splines), by at
        most ten edge tolerances (nearest_common_point): among analytic faces that meet
        tangentially and apart, midway (each face's tilt halved); with a B-spline face,
        only onto a point of all of them near the node (see below)."""
        from core.surfaces import nearest_common_point
        original = np.array(mesh.nodes, float)
        shifted = edges_onto_vertices(original, mesh.edges, self.edge_samples,
                                      math.tan(math.radians(self.smooth_deg)), RAMP_MIN_GAP * self.size)
        nodes = shifted.copy()
        faces_of, tolerance = {}, {}
        # each edge node's distance to the nearest node beside it along its edges
        spacing = np.full(len(nodes), np.inf)
        for ei, ids in mesh.edges.items():
            faces = self.edge_faces.get(ei, ())
            tol = self.edges[ei - 1].Tolerance
            for i in ids:
                faces_of.setdefault(int(i), set()).update(faces)
                tolerance[int(i)] = max(tolerance.get(int(i), 0.0), tol)
            ids = np.asarray(ids, np.int64)
            if len(ids) >= 2:
                seg = np.linalg.norm(np.diff(nodes[ids], axis=0), axis=1)
                np.minimum.at(spacing, ids[:-1], seg)
                np.minimum.at(spacing, ids[1:], seg)
        surfaces = {}
        for f in {f for faces in faces_of.values() for f in faces}:
            surface = self._face_surface(f)
            if surface is not None:
                surfaces[f] = surface
        groups = {}
        for i, faces in faces_of.items():
            if faces and all(f in surfaces for f in faces):
                groups.setdefault(tuple(sorted(faces)), []).append(i)
        # (faces with an edge node whose faces are not all known here: their CAD
        # edges' offset stands for their nodes', see gap_offset)
        partial = {f for faces in faces_of.values() if not all(g in surfaces for g in faces) for f in faces}
        # nodes moved further than a share of the spacing beside them, and where to
        # (kept only where the faces' interiors, carried along, do not turn over)
        far = []
        for faces, ids in groups.items():
            ids = np.array(ids)
            moved = nearest_common_point(nodes[ids], [surfaces[f] for f in faces])
            step = np.linalg.norm(moved - nodes[ids], axis=1)
            limit = 10.0 * np.array([tolerance[i] for i in ids]) + 1e-9 * self.size
            finite = np.isfinite(moved).all(axis=1)
            ok = finite & (step <= limit)
            if any(isinstance(surfaces[f], _FootSurface) for f in faces) and finite.any():
                # only onto a point of every face: where B-spline faces meet tangentially
                # and apart, midway put the gap on both (gmsh_SampleCrankshaft4A.stp's
                # blends lie on their edges, 0.18 mm from the faces beside them: 29 -> 47
                # failed faces); the edge's own curve keeps it on one
                off = np.full(len(ids), np.inf)
                off[finite] = np.max([np.abs(surfaces[f].signed_distance(moved[finite])) for f in faces], axis=0)
                ok &= off <= 1e-9 * self.size + 1e-3 * step
                # and near the node: faces meeting at a few degrees and apart meet far
                # off (there, 0.18 mm apart at 2 deg: 0.57 mm away), and the nodes
                # slid along the edge onto each other there
                gap = np.max([np.abs(surfaces[f].signed_distance(nodes[ids])) for f in faces], axis=0)
                ok &= step <= COMMON_POINT_REACH * gap + 1e-9 * self.size
            # a node moved by more than a share of the spacing beside it can pass the
            # faces' nodes beside it (gmsh_mesh_T106_V3.step, sewn at 0.73 mm: two
            # B-spline planes' patches turned over, 180 deg, their interiors left behind)
            far.append(ids[ok & (step > COMMON_POINT_SPACING * spacing[ids])])
            nodes[ids[ok]] = moved[ok]
        far = np.concatenate(far) if far else np.zeros(0, np.int64)
        turned = self._carry_interiors(original, nodes, mesh, faces_of)
        if turned and len(far):
            # the far moves of the faces whose elements turned over are taken back
            back = np.array([i for i in far if faces_of[int(i)] & turned], np.int64)
            nodes[back] = shifted[back]
            interior = np.ones(len(nodes), bool)
            interior[list(faces_of)] = False
            nodes[interior] = original[interior]
            self._carry_interiors(original, nodes, mesh, faces_of)
        self.edge_node_offsets = {}
        self.moved_edge_nodes = {}
        for faces, ids in groups.items():
            ids = np.array(ids)
            step = np.linalg.norm(nodes[ids] - original[ids], axis=1)
            for f in faces:
                left = np.abs(surfaces[f].signed_distance(nodes[ids]))
                if f not in partial:
                    self.edge_node_offsets[f] = max(self.edge_node_offsets.get(f, 0.0),
                                                    float(np.nanmax(left, initial=0.0)))
                big = step > 1e-9 * self.size
                if big.any():
                    n, largest = self.moved_edge_nodes.get(f, (0, 0.0))
                    self.moved_edge_nodes[f] = (n + int(big.sum()), max(largest, float(step[big].max())))
        return nodes

    def _carry_interiors(self, original, nodes, mesh, faces_of):
        """Interior nodes of every face with a moved edge node (nodes against original)
        moved by the discrete harmonic extension of its edge nodes' moves and put back
        on its surface, so that an edge node moved across the face takes the nodes
        beside it along (see _interior_laplacian); nodes is changed in place.  Returns
        the faces with an element that turned over (its corners' order reversed)."""
        from scipy.sparse.linalg import splu
        moved = np.flatnonzero(np.linalg.norm(nodes - original, axis=1) > RAMP_MIN_GAP * self.size)
        faces = {f for i in moved for f in faces_of.get(int(i), ())}
        on_edges = np.zeros(len(nodes), bool)
        on_edges[list(faces_of)] = True
        turned = set()
        for fi in sorted(faces):
            fm = mesh.faces.get(fi)
            surface = self._face_surface(fi)
            if fm is None or surface is None:
                continue
            tri = np.asarray(fm.tri, np.int64).reshape(-1, 3)
            quad = np.asarray(fm.quad, np.int64).reshape(-1, 4)
            system = _interior_laplacian(np.asarray(fm.node_ids, np.int64), on_edges, tri, quad)
            if system is not None:
                edge, inner, laplacian, coupling = system
                shift = splu(laplacian).solve(np.asarray(coupling @ (nodes[edge] - original[edge])))
                x = original[inner] + shift
                for _ in range(2):
                    x = _onto(surface, x)
                good = np.isfinite(x).all(axis=1)
                nodes[inner[good]] = x[good]
            if _turned_over(original, nodes, tri, quad):
                turned.add(fi)
        return turned

    def _face_surface(self, fi):
        """Face fi's surface with signed_distance and normal on numpy (core.surfaces or
        _FootSurface), or None."""
        if self.infos[fi - 1].surface is not None:
            return self.infos[fi - 1].surface
        ref = self._numpy_reference(fi)
        return _FootSurface(ref) if ref is not None else None

    def _ramp_gaps(self, nodes, mesh, asm_faces):
        """Interior nodes lifted along their normals where the face's edge nodes stay off
        its surface (a gap in the file that _nodes_on_faces could not close): the lifts
        are the discrete harmonic extension of the edge nodes' signed offsets over the
        face's mesh (each interior lift the mean of its neighbours'), so they fall
        smoothly from a gapped edge to the edges that lie on the face.  A gap taken up by
        one row of elements tilts them by gap / element (0.18 mm beside 0.09 mm triangles
        of gmsh_SampleCrankshaft4A.stp turned patches over, 180 deg); spread this way it
        tilts them by about gap / the face's width, and the distance error stays the
        gap's, which the edge nodes already have.  Node normals stay the surface's."""
        on_edges = np.zeros(len(nodes), bool)
        for ids in mesh.edges.values():
            on_edges[np.asarray(ids, np.int64)] = True
        self.ramped_nodes = {}
        for fi, info, face, ids, uv, tri, quad in asm_faces:
            surface = self._face_surface(fi)
            if surface is None:
                continue
            system = _interior_laplacian(ids, on_edges, tri, quad)
            if system is None:
                continue
            edge, inner, laplacian, coupling = system
            off = np.nan_to_num(surface.signed_distance(nodes[edge]), nan=0.0, posinf=0.0, neginf=0.0)
            if not (np.abs(off) > RAMP_MIN_GAP * self.size).any():
                continue
            from scipy.sparse.linalg import spsolve
            lift = np.atleast_1d(np.asarray(spsolve(laplacian, coupling @ off), float))
            if not np.isfinite(lift).all():
                continue
            normal = surface.normal(nodes[inner])
            good = np.isfinite(normal).all(axis=1) & (np.abs(lift) > RAMP_MIN_GAP * self.size)
            nodes[inner[good]] += lift[good, None] * normal[good]
            self.ramped_nodes[fi] = int(good.sum())
        return nodes

    def _quad_centres(self, face, info, nodes, quad, quad_uv):
        """Centre nodes of quads on the exact face (for the 4-triangle split); quad_uv is
        (Q, 4, 2), continuous within each element across seams."""
        cuv = quad_uv.reshape(-1, 4, 2).mean(axis=1)
        if info.surface is not None:
            pts = info.surface.foot(nodes[quad].mean(axis=1))
        else:
            pts = faceeval.values(face, cuv)
        return pts, cuv

    def _join_edges(self, asm, mesh):
        """Smooth CAD edges share averaged normals; sharp ones get tangent-based curves."""
        smooth_deg = self.smooth_deg
        self.sharp_edges = []
        for ei, faces in self.edge_faces.items():
            ids = mesh.edges.get(ei)
            faces = [f for f in faces if f in mesh.faces]      # (not a face left out)
            if ids is not None and len(ids) >= 2 and len(self.edge_faces[ei]) == 1 and faces:
                edge = self.edges[ei - 1]
                if type(edge.Curve).__name__ != "Line" and self.infos[faces[0] - 1].kind == "plane":
                    # a plane's free curved edge is its outline: its curve follows the
                    # edge's tangents (the plane's one normal alone would make chords; on a
                    # curved face the normals already bend the curve along the surface)
                    tangents = _edge_tangents(edge, asm.nodes[np.asarray(ids)])
                    for k in range(len(ids) - 1):
                        asm.set_sharp_edge(ids[k], ids[k + 1], tangents[k], tangents[k + 1])
                continue
            if ids is None or len(ids) < 2 or len(faces) < 2:
                continue
            worst = 0.0
            for a in range(len(faces)):
                for b in range(a + 1, len(faces)):
                    worst = max(worst, asm.join_smooth_edge(ids, faces[a], faces[b], smooth_deg))
            if worst < smooth_deg:
                continue
            self.sharp_edges.append(ei)
            edge = self.edges[ei - 1]
            tangents = _edge_tangents(edge, asm.nodes[np.asarray(ids)])
            if len(faces) == 2:
                # the line where both exact surfaces meet (across their node normals, the
                # surfaces' own at the nodes): a file's edge curve may stand off them by its
                # tolerance and lean by as much, which no refinement removes (a B-spline
                # blade's edge of gmsh_mesh_T106_V3.step, 0.7 mm off: its patches' normals
                # 5.3 deg off at their corners)
                line = np.cross(*(asm.node_normals(f, ids) for f in faces))
                norm = np.linalg.norm(line, axis=1)
                crossing = norm > math.sin(math.radians(2.0))
                line = line / np.where(crossing, norm, 1.0)[:, None]
                line *= np.where(np.einsum("ij,ij->i", line, tangents) < 0, -1.0, 1.0)[:, None]
                # only a correction: not where the normals are undefined (a cone apex);
                # where the node lies on both surfaces, along the nodes' own run (the
                # edge curve's tangent, up to its tolerance off, leans by more than 5 deg
                # there between 0.5 mm nodes); elsewhere, between analytic faces, along
                # the edge curve within 5 deg (off the line where they meet, two B-spline
                # faces' normals' cross is not the edge's way: meeting at 3 deg on
                # gmsh_SampleCrankshaft4A.stp, their patches went from 0.9 to 5.4 deg)
                pts = asm.nodes[np.asarray(ids)]
                run = np.gradient(pts, axis=0)
                run /= np.maximum(np.linalg.norm(run, axis=1), 1e-300)[:, None]
                on_both = np.ones(len(pts), bool)
                for f in faces:
                    surface = self._face_surface(f)
                    on_both &= (surface is not None) and (
                        np.abs(surface.signed_distance(pts)) <= 1e-6 * self.size)
                analytic = all(self.infos[f - 1].surface is not None for f in faces)
                crossing &= ((analytic & (np.einsum("ij,ij->i", line, tangents) > math.cos(math.radians(5.0))))
                             | (on_both & (np.einsum("ij,ij->i", line, run) > math.cos(math.radians(30.0)))))
                tangents = np.where(crossing[:, None], line, tangents)
            for k in range(len(ids) - 1):
                asm.set_sharp_edge(ids[k], ids[k + 1], tangents[k], tangents[k + 1])


def edges_onto_vertices(nodes, chains, samples, slope, least):
    """Mesh nodes (N, 3) with each CAD edge's inner nodes shifted so that the edge runs
    into its end vertices (a copy): chains {edge index: node ids from its first
    parameter to its last}, samples {edge index: points along its curve from its first
    parameter to its last, as sizing.edge_points gives; none for a degenerate edge},
    whose first and last are the curve's ends.  A file may store a vertex
    up to its tolerance off the ends of its edges' curves (gmsh_SampleCrankshaft4A.stp:
    0.149 mm at the end of a 22.5 mm edge), and the mesher puts a vertex node on the
    vertex and the nodes beside it on the curve: that jump, taken up by one spacing
    along the edge, tilted the patches of all three faces at the vertex by 12 deg.
    Shifted by the two end mismatches, blended linearly in arc length, the edge's
    offset from each face changes by the mismatch over the edge's length instead.  An
    edge whose mismatches are at most slope times the spacing beside them, plus least,
    is left as it is (gmsh_periodic_u_cst.step: 1.5e-5 mm at a 0.8 mm spacing)."""
    out = np.array(nodes, float, copy=True)
    for ei, ids in chains.items():
        ids = np.asarray(ids, np.int64)
        if len(ids) < 3 or ei not in samples:
            continue
        m0, m1 = nodes[ids[0]] - samples[ei][0], nodes[ids[-1]] - samples[ei][-1]
        seg = np.linalg.norm(np.diff(nodes[ids], axis=0), axis=1)
        if np.linalg.norm(m0) <= slope * seg[0] + least and np.linalg.norm(m1) <= slope * seg[-1] + least:
            continue
        run = np.concatenate([[0.0], np.cumsum(seg)])
        w = (run / max(run[-1], 1e-300))[1:-1, None]
        out[ids[1:-1]] = nodes[ids[1:-1]] + (1.0 - w) * m0 + w * m1
    return out


def _interior_laplacian(ids, on_edges, tri, quad):
    """The graph Laplacian of one face's mesh for a discrete harmonic extension from its
    edge nodes to its interior nodes (each interior value the mean of its neighbours'):
    (edge, inner, L, C) with edge and inner node ids and L x = C @ (edge values) the
    system for the interior values; None where the face has no interior node, or one in
    no element."""
    from scipy.sparse import coo_matrix
    ids = np.unique(np.asarray(ids, np.int64))
    edge, inner = ids[on_edges[ids]], ids[~on_edges[ids]]
    if not len(edge) or not len(inner):
        return None
    # the face's mesh edges, in local numbers (edge nodes first)
    local = np.full(max(int(ids.max()), int(np.max(tri, initial=0)), int(np.max(quad, initial=0))) + 1, -1, np.int64)
    local[edge] = np.arange(len(edge))
    local[inner] = len(edge) + np.arange(len(inner))
    pairs = [np.stack([el[:, k], el[:, (k + 1) % el.shape[1]]], axis=1)
             for el in (np.asarray(tri, np.int64), np.asarray(quad, np.int64)) if len(el)
             for k in range(el.shape[1])]
    if not pairs:
        return None
    pairs = local[np.concatenate(pairs)]
    pairs = pairs[(pairs[:, 0] != pairs[:, 1]) & (pairs >= 0).all(axis=1)]
    pairs = np.unique(np.sort(pairs, axis=1), axis=0)
    n = len(edge) + len(inner)
    a = coo_matrix((np.ones(2 * len(pairs)), (np.concatenate([pairs[:, 0], pairs[:, 1]]),
                                              np.concatenate([pairs[:, 1], pairs[:, 0]]))),
                   shape=(n, n)).tocsr()
    degree = np.asarray(a.sum(axis=1)).ravel()
    b = len(edge)
    if (degree[b:] == 0).any():
        return None
    laplacian = (coo_matrix((degree[b:], (np.arange(n - b), np.arange(n - b))), shape=(n - b, n - b))
                 - a[b:, b:]).tocsc()
    return edge, inner, laplacian, a[b:, :b]


def _onto(surface, x):
    """Points x (N, 3) moved along the surface's normal onto it (one step: exact on a
    plane, and near enough for the small moves of _carry_interiors elsewhere)."""
    distance = surface.signed_distance(x)
    return x - distance[:, None] * surface.normal(x)


def _turned_over(before, after, tri, quad):
    """Whether any element (node ids tri (T, 3), quad (Q, 4)) has its corners' turn
    reversed between node positions before and after (a degenerate one not counted)."""
    for el in (np.asarray(tri, np.int64), np.asarray(quad, np.int64)):
        if not len(el):
            continue
        k = el.shape[1]
        turn = [np.cross(p[el[:, 1]] - p[el[:, 0]], p[el[:, k - 1]] - p[el[:, 0]]) if k == 3 else
                np.cross(p[el[:, 2]] - p[el[:, 0]], p[el[:, 3]] - p[el[:, 1]]) for p in (before, after)]
        size = np.einsum("ij,ij->i", turn[0], turn[0])
        if ((np.einsum("ij,ij->i", turn[0], turn[1]) <= 0) & (size > 1e-24 * np.max(size, initial=0.0))).any():
            return True
    return False


class _FootSurface:
    """A free-form face as core.surfaces.nearest_common_point takes a surface: the unit
    normal at each point's foot and the signed distance along it (numpy feet of a
    verify.FaceReference; the feet of the last points asked are kept, as both are asked
    of the same points in turn)."""

    def __init__(self, reference):
        self.reference = reference
        self._last = None

    def _feet(self, x):
        x = np.asarray(x, float)
        if self._last is None or self._last[0].shape != x.shape or not np.array_equal(self._last[0], x):
            _, _, foot, normal, _ = self.reference.foot(x)
            self._last = (x.copy(), normal, np.einsum("ij,ij->i", x - foot, normal))
        return self._last

    def normal(self, x):
        return self._feet(x)[1]

    def signed_distance(self, x):
        return self._feet(x)[2]


def _apex_quads(cone, nodes, tri, quad, quad_uv, tri_uv, size):
    """Triangles with a corner at a cone apex become collapsed quads [P, B, C, P] (the
    apex node twice), so that each ruling keeps its own generator normal at the apex."""
    _, rho, _ = cone._cyl_coords(nodes[tri])
    at_apex = rho < 1e-9 * size
    sel = at_apex.sum(axis=1) == 1
    if not sel.any():
        return tri, quad, quad_uv
    k = np.argmax(at_apex[sel], axis=1)
    new_quads, new_uv = _collapsed(tri[sel], k), _collapsed(tri_uv[sel], k)
    return tri[~sel], np.concatenate([quad, new_quads]), np.concatenate([quad_uv, new_uv])


def _collapsed(tri, k):
    """Triangles [., ., .] (T, 3, ...) as collapsed quads [P, B, C, P] with P their corner k
    (T,), in the triangles' own cyclic order; works on node ids and on per-corner data."""
    rows = np.arange(len(tri))
    p, b, c = (tri[rows, (k + i) % 3] for i in range(3))
    return np.stack([p, b, c, p], axis=1)


def _collapse_corners(tri, quad, at_corner):
    """Elements with a corner P at a cusp (at_corner[P]) become collapsed quads [P, B, C, P].

    At a cusp both of the element's sides leave P along one tangent, so a patch with a
    corner there has no defined normal near P (x_u and x_v are parallel); the collapsed
    quad takes its normal along P from the secant across the face instead.  A quad
    [P, B, C, D] is split along B-D first: triangle [B, C, D] and collapsed [P, B, D, P]."""
    tri_hit = at_corner[tri].any(axis=1) if len(tri) else np.zeros(0, bool)
    quad_hit = at_corner[quad].any(axis=1) if len(quad) else np.zeros(0, bool)
    if not tri_hit.any() and not quad_hit.any():
        return tri, quad
    new_tri = [tri[~tri_hit]]
    new_quad = [quad[~quad_hit], _collapsed(tri[tri_hit], np.argmax(at_corner[tri[tri_hit]], axis=1))]
    for q in quad[quad_hit]:
        if q[0] == q[3] or q[1] == q[2]:
            new_quad.append(q[None])      # already collapsed (a cone apex)
            continue
        k = int(np.argmax(at_corner[q]))
        p, b, c, d = (q[(k + j) % 4] for j in range(4))
        new_tri.append(np.array([[b, c, d]]))
        new_quad.append(np.array([[p, b, d, p]]))
    return (np.concatenate(new_tri).astype(np.int64).reshape(-1, 3),
            np.concatenate(new_quad).astype(np.int64).reshape(-1, 4))


def _edge_tangents(edge, points):
    """Unit tangents of a CAD edge at points on it (exact, from its curve)."""
    import FreeCAD
    out = np.empty((len(points), 3))
    for k, p in enumerate(points):
        t = edge.tangentAt(edge.Curve.parameter(FreeCAD.Vector(*p)))
        out[k] = (t.x, t.y, t.z)
    n = np.linalg.norm(out, axis=1, keepdims=True)
    return np.divide(out, n, out=np.zeros_like(out), where=n > 0)
