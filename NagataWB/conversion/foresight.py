# SPDX-License-Identifier: LGPL-2.1-or-later
"""How long the next refinement pass will take (the time limit's foresight), from what
the passes before it cost face by face.

A pass meshes and measures again only the faces whose plan or edge counts changed; the
others keep their meshes (mesher.FaceMeshCache) and their measures.  So a face that
changes costs what it cost when it was last meshed and measured, times the growth of its
planned patches, and the rest of the pass (assembly, planning) grows with all the
patches.  (Foreseen as the whole last pass times the growth of all the patches, the
fusee's second pass, which re-meshes 101 of its 249 faces, was never started and 59
faces were left failed; foreseen this way it runs, and two more, and 26 are left.)"""
import hashlib
import json

import numpy as np

# (the foresight errs long by this factor: a pass foreseen short runs into the time
# limit, where its faces are left unmeasured)
SAFETY = 1.25


def _digest(plan):
    return hashlib.sha1(json.dumps(plan, sort_keys=True,
                                   default=lambda a: np.asarray(a).tolist()).encode()).hexdigest()


class PassForesight:
    def __init__(self, face_edges):
        self.face_edges = face_edges   # face -> its edges
        self.plans = {}          # face -> digest of its plan in the last pass
        self.counts = {}         # edge -> its count in the last pass
        self.mesh_cost = {}      # face -> gmsh seconds when last meshed
        self.verify_cost = {}    # face -> seconds when last measured
        self.cost_estimate = {}  # face -> its planned patches then
        self.mesh_share = 1.0    # wall seconds of meshing per face-second (workers side by side)
        self.verify_share = 1.0
        self.rest = None         # seconds of the last pass outside meshing and measuring
        self.estimate = 1        # all planned patches of the last pass

    def record(self, face_plans, edge_counts, estimates, seconds_before, seconds_after,
               pass_seconds, mesh_seconds, verify_seconds):
        """One pass run: its plans and counts, the per-face seconds of the plan before and
        after it ({face: {"mesh": s, "verify": s}}, summed over passes), and its wall
        seconds in all, meshing and measuring."""
        spent = {"mesh": 0.0, "verify": 0.0}
        for fi, after in seconds_after.items():
            before = seconds_before.get(fi, {})
            for stage, cost in (("mesh", self.mesh_cost), ("verify", self.verify_cost)):
                s = after.get(stage, 0.0) - before.get(stage, 0.0)
                if s > 0.0 and (fi not in self.plans or self._changed(fi, face_plans, edge_counts)):
                    cost[fi] = s
                    self.cost_estimate[fi] = estimates.get(fi, 1)
                    spent[stage] += s
        if spent["mesh"] > 0.0:
            self.mesh_share = min(1.0, mesh_seconds / spent["mesh"])
        if spent["verify"] > 0.0:
            self.verify_share = min(1.0, verify_seconds / spent["verify"])
        self.rest = max(0.0, pass_seconds - mesh_seconds - verify_seconds)
        self.estimate = max(1, sum(estimates.values()))
        self.plans = {fi: _digest(p) for fi, p in face_plans.items()}
        self.counts = dict(edge_counts)

    def _changed(self, fi, face_plans, edge_counts):
        if _digest(face_plans.get(fi)) != self.plans.get(fi):
            return True
        return any(edge_counts.get(ei) != self.counts.get(ei) for ei in self.face_edges.get(fi, ()))

    def floor(self):
        """The least any next pass takes: its assembly and planning (or None before a pass)."""
        return self.rest

    def foresee(self, face_plans, edge_counts, estimates):
        """Seconds the pass of these plans, counts and per-face estimates will take."""
        grow = max(1.0, sum(estimates.values()) / self.estimate)
        mesh = verify = 0.0
        for fi in face_plans:
            if not self._changed(fi, face_plans, edge_counts):
                continue
            g = max(0.5, estimates.get(fi, 1) / max(self.cost_estimate.get(fi, 1), 1))
            mesh += self.mesh_cost.get(fi, 0.0) * g
            verify += self.verify_cost.get(fi, 0.0) * g
        return SAFETY * ((self.rest or 0.0) * grow + self.mesh_share * mesh + self.verify_share * verify)
