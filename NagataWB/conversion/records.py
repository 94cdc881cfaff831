# SPDX-License-Identifier: LGPL-2.1-or-later
"""The report's record of each face (stage 8): what it is, its plan and mesh,
what was measured, and why it stopped."""
from NagataWB.conversion.checking import _worst_ratio


class Recording:
    """A stage of conversion.plan.Plan, on its state (see the module)."""

    def face_records(self, face_map, prep, refinement_stopped=None):
        records = []
        flipped_faces = set(prep.get("flipped_faces", ())) if isinstance(prep, dict) else set()
        for fi, info in enumerate(self.infos, start=1):
            sz = self.sizings[fi]
            meas = self.measured.get(fi, {})
            ratio = _worst_ratio(meas, self.options)
            route, attempts = self.routes.get(fi, ("", []))
            records.append({
                "index": int(face_map[fi - 1]), "type": info.kind, "params": info.params,
                "source_type": getattr(info, "source_type", None),
                "flipped": bool(self.options.flip) != (face_map[fi - 1] in flipped_faces),
                "rule": sz.rule, "element": sz.element, "counts": dict(sz.counts),
                "refinement": round(self.refinement[fi], 6), "patches": self.patch_counts.get(fi, 0),
                "mesh": "unstructured" if fi in self.unstructured else "structured",
                # a free curved face laid out in its (u, v) by its rule's steps (or at
                # aspect one, its boundary too fine for the rule's anisotropy)
                # (a free-form face by its curvature in each direction: freeform_metric)
                # (a four-sided free-form face as a grid of its sides' transfinite map:
                # Planning._tensor_faces)
                "layout": ("curvature metric" if self.plane_maps.get(fi) is not None
                           else "rule metric, aspect one" if fi in self.aspect_one else "rule metric")
                if fi in self.metric_faces else
                "free-form grid" if fi in self.tensor and fi not in self.unstructured else None,
                "fallback": fi in self.fallbacks,
                "route": route if fi not in self.mesh_failed else None,
                "counts_fixed_by": self.count_sources.get(fi, "rule"),
                "chain_broken": fi in self.chain_broken,
                "seconds": dict(self.seconds.get(fi, {})),
                "estimated_patches": self.estimates.get(fi),
                "route_attempts": [list(a) for a in attempts],
                "predicted": dict(sz.predicted), "measured": meas,
                # a fitted surface's own deviation from the CAD face over a grid of it, and
                # whether the fit was refused (the face is measured against itself)
                "fit_deviation": self.fit_checks.get(fi),
                "status": "ok" if ratio <= 1.0 and fi not in self.mesh_failed and fi not in self.unverified else "failed"})
            if fi in self.ramped_nodes:
                records[-1]["gap_ramp_nodes"] = self.ramped_nodes[fi]
            if fi in self.moved_edge_nodes:
                # edge nodes put on the exact surfaces of all their faces (_nodes_on_faces)
                n, largest = self.moved_edge_nodes[fi]
                records[-1]["edge_nodes_moved"] = {"nodes": n, "largest": largest}
            if fi in self.inner:
                records[-1].update(status="inner", reason=self.left_out[fi][1])
            elif fi in self.mesh_failed:
                records[-1]["reason"] = "not meshed: " + self.mesh_failed[fi]
            elif fi in self.unverified:
                records[-1]["reason"] = ("not verified: the time limit (%g s, --time-limit) ran out "
                                         "before its patches were measured" % self.options.time_limit)
            elif records[-1]["status"] == "failed":
                offset = self._boundary_offset_once(fi)
                records[-1]["boundary_offset"] = offset
                nodes_off = self.gap_offset(fi)
                if self._gap_explains(fi, nodes_off, meas):
                    records[-1]["reason"] = (
                        "its CAD edges lie up to %.3g off its surface (a gap in the file), and "
                        "its edge nodes, shared with the faces beside it, up to %.3g: the patches "
                        "follow them, so the errors beside them are the file's" % (offset, nodes_off))
                else:
                    records[-1]["reason"] = self._miss_reason(fi, attempts, refinement_stopped)
                    distance = meas.get("max_distance") or 0.0
                    if distance > 0 and nodes_off >= 0.1 * distance:
                        records[-1]["reason"] += (
                            "; its edge nodes lie up to %.3g off its surface (its CAD edges up to "
                            "%.3g: a gap in the file), %.0f %% of its distance error"
                            % (nodes_off, offset, 100.0 * nodes_off / distance))
        order = sorted(range(len(records)), key=lambda k: records[k]["index"])
        self.record_faces = [k + 1 for k in order]     # the shape's face of each record
        return [records[k] for k in order]
