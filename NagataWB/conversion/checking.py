# SPDX-License-Identifier: LGPL-2.1-or-later
"""Measuring a pass's patches against the CAD (stage 6): per face and per patch,
and the straightening of folded patches' curves at the end."""
import copy
import math
import time

import numpy as np

from NagataWB.conversion.settings import APEX_RADIAL_FLOOR, CUSP_STRAIGHTEN_DEG, FOLD_DEG


class Checking:
    """A stage of conversion.plan.Plan, on its state (see the module)."""

    # ------------------------------------------------------------ verification
    def verify(self, model, verify, progress=None):
        """{face: worst tolerance ratio} of the faces that miss; progress(k, n) before each."""
        failing = {}
        opt = self.options
        for fi, info in enumerate(self.infos, start=1):
            if progress is not None:
                progress(fi, len(self.infos))
            if fi in self.mesh_failed:
                self.measured[fi], self.patch_counts[fi] = {}, 0
                continue
            ref = self._reference(fi, info, verify)
            key = _face_patch_key(model, fi)
            self.patch_counts[fi] = sum(int((model.blocks[k]["face"] == fi).sum()) for k in model.KINDS)
            t_face = time.perf_counter()
            if self.measured_key.get(fi) == key:
                maxima = self.measured[fi]      # the same patches as last pass: same errors
            elif self.deadline is not None and self.passes > 0 and not self.measure_all \
                    and t_face > self.deadline:
                # the time limit has run out in a refinement pass: reported failed, not
                # verified.  The first pass is measured whole whatever the time: at a
                # 100 s limit a 1 018-face part (pythonocc's 11752.stp) was still
                # meshing it at 100 s, and every face came out failed, unmeasured
                self.unverified.add(fi)
                self.measured[fi], self.measured_key[fi] = {}, None
                failing[fi] = math.inf
                continue
            else:
                per_kind, maxima = verify.measure_face(model, fi, ref, freeform=info.surface is None,
                                                       fine=self.plane_maps.get(fi) is not None,
                                                       tolerance=opt.tolerance_dict())
                self.patch_measures[fi] = per_kind
                self.patch_errors.pop(fi, None)
                if _worst_ratio(maxima, opt) > 1.0:
                    # a face that misses: each patch's centre and worst ratio (where a
                    # free face is refined, and whether a gapped face's worst lies along
                    # its edges: refinement)
                    ratios = verify.patch_ratios(per_kind, opt.tolerance_dict())
                    centres = verify.patch_centres(model, fi)
                    self.patch_errors[fi] = (np.concatenate([centres[k] for k in ratios]),
                                             np.concatenate([ratios[k] for k in ratios]))
            seconds = self.seconds.setdefault(fi, {})
            seconds["verify"] = round(seconds.get("verify", 0.0) + time.perf_counter() - t_face, 3)
            self.measured[fi] = maxima
            self.measured_key[fi] = key
            self.unverified.discard(fi)
            ratio = _worst_ratio(maxima, opt)
            if ratio > 1.0:
                failing[fi] = ratio
        return failing

    def _reference(self, fi, info, verify):
        """What face fi is measured against: its recognised surface (a fitted one only
        if it lies off the face by less than FIT_SHARE of the tolerance over a grid of
        it: _checked_fit), else the CAD face.  (Measured against the CAD face, a fusee
        B-spline cylinder exact to 1e-10 deg "missed" by 3.6 deg at its edges, which lie
        0.003 off it: the feet of patch points beyond its parameter box.)"""
        if info.surface is not None:
            return _reference_surface(info, self.options.flip)
        return verify.FaceReference(self.faces[fi - 1], flip=self.options.flip)

    def remeasure(self, model, verify, changed):
        """After straightening: the patches whose curves changed ({kind: mask over the
        model's blocks}) measured again, and their faces' maxima updated (only those
        patches: the first pass of a large file can have used all the time there is).
        A face never measured stays not verified."""
        for fi, info in enumerate(self.infos, start=1):
            if fi not in self.patch_measures or fi in self.unverified:
                continue
            mine = {k: m[model.blocks[k]["face"] == fi] for k, m in changed.items()}
            if not any(m.any() for m in mine.values()):
                continue
            ref = self._reference(fi, info, verify)
            freeform = info.surface is None
            maxima = verify.remeasure_patches(model, fi, ref, self.patch_measures[fi], mine, freeform=freeform)
            if _worst_ratio(maxima, self.options) <= 1.0:
                # (the other patches were searched only near the old maxima: a face that
                # now passes is measured whole before it is called ok)
                self.patch_measures[fi], maxima = verify.measure_face(
                    model, fi, ref, freeform=freeform, fine=self.plane_maps.get(fi) is not None,
                    tolerance=self.options.tolerance_dict())
            self.measured[fi] = maxima
            self.measured_key[fi] = _face_patch_key(model, fi)

    def folded(self):
        """Faces measured with a fold (a normal error past FOLD_DEG)."""
        return {fi for fi, m in self.measured.items() if (m.get("max_normal_deg") or 0.0) > FOLD_DEG}

    def straighten(self, model, folded, assemble, verify):
        """Straighten the curves of the folded faces' patches that fold (in place), and
        measure the changed patches again; returns how many mesh edges changed.  The
        curves changed are those of the neighbours too: a neighbour that met the
        tolerance and no longer does keeps its curves, the folded face's edges with it,
        unless a folded face beside it no longer folds (gmsh_model1.igs: a cusp's fold on
        a cylinder, not undone, cost three 45-degree cylinders beside it 0.01 -> 2.8 deg;
        an OCC-triangulated disc's ear unfolded costs the cone beside it 1.2 deg, and a
        patch turned over is the worse miss)."""
        done = 0
        # first the sides at the cusp corners of collapsed quads, on the cusp faces whose
        # patches turn by over CUSP_STRAIGHTEN_DEG (folded or not: their error sits at the
        # corner and does not fall with refinement)
        cusp_faces = {fi for fi in self.cusps if (self.measured.get(fi, {}).get("max_normal_deg") or 0.0)
                      > CUSP_STRAIGHTEN_DEG}
        if cusp_faces:
            from scipy.spatial import cKDTree
            points = np.array([p for fi in sorted(cusp_faces) for p in self.cusps[fi]], float)
            d, k = cKDTree(model.nodes).query(points)
            cusp_nodes = set(k[d <= 1e-7 * self.size].tolist())
            n, _ = self._straighten_step(model, folded | cusp_faces, verify,
                                         lambda: assemble.straighten_cusp_sides(model, cusp_nodes, cusp_faces),
                                         cap_deg=CUSP_STRAIGHTEN_DEG)
            done += n
            folded = {fi for fi in folded if (self.measured.get(fi, {}).get("max_normal_deg") or 0.0) > FOLD_DEG}
        if not folded:
            return done
        keep = set()
        for _ in range(4):
            n, harmed = self._straighten_step(model, folded, verify,
                                              lambda: assemble.straighten_folds(model, folded, keep))
            if n or not harmed:
                return done + n
            keep |= harmed
        return done

    def _straighten_step(self, model, folded, verify, change, cap_deg=None):
        """One straightening, change() (in place on the model's curves: (mesh edges
        changed, {kind: mask of the patches changed})), its patches measured again; undone
        if it put a face that met the tolerance out of it, unless a folded face beside
        that one no longer folds, and in any case if it turned a face other than `folded`'s
        by more than cap_deg where it was not before.  Returns (mesh edges changed and
        kept, faces harmed)."""
        saved_c = {k: b["c"].copy() for k, b in model.blocks.items()}
        n, changed = change()
        if not n:
            return 0, set()
        touched = {int(fi) for k, m in changed.items() for fi in np.unique(model.blocks[k]["face"][m])}
        saved = {fi: (self.measured.get(fi), self.measured_key.get(fi),
                      copy.deepcopy(self.patch_measures.get(fi))) for fi in touched}
        passed = {fi for fi in touched if fi not in folded and self.measured.get(fi)
                  and _worst_ratio(self.measured[fi], self.options) <= 1.0}
        self.remeasure(model, verify, changed)
        unfolded = {fi for fi in folded if (self.measured.get(fi, {}).get("max_normal_deg") or 0.0) <= FOLD_DEG}
        harmed = {fi for fi in passed if _worst_ratio(self.measured[fi], self.options) > 1.0
                  and not any(set(self.face_edges[fi]) & set(self.face_edges[f]) for f in unfolded)}
        if cap_deg is not None:
            def turn(m):
                return (m or {}).get("max_normal_deg") or 0.0
            harmed |= {fi for fi in touched if fi not in folded and turn(self.measured.get(fi)) > cap_deg
                       and turn(self.measured.get(fi)) > turn(saved[fi][0])}
        if not harmed:
            return n, set()
        for k, b in model.blocks.items():
            b["c"] = saved_c[k]
        for fi, (measured, key, per_kind) in saved.items():
            self.measured[fi], self.measured_key[fi] = measured, key
            if per_kind is not None:
                self.patch_measures[fi] = per_kind
        return 0, harmed


def _face_patch_key(model, face):
    """A digest of one face's patches (positions and edge vectors)."""
    import hashlib
    h = hashlib.sha1()
    for kind in model.KINDS:
        b = model.blocks[kind]
        sel = b["face"] == face
        h.update(np.ascontiguousarray(model.nodes[b["conn"][sel]]).tobytes())
        h.update(np.ascontiguousarray(b["c"][sel]).tobytes())
    return h.hexdigest()


def _reference_surface(info, flip):
    """The analytic surface a face is measured against (its orientation flipped with
    the patches; the radial error undefined in the apex region of a cone)."""
    import copy
    s = copy.copy(info.surface)
    if flip and info.kind == "plane":
        s.n = -s.n          # a plane's orientation is its normal
    elif flip:
        s.sense = -s.sense
    if info.kind == "cone":
        r_max = info.extents["radius_max"] / math.cos(info.surface.semi_angle)
        s.min_char_radius = APEX_RADIAL_FLOOR * abs(r_max)
    return s


def _worst_ratio(maxima, options):
    """Largest measured/admissible ratio over the tolerances given (> 1: the face fails)."""
    worst = 0.0
    for key, tol in (("max_radial_percent", options.radial_percent), ("max_normal_deg", options.normal_deg),
                     ("max_distance", options.distance)):
        v = maxima.get(key)
        if tol is None or v is None:
            continue
        worst = max(worst, v / tol)
    return worst
