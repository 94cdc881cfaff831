# SPDX-License-Identifier: LGPL-2.1-or-later
"""From a CAD shape to verified Nagata patches: the product's main job.

    result = convert(source, Options(radial_percent=0.02, normal_deg=0.1))
    result.model    # core.model.ContactModel (native JSON via core.model.dumps)
    result.report   # dict: per face and totals (see report.py)
    result.exit_code  # 0 every face meets the tolerance, 1 some face misses it

source: a path (STEP/IGES/BREP), a Part.Shape, or a list of Part.Face.
"""
import math
import os
import time
from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np

from NagataWB.conversion.meshing import check_cancel
from NagataWB.conversion.foresight import PassForesight
from NagataWB.conversion.plan import Plan as _Plan
# (re-exported: the tests' and bench's names for them)
from NagataWB.conversion.checking import _reference_surface  # noqa: F401
from NagataWB.conversion.settings import FIT_SHARE, FOLD_PASS_SLACK, PassOverTime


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
    check_cancel(options, message)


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
        source, str) else name, poll=lambda: check_cancel(options, "%s: reading" % name))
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
    refinement_run = None      # plan.refinement of the last pass run (reported if the next stops)
    fold_pass = False          # a pass past the time limit, for folded faces only
    foresight = PassForesight(plan.face_edges)
    for refine_pass in range(options.refine_passes + 1):
        pass_start = time.perf_counter()
        pass_timings = dict(timer.timings)
        seconds_before = {fi: dict(s) for fi, s in plan.seconds.items()}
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
        if model is not None and options.time_limit is not None and not fold_pass:
            # the faces it meshes again cost what they cost last, times the growth of
            # their patches (fusee's third pass planned 7 times the second's)
            foreseen = foresight.foresee(face_plans, edge_counts, plan.estimates)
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
                plan.kept_boundaries = set(refold)
                fold_pass = True
                refinement_stopped += "; pass %d re-meshed only the folded faces %s" % (
                    refine_pass + 1, ", ".join(str(face_map[fi - 1]) for fi in sorted(refold)))
                face_plans, edge_counts = plan.mesh_plan()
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
        now = time.perf_counter()
        foresight.record(face_plans, edge_counts, plan.estimates, seconds_before, plan.seconds,
                         now - pass_start, timer.timings.get("mesh", 0.0) - pass_timings.get("mesh", 0.0),
                         timer.timings.get("verify", 0.0) - pass_timings.get("verify", 0.0))
        if not failing or refine_pass == options.refine_passes or fold_pass:
            break
        if options.time_limit is not None and now - t_start + foresight.floor() > options.time_limit:
            # the next pass takes at least this one's assembly and planning: started only
            # if it can end in time (checked again with its plans, above)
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
    plan.straightened_edges = plan.straighten(model, folded, assemble, verify)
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
              # free-form triangles whose plane stood over FLIP_TILT_DEG off their nodes'
              # normals, their longest side flipped with the triangle beside it
              "flipped_triangles": plan.flipped_triangles,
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
