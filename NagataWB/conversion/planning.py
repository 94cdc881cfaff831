# SPDX-License-Identifier: LGPL-2.1-or-later
"""Planning a pass (stage 3 of pipeline.convert): each face's sizes and layout
(grid, rule metric, curvature metric, size map, graded plane) and every CAD edge's
node count, reconciled between the faces beside it; and the patch estimates."""
import dataclasses
import math

import numpy as np

from core.surfaces import angle_deg
from NagataWB.meshing import meshplan
from NagataWB.conversion.settings import (METRIC_BOUNDARY_SHARE, METRIC_TRI_SIZE, PLANE_GRADING,
    CHAIN_RATIO, CHAIN_SLACK, FALLBACK_FINER, QUALITY_JUMP, GROW_RATIO, TENSOR_SHARE,
    TENSOR_CORNER_SHARE, TENSOR_MIN_CORNER_DEG)


class Planning:
    """A stage of conversion.plan.Plan, on its state (see the module)."""

    def _swept_faces(self):
        """{face: {kind, direction, generators, profiles}} of the free-form faces swept
        along a line ("extrusion": generators along the sweep, one element) or turned
        about an axis ("revolution": generators are the parallels, sized by the circle
        law), with one wire of four sides, two opposite ones generators (a seam counts
        as both meridians)."""
        from NagataWB.meshing import sizing
        out = {}
        for fi, info in enumerate(self.infos, start=1):
            entry = self.topology[fi - 1]
            if info.surface is not None or not entry["structurable"] or len(entry["edges"]) != 4:
                continue
            face = self.faces[fi - 1]
            try:
                direction = sizing.extrusion_direction(face)
                turn = None if direction is not None else sizing.revolution_axis(face)
            except Exception:     # OCC refusing the surface's poles: a free-form face
                direction = turn = None
            if direction is None and turn is None:
                continue
            sides = entry["edges"]
            if direction is not None:
                along = [sizing.is_generator(self.edges[ei - 1], direction) for ei in sides]
            else:
                # (a degenerate side is a parallel of radius 0: the tip of a revolved nose,
                # a grid whose quads collapse there, as at a cone's apex)
                along = [self.edges[ei - 1].Degenerated or sizing.is_parallel(self.edges[ei - 1], *turn)
                         for ei in sides]
            if along not in ([True, False, True, False], [False, True, False, True]):
                continue
            out[fi] = {"kind": "extrusion" if direction is not None else "revolution",
                       "direction": direction if direction is not None else turn[1],
                       "point": None if turn is None else turn[0],
                       "generators": {ei for ei, g in zip(sides, along) if g},
                       "profiles": {ei for ei, g in zip(sides, along) if not g}}
            sz = self.sizings[fi]
            axis = ", ".join("%.4g" % x for x in out[fi]["direction"])
            self.sizings[fi] = dataclasses.replace(
                sz, element="tri" if self.options.elements == "tri" else "quad",
                rule=("extrusion along (%s): a grid graded along the profile by the curvature "
                      "law there (SEED.md 4's circle law, as on a cylinder, with the free-form "
                      "gradient terms), one element along the sweep" % axis)
                if direction is not None else
                ("revolution about (%s): a grid graded along the profile by the curvature law "
                 "there (SEED.md 4's circle law, with the free-form gradient terms), uniform "
                 "along the parallels by the circle law at their radius, as on a cylinder" % axis))
        return out

    def _profile_request(self, fi, ei):
        """Elements of a profile edge of an extrusion or revolution (or a parallel of a
        revolution); its graded spacing joins edge_profiles.  Both profile edges of the
        face get one spacing, from the larger curvature of the two at each fraction of
        their length: their nodes then face each other along the sweep, and the grid's
        lines run along it.  Each parallel is spaced by its own curvature (the same
        angle per element at any radius)."""
        from NagataWB.meshing import sizing
        ext = self.swept[fi]
        key = (fi, self.refinement[fi])
        floor = sizing.MIN_SIZE_FRACTION * self.faces[fi - 1].BoundBox.DiagonalLength
        if key not in self.profiles:
            def own(ei):
                """The spacing of an edge by its own curvature alone."""
                edge = self.edges[ei - 1]
                return sizing.profile_spacing(edge.Length, *sizing.profile_curvature(edge),
                                              self.options, self.refinement[fi], floor)
            self.profiles[key] = {g: own(g) for g in ext["generators"]
                                  if ext["kind"] == "revolution" and not self.edges[g - 1].Degenerated}
            if len(ext["profiles"]) == 1:
                # one meridian, the seam of a whole turn
                (a,) = ext["profiles"]
                self.profiles[key][a] = own(a)
            else:
                a, b = sorted(ext["profiles"])
                ea, eb = self.edges[a - 1], self.edges[b - 1]
                ta, ka = sizing.profile_curvature(ea)
                _, kb = sizing.profile_curvature(eb)
                # b runs the other way if its first point is across the sweep from a's last
                pa = np.array(tuple(ea.valueAt(ea.FirstParameter)))
                ends = [np.array(tuple(eb.valueAt(x))) for x in (eb.FirstParameter, eb.LastParameter)]
                across = [self._across(p, pa, ext) for p in ends]
                reverse = across[1] < across[0]
                k = np.maximum(ka, kb[::-1] if reverse else kb)
                length = max(ea.Length, eb.Length)
                s, h = sizing.profile_spacing(length, ta, k, self.options, self.refinement[fi], floor)
                t = s / length
                self.profiles[key].update({
                    a: (t * ea.Length, h),
                    b: ((1.0 - t[::-1]) * eb.Length, h[::-1]) if reverse else (t * eb.Length, h)})
        profile = self.profiles[key][ei]
        self.edge_profiles[ei] = _merge_profile(self.edge_profiles.get(ei), profile)
        return sizing.profile_count(profile)

    @staticmethod
    def _size_map_plan(smap, fmetric=None):
        """The mesh plan of a free-form face meshed freely by its size map (and laid out
        by its curvature metric where it has one)."""
        # no size of its own pushed onto its edges: they follow the map (mesh_plan);
        # the interior grows from a finer boundary up to the map's sizes (the
        # boundary's spacing all over filled a flat extrusion of gmsh_part.step with
        # 10 259 triangles)
        plan = {"quads": False, "structured": False, "size": None, "size_map": smap,
                "grow": PLANE_GRADING}
        if fmetric is not None:
            # laid out by its curvature in each direction: in (su u, sv v) with the
            # plane map's sizes (the 3D map for gmsh's own route, a fallback)
            su, sv, plane, patches = fmetric
            plan.update({"metric": [su, sv], "plane_size_map": plane.tolist(),
                         "size": float(plane[:, 3].max()), "estimate": patches,
                         "freeform_metric": True})
        return plan

    def _tensor_faces(self):
        """{face: {edge: ("xi" or "eta", whether it runs the way that parameter grows)}}
        of the free-form faces laid out as a grid of the transfinite map of their sides
        (sizing.tensor_steps): one wire of four edges meeting end to end in (u, v), no
        pole, no cusp nor sharp corner (_tensor_sides), not swept, and the grid needs at
        most TENSOR_SHARE times the patches of the face's free layout (else it is meshed
        freely by its size map)."""
        from NagataWB.meshing import sizing
        out = {}
        for fi, info in enumerate(self.infos, start=1):
            entry = self.topology[fi - 1]
            face = self.faces[fi - 1]
            if info.surface is not None or fi in self.swept or fi in self.left_out or fi in self.cusps \
                    or not entry["structurable"] or len(entry["edges"]) != 4 \
                    or len(set(entry["edges"])) != 4 or entry["degenerate"]:
                continue
            found = self._tensor_sides(fi, entry["edges"])
            if found is None:
                continue
            uv_sides, sides = found
            layout = self.tensor_steps[(fi, 1.0)] = sizing.tensor_steps(face, uv_sides, self.options)
            if layout is None:
                continue
            (xi, dxi), (eta, deta) = layout
            along = {"xi": sizing.tensor_count(xi, dxi), "eta": sizing.tensor_count(eta, deta)}
            if not self._sides_turn_with_grid(fi, sides, along):
                continue
            grid = along["xi"] * along["eta"]
            # (the free layout's maps kept: the face is meshed by them if it is no grid)
            smap = self.size_maps[fi] = sizing.freeform_size_map(
                face, info, self.options, reference=self._numpy_reference(fi))
            free = sizing.size_map_patches(smap, face.Area)
            metric = self.plane_maps[fi] = sizing.freeform_metric(face, self.options)
            if metric is not None:
                free = min(free, metric[3])
            if grid <= TENSOR_SHARE * free:
                out[fi] = sides
        return out

    def _sides_turn_with_grid(self, fi, sides, along):
        """Whether no side of a grid face turns within the face so much that its spacing
        by that turn (sizing.geodesic_spacing, kept for the side requests) needs over
        TENSOR_SHARE times the grid's lines along it: such a side (a blend's edge along a
        curved path, a thread flank's helix) would crowd its grid all across, and the
        face is meshed freely instead."""
        from NagataWB.meshing import sizing
        for ei, (direction, _) in sides.items():
            # (at the first pass's refinement: the plan's are not made yet)
            profile = self._side_geodesic_spacing(fi, ei, 1.0)
            if profile is not None and sizing.profile_count(profile) > TENSOR_SHARE * along[direction]:
                return False
        return True

    def _side_geodesic_spacing(self, fi, ei, refinement=None):
        """A grid side's spacing by its turn within the face, at `refinement` (default:
        the face's) (sizing.geodesic_spacing; the side's geodesic curvature found once),
        or None."""
        from NagataWB.meshing import sizing
        if (fi, ei) not in self.tensor_geodesic:
            self.tensor_geodesic[(fi, ei)] = sizing.geodesic_curvature(
                self.edges[ei - 1], self.faces[fi - 1], reference=self._numpy_reference(fi))
        curve = self.tensor_geodesic[(fi, ei)]
        if curve is None:
            return None
        return sizing.geodesic_spacing(curve, self.options,
                                       self.refinement[fi] if refinement is None else refinement)

    def _tensor_sides(self, fi, edges):
        """((bottom, right, top, left) (u, v) of the face's four edges in the transfinite
        map's directions, {edge: ("xi" or "eta", runs the way it grows)}), or None where
        the sides do not meet end to end in (u, v) (a seam between them) or two meet at
        a corner sharper than TENSOR_MIN_CORNER_DEG."""
        from NagataWB.meshing import sizing
        face = self.faces[fi - 1]
        pts = [self.edge_samples.get(ei) for ei in edges]
        if any(p is None for p in pts):
            return None
        # each edge's run along the loop: side 0 towards side 1, the rest end to end
        flip = [min(np.linalg.norm(pts[0][0] - pts[1][j]) for j in (0, -1)) <
                min(np.linalg.norm(pts[0][-1] - pts[1][j]) for j in (0, -1))]
        for k in (1, 2, 3):
            end = pts[k - 1][0] if flip[k - 1] else pts[k - 1][-1]
            flip.append(np.linalg.norm(end - pts[k][-1]) < np.linalg.norm(end - pts[k][0]))
        # no corner sharper than TENSOR_MIN_CORNER_DEG: the grid's cells there collapse
        # into slivers (on a trimmed blend of gmsh_Solid_56.step, a quad 0.0013 mm wide
        # whose patch turned over when the grid was refined)
        runs = [p[::-1] if f else p for p, f in zip(pts, flip)]
        for k in range(4):
            into, out = runs[k][-1] - runs[k][-2], runs[(k + 1) % 4][1] - runs[(k + 1) % 4][0]
            cos = float(np.dot(-into, out) / max(np.linalg.norm(into) * np.linalg.norm(out), 1e-300))
            if math.degrees(math.acos(max(-1.0, min(1.0, cos)))) < TENSOR_MIN_CORNER_DEG:
                return None
        loop_uv = []
        for ei, f in zip(edges, flip):
            if (fi, ei) not in self.edge_uv:
                self.edge_uv[(fi, ei)] = self._feet_uv(fi, self.edge_samples[ei])
            uv = self.edge_uv[(fi, ei)]
            loop_uv.append(uv[::-1] if f else uv)
        u0, u1, v0, v1 = face.ParameterRange
        scale = np.array([max(u1 - u0, 1e-300), max(v1 - v0, 1e-300)])
        for k in range(4):
            # (a corner whose two sides disagree in (u, v) is across a seam or a period)
            if np.abs((loop_uv[k][-1] - loop_uv[(k + 1) % 4][0]) / scale).max() > TENSOR_CORNER_SHARE:
                return None
        bottom, right, top, left = loop_uv[0], loop_uv[1], loop_uv[2][::-1], loop_uv[3][::-1]
        sides = {edges[0]: ("xi", not flip[0]), edges[1]: ("eta", not flip[1]),
                 edges[2]: ("xi", flip[2]), edges[3]: ("eta", flip[3])}
        return (bottom, right, top, left), sides

    def _tensor_to_free(self, fi):
        """A face laid out as a grid that is meshed freely from now on (a broken chain, a
        fold): by its size map, with its free-form sizing back."""
        self.size_maps.setdefault(fi, None)
        self.sizings[fi] = self.free_sizings.get(fi, self.sizings[fi])

    def _tensor_layout(self, fi):
        """((xi, steps), (eta, steps)) of a face laid out as a grid of the transfinite map
        of its sides, at its refinement (sizing.tensor_steps, once per refinement), or
        None: not such a face, or meshed freely now (a broken chain, a fold)."""
        if fi not in self.tensor or fi in self.unstructured:
            return None
        from NagataWB.meshing import sizing
        key = (fi, self.refinement[fi])
        if key not in self.tensor_steps:
            uv_sides, _ = self._tensor_sides(fi, self.topology[fi - 1]["edges"])
            self.tensor_steps[key] = sizing.tensor_steps(self.faces[fi - 1], uv_sides, self.options,
                                                         self.refinement[fi])
        return self.tensor_steps[key]

    def _tensor_request(self, fi, ei, layout):
        """Elements of a side of a face laid out as a grid: nodes spaced as the grid's
        lines along it (a graded spacing, joined to edge_profiles; the map's parameter
        is the share of the side's length), as many as the integral of 1 / step."""
        from NagataWB.meshing import sizing
        direction, forward = self.tensor[fi][ei]
        params, steps = layout[0] if direction == "xi" else layout[1]
        length = float(self.edges[ei - 1].Length)
        share = params if forward else 1.0 - params
        order = np.argsort(share)
        profile = (share[order] * length, np.maximum(steps[order] * length, 1e-12 * length))
        # and no coarser than the side's turn within the face allows
        turn = self._side_geodesic_spacing(fi, ei)
        if turn is not None:
            profile = _merge_profile(profile, turn)
        if not any(f != fi and f in self.size_maps for f in self.edge_faces.get(ei, ())):
            # graded nodes, but not on an edge of a face meshed by its size map: graded
            # edges send that face to the parameter plane's route, which did worse on
            # B-spline faces than gmsh's own (gmsh_wrenchnut.stp: 54 -> 93 s), so that
            # edge is even, as many as the grading asks
            self.edge_profiles[ei] = _merge_profile(self.edge_profiles.get(ei), profile)
        return max(sizing.profile_count(profile), sizing.tensor_count(params, steps))

    @staticmethod
    def _across(p, q, ext):
        """How far apart p and q are across the sweep: their distance off one line along
        an extrusion's direction, or off one circle about a revolution's axis (their
        heights along it and distances from it)."""
        d = ext["direction"]
        if ext["kind"] == "extrusion":
            return float(np.linalg.norm(np.cross(p - q, d)))
        p, q = p - ext["point"], q - ext["point"]
        return abs(float((p - q) @ d)) + abs(float(np.linalg.norm(np.cross(p, d))) -
                                                float(np.linalg.norm(np.cross(q, d))))

    def _sharp_edge_requests(self):
        """Counts the sharp CAD edges need as curves of their own (see sizing)."""
        from NagataWB.meshing import sizing
        out = {}
        for ei, faces in self.edge_faces.items():
            pts = self.edge_samples.get(ei)
            if pts is None:
                continue
            if len(faces) == 1:
                if self.infos[faces[0] - 1].kind != "plane":
                    continue      # a curved face's own rule sizes its outline
                # a plane's free edge is its outline: nothing else sizes it, and a chord
                # would cut the face short (the edge's own radius sets the radial error)
                out[ei] = sizing.sharp_edge_request(self.edges[ei - 1], pts,
                                                    [self.infos[faces[0] - 1]], self.options,
                                                    outline=True)
                continue
            normals = [sizing.face_normals_at(self.faces[f - 1], self.infos[f - 1], pts,
                                              reference=self._numpy_reference(f)) for f in faces]
            # (NaN where a face has no normal: those points say nothing)
            worst = max(float(np.nanmax(np.append(angle_deg(a, b), 0.0)))
                        for i, a in enumerate(normals) for b in normals[i + 1:])
            if worst >= self.smooth_deg:
                out[ei] = sizing.sharp_edge_request(self.edges[ei - 1], pts,
                                                    [self.infos[f - 1] for f in faces], self.options)
        return out

    def mesh_plan(self):
        from NagataWB.meshing import mesher, sizing
        from NagataWB.errors import CapExceeded
        requests = {}
        face_plans = {}
        self.own_requests = own = {}     # (face, edge) -> what the face's own rule asks
        for fi, info in enumerate(self.infos, start=1):
            if fi in self.tensor and fi in self.unstructured:
                self._tensor_to_free(fi)
            sz = self.sizings[fi]
            tensor = self._tensor_layout(fi)
            steps = {} if fi in self.swept or tensor is not None else \
                {k: v / self.refinement[fi] for k, v in sizing.face_steps(info, sz).items()}
            smap = self._size_map(fi) if fi in self.size_maps and tensor is None else None
            fmetric = self._freeform_metric(fi) if smap is not None else None
            ext = self.swept.get(fi)
            for ei in self.face_edges[fi]:
                pts = self.edge_samples.get(ei)
                if pts is None or fi in self.left_out:
                    continue
                if ext is not None:
                    n = 1 if ei in ext["generators"] and ext["kind"] == "extrusion" \
                        else self._profile_request(fi, ei)
                elif tensor is not None:
                    n = self._tensor_request(fi, ei, tensor)
                elif smap is None:
                    n = self._edge_request(fi, ei, info, steps, pts)
                elif fmetric is not None:
                    n = self._plane_map_edge_request(fi, ei, fmetric, pts)
                else:
                    n = self._map_edge_request(ei, smap, pts)
                own[(fi, ei)] = max(own.get((fi, ei), 1), n)
                requests[ei] = max(requests.get(ei, 1), own[(fi, ei)])
            # triangles on quad-ruled faces are the seed's four triangles per quad
            split = sz.element == "tri" and info.kind != "sphere"
            quads = sz.element == "quad" or split
            if fi in self.unstructured and self.options.elements != "quad":
                # recombined unstructured quads come out distorted, and a distorted Nagata quad
                # has an uncontrolled normal error: triangles there unless quads are forced
                quads = False
            face_plans[fi] = {"quads": quads, "structured": fi not in self.unstructured,
                              "size": sizing.face_element_size(info, steps)}
            if fi in self.unstructured:
                self._try_metric(fi, face_plans)
            if smap is not None:
                face_plans[fi] = self._size_map_plan(smap, fmetric)
            if ext is not None:
                # a grid (the tri policy splits its quads as on a cylinder); meshed freely
                # only as a fallback, no finer than its boundary
                free = fi in self.unstructured
                face_plans[fi] = {"quads": not free or self.options.elements == "quad",
                                  "structured": not free, "size": None}
                self.sizings[fi] = dataclasses.replace(self.sizings[fi], counts={
                    "profile": max(own.get((fi, e), 1) for e in ext["profiles"]), "sweep": 1})
            if tensor is not None:
                # a grid of its (u, v), quads (the tri policy splits them, as on a cylinder)
                face_plans[fi] = {"quads": True, "structured": True, "size": None, "tensor": True}
                self.free_sizings.setdefault(fi, self.sizings[fi])
                (xi, dxi), (eta, deta) = tensor
                self.sizings[fi] = dataclasses.replace(
                    self.sizings[fi], element="tri" if self.options.elements == "tri" else "quad",
                    counts={"xi": sizing.tensor_count(xi, dxi), "eta": sizing.tensor_count(eta, deta)},
                    rule="free-form grid (the transfinite map of its four sides): each line "
                         "spaced by the smallest step along it that the face asks, by SEED.md "
                         "4's circle law for the turn of the normal along it, with the "
                         "free-form gradient terms; its sides no coarser than their turn "
                         "within the face allows at the radial tolerance")
            if info.kind == "plane" and fi in self.unstructured:
                # a plane is exact with any mesh: its boundary nodes as the neighbours need
                # them, the interior growing away from them (recombined quads are exact
                # on a plane too, and half as many)
                face_plans[fi] = {"quads": self.options.elements != "tri", "structured": False,
                                  "size": None, "grading": PLANE_GRADING}
            if info.kind == "plane" and type(self.faces[fi - 1].Surface).__name__ != "Plane":
                # a B-spline (or other) surface recognised as a plane: the mesher may lay it
                # out in the plane itself, by its boundary nodes alone (its p-curves can lie
                # off its edges: a face of gmsh_917_fusee.stp folded on every other route)
                face_plans[fi]["flat"] = mesher.flat_frame(info.surface.point, info.surface.n)
        for ei, n in self.count_floor.items():
            requests[ei] = max(requests.get(ei, 1), n)
        for ei, n in self.sharp_requests.items():
            if ei in self.profile_edges:
                continue          # graded by its own curvature already (_profile_request)
            if ei in self.sweep_edges:
                # straight along an extrusion's sweep: refining the faces beside it
                # asks nothing of it
                requests[ei] = max(requests.get(ei, 1), n)
                continue
            # refined faces refine their sharp edges too
            factor = max(self.refinement[f] for f in self.edge_faces[ei])
            requests[ei] = max(requests.get(ei, 1), int(math.ceil(n * factor - 1e-9)))
        for fi in self.kept_boundaries:
            # re-meshed inside the boundary it had (the pass for folds alone, past the
            # time limit: its neighbours keep their meshes and measures; a fold re-meshed
            # with finer edges made gmsh_Solid_56.step's blend beside it go from 6.1 to
            # 13.0 deg, with no pass after it)
            for ei in self.face_edges[fi]:
                if ei in self.used_counts:
                    requests[ei] = self.used_counts[ei]
        # a face the mesher cannot grid gets isotropic elements and its edges follow that
        # size, else the elements next to a one-element edge are slivers across the face;
        # a face that folded also gets no element larger than the finest spacing on its
        # curved boundary edges (slivers fold where a curved boundary bulges)
        self._break_chains(face_plans, requests)
        self._graded_plane_edges(face_plans, requests)
        aspect_one = set()
        for fi in sorted(self.unstructured):
            if face_plans[fi].get("metric") and not face_plans[fi].get("freeform_metric"):
                if self._metric_fits(fi, face_plans[fi], requests):
                    # the rule's own layout; its triangles no shorter across than half
                    # their length along the circumference (a thin band's triangles, long
                    # along it, have the seed's triangle excess at a small aspect: a
                    # 650 mm cylinder band of an impeller missed by 0.45 deg)
                    steps = self._metric_steps(fi)
                else:
                    # too fine a boundary for the rule's anisotropy: the same layout at
                    # aspect one in 3D (a seam of one element beside such elements left
                    # triangles 1.5 steps wide)
                    steps = sizing.isotropic_steps(self.infos[fi - 1], self._metric_steps(fi))
                    aspect_one.add(fi)
                if not face_plans[fi]["quads"]:
                    steps = sizing.triangle_steps(self.infos[fi - 1], steps)
                face_plans[fi] = self._metric_plan(fi, steps)
                # its edges no coarser than that layout
                for ei in set(self.face_edges[fi]):
                    if ei in self.edge_samples:
                        n = math.ceil(sizing.metric_span(self.infos[fi - 1], steps, self.edge_samples[ei]) - 1e-9)
                        requests[ei] = max(requests.get(ei, 1), int(n))
            if face_plans[fi].get("grading") or face_plans[fi].get("metric"):
                # a plane: no size of its own to push onto its edges; a face meshed by its
                # rule's metric: its edges ask what the rule asks along them
                continue
            edges = [ei for ei in set(self.face_edges[fi]) if ei in self.edge_samples]
            # (only on faces that folded: elsewhere it would push counts into neighbours
            # and change their element shapes, on a torus for the worse)
            spacing = [self.edges[ei - 1].Length / requests.get(ei, 1) for ei in edges
                       if fi in self.fallbacks and type(self.edges[ei - 1].Curve).__name__ != "Line"]
            sizes = [s for s in [face_plans[fi]["size"]] + spacing if s and s > 0]
            if not sizes:
                continue
            size = min(sizes)
            if face_plans[fi]["size"]:
                # the boundary's spacing near the boundary, not over the whole face: one
                # edge crowded by a neighbour made fusee's cylinder 79 341 916 patches
                size = max(size, face_plans[fi]["size"] / FALLBACK_FINER)
            face_plans[fi]["size"] = size
            for ei in edges:
                if fi in self.kept_boundaries:
                    break          # (its edges as they were: see kept_boundaries)
                n = int(math.ceil(self.edges[ei - 1].Length / size - 1e-9))
                requests[ei] = max(requests.get(ei, 1), n)
            finest = min((self.edges[ei - 1].Length / requests.get(ei, 1) for ei in edges), default=size)
            if finest * GROW_RATIO < size:
                # a boundary far finer than the face (narrow free-form neighbours): the
                # interior grows from it to the face's size; gmsh spreading the boundary's
                # spacing over the face filled a cylinder of occt_Ball.brep with 84 270
                # triangles, 66 times its estimate
                face_plans[fi]["grow"] = PLANE_GRADING
        self._grids_again(face_plans, requests)
        self.metric_faces = {fi for fi, p in face_plans.items() if p.get("metric")}
        self.aspect_one = aspect_one & self.metric_faces
        estimate, per_face, counts = self._estimate(face_plans, requests)
        self.count_sources = self._count_sources(counts, requests)
        self.estimates = per_face
        if estimate > self.options.max_patches:
            worst = max(per_face, key=per_face.get)
            edge = max(set(self.face_edges[worst]), key=lambda e: counts.get(e, 1))
            raise CapExceeded("%s: the tolerance needs about %d patches, more than the cap of %d; "
                              "face %d (%s) alone about %d, its edge %d with %d elements (%s) "
                              "(raise --max-patches or loosen the tolerance)"
                              % (self.name, estimate, self.options.max_patches,
                                 self.face_map[worst - 1], self.infos[worst - 1].kind, per_face[worst],
                                 edge, counts.get(edge, 1), self.count_sources[worst]))
        return face_plans, requests

    def _try_metric(self, fi, face_plans):
        """Plan face fi by its rule's metric where it has one (_metric_plan)."""
        face_plans[fi] = self._metric_plan(fi) or face_plans[fi]

    def _metric_fits(self, fi, plan, requests):
        """The rule's metric is kept only where the face's boundary is no finer than
        METRIC_BOUNDARY_SHARE of the rule's element in that metric: near a finer boundary
        (a hole, a small neighbour) its elements are stretched across the boundary's
        spacing in 3D, and such slivers beside a sharp edge missed by 1.4 deg (a
        cylinder with a hole); those faces are laid out at aspect one instead."""
        from NagataWB.meshing import sizing
        info = self.infos[fi - 1]
        steps = self._metric_steps(fi)
        for ei in set(self.face_edges[fi]):
            pts = self.edge_samples.get(ei)
            if pts is None:
                continue
            span = sizing.metric_span(info, steps, pts)
            if span / requests.get(ei, 1) < METRIC_BOUNDARY_SHARE:
                return False
        return True

    def _metric_steps(self, fi):
        """The steps of face fi if it is a curved face meshed freely by its rule's metric
        (sizing.has_rule_metric), else None."""
        from NagataWB.meshing import sizing
        info = self.infos[fi - 1]
        # (not at cusp corners, where errors fall only linearly with the size and the
        # whole face's refinement met the tolerance that local refinement did not: a cone
        # of models.chamfered_hex_nut stayed at 0.197 deg after five passes)
        if fi not in self.unstructured or info.surface is None or info.kind == "plane" \
                or fi in self.swept or fi in self.cusps:
            return None
        steps = {k: v / self.refinement[fi] for k, v in sizing.face_steps(info, self.sizings[fi]).items()}
        return steps if sizing.has_rule_metric(self.faces[fi - 1], info, steps) else None

    def _metric_quads(self, fi):
        # (recombined quads of a free layout came out skewed beside holes and missed by
        # 4.9 deg on a cylinder with a hole, where its triangles missed by 1.4; on a
        # strip of one element across, gmsh inserted a row of nodes and skewed them,
        # 0.34 deg: triangles unless quads are forced, as on every free curved face)
        return self.options.elements == "quad"

    def _metric_plan(self, fi, steps=None):
        """The plan of a curved face of any outline meshed by its rule: in its own (u, v)
        scaled by the rule (sizing.rule_metric; steps: other steps than the rule's), the
        interior graded up to the rule's size from its boundary's spacing, refined where
        refine_locally asked; None where the face has no such metric (planes, free-form
        faces, B-splines recognised as canonical surfaces)."""
        from NagataWB.meshing import sizing
        steps = steps or self._metric_steps(fi)
        if steps is None:
            return None
        su, sv, length = sizing.rule_metric(self.faces[fi - 1], self.infos[fi - 1], steps)
        quads = self._metric_quads(fi)
        if not quads:
            length *= METRIC_TRI_SIZE
        plan = {"quads": quads, "structured": False, "size": length,
                "metric": [su, sv], "grow": PLANE_GRADING}
        if fi in self.metric_maps:
            uv, factor = self.metric_maps[fi]
            plan["plane_size_map"] = np.column_stack([uv * [su, sv], np.zeros(len(uv)),
                                                      factor * length]).tolist()
        return plan

    def _size_map(self, fi):
        """The size map of a free-form face: from its curvature the first time, refined
        by refine() after that."""
        if self.size_maps[fi] is None:
            from NagataWB.meshing import sizing
            self.size_maps[fi] = sizing.freeform_size_map(self.faces[fi - 1], self.infos[fi - 1], self.options,
                                                           reference=self._numpy_reference(fi))
        return self.size_maps[fi]

    def _freeform_metric(self, fi):
        """(su, sv, plane map, patches) of a free-form face laid out by its curvature
        metric (sizing.freeform_metric, made once; the map refined by refine()), or None:
        not at cusp corners (as the rule metric) nor on a face with a pole (a degenerate
        edge, where the plane's metric collapses: such a face of
        gmsh_periodic_u_cst.step missed by 21.6 deg, against 0.72 on its 3D map), nor
        where it has none."""
        if fi not in self.plane_maps:
            from NagataWB.meshing import sizing
            metric = None
            face = self.faces[fi - 1]
            if fi not in self.cusps and not any(e.Degenerated for e in face.Edges):
                metric = sizing.freeform_metric(face, self.options)
            self.plane_maps[fi] = metric
        return self.plane_maps[fi]

    def _plane_map_edge_request(self, fi, ei, fmetric, pts):
        """Elements of an edge of a face laid out by its curvature metric: its span in
        the scaled plane, each stretch in units of the plane map's size there (the
        spacing the plane route gives its boundary is that plane's own)."""
        from NagataWB.meshing import sizing
        su, sv, plane, _ = fmetric
        if (fi, ei) not in self.edge_uv:
            self.edge_uv[(fi, ei)] = self._feet_uv(fi, pts)
        xy = self.edge_uv[(fi, ei)] * [su, sv]
        return sizing.size_map_edge_request(plane, np.column_stack([xy, np.zeros(len(xy))]))

    def _map_edge_request(self, ei, smap, pts):
        """Elements of an edge of a size-map face: evenly spaced nodes (the mesher's
        default), no coarser than the smallest size of the map along the edge; at the
        mean count (sizing.size_map_edge_request, the integral of 1 / size) the edge's
        most curved stretch would be coarser than the map asks there.  (Nodes graded by
        the map through edge_profiles, tried on models.bspline_sheet, made its passes
        grow 9 602 -> 31 470 patches in three refinements; graded only beside grids,
        they sent the faces of gmsh_Top.brep to the parameter plane's route, where
        B-spline faces folded by 55 deg: not used until understood.)"""
        from NagataWB.meshing import sizing
        h = sizing.map_sizes(smap, pts)
        return max(1, int(math.ceil(self.edges[ei - 1].Length / float(h.min()) - 1e-9)))

    def _edge_request(self, fi, ei, info, steps, pts):
        from NagataWB.meshing import sizing
        uv = None
        if info.surface is None and "u" in steps:
            # free-form: the edge's (u, v) on the face, projected once and kept
            if (fi, ei) not in self.edge_uv:
                self.edge_uv[(fi, ei)] = self._feet_uv(fi, pts)
            uv = self.edge_uv[(fi, ei)]
        return sizing.edge_request(info, steps, pts, uv)

    def _planned(self, face_plans, requests):
        """The mesher's own reconciled counts for these plans (one place: mesher.plan_counts)."""
        from NagataWB.meshing import mesher
        topo = mesher.face_topology(self.shape, face_plans, self.topology)
        return topo, mesher.plan_counts(self.shape, topo, face_plans, requests, self.name,
                                        self.cusp_corners)

    def _break_chains(self, face_plans, requests):
        """Structured faces whose paired counts come from far along a chain of grids (a
        tiny edge, a fine neighbour), not from what the face or its edges need, are meshed
        freely instead: the chain stops there."""
        # what the edges need without any pairing (the mesher's own floors at cusps,
        # poles and closed edges included)
        free = {fi: dict(p, structured=False) for fi, p in face_plans.items()}
        _, needs = self._planned(free, requests)
        for _ in range(8):
            topo, counts = self._planned(face_plans, requests)
            broken = []
            for f in topo:
                if not f["structured"]:
                    continue
                e = f["edges"]
                pairs = [(e[0], e[2]), (e[1], e[3])] if len(e) == 4 else [(a, b) for a in e for b in e if a < b]
                for a, b in pairs:
                    need = max(needs.get(a, 1), needs.get(b, 1))
                    if counts.get(a, 1) > max(CHAIN_RATIO * need, need + CHAIN_SLACK) or \
                            counts.get(b, 1) > max(CHAIN_RATIO * need, need + CHAIN_SLACK):
                        broken.append(f["index"])
                        break
            if not broken:
                return
            for fi in broken:
                self.unstructured.add(fi)
                self.chain_broken.add(fi)
                face_plans[fi]["structured"] = False
                if self.options.elements != "quad" and self.infos[fi - 1].kind != "plane":
                    face_plans[fi]["quads"] = False
                self._try_metric(fi, face_plans)
                if fi in self.tensor:
                    # a grid no more: its size map (its edges keep the grid's spacing
                    # this pass)
                    self._tensor_to_free(fi)
                    face_plans[fi] = self._size_map_plan(self._size_map(fi))
                if self.infos[fi - 1].kind == "plane":
                    face_plans[fi].update(quads=self.options.elements != "tri", size=None,
                                          grading=PLANE_GRADING)

    def _grids_again(self, face_plans, requests):
        """A curved four-sided face whose chain of grids was broken (_break_chains) is a
        grid again where, every count planned, its opposite sides came out alike: pairing
        them then asks nothing of any neighbour, and its rule's quads are what the free
        layout only approximates (gmsh_Top.brep: 30 tori of a broken chain, each with its
        own rule's counts on its sides, laid out freely in triangles, all missed by 1.5
        to 4 times the tolerance; every one of its 41 torus grids met it)."""
        topo, counts = self._planned(face_plans, requests)
        for f in topo:
            fi = f["index"]
            e = f["edges"]
            info = self.infos[fi - 1]
            # (an analytic surface: no free-form size map, sweep or transfinite layout)
            if fi not in self.chain_broken or fi in self.fallbacks or len(e) != 4 \
                    or info.kind not in ("cylinder", "cone", "torus") or info.surface is None:
                continue
            if counts.get(e[0], 1) != counts.get(e[2], 1) or counts.get(e[1], 1) != counts.get(e[3], 1):
                continue
            # (quads, which the tri policy splits, as on every such grid)
            face_plans[fi] = {"quads": True, "structured": True, "size": face_plans[fi].get("size")}
            self.unstructured.discard(fi)
            self.chain_broken.discard(fi)

    def _graded_plane_edges(self, face_plans, requests):
        """Edges of graded planes no coarser than the grading allows where they run: the
        size gmsh grows from the rest of the boundary (spacing + grading x distance),
        times QUALITY_JUMP.  Without it a long one-element edge beside a fine hole
        leaves slivers between them (the plane's quality floor, docs/meshing.md)."""
        for fi, plan in face_plans.items():
            if not plan.get("grading"):
                continue
            g = plan["grading"]
            edges = [ei for ei in set(self.face_edges[fi]) if ei in self.edge_samples]
            pts, spacing, owner = [], [], []
            for ei in edges:
                e = self.edges[ei - 1]
                n = requests.get(ei, 1)
                p = np.array([tuple(v) for v in e.discretize(n + 1)])
                pts.append(p)
                spacing.append(np.full(len(p), e.Length / n))
                owner.append(np.full(len(p), ei))
            if len(edges) < 2:
                continue
            pts, spacing, owner = np.concatenate(pts), np.concatenate(spacing), np.concatenate(owner)
            for ei in edges:
                e = self.edges[ei - 1]
                other = owner != ei
                samples = self.edge_samples[ei]
                d = np.linalg.norm(samples[:, None, :] - pts[None, other, :], axis=2)
                h = QUALITY_JUMP * (spacing[other][None, :] + g * d).min(axis=1)
                # the nodes follow that size along the edge (graded, see
                # boundary.discretise_edges): as many as its integral asks
                s = np.linspace(0.0, e.Length, len(samples))
                density = 1.0 / np.minimum(h, e.Length)
                n = int(math.ceil(np.trapz(density, s) - 1e-9))
                if ei in self.cusp_edges:
                    # a cusp needs equal spacings on its two edges (mesher.cusp_pairs):
                    # uniform nodes there, as fine as the finest graded spacing
                    n = max(n, int(math.ceil(e.Length / float(h.min()) - 1e-9)))
                    if n > requests.get(ei, 1):
                        requests[ei] = n
                        self.quality_raised[ei] = n
                    continue
                if n > requests.get(ei, 1):
                    requests[ei] = n
                    self.quality_raised[ei] = n
                    # (a bound: nodes the faces beside it add go where it is coarsest)
                    self.edge_profiles[ei] = _merge_profile(self.edge_profiles.get(ei), (s, h, True))
        self._even_skewed_grids(face_plans, requests)

    def _even_skewed_grids(self, face_plans, requests):
        """Both sides across a four-sided curved grid evenly spaced where their spacing
        profiles differ (one graded by a plane beside it, the other even or graded by
        another): the grid's lines join nodes spaced alike, or its cells are skewed
        (gmsh_part.step's cylinder beside two planes: 140 deg corners, 5.3 deg, refined
        from 11 to 342 patches)."""
        from NagataWB.meshing import boundary
        for fi, plan in face_plans.items():
            sides = self.topology[fi - 1]["edges"]
            # (analytic grids: a free-form grid's sides are graded alike by its layout)
            if not plan.get("structured") or len(sides) != 4 or len(set(sides)) != 4 \
                    or self.infos[fi - 1].kind == "plane" or self.infos[fi - 1].surface is None \
                    or any(e not in self.edge_samples for e in sides):
                continue
            for k in (0, 1):
                a, b, beside = sides[k], sides[k + 2], sides[k + 1]
                if a not in self.edge_profiles and b not in self.edge_profiles:
                    continue
                n = max(requests.get(a, 1), requests.get(b, 1))
                ends = self.edge_samples[beside][[0, -1]]
                at = [int(np.linalg.norm(ends - self.edge_samples[x][-1], axis=1).min()
                          < np.linalg.norm(ends - self.edge_samples[x][0], axis=1).min()) for x in (a, b)]
                shares = []
                for x in (a, b):
                    length = self.edges[x - 1].Length
                    profile = self.edge_profiles.get(x)
                    t = boundary.graded_lengths(length, n, profile) / length if profile is not None \
                        else np.linspace(0.0, 1.0, n + 1)
                    shares.append(t)
                if at[0] != at[1]:
                    shares[1] = 1.0 - shares[1][::-1]
                # (nodes across from each other more than a tenth of a spacing apart)
                if np.abs(shares[0] - shares[1]).max() * n > 0.1:
                    for x in (a, b):
                        self.edge_profiles.pop(x, None)

    def _estimate(self, face_plans, requests):
        """(total, {face: patches}, counts): patches each face will get, from the counts the
        mesher will use: a grid's n0 x n1, a free face's area over its element size, a
        graded plane about twice its boundary nodes."""
        topo, counts = self._planned(face_plans, requests)
        per_face = {}
        for f in topo:
            fi = f["index"]
            edges = set(self.face_edges[fi])
            boundary = sum(counts.get(e, 1) for e in edges)
            if f["structured"]:
                e = f["edges"]
                n = counts.get(e[0], 1) * counts.get(e[1], 1)
            elif face_plans[fi].get("estimate"):
                n = max(boundary, int(face_plans[fi]["estimate"]))
            elif face_plans[fi].get("size_map") is not None:
                from NagataWB.meshing import sizing
                n = max(boundary, sizing.size_map_patches(face_plans[fi]["size_map"], self.faces[fi - 1].Area))
            elif face_plans[fi].get("size"):
                h = face_plans[fi]["size"]
                n = max(boundary, int(meshplan.free_mesh_elements(self.faces[fi - 1].Area, h)))
            else:
                n = 2 * boundary
            per_face[fi] = n
        return sum(per_face.values()), per_face, counts

    def _count_sources(self, counts, requests):
        """{face: what fixed its largest count}: its own rule, a neighbour's rule on a
        shared edge, or the pairing of a structured chain (or the mesher's floors)."""
        out = {}
        for fi, edges in self.face_edges.items():
            worst, why = 1.0, "rule"
            for ei in set(edges):
                c = counts.get(ei, 1)
                mine = self.own_requests.get((fi, ei), 1)
                if c <= mine:
                    continue
                ratio = c / mine
                if ratio <= worst:
                    continue
                worst = ratio
                askers = [f for f in self.edge_faces.get(ei, ()) if self.own_requests.get((f, ei), 1) >= c]
                if askers:
                    why = "neighbour (face %d's rule on edge %d)" % (self.face_map[askers[0] - 1], ei)
                elif ei in self.quality_raised and c <= self.quality_raised[ei]:
                    why = "quality (edge %d of a graded plane)" % ei
                elif c <= requests.get(ei, 1):
                    why = "sharp edge or refinement (edge %d)" % ei
                else:
                    why = "pairing (edge %d, a structured chain)" % ei
            out[fi] = why
        return out


def _merge_profile(old, new):
    """The finer of two spacing profiles (arc lengths, spacings[, bound]) of one edge, on
    the union of their arc lengths; a bound (boundary.graded_lengths) only if both are."""
    if old is None:
        return new
    s = np.union1d(old[0], new[0])
    h = np.minimum(np.interp(s, old[0], old[1]), np.interp(s, new[0], new[1]))
    bound = len(old) > 2 and bool(old[2]) and len(new) > 2 and bool(new[2])
    return (s, h, True) if bound else (s, h)
