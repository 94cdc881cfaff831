# SPDX-License-Identifier: LGPL-2.1-or-later
"""From a CAD shape to verified Nagata patches: the product's main job.

    result = convert(source, Options(radial_percent=0.02, normal_deg=0.1))
    result.model    # core.model.ContactModel (native JSON via core.model.dumps)
    result.report   # dict: per face and totals (see report.py)
    result.exit_code  # 0 every face meets the tolerance, 1 some face misses it

source: a path (STEP/IGES/BREP), a Part.Shape, or a list of Part.Face.
"""
import copy
import dataclasses
import functools
import math
import os
import re
import time
from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np

from core.surfaces import angle_deg
from NagataWB.cadinput import faceeval
from NagataWB.meshing import meshplan


# seconds after which no refinement pass is started and no face measured (the CLI's and
# the document object's default too): a part comes out in about two minutes at most on a
# 2-core machine, what still misses reported (at 240 s the fusee and a crankshaft took
# 150 to 250 s for a few more faces)
DEFAULT_TIME_LIMIT = 100.0


@dataclass
class Options:
    radial_percent: Optional[float] = 0.02   # admissible max radial error, % of the local radius
    normal_deg: Optional[float] = 0.1        # admissible max normal error, degrees
    distance: Optional[float] = None         # admissible max distance, model length unit
    elements: str = "auto"                   # auto | quad | tri
    flip: bool = False                       # contact on the other side of the faces
    max_aspect: Optional[float] = None       # cap on element aspect ratio (axial / circumferential)
    max_patches: int = 2_000_000             # refuse work that would exceed this
    refine_passes: int = 5                   # bounded re-meshing of faces that miss
    mesh_timeout: float = 600.0              # seconds for one gmsh run
    # no refinement pass is started that would end past this many seconds since the start
    # (its length foreseen from the last pass's); None: no limit
    time_limit: Optional[float] = DEFAULT_TIME_LIMIT
    sew_tolerance: Optional[float] = None
    progress: Optional[Callable[[str, float], None]] = None   # (stage message, fraction 0..1)
    cancel: Optional[Callable[[], bool]] = None               # returns True to stop

    def tolerance_dict(self):
        return {"radial_percent": self.radial_percent, "normal_deg": self.normal_deg,
                "distance": self.distance}


@dataclass
class Result:
    model: object
    report: dict
    exit_code: int = 0
    timings: dict = field(default_factory=dict)


POLICIES = ("auto", "quad", "tri")


def check_options(options):
    """Reject option values that cannot mean anything, before any work is done."""
    from NagataWB.errors import InputError
    for name in ("radial_percent", "normal_deg", "distance"):
        v = getattr(options, name)
        if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise InputError("option %s: must be a positive number, got %r" % (name.replace("_", "-"), v))
    if options.radial_percent is None and options.normal_deg is None and options.distance is None:
        raise InputError("options: at least one of radial, normal or distance tolerance is needed")
    if options.elements not in POLICIES:
        raise InputError("option elements: must be one of %s, got %r" % ("|".join(POLICIES), options.elements))
    if options.max_aspect is not None and not (math.isfinite(options.max_aspect) and options.max_aspect > 0):
        raise InputError("option max-aspect: must be a positive number, got %r" % options.max_aspect)
    if not (isinstance(options.max_patches, int) and options.max_patches > 0):
        raise InputError("option max-patches: must be a positive integer, got %r" % options.max_patches)
    if options.time_limit is not None and not (isinstance(options.time_limit, (int, float))
                                               and math.isfinite(options.time_limit) and options.time_limit > 0):
        raise InputError("option time-limit: must be a positive number of seconds, got %r" % options.time_limit)


def _progress(options, message, fraction):
    if options.progress is not None:
        options.progress(message, fraction)
    _check_cancel(options, message)


def _check_cancel(options, message):
    if options.cancel is not None and options.cancel():
        from NagataWB.errors import NagataError
        raise NagataError("cancelled by the user during: %s" % message)


class _Timer:
    def __init__(self):
        self.t = time.perf_counter()
        self.timings = {}

    def lap(self, name):
        now = time.perf_counter()
        self.timings[name] = self.timings.get(name, 0.0) + now - self.t
        self.t = now


def convert(source, options=None, name=None):
    """Convert a path, a Part.Shape or a list of faces into verified Nagata patches."""
    from NagataWB.patches import assemble
    from NagataWB.cadinput import cad, recognize
    from NagataWB import report as report_mod
    from NagataWB.meshing import sizing
    from NagataWB.verification import verify
    from NagataWB.errors import CapExceeded
    options = options or Options()
    check_options(options)
    t_start = time.perf_counter()
    timer = _Timer()
    if isinstance(source, (str, os.PathLike)):
        name = name or os.path.basename(str(source))
        _progress(options, "%s: reading" % name, 0.0)
        source = str(source)
    else:
        name = name or "<shape>"
    # read and prepared in a child process: an OpenCASCADE crash there is a fallback route
    shape, face_map, prep = cad.load(source, options.sew_tolerance, source if isinstance(
        source, str) else name, poll=lambda: _check_cancel(options, "%s: reading" % name))
    timer.lap("read")

    _progress(options, "%s: recognising %d faces" % (name, len(shape.Faces)), 0.05)
    infos = [recognize.recognize(f) for f in shape.Faces]
    fit_checks = {}
    for i, (face, info) in enumerate(zip(shape.Faces, infos)):
        if info.fitted:
            infos[i], fit_checks[i + 1] = _checked_fit(face, info, options)
    timer.lap("recognise")

    plan = _Plan(shape, infos, options, name)
    plan.fit_checks = fit_checks
    if options.time_limit is not None:
        plan.deadline = t_start + options.time_limit
    plan.face_map = face_map         # numbers in messages are the file's own
    timer.lap("size")
    model = None
    refinement_stopped = None
    last_seconds = last_estimate = None
    refinement_run = None      # plan.refinement of the last pass run (reported if the next stops)
    fold_pass = False          # a pass past the time limit, for folded faces only
    for refine_pass in range(options.refine_passes + 1):
        pass_start = time.perf_counter()
        kept = (dict(plan.estimates), dict(plan.count_sources))
        try:
            face_plans, edge_counts = plan.mesh_plan()
        except CapExceeded as exc:
            if model is None:
                raise              # the first mesh alone is over the cap: refused
            # refining further would pass the cap: keep the last pass, its failing faces
            # reported as such (exit 1), not a refusal of a readable shape
            refinement_stopped = str(exc)
            plan.keep_last_pass(kept, refinement_run)
            break
        estimate = sum(plan.estimates.values())
        if model is not None and options.time_limit is not None and not fold_pass:
            # the pass takes about as long as the last one, times the growth of the
            # patches it plans (fusee's third pass planned 7 times the second's)
            foreseen = last_seconds * max(1.0, estimate / max(last_estimate, 1))
            if pass_start - t_start + foreseen > options.time_limit:
                refinement_stopped = _time_limit_stop(refine_pass + 1, options)
                refold = plan.last_refined & plan.folded()
                if not refold:
                    plan.keep_last_pass(kept, refinement_run)
                    break
                # a fold is no surface to write: the pass runs all the same, for the
                # folded faces alone (the others back to their last plans, their meshes
                # and measures kept).  At a 100 s limit gmsh_wrenchnut.stp's four
                # B-spline planes kept their first pass's folded grids (180 deg)
                plan.undo_refine(plan.last_refined - refold)
                fold_pass = True
                refinement_stopped += "; pass %d re-meshed only the folded faces %s" % (
                    refine_pass + 1, ", ".join(str(face_map[fi - 1]) for fi in sorted(refold)))
                face_plans, edge_counts = plan.mesh_plan()
        last_estimate = estimate
        # each pass takes half of what is left of the bar, so it never runs backwards
        lo, hi = 1.0 - 0.9 * 0.5 ** refine_pass, 1.0 - 0.9 * 0.5 ** (refine_pass + 1)
        _progress(options, "%s: meshing (pass %d)" % (name, refine_pass + 1), lo)
        plan.mesh_progress = lambda k, n, p=refine_pass, lo=lo, hi=hi: _progress(
            options, "%s: meshing, %d of %d faces done (pass %d)" % (name, k, n, p + 1),
            lo + 0.4 * (hi - lo) * k / max(n, 1))
        # a refinement pass still meshing at the time limit is stopped, the last pass kept
        # (foreseen from the last pass, gmsh_SampleCrankshaft4A.stp's third pass meshed
        # for 75 s against 19 s for the second: over 330 s in all, on a loaded machine)
        plan.mesh_deadline = plan.deadline if model is not None and not fold_pass else None
        if fold_pass:
            # (the pass for folds alone stops too, a share of the limit later: on
            # gmsh_SampleCrankshaft4A.stp one gapped blend meshed for 54 s in it)
            plan.mesh_deadline = t_start + FOLD_PASS_SLACK * options.time_limit
        plan.measure_all = fold_pass
        try:
            mesh = plan.mesh(face_plans, edge_counts)
            lost = plan.lost_faces(mesh)
            if lost:
                # faces the last pass meshed that no route meshes now (gmsh hanging on the
                # finer face, OCC's triangulation folding): back to their last plan, which
                # meshed, rather than left out
                _progress(options, "%s: meshing faces %s again as in pass %d" % (
                    name, ", ".join(str(face_map[fi - 1]) for fi in sorted(lost)), refine_pass), lo)
                plan.restore_lost(lost)
                face_plans, edge_counts = plan.mesh_plan()
                mesh = plan.mesh(face_plans, edge_counts)
        except PassOverTime:
            refinement_stopped = ("time limit: pass %d was still meshing at %.0f s (--time-limit%s) "
                                  "and was stopped; the faces that miss are those of pass %d"
                                  % (refine_pass + 1, plan.mesh_deadline - t_start,
                                     " x %g, re-meshing folded faces" % FOLD_PASS_SLACK if fold_pass else "",
                                     refine_pass))
            plan.keep_last_pass(kept, refinement_run)
            timer.lap("mesh")
            break
        timer.lap("mesh")
        _progress(options, "%s: patches (pass %d)" % (name, refine_pass + 1), lo + 0.4 * (hi - lo))
        model = plan.assemble(mesh, assemble)
        timer.lap("patches")
        _progress(options, "%s: verifying %d patches" % (name, model.patch_count()), lo + 0.5 * (hi - lo))
        failing = plan.verify(model, verify, lambda k, n: _progress(
            options, "%s: verifying face %d of %d (pass %d)" % (name, k, n, refine_pass + 1),
            lo + (0.5 + 0.5 * (k - 1) / n) * (hi - lo)))
        timer.lap("verify")
        if not failing or refine_pass == options.refine_passes or fold_pass:
            break
        now = time.perf_counter()
        last_seconds = now - pass_start
        if options.time_limit is not None and now - t_start + last_seconds > options.time_limit:
            # the next pass takes at least about as long as this one: started only if it
            # can end in time (checked again with its planned patches, above)
            refinement_stopped = _time_limit_stop(refine_pass + 2, options)
            if not set(failing) & plan.folded():
                break
            # (folded faces: refined all the same; the next pass's time check above
            # runs it for them alone)
        refinement_run = dict(plan.refinement)
        plan.refine(failing)
    # patches of faces measured folded that fold because of their curves get straighter
    # ones, measured again
    folded = plan.folded()
    plan.straightened_edges = plan.straighten(model, folded, assemble, verify) if folded else 0
    gap, boundary, nonmanifold = verify.edge_gaps(model)
    bad_orient, worst_orient = verify.orientation_errors(model)
    timer.lap("verify")

    faces = plan.face_records(face_map, prep, refinement_stopped)
    quality = _element_quality(model)
    for f, fi in zip(faces, plan.record_faces):
        f.update(quality.get(fi, {"quads": 0, "triangles": 0}))
    # (with the reason of a face that is not ok: a reader of this file alone learns why)
    model.faces = [{k: f[k] for k in ("index", "type", "params", "flipped", "measured", "status",
                                      "reason") if k in f} for f in faces]
    model.source = name
    model.tolerance = options.tolerance_dict()
    # patches refer to the original file's face numbering
    for b in model.blocks.values():
        b["face"] = np.array([face_map[int(i) - 1] for i in b["face"]], dtype=np.int64)
    failed = [f["index"] for f in faces if f["status"] not in ("ok", "inner")]
    totals = {"faces": len(faces), "faces_failed": len(failed), "failed_faces": failed,
              "patches": model.patch_count(), "tri": len(model.blocks["tri"]["conn"]),
              "quad": len(model.blocks["quad"]["conn"]), "nodes": len(model.nodes),
              "max_radial_percent": _max(f["measured"].get("max_radial_percent") for f in faces),
              "max_normal_deg": _max(f["measured"].get("max_normal_deg") for f in faces),
              "max_distance": _max(f["measured"].get("max_distance") for f in faces),
              "max_gap": gap, "boundary_edges": boundary, "nonmanifold_edges": nonmanifold,
              "orientation_errors": bad_orient, "max_patch_normal_vs_corner_deg": worst_orient,
              # shared mesh edges whose faces' curves differed, given their mean curve
              "averaged_edges": plan.averaged_edges,
              # mesh edges whose curves were straightened where patches still folded
              "straightened_edges": plan.straightened_edges,
              # quads cut into two triangles at an inverted corner (not beside a cusp)
              "split_quads": plan.split_quads,
              # node normals OCC gave against those of every element around them, replaced
              # by the normal just inside an element
              "turned_normals": plan.turned_normals,
              # face meshes of a pass taken again in a later one (plan and boundary unchanged)
              "reused_meshes": plan.mesh_cache.reused,
              "refine_passes": plan.passes, "preparation": prep,
              "refinement_stopped": refinement_stopped,
              "status": "ok" if not failed else "failed"}
    # seconds per face go with the stage times (they vary by run; nothing else does)
    face_seconds = {f["index"]: f.pop("seconds") for f in faces}
    rep = report_mod.build(name, options, faces, totals, timer.timings,
                           slowest_faces=_slowest(faces, face_seconds), face_seconds=face_seconds)
    _progress(options, "%s: done" % name, 1.0)
    return Result(model=model, report=rep, exit_code=0 if not failed else 1, timings=timer.timings)


def _checked_fit(face, info, options):
    """(info, check) of a face recognised by fitting: the fit's own deviation from the
    face over a grid borders included (recognize.fit_deviation); a fit off by more than
    FIT_SHARE of an admissible error is refused and the face is free-form (sized by its
    own curvature, measured against itself), said in check["refused"]."""
    from NagataWB.cadinput import recognize
    distance, normal, relative = recognize.fit_deviation(face, info)
    check = {"kind": info.kind, "distance": distance, "normal_deg": normal,
             "radial_percent": 100.0 * relative if info.kind != "plane" else None}
    over = []
    if options.normal_deg is not None and normal > FIT_SHARE * options.normal_deg:
        over.append("normal %.3g deg" % normal)
    if options.radial_percent is not None and check["radial_percent"] is not None and \
            check["radial_percent"] > FIT_SHARE * options.radial_percent:
        over.append("radial %.3g %%" % check["radial_percent"])
    if options.distance is not None and distance > FIT_SHARE * options.distance:
        over.append("distance %.3g" % distance)
    if not over:
        return info, check
    check["refused"] = ("the %s fitted to it lies off the face by %s, over %g of the "
                        "admissible error: meshed as free-form" % (info.kind, ", ".join(over), FIT_SHARE))
    return recognize.as_freeform(face, info, check["refused"]), check


class PassOverTime(Exception):
    """A refinement pass was still meshing at the time limit (see _Plan._poll)."""


def _time_limit_stop(pass_number, options):
    """Why refinement stopped before pass `pass_number` (1-based) for the time limit."""
    return ("time limit: pass %d would end past %.0f s (--time-limit); the faces that miss are "
            "those of pass %d" % (pass_number, options.time_limit, pass_number - 1))


def _element_quality(model):
    """{face: {quads, triangles, min_angle_deg, max_angle_deg}} of the corner nodes'
    elements as written (collapsed quads [P, B, C, P] count as quads, measured as their
    triangle): the element-quality figures of the report (docs/meshing.md)."""
    from NagataWB.meshing.boundary import min_angle_deg, quad_quality
    out = {}
    nodes = model.nodes
    for kind in model.KINDS:
        b = model.blocks[kind]
        if not len(b["conn"]):
            continue
        if kind == "tri":
            lo, hi = min_angle_deg(nodes, b["conn"]), None
        else:
            lo, hi = quad_quality(nodes, b["conn"])
        for fi in np.unique(b["face"]).tolist():
            sel = b["face"] == fi
            rec = out.setdefault(int(fi), {"quads": 0, "triangles": 0, "min_angle_deg": 180.0,
                                           "max_angle_deg": 0.0})
            rec["quads" if kind == "quad" else "triangles"] += int(sel.sum())
            rec["min_angle_deg"] = round(min(rec["min_angle_deg"], float(lo[sel].min())), 3)
            if hi is not None:
                rec["max_angle_deg"] = round(max(rec["max_angle_deg"], float(hi[sel].max())), 3)
    return out


def _slowest(faces, seconds, k=5):
    """The k faces that took longest (mesher plus verification of the last pass): where
    a slow conversion spent its time."""
    def total(f):
        return sum((seconds.get(f["index"]) or {}).values())
    top = sorted(faces, key=total, reverse=True)[:k]
    return [{"face": f["index"], "type": f["type"], **(seconds.get(f["index"]) or {})}
            for f in top if total(f) > 0]


def _max(values):
    vals = [v for v in values if v is not None]
    return max(vals) if vals else None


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


# a failed face whose CAD edges lie off its surface by this share of its largest distance
# error or more, a gap that alone uses this share of a tolerance, is reported as failed
# by that gap
BOUNDARY_GAP_SHARE = 0.5
# a patch normal this far from the surface's is a fold of the patch, not an approximation error
FOLD_DEG = 30.0
# a B-spline face's edge node is moved onto the point all its faces share only within
# this many times its largest distance from them (_nodes_on_faces)
COMMON_POINT_REACH = 3.0
# gaps between a face and its edge nodes under this share of the part's size are left
# alone (_ramp_gaps), and interior lifts under it are not made
RAMP_MIN_GAP = 1e-7
# the pass past the time limit that re-meshes folded faces alone stops meshing at this
# many times the limit (its last pass kept)
FOLD_PASS_SLACK = 1.15
# a surface recognised by fitting is accepted only if it lies off the face by less than
# this share of each admissible error (_checked_fit; issue 24: "far below", "say under a
# tenth of it")
FIT_SHARE = 0.1
# a face meshed by its rule's metric has no boundary spacing finer than this share of the
# rule's element in that metric (else it is laid out at aspect one: _metric_fits)
METRIC_BOUNDARY_SHARE = 0.5
# a free triangle layout in the rule's metric targets this share of the rule's element:
# a free mesh's triangles span up to about 1.2 sizes (cylinder with holes: at the rule's
# size its interior triangles missed at 0.15 deg, spanning 24 deg where the rule's step
# is 22.5; at 0.8 it converged in 669 triangles, at 1.0 it stalled)
METRIC_TRI_SIZE = 0.8
# element size growth away from a plane's boundary (size = boundary spacing + this x distance)
PLANE_GRADING = 1.0
# a structured face whose paired count exceeds what its edges need by this factor (and
# slack) is meshed freely: the chain of grids carrying that count stops there
CHAIN_RATIO, CHAIN_SLACK = 3.0, 8
# a folded face meshed freely gets elements at most this much finer than its own rule's
# (its curved boundary's spacing, else: see mesh_plan)
FALLBACK_FINER = 4.0
# a graded plane's edge spacing at most this times the size grown from the rest of its boundary
QUALITY_JUMP = 2.0
# a free curved face whose finest boundary spacing is this many times below its element
# size grows its elements from the boundary at PLANE_GRADING (see mesh_plan)
GROW_RATIO = 4.0
# a face whose error fell slower than step^SLOW_ORDER in each of its last two refinements
# is not refined further (the mesh is not what limits it)
SLOW_ORDER = 0.5
# a free-form face whose worst ratio stays but whose missing patches fell below this share
# of the last pass's is still refined: remeshed freely, its worst element moves (the
# B-spline sheet of models.bspline_sheet: 87, 40, 34, 14 patches missing, the worst 2.38,
# 1.72, 1.71, 1.71 times the tolerance, each time somewhere else)
FEWER_MISSES = 0.7
# ... or whose worst patch is more than this many of its map's local sizes from the last
# pass's worst (the sheet's in-process copy: the worst at 1.47, 1.38, 1.28 times the
# tolerance, each somewhere else, while its misses went 22, 3, 8)
WORST_MOVED = 4.0
# a free-form face's size map shrinks where patches miss by (ratio / MAP_AIM)^(1 / MAP_ORDER).
# (Free-form patches' normal error falls as the square of their size, but order 2 with an
# aim of 0.9 refined a face of gmsh_periodic_u_cst.step whose CAD edges lie off it from
# 8 404 to 30 796 triangles in one pass, which gmsh folded over itself: kept at 3 and 1.)
MAP_ORDER = 3.0
MAP_AIM = 1.0


class _Plan:
    """State of one conversion between the passes: sizing, refinement, mesh plan."""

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
        self.edge_profiles = {}    # edge -> (arc length, target spacing) of graded nodes
        self.count_sources, self.estimates, self.own_requests = {}, {}, {}
        self.mesh_failed = {}    # face -> why no mesher route could mesh it
        self.deadline = None     # perf_counter time past which no face is measured
        self.measure_all = False  # measure every face whatever the time (a fold pass)
        self.last_refined = set()  # the faces the last refine() changed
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
        self.unstructured |= set(self.size_maps)
        self.patch_errors = {}   # free-form face -> (patch centres, worst tolerance ratio per patch)
        # free-form face -> (su, sv, plane map) of its curvature metric (sizing.freeform_metric;
        # the map refined where patches miss), None where it has none
        self.plane_maps = {}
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
            sz = self.sizings[fi]
            steps = {} if fi in self.swept else \
                {k: v / self.refinement[fi] for k, v in sizing.face_steps(info, sz).items()}
            smap = self._size_map(fi) if fi in self.size_maps else None
            fmetric = self._freeform_metric(fi) if smap is not None else None
            ext = self.swept.get(fi)
            for ei in self.face_edges[fi]:
                pts = self.edge_samples.get(ei)
                if pts is None or fi in self.left_out:
                    continue
                if ext is not None:
                    n = 1 if ei in ext["generators"] and ext["kind"] == "extrusion" \
                        else self._profile_request(fi, ei)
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
                # no size of its own pushed onto its edges: they follow the map (above);
                # the interior grows from a finer boundary up to the map's sizes (on the
                # parameter plane's route, which takes the map's smallest size, the
                # boundary's spacing filled a flat extrusion of gmsh_part.step with
                # 10 259 triangles)
                face_plans[fi] = {"quads": False, "structured": False, "size": None, "size_map": smap,
                                  "grow": PLANE_GRADING}
                if fmetric is not None:
                    # laid out by its curvature in each direction: in (su u, sv v) with the
                    # plane map's sizes (the 3D map for gmsh's own route, a fallback)
                    su, sv, plane, patches = fmetric
                    face_plans[fi].update({"metric": [su, sv], "plane_size_map": plane.tolist(),
                                           "size": float(plane[:, 3].max()), "estimate": patches,
                                           "freeform_metric": True})
            if ext is not None:
                # a grid (the tri policy splits its quads as on a cylinder); meshed freely
                # only as a fallback, no finer than its boundary
                free = fi in self.unstructured
                face_plans[fi] = {"quads": not free or self.options.elements == "quad",
                                  "structured": not free, "size": None}
                self.sizings[fi] = dataclasses.replace(self.sizings[fi], counts={
                    "profile": max(own.get((fi, e), 1) for e in ext["profiles"]), "sweep": 1})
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
                n = int(math.ceil(self.edges[ei - 1].Length / size - 1e-9))
                requests[ei] = max(requests.get(ei, 1), n)
            finest = min((self.edges[ei - 1].Length / requests.get(ei, 1) for ei in edges), default=size)
            if finest * GROW_RATIO < size:
                # a boundary far finer than the face (narrow free-form neighbours): the
                # interior grows from it to the face's size; gmsh spreading the boundary's
                # spacing over the face filled a cylinder of occt_Ball.brep with 84 270
                # triangles, 66 times its estimate
                face_plans[fi]["grow"] = PLANE_GRADING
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
            self.size_maps[fi] = sizing.freeform_size_map(self.faces[fi - 1], self.infos[fi - 1], self.options)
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
        metric = self.plane_maps[fi]
        if metric is None:
            return None
        su, sv, plane, patches = metric
        return su, sv, plane, patches

    def _plane_map_edge_request(self, fi, ei, fmetric, pts):
        """Elements of an edge of a face laid out by its curvature metric: its span in
        the scaled plane, each stretch in units of the plane map's size there (the
        spacing the plane route gives its boundary is that plane's own)."""
        from NagataWB.meshing import sizing
        su, sv, plane, _ = fmetric
        if (fi, ei) not in self.edge_uv:
            self.edge_uv[(fi, ei)] = sizing.face_parameters(self.faces[fi - 1], pts)
        xy = self.edge_uv[(fi, ei)] * [su, sv]
        seg = np.linalg.norm(np.diff(xy, axis=0), axis=1)
        mid = 0.5 * (xy[1:] + xy[:-1])
        h = sizing.map_sizes(plane, np.column_stack([mid, np.zeros(len(mid))]))
        return max(1, int(math.ceil(float((seg / h).sum()) - 1e-9)))

    def _map_edge_request(self, ei, smap, pts):
        """Elements of an edge of a size-map face: evenly spaced nodes (the mesher's
        default), no coarser than the smallest size of the map along the edge; at the
        mean count (sizing.size_map_edge_request, the integral of 1 / size) the edge's
        most curved stretch would be coarser than the map asks there.  (Nodes graded by
        the map through edge_profiles, tried on models.bspline_sheet, made its passes
        grow 9 602 -> 31 470 patches in three refinements: not used until understood.)"""
        from NagataWB.meshing import sizing
        h = sizing.map_sizes(smap, pts)
        return max(1, int(math.ceil(self.edges[ei - 1].Length / float(h.min()) - 1e-9)))

    def _edge_request(self, fi, ei, info, steps, pts):
        from NagataWB.meshing import sizing
        uv = None
        if info.surface is None and "u" in steps:
            # free-form: the edge's (u, v) on the face, projected once and kept
            if (fi, ei) not in self.edge_uv:
                self.edge_uv[(fi, ei)] = sizing.face_parameters(self.faces[fi - 1], pts)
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
                if self.infos[fi - 1].kind == "plane":
                    face_plans[fi].update(quads=self.options.elements != "tri", size=None,
                                          grading=PLANE_GRADING)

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
                    self.edge_profiles[ei] = _merge_profile(self.edge_profiles.get(ei), (s, h))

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

    def _poll(self):
        """Called while gmsh runs: the caller's cancel, and the time limit of a refinement
        pass (PassOverTime)."""
        _check_cancel(self.options, "%s: meshing" % self.name)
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

    def undo_refine(self, faces):
        """Faces back to their plan before the last refine() (their meshes of the last
        pass are taken again, if their boundaries are unchanged)."""
        snap = self.before_refine
        for fi in faces:
            self.refinement[fi] = snap["refinement"][fi]
            if fi in self.size_maps:
                self.size_maps[fi] = snap["size_maps"][fi]
            if fi in snap["plane_maps"]:
                self.plane_maps[fi] = snap["plane_maps"][fi]
            if fi in snap["metric_maps"]:
                self.metric_maps[fi] = snap["metric_maps"][fi]
            else:
                self.metric_maps.pop(fi, None)
            for ei in set(self.face_edges[fi]):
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

    # ------------------------------------------------------------ patches
    def assemble(self, mesh, assemble):
        from NagataWB.verification import bspline
        nodes = self._nodes_on_faces(mesh)
        self.turned_normals = 0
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
        """Mesh nodes, those on CAD edges moved onto all their faces' exact surfaces.

        The mesher puts edge nodes on the CAD edge curve, which a file may store up to
        its edge tolerance off the faces (4e-3 mm in gmsh_t20_data.step); a node off its
        surface tilts every patch around it, and refining only makes that worse.  Moved
        are nodes whose faces are all analytic or evaluated with numpy (B-splines), by at
        most a few edge tolerances; where the faces meet tangentially and apart, the node
        goes midway (nearest_common_point), each face's tilt halved."""
        from core.surfaces import nearest_common_point
        nodes = np.array(mesh.nodes, float)
        faces_of, tolerance = {}, {}
        for ei, ids in mesh.edges.items():
            faces = self.edge_faces.get(ei, ())
            tol = self.edges[ei - 1].Tolerance
            for i in ids:
                faces_of.setdefault(int(i), set()).update(faces)
                tolerance[int(i)] = max(tolerance.get(int(i), 0.0), tol)
        surfaces = {}
        for f in {f for faces in faces_of.values() for f in faces}:
            if self.infos[f - 1].surface is not None:
                surfaces[f] = self.infos[f - 1].surface
            elif self._numpy_reference(f) is not None:
                # a B-spline face too, where its edge nodes then lie on all their faces
                # (below)
                surfaces[f] = _FootSurface(self._numpy_reference(f))
        groups = {}
        for i, faces in faces_of.items():
            if faces and all(f in surfaces for f in faces):
                groups.setdefault(tuple(sorted(faces)), []).append(i)
        # (faces with an edge node whose faces are not all known here: their CAD
        # edges' offset stands for their nodes', see gap_offset)
        partial = {f for faces in faces_of.values() if not all(g in surfaces for g in faces) for f in faces}
        self.edge_node_offsets = {}
        self.moved_edge_nodes = {}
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
            nodes[ids[ok]] = moved[ok]
            for f in faces:
                left = np.abs(surfaces[f].signed_distance(nodes[ids]))
                if f not in partial:
                    self.edge_node_offsets[f] = max(self.edge_node_offsets.get(f, 0.0),
                                                    float(np.nanmax(left, initial=0.0)))
                big = ok & (step > 1e-9 * self.size)
                if big.any():
                    n, largest = self.moved_edge_nodes.get(f, (0, 0.0))
                    self.moved_edge_nodes[f] = (n + int(big.sum()), max(largest, float(step[big].max())))
        return nodes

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
        from scipy.sparse import coo_matrix
        from scipy.sparse.linalg import spsolve
        on_edges = np.zeros(len(nodes), bool)
        for ids in mesh.edges.values():
            on_edges[np.asarray(ids, np.int64)] = True
        self.ramped_nodes = {}
        for fi, info, face, ids, uv, tri, quad in asm_faces:
            ids = np.unique(ids)
            edge, inner = ids[on_edges[ids]], ids[~on_edges[ids]]
            if not len(edge) or not len(inner):
                continue
            surface = self._face_surface(fi)
            if surface is None:
                continue
            off = np.nan_to_num(surface.signed_distance(nodes[edge]), nan=0.0, posinf=0.0, neginf=0.0)
            if not (np.abs(off) > RAMP_MIN_GAP * self.size).any():
                continue
            # the face's mesh edges, in local numbers (edge nodes first)
            local = np.full(len(nodes), -1, np.int64)
            local[edge] = np.arange(len(edge))
            local[inner] = len(edge) + np.arange(len(inner))
            pairs = [np.stack([el[:, k], el[:, (k + 1) % el.shape[1]]], axis=1)
                     for el in (np.asarray(tri, np.int64), np.asarray(quad, np.int64)) if len(el)
                     for k in range(el.shape[1])]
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
                continue             # (a node in no element: no mean to take)
            laplacian = (coo_matrix((degree[b:], (np.arange(n - b), np.arange(n - b))), shape=(n - b, n - b))
                         - a[b:, b:]).tocsc()
            lift = spsolve(laplacian, a[b:, :b] @ off)
            lift = np.atleast_1d(np.asarray(lift, float))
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
            surfaces = [self.infos[f - 1].surface for f in faces]
            if len(faces) == 2 and all(s is not None for s in surfaces):
                # the line where both exact surfaces meet: a file's edge curve may stand off
                # them by its tolerance and lean by as much, which no refinement removes
                pts = asm.nodes[np.asarray(ids)]
                line = np.cross(surfaces[0].normal(pts), surfaces[1].normal(pts))
                norm = np.linalg.norm(line, axis=1)
                crossing = norm > math.sin(math.radians(2.0))
                line = line / np.where(crossing, norm, 1.0)[:, None]
                line *= np.where(np.einsum("ij,ij->i", line, tangents) < 0, -1.0, 1.0)[:, None]
                # only a correction: not where the normals are undefined (a cone apex)
                crossing &= np.einsum("ij,ij->i", line, tangents) > math.cos(math.radians(5.0))
                tangents = np.where(crossing[:, None], line, tangents)
            for k in range(len(ids) - 1):
                asm.set_sharp_edge(ids[k], ids[k + 1], tangents[k], tangents[k + 1])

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
                per_kind, maxima = verify.measure_face(model, fi, ref, freeform=info.surface is None)
                self.patch_measures[fi] = per_kind
                if fi in self.size_maps or fi in self.metric_faces:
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
                self.patch_measures[fi], maxima = verify.measure_face(model, fi, ref, freeform=freeform)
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
        cusp_faces = {fi for fi in folded if fi in self.cusps}
        if cusp_faces:
            # first the sides at the cusp corners of the folded faces' collapsed quads
            from scipy.spatial import cKDTree
            points = np.array([p for fi in sorted(cusp_faces) for p in self.cusps[fi]], float)
            d, k = cKDTree(model.nodes).query(points)
            cusp_nodes = set(k[d <= 1e-7 * self.size].tolist())
            n, _ = self._straighten_step(model, folded, verify, lambda: assemble.straighten_cusp_sides(
                model, cusp_nodes, cusp_faces))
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

    def _straighten_step(self, model, folded, verify, change):
        """One straightening, change() (in place on the model's curves: (mesh edges
        changed, {kind: mask of the patches changed})), its patches measured again; undone
        if it put a face that met the tolerance out of it, unless a folded face beside
        that one no longer folds.  Returns (mesh edges changed and kept, faces harmed)."""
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
        if not harmed:
            return n, set()
        for k, b in model.blocks.items():
            b["c"] = saved_c[k]
        for fi, (measured, key, per_kind) in saved.items():
            self.measured[fi], self.measured_key[fi] = measured, key
            if per_kind is not None:
                self.patch_measures[fi] = per_kind
        return 0, harmed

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
            if len(past) >= 2 and ratio >= past[-2] and \
                    self._gap_explains(fi, self.gap_offset(fi), self.measured.get(fi, {})):
                # a miss the file's gap explains that the last refinement did not lower:
                # finer elements only tilt more against the gap (gmsh_Block.stp's cylinder
                # 255 went from 722 to 111 523 patches, 1.54 to 1.97 deg)
                stalled = True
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

    def _refine_plane_map(self, fi, centres, ratios):
        """The plane map of a face laid out by its curvature metric, refined where its
        patches miss (sizing.refine_size_map in the scaled plane, at the (u, v) of the
        centres of the patches that miss)."""
        from NagataWB.meshing import sizing
        su, sv, plane, patches = self.plane_maps[fi]
        miss = np.isfinite(ratios) & (ratios > 1.0)
        if not miss.any():
            return
        uv = self._feet_uv(fi, centres[miss])
        xy = np.column_stack([uv * [su, sv], np.zeros(len(uv))])
        refined = sizing.refine_size_map(plane, xy, ratios[miss] / MAP_AIM, order=MAP_ORDER,
                                         min_size=sizing.MIN_SIZE_FRACTION * float(plane[:, 3].min()))
        # (the estimate grows as the map's mean 1 / h^2)
        grown = float(np.mean(refined[:, 3] ** -2.0) / np.mean(plane[:, 3] ** -2.0))
        self.plane_maps[fi] = (su, sv, refined, int(math.ceil(patches * grown)))

    def _feet_uv(self, fi, points):
        """(u, v) of points on a free-form face: numpy feet where its surface has them."""
        ref = self._numpy_reference(fi)
        if ref is not None:
            u, v = ref.foot(np.asarray(points, float))[:2]
            return np.column_stack([u, v])
        from NagataWB.meshing import sizing
        return sizing.face_parameters(self.faces[fi - 1], np.asarray(points, float))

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
                "layout": ("curvature metric" if self.plane_maps.get(fi) is not None
                           else "rule metric, aspect one" if fi in self.aspect_one else "rule metric")
                if fi in self.metric_faces else None,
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


def _merge_profile(old, new):
    """The finer of two spacing profiles (arc lengths, spacings) of one edge, on the union
    of their arc lengths."""
    if old is None:
        return new
    s = np.union1d(old[0], new[0])
    return s, np.minimum(np.interp(s, old[0], old[1]), np.interp(s, new[0], new[1]))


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


def _edge_tangents(edge, points):
    """Unit tangents of a CAD edge at points on it (exact, from its curve)."""
    import FreeCAD
    out = np.empty((len(points), 3))
    for k, p in enumerate(points):
        t = edge.tangentAt(edge.Curve.parameter(FreeCAD.Vector(*p)))
        out[k] = (t.x, t.y, t.z)
    n = np.linalg.norm(out, axis=1, keepdims=True)
    return np.divide(out, n, out=np.zeros_like(out), where=n > 0)


# on cones the radial error is measured where r' is at least this share of its largest value
APEX_RADIAL_FLOOR = 1e-2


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
