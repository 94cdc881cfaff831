# SPDX-License-Identifier: LGPL-2.1-or-later
"""Refining between passes (stage 7): smaller elements where faces miss, locally
where their layout allows, and the reasons to stop (a gap in the file, an error that
no longer falls)."""
import math

import numpy as np

from NagataWB.conversion.settings import (BOUNDARY_GAP_SHARE, FOLD_DEG, SLOW_ORDER, FEWER_MISSES,
    WORST_MOVED, MAP_ORDER, MAP_AIM, GAP_MISS_REACH)


class Refining:
    """A stage of conversion.plan.Plan, on its state (see the module)."""

    def keep_last_pass(self, kept, refinement_run):
        """A planned pass is not run: back to the last run pass's estimates, count
        sources and refinement (the report describes the patches written)."""
        self.estimates, self.count_sources = kept
        self.refinement, self.passes = refinement_run, self.passes - 1

    def refine(self, failing):
        """Smaller steps on failing faces: errors fall like step^3 (normal) to step^4 (radial),
        so a factor of ratio^(1/3), between 1.25 and 2, reaches the tolerance in a pass or two."""
        from NagataWB.meshing import sizing
        self.passes += 1
        # (what restore_lost goes back to for a face the next pass cannot mesh)
        self.last_refined = set(failing)
        # (the plan of the pass before the last: a face worse for its last refinement
        # goes back to it)
        earlier = self.before_refine
        back = []
        self.before_refine = {"refinement": dict(self.refinement), "size_maps": dict(self.size_maps),
                              "metric_maps": dict(self.metric_maps), "plane_maps": dict(self.plane_maps),
                              "count_floor": dict(self.count_floor),
                              "unstructured": set(self.unstructured), "fallbacks": set(self.fallbacks)}
        for fi, ratio in failing.items():
            past = self.history.setdefault(fi, [])
            past.append(ratio)
            normal = self.measured.get(fi, {}).get("max_normal_deg")
            folded = normal is not None and normal > FOLD_DEG
            # (a fold is re-meshed freely first; one that stays after that, or on an
            # extrusion's grid, is the file's, and refining does not unfold it)
            may_freeze = not folded or fi in self.fallbacks
            if len(past) >= 2 and fi in self.factors:
                # the order of convergence the last refinement showed
                self.orders.setdefault(fi, []).append(
                    math.log(max(past[-2] / ratio, 1e-300)) / math.log(self.factors[fi]))
            elif fi in self.size_maps:
                # a free-form face refines its size map locally: the step it took is told
                # by its patch count, so one whose error does not fall as its patches
                # multiply stops being refined (see SLOW_ORDER)
                counts = self.count_history.setdefault(fi, [])
                counts.append(self.patch_counts.get(fi, 0))
                if len(past) >= 2 and len(counts) >= 2 and counts[-2] > 0 \
                        and counts[-1] > 1.1 * counts[-2]:
                    step = math.sqrt(counts[-1] / counts[-2])
                    self.orders.setdefault(fi, []).append(
                        math.log(max(past[-2] / ratio, 1e-300)) / math.log(step))
            slow = self.orders.get(fi, [])[-2:]
            stalled = len(past) >= 3 and ratio > 0.9 * past[-2] and past[-2] > 0.9 * past[-3]
            # a free-form face's per-patch centres and ratios of the last pass
            map_errors = self.patch_errors.get(fi) if fi in self.size_maps else None
            if map_errors is not None:
                # a free face is remeshed whole, so its worst patch moves: it has stalled
                # only where the worst patch stays where it was and the misses are as many
                centres, ratios = map_errors
                misses = self.miss_history.setdefault(fi, [])
                worst = centres[int(np.nanargmax(ratios))] if np.isfinite(ratios).any() else None
                misses.append((int(np.count_nonzero(ratios > 1.0)), worst))
                if len(misses) >= 2:
                    (before, where), (now, here) = misses[-2], misses[-1]
                    moved = where is not None and here is not None and np.linalg.norm(here - where) > \
                        WORST_MOVED * float(sizing.map_sizes(self._size_map(fi), here[None])[0])
                    # (and only while the worst still falls: one that rises, as on the
                    # face of gmsh_periodic_u_cst.step whose CAD edges lie off it, 5.09,
                    # 7.68, 11.58, is frozen as before)
                    if (moved or now < FEWER_MISSES * before) and ratio < past[-2]:
                        stalled = False
            if not folded and self._gap_explains(fi, self.gap_offset(fi), self.measured.get(fi, {})) \
                    and self._worst_along_edges(fi):
                # its worst patch lies along the edges whose gap explains the miss: finer
                # elements would only tilt it more, and the face misses by its gap anyway
                # (GAP_MISS_REACH)
                self.frozen.add(fi)
                continue
            if len(past) >= 2 and ratio >= past[-2] and \
                    self._gap_explains(fi, self.gap_offset(fi), self.measured.get(fi, {})):
                # a miss the file's gap explains that the last refinement did not lower:
                # finer elements only tilt more against the gap (gmsh_Block.stp's cylinder
                # 255 went from 722 to 111 523 patches, 1.54 to 1.97 deg)
                stalled = True
                if ratio > past[-2] and earlier is not None:
                    # and one it raised goes back to its plan before, its best, folded or
                    # not (gapped faces of gmsh_SampleCrankshaft4A.stp went 12, 21, 37 deg
                    # and 12, 35 deg, the second then re-meshed freely as a fold)
                    self.frozen.add(fi)
                    back.append(fi)
                    continue
            if self.plane_maps.get(fi) is not None and len(past) >= 2 and ratio >= past[-2] \
                    and not self._gap_explains(fi, self.gap_offset(fi), self.measured.get(fi, {})):
                # a face laid out by its curvature metric whose error did not fall: its
                # isotropic 3D map from now on, which the mesher follows more closely (a
                # thread's flank went 1.85, 2.97, 2.23, 2.23, 3.57 times the tolerance in
                # the plane, refined where it missed)
                self.plane_maps[fi] = None
                self.size_maps[fi] = None       # (its first map again, refined as before)
                self.history[fi] = [ratio]      # (judged afresh on that map)
                for record in (self.count_history, self.miss_history, self.orders):
                    record.pop(fi, None)
                continue
            if may_freeze and (stalled or (len(slow) == 2 and max(slow) < SLOW_ORDER)):
                # refining did not help, twice (a free mesh's worst element may not improve
                # in one pass; a node the file puts off its face never does), or helped far
                # less than the steps shrank (an error that is not the mesh's: counts
                # doubling each pass for 1 % of gain blew fusee's cylinder 79 up to
                # 341 916 patches): stop refining
                self.frozen.add(fi)
            if folded and fi in self.swept:
                # a fold on an extrusion's grid is the file's (edges far off the face, as
                # at gmsh_mesh_T106_V3's trailing edge): refining only crowds the faces
                # beside it, whose meshes then fold too
                self.frozen.add(fi)
            if fi in self.frozen:
                continue
            if fi in self.metric_faces and fi in self.patch_errors and fi not in self.size_maps:
                self.refine_locally(fi, *self.patch_errors[fi])
                continue
            if map_errors is not None:
                # smaller sizes only around the patches that miss, by their own ratios
                # (centres, ratios: unpacked above)
                floor = sizing.MIN_SIZE_FRACTION * self.faces[fi - 1].BoundBox.DiagonalLength
                self.size_maps[fi] = sizing.refine_size_map(self._size_map(fi), centres,
                                                            ratios / MAP_AIM, order=MAP_ORDER,
                                                            min_size=floor)
                if self.plane_maps.get(fi) is not None:
                    self._refine_plane_map(fi, centres, ratios)
                continue
            if folded and fi not in self.fallbacks:
                # (not an extrusion's: frozen above) a folded grid (a squashed corner of a three-sided face, slivers along a
                # long curved side) does not unfold by refining it: mesh the face freely,
                # no coarser than its curved boundary (see mesh_plan)
                self.unstructured.add(fi)
                self.fallbacks.add(fi)
                continue
            # at most 2x per pass: a far-off ratio usually means a bad element, not a
            # uniformly coarse face, and must not blow the patch count up
            order = 3.0
            if len(past) >= 2 and fi in self.factors:
                # the order the face showed in its last refinement (a cusp corner converges
                # only linearly), between 1 and 3
                order = min(3.0, max(1.0, self.orders[fi][-1]))
            factor = min(2.0, max(1.25, ratio ** (1.0 / order)))
            self.factors[fi] = factor
            self.refinement[fi] *= factor
            # relative to the counts the face got, which its neighbours may have raised
            # far above its own rule's: else refining a grid can leave its mesh unchanged
            # (curved edges only: along a straight edge of a ruled face the rules ask
            # for nothing, and extra counts there only spread into the neighbours). Not
            # on a free mesh, which its own element size refines: its boundary's counts,
            # raised by narrow free-form neighbours, grew by the factor each pass and
            # filled a cylinder of occt_Ball.brep with 253 073 triangles, 113 times its
            # estimate
            if fi in self.unstructured:
                continue
            ext = self.swept.get(fi, {})
            sweep = ext.get("generators", ()) if ext.get("kind") == "extrusion" else ()
            for ei in set(self.face_edges[fi]):
                if ei in sweep:
                    continue      # exact with one element along an extrusion's sweep
                if ei in self.used_counts and type(self.edges[ei - 1].Curve).__name__ != "Line":
                    self.count_floor[ei] = max(self.count_floor.get(ei, 1),
                                               int(math.ceil(self.used_counts[ei] * factor - 1e-9)))
        if back:
            # (edges beside a face refined now keep its counts)
            refined = set(failing) - self.frozen
            self.undo_refine(back, earlier, keep_edges={ei for f in refined for ei in self.face_edges[f]})

    def _refine_plane_map(self, fi, centres, ratios):
        """The plane map of a face laid out by its curvature metric, refined where its
        patches miss (sizing.refine_size_map in the scaled plane, at the (u, v) of the
        centres of the patches that miss)."""
        from NagataWB.meshing import sizing
        su, sv, plane, patches = self.plane_maps[fi]
        miss = np.isfinite(ratios) & (ratios > 1.0)
        if not miss.any():
            return
        uv = self._feet_uv(fi, centres[miss], polyline=False)
        xy = np.column_stack([uv * [su, sv], np.zeros(len(uv))])
        refined = sizing.refine_size_map(plane, xy, ratios[miss] / MAP_AIM, order=MAP_ORDER,
                                         min_size=sizing.MIN_SIZE_FRACTION * float(plane[:, 3].min()))
        # (the estimate grows as the map's mean 1 / h^2)
        grown = float(np.mean(refined[:, 3] ** -2.0) / np.mean(plane[:, 3] ** -2.0))
        self.plane_maps[fi] = (su, sv, refined, int(math.ceil(patches * grown)))

    def _feet_uv(self, fi, points, polyline=True):
        """(u, v) of points on a free-form face, continuous along their polyline (if
        polyline): numpy feet where its surface has them (sizing.face_parameters)."""
        from NagataWB.meshing import sizing
        return sizing.face_parameters(self.faces[fi - 1], np.asarray(points, float),
                                      self._numpy_reference(fi), polyline=polyline)

    def refine_locally(self, fi, centres, ratios):
        """Smaller elements only where a face laid out by its rule's metric misses: each
        patch over the tolerance asks for its size over ratio^(1/3) (errors fall like
        step^3 to step^4), between 1.25 and 2 times smaller, at its centre's (u, v); the
        rest keep theirs.  The edges beside such patches get as many more nodes (the
        boundary's spacing is the elements' there).  Refining the whole face multiplied a
        crankshaft's cylinders 1.25 to 1.7 times over in both directions for a few
        patches at their holes."""
        from NagataWB.meshing import sizing
        face = self.faces[fi - 1]
        uv = _face_uv(face, centres)
        old_uv, old_factor = self.metric_maps.get(fi, (np.zeros((0, 2)), np.zeros(0)))
        steps = self._metric_steps(fi)
        su, sv, length = sizing.rule_metric(face, self.infos[fi - 1], steps)
        scale = np.array([su, sv])
        # the factor each patch had (its nearest map point within one element), then
        # the smaller one it asks for
        current = np.ones(len(uv))
        if len(old_uv):
            from scipy.spatial import cKDTree
            d, k = cKDTree(old_uv * scale).query(uv * scale)
            near = d <= length
            current[near] = old_factor[k[near]]
        shrink = np.where(ratios > 1.0, np.clip(np.nan_to_num(ratios, nan=2.0, posinf=2.0) ** (1.0 / 3.0),
                                                1.25, 2.0), 1.0)
        factor = current / shrink
        self.metric_maps[fi] = (uv, factor)     # (the new patches cover the whole face)
        missing = centres[ratios > 1.0]
        if not len(missing):
            return
        from scipy.spatial import cKDTree
        tree = cKDTree(missing)
        for ei in set(self.face_edges[fi]):
            pts = self.edge_samples.get(ei)
            if pts is None or ei not in self.used_counts:
                continue
            d, k = tree.query(pts)
            # (an edge within about one element of a missing patch)
            near = d <= 2.0 * self.edges[ei - 1].Length / max(self.used_counts[ei], 1) + length
            if near.any():
                worst = float(shrink[ratios > 1.0][k[near]].max())
                self.count_floor[ei] = max(self.count_floor.get(ei, 1),
                                           int(math.ceil(self.used_counts[ei] * worst - 1e-9)))

    def _numpy_reference(self, fi):
        """Face fi's verify.FaceReference if its surface is evaluated with numpy, else
        None; made once per face (not once per edge and face that asks), and used only
        for feet of points, not for verification (whose references remember feet
        between calls)."""
        if fi not in self.numpy_references:
            from NagataWB.verification import bspline, verify
            ref = None
            if self.infos[fi - 1].surface is None and bspline.supports(self.faces[fi - 1].Surface):
                ref = verify.FaceReference(self.faces[fi - 1], remember=False)
            self.numpy_references[fi] = ref if ref is not None and ref.vectorised else None
        return self.numpy_references[fi]

    def gap_offset(self, fi):
        """How far the face's edge nodes stay off its surface in the last mesh, where
        every one of them was put on all its faces it could be (_nodes_on_faces), else
        its CAD edges' offset (boundary_offset): the gap the patches must follow."""
        if fi in self.edge_node_offsets:
            return self.edge_node_offsets[fi]
        return self._boundary_offset_once(fi)

    def _boundary_offset_once(self, fi):
        """boundary_offset(fi), computed once per face (its edges do not change)."""
        if fi not in self.offsets:
            self.offsets[fi] = self.boundary_offset(fi)
        return self.offsets[fi]

    def boundary_offset(self, fi):
        """Largest distance of the face's CAD edges (their samples) from its surface: a gap
        the file leaves between a face and its boundary, which the patches cannot close
        (they follow the edges, shared with the neighbours)."""
        import FreeCAD
        surface = self.faces[fi - 1].Surface
        worst = 0.0
        for ei in set(self.face_edges[fi]):
            for p in self.edge_samples.get(ei, ()):
                x = FreeCAD.Vector(*p)
                worst = max(worst, (surface.value(*surface.parameter(x)) - x).Length)
        return worst

    def _gap_explains(self, fi, offset, measured):
        """Whether a gap of `offset` between the face and its edges accounts for its miss:
        it is most of the face's distance error, and alone it would use up a good share of
        a tolerance (the slope it forces over the face's mean element, or the distance)."""
        if offset < BOUNDARY_GAP_SHARE * (measured.get("max_distance") or math.inf):
            return False
        opt = self.options
        patches = max(1, self.patch_counts.get(fi, 1))
        element = math.sqrt(self.faces[fi - 1].Area / patches)
        slope_deg = math.degrees(math.atan2(offset, element))
        return ((opt.normal_deg is not None and slope_deg >= BOUNDARY_GAP_SHARE * opt.normal_deg)
                or (opt.distance is not None and offset >= BOUNDARY_GAP_SHARE * opt.distance))

    def _worst_along_edges(self, fi):
        """Whether the patch of face fi that missed most in the last pass has its centre
        within GAP_MISS_REACH of the face's mean elements of its CAD edges (False where
        its patches' errors were not kept, or none missed)."""
        errors = self.patch_errors.get(fi)
        if errors is None:
            return False
        centres, ratios = errors
        ratios = np.nan_to_num(ratios, nan=0.0)
        if not len(ratios) or ratios.max() <= 1.0:
            return False
        runs = [self.edge_samples[ei] for ei in set(self.face_edges[fi]) if ei in self.edge_samples]
        if not runs:
            return False
        a = np.concatenate([r[:-1] for r in runs])
        ab = np.concatenate([r[1:] for r in runs]) - a
        p = centres[int(np.argmax(ratios))]
        # its distance to the nearest segment of the edges' polylines
        t = np.clip(((p - a) * ab).sum(axis=1) / np.maximum((ab * ab).sum(axis=1), 1e-300), 0.0, 1.0)
        distance = float(np.linalg.norm(a + t[:, None] * ab - p, axis=1).min())
        element = math.sqrt(self.faces[fi - 1].Area / max(1, self.patch_counts.get(fi, 1)))
        return distance <= GAP_MISS_REACH * element

    def _miss_reason(self, fi, attempts, refinement_stopped):
        """Why a meshed and measured face still misses the tolerance, in a sentence."""
        ratios = ", ".join("%.3g" % r for r in self.history.get(fi, [])[-3:])
        taken = [a[1] for a in attempts if a and a[0] == "taken"]
        if taken:
            why = "no route meshed it without folds (%s)" % taken[-1]
        elif fi in self.frozen:
            why = ("refining it stopped lowering its error (worst measured/admissible ratio "
                   "of its last passes: %s)" % ratios)
        elif refinement_stopped:
            why = "refinement stopped before it met the tolerance (%s)" % refinement_stopped
        else:
            why = "still over the tolerance after the last refinement pass (%d, --refine-passes)" \
                % self.options.refine_passes
        return why


def _face_uv(face, points):
    """(u, v) of points on an analytic face, in the branch of its parameter range
    (OCC's projection gives a periodic parameter in [0, period))."""
    import FreeCAD
    s = face.Surface
    uv = np.array([s.parameter(FreeCAD.Vector(*map(float, p))) for p in points]).reshape(-1, 2)
    u0, _, v0, _ = face.ParameterRange
    if s.isUPeriodic():
        uv[:, 0] = u0 + np.mod(uv[:, 0] - u0, s.UPeriod())
    if s.isVPeriodic():
        uv[:, 1] = v0 + np.mod(uv[:, 1] - v0, s.VPeriod())
    return uv
