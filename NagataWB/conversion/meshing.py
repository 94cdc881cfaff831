# SPDX-License-Identifier: LGPL-2.1-or-later
"""Meshing a pass (stage 4): the planned faces through NagataWB.meshing.mesher,
faces lost by a finer plan put back to their last one."""
import os
import re
import time

from NagataWB.conversion.settings import PassOverTime


def check_cancel(options, message):
    """Raises NagataError if the caller's cancel (Options.cancel) says stop."""
    if options.cancel is not None and options.cancel():
        from NagataWB.errors import NagataError
        raise NagataError("cancelled by the user during: %s" % message)


class Meshing:
    """A stage of conversion.plan.Plan, on its state (see the module)."""

    def _poll(self):
        """Called while gmsh runs: the caller's cancel, and the time limit of a refinement
        pass (PassOverTime)."""
        check_cancel(self.options, "%s: meshing" % self.name)
        if self.mesh_deadline is not None and time.perf_counter() > self.mesh_deadline:
            raise PassOverTime()

    def lost_faces(self, mesh):
        """Faces the last pass meshed that `mesh` leaves out."""
        return {fi for fi in self.meshed_before if fi not in mesh.faces and fi not in self.restored}

    def restore_lost(self, lost):
        """Faces of `lost` back to the plan of the last pass (which meshed them), not
        refined further; the rest keeps this pass's refinement."""
        self.undo_refine(lost)
        self.frozen |= set(lost)
        self.restored |= set(lost)

    def undo_refine(self, faces, snap=None, keep_edges=()):
        """Faces back to their plan before the last refine() (their meshes of the last
        pass are taken again, if their boundaries are unchanged), or to the plan of the
        snapshot `snap` of an earlier one; the count floors of the edges `keep_edges`
        stay as they are."""
        snap = self.before_refine if snap is None else snap
        for fi in faces:
            self.refinement[fi] = snap["refinement"][fi]
            if fi in snap["size_maps"]:
                self.size_maps[fi] = snap["size_maps"][fi]
            elif fi in self.tensor:
                self.size_maps.pop(fi, None)    # a grid again, as it was
            if fi in snap["plane_maps"]:
                self.plane_maps[fi] = snap["plane_maps"][fi]
            if fi in snap["metric_maps"]:
                self.metric_maps[fi] = snap["metric_maps"][fi]
            else:
                self.metric_maps.pop(fi, None)
            for ei in set(self.face_edges[fi]) - set(keep_edges):
                if ei in snap["count_floor"]:
                    self.count_floor[ei] = snap["count_floor"][ei]
                else:
                    self.count_floor.pop(ei, None)
            for kept, now in ((snap["unstructured"], self.unstructured), (snap["fallbacks"], self.fallbacks)):
                if fi not in kept:
                    now.discard(fi)

    def mesh(self, face_plans, edge_counts):
        from NagataWB.meshing import mesher
        mesh = mesher.mesh_shape(self.shape, face_plans, edge_counts,
                                 timeout=self.options.mesh_timeout, input_name=self.name,
                                 poll=self.poll, edge_profiles=self.edge_profiles,
                                 topology=self.topology, progress=self.mesh_progress,
                                 cusps=self.cusp_corners, cache=self.mesh_cache,
                                 # (the gmsh workers' jobs and logs kept there, for diagnosis)
                                 keep_dir=os.environ.get("NAGATA_KEEP_MESH"),
                                 left_out=self.left_out)
        self.used_counts = dict(mesh.edge_counts)
        self.meshed_before, self.meshed = self.meshed, set(mesh.faces)
        # (the mesher numbers faces as the prepared shape does; the report row says which)
        self.mesh_failed = {fi: re.sub(r"mesher: face \d+: ", "", why) for fi, why in mesh.failed.items()}
        for fi, fm in mesh.faces.items():
            self.routes[fi] = (fm.route, [(r, re.sub(r"mesher: face \d+: ", "", why))
                                          for r, why in fm.attempts])
            # (over all passes: a face whose mesh is taken again costs nothing more)
            seconds = self.seconds.setdefault(fi, {})
            seconds["mesh"] = round(seconds.get("mesh", 0.0) + fm.seconds, 3)
            if fm.route != "grid" and fi not in self.unstructured:
                # the grid route failed there (a fold, a boundary it cannot lay out): the
                # face is meshed freely from now on, its counts no longer paired
                self.unstructured.add(fi)
                self.fallbacks.add(fi)
        return mesh
