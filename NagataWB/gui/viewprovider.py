# SPDX-License-Identifier: LGPL-2.1-or-later
"""View provider of the contact surface: the smooth Nagata patches as a Coin face set
(every patch evaluated on a Resolution x Resolution grid), optional patch edges and an
error colour map (per-vertex errors against the exact CAD faces)."""
import os

import FreeCAD
import FreeCADGui
import numpy as np

import NagataWB
from core.errors import SurfaceReference
from NagataWB.gui import display
from NagataWB.objects.proxy import StatelessProxy

ERROR_MAPS = ["Off", "Radial", "Normal", "Distance"]
# error map -> (display quantity, tolerance property of the object, unit text)
ERROR_MAP_SPEC = {"Radial": ("radial", "RadialPercent", "%"), "Normal": ("normal", "NormalDeg", "deg"),
                  "Distance": ("distance", "Distance", "mm")}
DISPLAY_PROPERTIES = ("Resolution", "ShowPatchEdges", "ErrorMap", "ErrorMapMax", "SurfaceColour",
                      "EdgeColour", "EdgeWidth")


def icon(name):
    return os.path.join(NagataWB.RESOURCES, "icons", name + ".svg")


class ViewProviderContactSurface(StatelessProxy):
    def __init__(self, vobj):
        self._add_properties(vobj)
        vobj.Proxy = self

    def _add_properties(self, vobj):
        present = set(vobj.PropertiesList)
        spec = [
            ("Resolution", "App::PropertyIntegerConstraint", "Display",
             "Display grid intervals per patch direction (display only; the patches are exact)"),
            ("ShowPatchEdges", "App::PropertyBool", "Display", "Draw the boundary curves of the patches"),
            ("ErrorMap", "App::PropertyEnumeration", "Display",
             "Colour the surface by its error against the CAD faces: radial (% of radius), "
             "normal (deg) or distance"),
            ("ErrorMapMax", "App::PropertyFloat", "Display",
             "Error shown in red (0 = the object's tolerance for that error)"),
            ("SurfaceColour", "App::PropertyColor", "Display", "Colour of the surface without error map"),
            ("EdgeColour", "App::PropertyColor", "Display", "Colour of the patch edges"),
            ("EdgeWidth", "App::PropertyFloatConstraint", "Display", "Width of the patch edges, pixels"),
        ]
        for name, ptype, group, tip in spec:
            if name in present:
                continue
            vobj.addProperty(ptype, name, group, tip)
            if name == "Resolution":
                vobj.Resolution = (6, 1, 64, 1)
            elif name == "ShowPatchEdges":
                vobj.ShowPatchEdges = True
            elif name == "ErrorMap":
                vobj.ErrorMap = ERROR_MAPS
            elif name == "SurfaceColour":
                vobj.SurfaceColour = (0.45, 0.62, 0.85)
            elif name == "EdgeColour":
                vobj.EdgeColour = (0.1, 0.1, 0.1)
            elif name == "EdgeWidth":
                vobj.EdgeWidth = (1.0, 0.5, 8.0, 0.5)

    # ---------------------------------------------------------------- Coin scene
    def attach(self, vobj):
        from pivy import coin
        self.Object = vobj.Object
        self.ViewObject = vobj
        self.vertex_values = None
        self.range = None
        root = coin.SoSeparator()
        hints = coin.SoShapeHints()
        hints.vertexOrdering = coin.SoShapeHints.COUNTERCLOCKWISE
        hints.shapeType = coin.SoShapeHints.UNKNOWN_SHAPE_TYPE   # two-sided lighting
        self.coords = coin.SoCoordinate3()
        self.normals = coin.SoNormal()
        normal_binding = coin.SoNormalBinding()
        normal_binding.value = coin.SoNormalBinding.PER_VERTEX_INDEXED
        self.material = coin.SoMaterial()
        self.material_binding = coin.SoMaterialBinding()
        offset = coin.SoPolygonOffset()   # edges drawn on top of the surface
        offset.factor = 1.0
        offset.units = 1.0
        self.faces = coin.SoIndexedFaceSet()
        surface = coin.SoSeparator()
        for node in (self.material, self.material_binding, offset, self.faces):
            surface.addChild(node)
        self.edge_switch = coin.SoSwitch()
        edges = coin.SoSeparator()
        light = coin.SoLightModel()
        light.model = coin.SoLightModel.BASE_COLOR
        self.edge_material = coin.SoMaterial()
        self.edge_style = coin.SoDrawStyle()
        self.lines = coin.SoIndexedLineSet()
        for node in (light, self.edge_material, self.edge_style, self.lines):
            edges.addChild(node)
        self.edge_switch.addChild(edges)
        for node in (hints, self.coords, self.normals, normal_binding, surface, self.edge_switch):
            root.addChild(node)
        self.root = root
        vobj.addDisplayMode(root, "Surface")
        self.rebuild()

    def getDisplayModes(self, vobj):
        return ["Surface"]

    def getDefaultDisplayMode(self):
        return "Surface"

    def setDisplayMode(self, mode):
        return mode

    def updateData(self, obj, prop):
        if prop == "ModelFile":
            self.request_rebuild()

    def onChanged(self, vobj, prop):
        if prop in DISPLAY_PROPERTIES:
            self.request_rebuild()

    def request_rebuild(self):
        """Rebuild now, or once after a document restore (which sets every property, one
        at a time, and would otherwise tessellate once per property)."""
        obj = getattr(getattr(self, "ViewObject", None), "Object", None)
        if obj is None or not obj.Document.Restoring:
            self.rebuild()
            return
        if getattr(self, "_rebuild_pending", False):
            return
        self._rebuild_pending = True
        from PySide import QtCore
        QtCore.QTimer.singleShot(0, self._deferred_rebuild)

    def _deferred_rebuild(self):
        self._rebuild_pending = False
        try:
            self.rebuild()
        except ReferenceError:   # the document was closed before the event loop ran
            pass

    def rebuild(self):
        """Rebuild the Coin nodes from the object's model and the display properties."""
        vobj = getattr(self, "ViewObject", None)
        if vobj is None or not hasattr(self, "coords") or "EdgeWidth" not in vobj.PropertiesList:
            return
        obj = vobj.Object
        try:
            model = obj.Proxy.model(obj)
        except Exception as exc:  # a broken embedded file: show nothing, say why
            FreeCAD.Console.PrintError("%s: cannot read the patches (%s)\n" % (obj.Label, exc))
            model = None
        if model is None or model.patch_count() == 0:
            self.mesh = None
            self.coords.point.setNum(0)
            self.normals.vector.setNum(0)
            self.faces.coordIndex.setNum(0)
            self.lines.coordIndex.setNum(0)
            self.vertex_values = None
            return
        self.mesh = mesh = display.tessellate(model, int(vobj.Resolution))
        pts = mesh.points.astype(np.float32)
        nrm = mesh.normals.astype(np.float32)
        self.coords.point.setNum(0)
        self.coords.point.setValues(0, len(pts), pts)
        self.normals.vector.setNum(0)
        self.normals.vector.setValues(0, len(nrm), nrm)
        index = np.hstack([mesh.triangles, -np.ones((len(mesh.triangles), 1), dtype=np.int64)]).ravel()
        self.faces.coordIndex.setNum(0)
        self.faces.coordIndex.setValues(0, len(index), index.astype(np.int32))
        self.colour(model)
        self.edge_material.diffuseColor = tuple(vobj.EdgeColour)[:3]
        self.edge_style.lineWidth = float(vobj.EdgeWidth)
        if vobj.ShowPatchEdges:
            lines = mesh.edge_index().astype(np.int32)
            self.lines.coordIndex.setNum(0)
            self.lines.coordIndex.setValues(0, len(lines), lines)
            self.edge_switch.whichChild = 0
        else:
            self.edge_switch.whichChild = -1

    def colour(self, model):
        from pivy import coin
        vobj = self.ViewObject
        mode = str(vobj.ErrorMap)
        self.vertex_values = None
        self.range = None
        if mode == "Off":
            self.material_binding.value = coin.SoMaterialBinding.OVERALL
            self.material.diffuseColor.setNum(0)
            self.material.diffuseColor = tuple(vobj.SurfaceColour)[:3]
            return
        quantity, tolerance_prop, unit = ERROR_MAP_SPEC[mode]
        refs = error_references(self.Object, model)
        slow = {i for i, r in refs.items() if not isinstance(r, SurfaceReference)}
        errors = display.vertex_errors(self.mesh, refs, slow=slow)
        values = errors[quantity]
        vmax = float(vobj.ErrorMapMax)
        if vmax <= 0:
            tol = getattr(self.Object, tolerance_prop)
            vmax = float(getattr(tol, "Value", tol))
        if vmax <= 0:
            finite = values[np.isfinite(values)]
            vmax = float(finite.max()) if finite.size else 1.0
        rgb = display.scale_colours(values, vmax).astype(np.float32)
        self.vertex_values = values
        self.range = (0.0, vmax, unit, mode)
        self.material.diffuseColor.setNum(0)
        self.material.diffuseColor.setValues(0, len(rgb), rgb)
        self.material_binding.value = coin.SoMaterialBinding.PER_VERTEX_INDEXED

    # ---------------------------------------------------------------- GUI hooks
    def getIcon(self):
        return icon("Nagata_ContactSurface")

    def setEdit(self, vobj, mode=0):
        if mode != 0:
            return None
        from NagataWB.gui import taskpanels
        FreeCADGui.Control.showDialog(taskpanels.ReportPanel(vobj.Object))
        return True

    def unsetEdit(self, vobj, mode=0):
        if mode != 0:
            return None
        FreeCADGui.Control.closeDialog()
        return True

    def doubleClicked(self, vobj):
        if FreeCADGui.Control.activeDialog():
            return False
        FreeCADGui.ActiveDocument.setEdit(vobj.Object.Name)
        return True

    def onDelete(self, vobj, subelements):
        """Deleting the contact surface shows its sources again (the command hid them)."""
        for src, _ in vobj.Object.Source:
            if src.ViewObject is not None:
                src.ViewObject.Visibility = True
        return True


def error_references(obj, model):
    """{face index: reference} for the error map: the recognised analytic surface of
    canonical faces (vectorised), the CAD face itself for free-form ones (as the pipeline
    verifies; a projection per point, so the map samples those coarsely)."""
    import copy
    from NagataWB.cadinput import recognize
    from NagataWB.verification import verify
    from NagataWB.objects.feature import converted_faces
    refs = {}
    flipped = {int(f["index"]): bool(f.get("flipped")) for f in model.faces if "index" in f}
    for index, face in converted_faces(obj).items():
        if face is None:
            continue
        flip = flipped.get(index, bool(obj.Flip))
        info = recognize.recognize(face)
        if info.surface is not None:
            ref = info.surface
            if flip:
                ref = copy.copy(ref)
                ref.sense = -ref.sense
        else:
            ref = verify.FaceReference(face, flip=flip)
        refs[index] = ref
    return {i: (SurfaceReference(r) if hasattr(r, "signed_distance") else r) for i, r in refs.items()}
