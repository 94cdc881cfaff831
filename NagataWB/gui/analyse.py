# SPDX-License-Identifier: LGPL-2.1-or-later
"""Analyse faces: colour every face of the given objects by its recognised type and list
types and parameters in a task panel (with a legend).  Closing the panel restores the
objects' own face colours."""
import FreeCAD
import FreeCADGui

# recognised kind -> colour (r, g, b); anything else is shown as free-form
KIND_COLOURS = {
    "plane": (0.70, 0.70, 0.72),
    "cylinder": (0.20, 0.55, 0.90),
    "cone": (0.95, 0.60, 0.10),
    "sphere": (0.85, 0.15, 0.15),
    "torus": (0.20, 0.75, 0.30),
    "freeform": (0.75, 0.25, 0.85),
}
FREEFORM = "freeform"


def kind_colour(kind):
    return KIND_COLOURS.get(kind, KIND_COLOURS[FREEFORM])


def classify(obj):
    """FaceInfo of every face of obj.Shape (NagataWB.cadinput.recognize)."""
    from NagataWB.cadinput import recognize
    shape = getattr(obj, "Shape", None)
    if shape is None or shape.isNull() or not shape.Faces:
        raise ValueError("%s: has no faces to analyse" % obj.Label)
    return recognize.classify_shape(shape)


def colour_faces(obj, infos):
    """Set obj's per-face DiffuseColor from the kinds; returns the colours it replaced."""
    vobj = obj.ViewObject
    old = list(vobj.DiffuseColor)
    vobj.DiffuseColor = [kind_colour(i.kind) + (0.0,) for i in infos]
    return old


def format_params(params):
    if not params:
        return ""
    parts = []
    for key, val in params.items():
        if isinstance(val, float):
            parts.append("%s=%.6g" % (key, val))
        elif isinstance(val, (list, tuple)) and all(isinstance(v, (int, float)) for v in val):
            parts.append("%s=(%s)" % (key, ", ".join("%.4g" % v for v in val)))
        else:
            parts.append("%s=%s" % (key, val))
    return ", ".join(parts)


def analyse(objects):
    """Classify and colour the faces of `objects`, open the analysis panel; returns it."""
    results = []
    for obj in objects:
        infos = classify(obj)
        results.append((obj, infos, colour_faces(obj, infos)))
    from NagataWB.gui.taskpanels import AnalysePanel
    panel = AnalysePanel(results)
    if FreeCADGui.Control.activeDialog():
        FreeCADGui.Control.closeDialog()
    FreeCADGui.Control.showDialog(panel)
    FreeCAD.Console.PrintMessage("Nagata: analysed %d face(s) of %d object(s)\n"
                                 % (sum(len(r[1]) for r in results), len(results)))
    return panel
