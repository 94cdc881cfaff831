# SPDX-License-Identifier: LGPL-2.1-or-later
"""The parametric contact-surface document object (App side; works under freecadcmd).

    import NagataWB.objects.feature as nf
    obj = nf.makeContactSurface(doc, [(body, ["Face1", "Face3"]), other_body])
    doc.recompute()
    obj.PatchCount, obj.MaxRadialPercent, obj.Status
    model = nf.contact_model(obj)        # core.model.ContactModel
    report = nf.contact_report(obj)      # the pipeline's report dict

Inputs are properties (source link, tolerances, element policy, flip); recompute runs
NagataWB.pipeline.convert.  The result's native JSON is embedded in the document as a file
(PropertyFileIncluded), so a saved document reopens with its patches and needs no
recompute.  A failed recompute leaves the object Invalid with the cause in Status and in
the report view; an unmet tolerance is a result, flagged in Status and as a warning.
"""
import json
import math
import os
import tempfile

import FreeCAD

from NagataWB.errors import InputError

PARAM_PATH = "User parameter:BaseApp/Preferences/Mod/Nagata"
ELEMENT_POLICIES = ["auto", "quad", "tri"]
# preference name -> default; the preference page (resources/ui) writes the same names
PREFERENCE_DEFAULTS = {"RadialPercent": 0.02, "NormalDeg": 0.1, "Distance": 0.0, "ElementPolicy": 0}

STATUS_NOT_COMPUTED = "not computed"
STATUS_OK = "ok"
STATUS_INNER = "inner"     # an inner wall between two solids: no patches, not a miss
STATUS_MISSED = "tolerance not met"
STATUS_ERROR = "error"
STATUS_CANCELLED = "cancelled"

# Installed by the GUI: called with the object, returns an object with
# progress(message, fraction), cancel() -> bool and close(); if it also has pump(), the
# conversion runs in a worker thread and pump() is called in this thread meanwhile.
# None under freecadcmd.
_progress_factory = None


def set_progress_factory(factory):
    global _progress_factory
    _progress_factory = factory


def preferences():
    """The workbench defaults from User parameter:BaseApp/Preferences/Mod/Nagata."""
    p = FreeCAD.ParamGet(PARAM_PATH)
    policy = p.GetInt("ElementPolicy", PREFERENCE_DEFAULTS["ElementPolicy"])
    if not 0 <= policy < len(ELEMENT_POLICIES):
        policy = 0
    return {"radial_percent": p.GetFloat("RadialPercent", PREFERENCE_DEFAULTS["RadialPercent"]),
            "normal_deg": p.GetFloat("NormalDeg", PREFERENCE_DEFAULTS["NormalDeg"]),
            "distance": p.GetFloat("Distance", PREFERENCE_DEFAULTS["Distance"]),
            "elements": ELEMENT_POLICIES[policy]}


def _link_list(sources):
    """[(obj, [subs...]), obj, ...] -> PropertyLinkSubList value."""
    links = []
    for item in sources:
        if isinstance(item, (tuple, list)):
            obj, subs = item[0], item[1] if len(item) > 1 else []
            if isinstance(subs, str):
                subs = [subs]
            links.append((obj, tuple(s for s in subs if s) or ("",)))
        else:
            links.append((item, ("",)))
    return links


# (name, type, group, tooltip) of the inputs; outputs are read-only and do not touch
INPUTS = [
    ("Source", "App::PropertyLinkSubList", "Source",
     "Objects and/or faces the contact surface is built from"),
    ("RadialPercent", "App::PropertyFloat", "Tolerance",
     "Admissible maximum radial error, percent of the local radius (0 = not used)"),
    ("NormalDeg", "App::PropertyFloat", "Tolerance",
     "Admissible maximum normal error, degrees (0 = not used)"),
    ("Distance", "App::PropertyLength", "Tolerance",
     "Admissible maximum distance to the CAD face (0 = not used)"),
    ("ElementPolicy", "App::PropertyEnumeration", "Mesh",
     "Element type: auto (quads on planes, cylinders, cones, tori; triangles on spheres), "
     "quad or tri everywhere"),
    ("Flip", "App::PropertyBool", "Mesh",
     "Contact on the other side of the faces (normals reversed)"),
    ("MaxPatches", "App::PropertyInteger", "Mesh",
     "Refuse work that would need more patches than this"),
    ("RefinePasses", "App::PropertyInteger", "Mesh",
     "Re-meshing passes for faces that miss the tolerance after the first mesh (0 = none)"),
    ("TimeLimit", "App::PropertyFloat", "Mesh",
     "Start no re-meshing pass that would end more than this many seconds after the start; "
     "the faces still missing are reported (0 = no limit)"),
]
OUTPUTS = [
    ("Status", "App::PropertyString", "Result",
     "Result of the last recompute: ok, tolerance not met, cancelled or error with its cause"),
    ("PatchCount", "App::PropertyInteger", "Result", "Number of Nagata patches"),
    ("TriangleCount", "App::PropertyInteger", "Result", "Number of triangular patches"),
    ("QuadCount", "App::PropertyInteger", "Result", "Number of quadrilateral patches"),
    ("NodeCount", "App::PropertyInteger", "Result", "Number of mesh nodes"),
    ("FaceCount", "App::PropertyInteger", "Result", "Number of CAD faces converted"),
    ("FacesMissed", "App::PropertyInteger", "Result", "CAD faces whose measured error exceeds a tolerance"),
    ("MaxRadialPercent", "App::PropertyFloat", "Result",
     "Measured maximum radial error over all patches, percent of the local radius"),
    ("MaxNormalDeg", "App::PropertyFloat", "Result", "Measured maximum normal error over all patches, degrees"),
    ("MaxDistance", "App::PropertyFloat", "Result", "Measured maximum distance to the CAD faces, model length unit"),
]
HIDDEN = [
    ("ModelFile", "App::PropertyFileIncluded", "Result",
     "Native JSON of the patches (embedded in the document)"),
    ("ReportJson", "App::PropertyString", "Result", "The pipeline's report, JSON"),
    ("FaceMap", "App::PropertyStringList", "Result",
     "For every converted face (1-based index), its source: ObjectName.FaceN"),
]
PROP_READONLY, PROP_HIDDEN, PROP_OUTPUT = 1, 4, 8


class ContactSurface:
    """Proxy of App::FeaturePython 'ContactSurface'.  All state lives in properties."""

    TYPE = "Nagata::ContactSurface"

    def __init__(self, obj):
        obj.Proxy = self
        self.Type = self.TYPE
        self._add_properties(obj)

    def _add_properties(self, obj):
        from NagataWB import pipeline
        present = set(obj.PropertiesList)
        for name, ptype, group, tip in INPUTS:
            if name not in present:
                obj.addProperty(ptype, name, group, tip)
                if name == "ElementPolicy":
                    obj.ElementPolicy = ELEMENT_POLICIES
                elif name == "MaxPatches":
                    obj.MaxPatches = 2_000_000
                elif name == "RefinePasses":
                    obj.RefinePasses = 3
                elif name == "TimeLimit":
                    obj.TimeLimit = pipeline.DEFAULT_TIME_LIMIT
        for name, ptype, group, tip in OUTPUTS:
            if name not in present:
                obj.addProperty(ptype, name, group, tip, PROP_READONLY | PROP_OUTPUT)
                if name == "Status":
                    obj.Status = STATUS_NOT_COMPUTED
        for name, ptype, group, tip in HIDDEN:
            if name not in present:
                obj.addProperty(ptype, name, group, tip, PROP_HIDDEN | PROP_OUTPUT)

    def onDocumentRestored(self, obj):
        self.Type = self.TYPE
        self._add_properties(obj)

    # ---------------------------------------------------------------- recompute
    def execute(self, obj):
        from NagataWB import pipeline
        hooks = _progress_factory(obj) if _progress_factory else None
        cancelled = []

        def cancel():
            if hooks is not None and hooks.cancel():
                cancelled.append(True)
            return bool(cancelled)

        try:
            source, face_map = source_faces(obj)
            options = options_from(obj, progress=hooks.progress if hooks else None, cancel=cancel)
            if hooks is not None and hasattr(hooks, "pump"):
                result = _run_pumped(pipeline.convert, source, options, hooks)
            else:
                result = pipeline.convert(source, options)
            if cancelled:
                raise InputError("%s: recompute cancelled" % obj.Label)
        except Exception as exc:
            if hooks is not None:
                hooks.close()
            status = STATUS_CANCELLED if cancelled else "%s: %s" % (STATUS_ERROR, exc)
            _clear_results(obj, status)
            if not cancelled:
                FreeCAD.Console.PrintError("%s: %s\n" % (obj.Label, exc))
            raise
        if hooks is not None:
            hooks.close()
        store_result(obj, result, face_map)

    def onChanged(self, obj, prop):
        if prop == "ModelFile":
            self._cache = None

    # ---------------------------------------------------------------- access
    def model(self, obj):
        """The ContactModel of the last result (None if there is none), cached per file."""
        from core.model import read
        path = obj.ModelFile
        if not path or not os.path.isfile(path) or os.path.getsize(path) == 0:
            return None
        key = (path, os.path.getmtime(path), os.path.getsize(path))
        cache = getattr(self, "_cache", None)
        if cache is None or cache[0] != key:
            self._cache = (key, read(path))
        return self._cache[1]

    # ---------------------------------------------------------------- persistence
    def __getstate__(self):
        return {"Type": self.TYPE}

    def __setstate__(self, state):
        self.Type = self.TYPE
        return None

    def dumps(self):
        return self.__getstate__()

    def loads(self, state):
        return self.__setstate__(state)


def _run_pumped(convert, source, options, hooks):
    """convert() in a worker thread while the calling (GUI) thread keeps calling
    hooks.pump(), which repaints and reads the Cancel button; the pipeline's progress and
    cancel callbacks then run in the worker and must not touch Qt (see gui/progress.py).
    The worker reads shapes only; the document is written back here, in this thread."""
    import threading
    box = {}

    def work():
        try:
            box["result"] = convert(source, options)
        except BaseException as exc:   # re-raised in the calling thread
            box["error"] = exc

    # Python output of the worker (warnings, prints) must not reach the report view, a Qt
    # widget, from that thread: collect it and pass it on from here afterwards
    import io
    import sys
    captured = io.StringIO()
    saved = sys.stdout, sys.stderr
    sys.stdout = sys.stderr = captured
    try:
        worker = threading.Thread(target=work, name="nagata-convert", daemon=True)
        worker.start()
        while worker.is_alive():
            hooks.pump()
            worker.join(0.05)
    finally:
        sys.stdout, sys.stderr = saved
    if captured.getvalue():
        FreeCAD.Console.PrintWarning(captured.getvalue().rstrip("\n") + "\n")
    hooks.pump()
    if "error" in box:
        raise box["error"]
    return box["result"]


def _clear_results(obj, status):
    obj.Status = status
    for name in ("PatchCount", "TriangleCount", "QuadCount", "NodeCount", "FaceCount", "FacesMissed"):
        setattr(obj, name, 0)
    for name in ("MaxRadialPercent", "MaxNormalDeg", "MaxDistance"):
        setattr(obj, name, 0.0)
    obj.ReportJson = ""
    obj.FaceMap = []
    if obj.ModelFile:
        # an empty native file rather than a dangling one: the view shows nothing
        _set_model_file(obj, "")


def _set_model_file(obj, text, name="model.json"):
    """Embed `text` as the object's ModelFile (the property copies the file into the
    document's transient folder; the temporary original is removed)."""
    import shutil
    folder = tempfile.mkdtemp(prefix="nagata-")
    try:
        path = os.path.join(folder, name)
        with open(path, "w", encoding="utf-8") as fh:
            fh.write(text)
        obj.ModelFile = path
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def _json_safe(obj):
    import math
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {str(k): _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v) for v in obj]
    if hasattr(obj, "tolist"):
        return _json_safe(obj.tolist())
    if hasattr(obj, "item"):
        return _json_safe(obj.item())
    return obj


def _maximum(values):
    vals = [float(v) for v in values if v is not None and v == v]
    return max(vals) if vals else 0.0


def face_maxima(model, report, index):
    """Measured maxima of one face: {max_radial_percent, max_normal_deg, max_distance}."""
    out = {}
    rep = report_face(report, index)
    info = {}
    try:
        info = model.face(index)
    except (KeyError, AttributeError):
        pass
    for key in ("max_radial_percent", "max_normal_deg", "max_distance"):
        val = None
        for src in (rep.get("measured") if rep else None, rep, info.get("measured"), info):
            if isinstance(src, dict) and src.get(key) is not None:
                val = src[key]
                break
        out[key] = val
    return out


def report_face(report, index):
    """The report's entry for 1-based face `index` ({} if there is none)."""
    faces = (report or {}).get("faces") or []
    if isinstance(faces, dict):
        return faces.get(str(index)) or faces.get(index) or {}
    for f in faces:
        if isinstance(f, dict) and f.get("index") == index:
            return f
    return {}


def store_result(obj, result, face_map):
    """Write a pipeline Result into the object's properties and its embedded file."""
    from core.model import dumps
    model = result.model
    report = _json_safe(result.report or {})
    _set_model_file(obj, dumps(model))
    obj.ReportJson = json.dumps(report, allow_nan=False)
    obj.FaceMap = list(face_map)
    obj.TriangleCount = int(len(model.blocks["tri"]["conn"]))
    obj.QuadCount = int(len(model.blocks["quad"]["conn"]))
    obj.PatchCount = int(model.patch_count())
    obj.NodeCount = int(len(model.nodes))
    indices = sorted({int(f["index"]) for f in model.faces if "index" in f}) or list(range(1, len(face_map) + 1))
    obj.FaceCount = len(indices)
    maxima = [face_maxima(model, report, i) for i in indices]
    obj.MaxRadialPercent = _maximum(m["max_radial_percent"] for m in maxima)
    obj.MaxNormalDeg = _maximum(m["max_normal_deg"] for m in maxima)
    obj.MaxDistance = _maximum(m["max_distance"] for m in maxima)
    missed = [i for i in indices if face_status(model, report, i) not in (None, STATUS_OK, STATUS_INNER)]
    obj.FacesMissed = len(missed)
    if result.exit_code == 0 and not missed:
        obj.Status = STATUS_OK
    else:
        names = ", ".join(face_map[i - 1] if 0 < i <= len(face_map) else str(i) for i in missed[:8])
        obj.Status = "%s on %d face(s)%s" % (STATUS_MISSED, max(len(missed), 1),
                                             (": " + names) if names else "")
        FreeCAD.Console.PrintWarning("%s: %s\n" % (obj.Label, obj.Status))


def face_status(model, report, index):
    """'ok' or the reason a face misses (from the report, else the model's face entry)."""
    rep = report_face(report, index)
    for src in (rep, _model_face(model, index)):
        status = src.get("status") if isinstance(src, dict) else None
        if status is not None:
            return STATUS_OK if status in (STATUS_OK, "pass", True) else str(status)
    return None


def _model_face(model, index):
    try:
        return model.face(index)
    except (KeyError, AttributeError):
        return {}


def options_from(obj, progress=None, cancel=None):
    """pipeline.Options from the object's properties (0 means a tolerance is not used)."""
    from NagataWB import pipeline
    from NagataWB.pipeline import Options
    radial = obj.RadialPercent or None
    normal = obj.NormalDeg or None
    distance = float(obj.Distance.Value) or None
    for name, val in (("RadialPercent", radial), ("NormalDeg", normal), ("Distance", distance)):
        if val is not None and val < 0:
            raise InputError("%s.%s: must not be negative, got %g" % (obj.Label, name, val))
    if radial is None and normal is None and distance is None:
        raise InputError("%s: no tolerance set (RadialPercent, NormalDeg and Distance are all 0)" % obj.Label)
    if obj.MaxPatches <= 0:
        raise InputError("%s.MaxPatches: must be positive, got %d" % (obj.Label, obj.MaxPatches))
    if obj.RefinePasses < 0:
        raise InputError("%s.RefinePasses: must not be negative, got %d" % (obj.Label, obj.RefinePasses))
    # (a document saved before the property existed: the pipeline's default)
    limit = float(getattr(obj, "TimeLimit", pipeline.DEFAULT_TIME_LIMIT))
    if not math.isfinite(limit) or limit < 0:
        raise InputError("%s.TimeLimit: must be 0 (no limit) or a positive number of seconds, "
                         "got %g" % (obj.Label, limit))
    return Options(radial_percent=radial, normal_deg=normal, distance=distance,
                   elements=str(obj.ElementPolicy), flip=bool(obj.Flip), max_patches=int(obj.MaxPatches),
                   refine_passes=int(obj.RefinePasses), time_limit=limit or None,
                   progress=progress, cancel=cancel)


def source_faces(obj):
    """(source for pipeline.convert, face map): one whole object gives its shape, anything
    else a list of faces; face map entry i is 'ObjectName.FaceN' of converted face i + 1."""
    links = obj.Source
    if not links:
        raise InputError("%s.Source: empty, select objects or faces to convert" % obj.Label)
    faces, face_map, whole = [], [], []
    for src, subs in links:
        shape = getattr(src, "Shape", None)
        if shape is None or shape.isNull():
            raise InputError("%s.Source: %s has no shape" % (obj.Label, src.Label))
        subs = [s for s in subs if s]
        if not subs:
            if not shape.Faces:
                raise InputError("%s.Source: %s has no faces" % (obj.Label, src.Label))
            whole.append(src)
            subs = ["Face%d" % (i + 1) for i in range(len(shape.Faces))]
        for sub in subs:
            if not sub.startswith("Face"):
                raise InputError("%s.Source: %s.%s is not a face" % (obj.Label, src.Label, sub))
            try:
                faces.append(shape.getElement(sub))
            except Exception as exc:
                raise InputError("%s.Source: %s.%s does not exist (%s)" % (obj.Label, src.Label, sub, exc))
            face_map.append("%s.%s" % (src.Name, sub))
    if len(links) == 1 and whole:
        return whole[0].Shape, face_map
    return faces, face_map


def face_of(doc, entry):
    """(object, 'FaceN') of a FaceMap entry, or (None, None) if it is gone."""
    name, _, sub = entry.partition(".")
    obj = doc.getObject(name)
    return (obj, sub) if obj is not None else (None, None)


def converted_faces(obj):
    """{1-based face index: Part.Face or None (source gone)} of the last result."""
    out = {}
    for i, entry in enumerate(obj.FaceMap, start=1):
        src, sub = face_of(obj.Document, entry)
        try:
            out[i] = src.Shape.getElement(sub) if src is not None else None
        except Exception:
            out[i] = None
    return out


def contact_model(obj):
    return obj.Proxy.model(obj)


def contact_report(obj):
    return json.loads(obj.ReportJson) if obj.ReportJson else {}


def makeContactSurface(doc, sources, name="ContactSurface", radial_percent=None, normal_deg=None,
                       distance=None, elements=None, flip=False):
    """Create a contact surface from sources ([obj, (obj, ['Face1', ...]), ...]); unset
    tolerances and policy come from the preferences.  Does not recompute."""
    prefs = preferences()
    obj = doc.addObject("App::FeaturePython", name)
    ContactSurface(obj)
    obj.Source = _link_list(sources)
    obj.RadialPercent = prefs["radial_percent"] if radial_percent is None else float(radial_percent)
    obj.NormalDeg = prefs["normal_deg"] if normal_deg is None else float(normal_deg)
    obj.Distance = prefs["distance"] if distance is None else float(distance)
    policy = prefs["elements"] if elements is None else elements
    if policy not in ELEMENT_POLICIES:
        raise InputError("elements: %r is not one of %s" % (policy, ", ".join(ELEMENT_POLICIES)))
    obj.ElementPolicy = policy
    obj.Flip = bool(flip)
    if FreeCAD.GuiUp:
        from NagataWB.gui.viewprovider import ViewProviderContactSurface
        ViewProviderContactSurface(obj.ViewObject)
    return obj


def is_contact_surface(obj):
    return getattr(getattr(obj, "Proxy", None), "Type", None) == ContactSurface.TYPE


def export_contact_surface(obj, path, fmt=None, force=False):
    """Write the object's patches with NagataWB.exporters.export (format from the extension if not
    given); returns what export() returns."""
    from NagataWB.exporters import export as exporter
    model = contact_model(obj)
    if model is None or model.patch_count() == 0:
        raise InputError("%s: no patches to export, recompute it first" % obj.Label)
    if fmt is None:
        fmt = format_for_path(path)
    return exporter.export(model, fmt, path, force=force)


def format_for_path(path):
    """The export format whose file extension `path` has."""
    from NagataWB.exporters import export as exporter
    lower = str(path).lower()
    best = None
    for name, spec in export_formats().items():
        for ext in spec["extensions"]:
            if lower.endswith(ext.lower()) and (best is None or len(ext) > best[1]):
                best = (name, len(ext))
    if best is None:
        raise InputError("%s: no export format for this file extension" % path)
    return best[0]


def export_formats():
    """{format name: {"extensions": [...], "description": str}} from the export registry."""
    from NagataWB.exporters import export as exporter
    out = {}
    for name, spec in exporter.FORMATS.items():
        exts = _attr(spec, "extensions") or _attr(spec, "extension") or []
        if isinstance(exts, str):
            exts = [exts]
        exts = [e if e.startswith(".") else "." + e for e in exts]
        desc = _attr(spec, "description") or _attr(spec, "label") or name
        out[name] = {"extensions": exts, "description": str(desc)}
    return out


def _attr(spec, key):
    if isinstance(spec, dict):
        return spec.get(key)
    return getattr(spec, key, None)
