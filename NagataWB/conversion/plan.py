# SPDX-License-Identifier: LGPL-2.1-or-later
"""The state of one conversion between its passes, and the stages that act on it."""
from NagataWB.conversion.assembly import Assembling
from NagataWB.conversion.checking import Checking
from NagataWB.conversion.meshing import Meshing
from NagataWB.conversion.planning import Planning
from NagataWB.conversion.records import Recording
from NagataWB.conversion.refinement import Refining


class Plan(Planning, Meshing, Assembling, Checking, Refining, Recording):
    """State of one conversion between the passes: sizing, refinement, mesh plan.

    The stages are mixins, one module each (planning, meshing, assembly, checking,
    refinement, records), on the state made here; pipeline.convert runs them in order,
    pass after pass."""

    def __init__(self, shape, infos, options, name):
        from NagataWB.meshing import sizing
        self.shape, self.infos, self.options, self.name = shape, infos, options, name
        # (shape.Faces and shape.Edges build a new list at each access: 2.5 ms for the
        # 2 161 edges of pyocc_11752.stp, a minute over its planning)
        self.faces, self.edges = shape.Faces, shape.Edges
        self.size = shape.BoundBox.DiagonalLength
        self.face_edges, self.edge_faces = shape_topology(shape)
        self.edge_samples = {i: sizing.edge_points(e) for i, e in enumerate(shape.Edges, start=1)
                             if not e.Degenerated}
        self.sizings = {i: sizing.size_face(info, options) for i, info in enumerate(infos, start=1)}
        self.smooth_deg = 0.5 if options.normal_deg is None else min(0.5, 0.5 * options.normal_deg)
        self.numpy_references = {}   # face -> FaceReference on the numpy path (or None), once
        self.sharp_requests = self._sharp_edge_requests()
        from NagataWB.meshing import mesher
        self.cusps = {}          # face -> corner points where its boundary edges are tangent
        self.cusp_edges = set()  # edges meeting another tangentially at a face's corner
        self.cusp_corners = mesher.cusp_corners(shape)     # once: planning asks many times
        for fi, a, b, point in self.cusp_corners:
            self.cusps.setdefault(fi, []).append(point)
            self.cusp_edges.update((a, b))
        self.topology = mesher.topology_base(shape)     # what planning needs of the shape, once
        self.unstructured = {f["index"] for f in self.topology if not f["structurable"]}
        self.fallbacks = set()   # structured faces re-meshed unstructured after folding
        self.routes = {}         # face -> (mesher route, [(route, why it failed)])
        self.chain_broken = set()  # structured faces meshed freely to stop a chain of counts
        self.seconds = {}          # face -> {"mesh": s, "verify": s} of the last pass
        self.mesh_progress = None  # (faces meshed, faces) while the mesher runs
        self.quality_raised = {}   # edge -> count raised for a graded plane's element quality
        self.edge_profiles = {}    # edge -> (arc length, target spacing[, bound]) of graded nodes
        self.count_sources, self.estimates, self.own_requests = {}, {}, {}
        self.mesh_failed = {}    # face -> why no mesher route could mesh it
        self.deadline = None     # perf_counter time past which no face is measured
        self.measure_all = False  # measure every face whatever the time (a fold pass)
        self.last_refined = set()  # the faces the last refine() changed
        # faces re-meshed with their edges' counts of the last pass (mesh_plan)
        self.kept_boundaries = set()
        self.patch_measures = {}  # face -> {kind: PatchErrors} of its last measure
        self.unverified = set()  # faces whose patches were not measured (the time ran out)
        self.history = {}        # face -> worst tolerance ratio of each pass
        self.frozen = set()      # faces whose refinement stopped helping
        self.count_history = {}  # free-form face -> its patch count in each refined pass
        self.miss_history = {}   # free-form face -> (patches missing, worst centre), per pass
        self.edge_uv = {}        # (face, edge) -> (u, v) of the edge samples, free-form faces
        self.averaged_edges = 0  # shared mesh edges given their faces' mean curve (last pass)
        self.straightened_edges = 0  # mesh edges whose curves were straightened where patches folded
        self.split_quads = 0     # quads cut into two triangles at an inverted corner (last pass)
        self.flipped_triangles = 0   # free-form triangles' sides flipped where they tilted (last pass)
        self.turned_normals = 0  # node normals OCC gave against all their neighbours' (last pass)
        from NagataWB.meshing.mesher import FaceMeshCache
        self.mesh_cache = FaceMeshCache()   # faces unchanged since the last pass keep their mesh
        # free-form faces: meshed freely (triangles) at the sizes their curvature asks for,
        # a size map refined where the patches miss (sizing.freeform_size_map)
        # free-form faces swept along a straight line or turned about an axis: grids
        # graded along the profile (sizing.extrusion_direction, revolution_axis), the
        # rest meshed freely with a size map
        self.swept = self._swept_faces()
        self.profile_edges = {ei for ext in self.swept.values() for ei in ext["profiles"]} | \
            {ei for ext in self.swept.values() if ext["kind"] == "revolution" for ei in ext["generators"]}
        self.sweep_edges = {ei for ext in self.swept.values() if ext["kind"] == "extrusion"
                            for ei in ext["generators"]}
        self.profiles = {}       # (face, refinement) -> {profile edge: its spacing profile}
        # zero-area faces beside real ones (CAD debris) and inner walls between solids:
        # the mesher leaves them out, and they ask nothing of their edges (a zero-area
        # face has a size map of no points, no curvature)
        from NagataWB.cadinput import cad
        self.left_out = cad.left_out_faces(shape)
        self.inner = {fi for fi, (kind, _) in self.left_out.items() if kind == "inner"}
        self.offsets = {}        # face -> boundary_offset, once (its edges do not change)
        # face -> largest distance of its edge nodes from its surface, last mesh (where known)
        self.edge_node_offsets = {}
        self.moved_edge_nodes = {}  # face -> (edge nodes moved onto it, largest move), last mesh
        self.ramped_nodes = {}   # face -> interior nodes lifted towards its gapped edge nodes, last mesh
        self.size_maps = {fi: None for fi, info in enumerate(infos, start=1)
                          if info.surface is None and fi not in self.swept
                          and fi not in self.left_out}
        self.patch_errors = {}   # face that missed -> (patch centres, worst tolerance ratio per patch)
        # free-form face -> (su, sv, plane map) of its curvature metric (sizing.freeform_metric;
        # the map refined where patches miss), None where it has none
        self.plane_maps = {}
        self.tensor_steps = {}   # (face, refinement) -> its grid's steps (_tensor_layout)
        self.free_sizings = {}   # such a face -> its free-form sizing (if meshed freely later)
        self.tensor_geodesic = {}  # (face, side) -> the side's geodesic curvature (sizing.geodesic_curvature)
        # free-form faces of four sides laid out as a grid (Planning._tensor_faces; not in
        # size_maps, unless meshed freely later)
        self.tensor = self._tensor_faces()
        for fi in self.tensor:
            del self.size_maps[fi]
        self.unstructured |= set(self.size_maps)
        self.fit_checks = {}     # face -> its fit's deviation, if recognised by fitting (_checked_fit)
        self.metric_faces = set()  # faces the last plan laid out by their rule's metric
        self.aspect_one = set()    # those of them laid out at aspect one (_metric_fits)
        # face -> (points (P, 2) of its (u, v), size factors (P,) <= 1 on its rule's
        # element): where refinement asks for smaller elements (refine_locally)
        self.metric_maps = {}
        self.refinement = {i: 1.0 for i in self.sizings}
        self.used_counts = {}    # edge -> elements of the last mesh
        self.meshed = self.meshed_before = set()   # faces the last mesh and the one before cover
        self.restored = set()    # faces put back to an earlier pass's plan (restore_lost)
        self.before_refine = None
        self.count_floor = {}    # edge -> at least this many elements (refined faces)
        self.factors = {}        # face -> its last refinement factor
        self.orders = {}         # face -> convergence order seen in each of its refinements
        # while gmsh runs: the caller's cancel
        self.poll = self._poll
        self.mesh_deadline = None   # perf_counter time past which a refinement pass stops meshing
        self.passes = 0
        self.measured = {}
        self.measured_key = {}
        self.patch_counts = {}


def shape_topology(shape):
    """face_edges {face: [edge, ...]} and edge_faces {edge: [face, ...]}, 1-based FreeCAD
    FaceN/EdgeN numbers; an edge used twice by one face (a seam) is listed twice there."""
    from NagataWB.meshing.mesher import edge_index
    index_of = edge_index(shape)   # the mesher's own EdgeN lookup: one numbering
    face_edges, edge_faces = {}, {}
    for fi, face in enumerate(shape.Faces, start=1):
        ids = [index_of(e) for w in face.Wires for e in w.Edges]
        face_edges[fi] = ids
        for ei in ids:
            edge_faces.setdefault(ei, [])
            if fi not in edge_faces[ei]:
                edge_faces[ei].append(fi)
    return face_edges, edge_faces
