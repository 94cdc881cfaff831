# SPDX-License-Identifier: LGPL-2.1-or-later
"""Commands of the Nagata workbench.  Each command's work is a function taking its inputs
(objects, a path) so it can run without a dialog; document changes go through
FreeCADGui.doCommand inside a transaction, so they are undoable and recorded in macros."""
import os

import FreeCAD
import FreeCADGui

from NagataWB.objects import feature
from NagataWB.gui.viewprovider import icon


def _doc_expr(obj):
    return "App.getDocument(%r).getObject(%r)" % (obj.Document.Name, obj.Name)


def selection_sources(selection=None):
    """[(obj, [face names])] of the selected objects/faces (whole objects: no names)."""
    selection = FreeCADGui.Selection.getSelectionEx() if selection is None else selection
    out = []
    for sel in selection:
        obj = sel.Object
        if feature.is_contact_surface(obj) or getattr(obj, "Shape", None) is None:
            continue
        faces = [s for s in sel.SubElementNames if s.startswith("Face")]
        out.append((obj, faces))
    return out


def selected_contact_surfaces():
    return [s.Object for s in FreeCADGui.Selection.getSelectionEx() if feature.is_contact_surface(s.Object)]


def _sources_expr(sources):
    parts = []
    for obj, subs in sources:
        parts.append("(%s, %r)" % (_doc_expr(obj), list(subs)) if subs else _doc_expr(obj))
    return "[%s]" % ", ".join(parts)


def create_contact_surface(sources, recompute=True):
    """Create (and recompute) a contact surface from [(obj, [faces])]; one undo step.
    Hides the source objects; returns the new object."""
    if not sources:
        raise ValueError("contact surface: select objects or faces with a shape first")
    doc = sources[0][0].Document
    before = set(o.Name for o in doc.Objects)
    doc.openTransaction("Create contact surface")
    try:
        FreeCADGui.addModule("NagataWB.objects.feature")
        FreeCADGui.doCommand("_cs = NagataWB.objects.feature.makeContactSurface(App.getDocument(%r), %s)"
                             % (doc.Name, _sources_expr(sources)))
        for obj in {o.Name: o for o, _ in sources}.values():
            if obj.ViewObject is not None:
                FreeCADGui.doCommand("Gui.getDocument(%r).getObject(%r).Visibility = False" % (doc.Name, obj.Name))
        if recompute:
            FreeCADGui.doCommand("App.getDocument(%r).recompute()" % doc.Name)
    finally:
        doc.commitTransaction()
    created = [o for o in doc.Objects if o.Name not in before and feature.is_contact_surface(o)]
    return created[-1] if created else None


def analyse_objects(objects):
    FreeCADGui.addModule("NagataWB.gui.analyse")
    FreeCADGui.doCommand("NagataWB.gui.analyse.analyse([%s])" % ", ".join(_doc_expr(o) for o in objects))
    return FreeCADGui.Control.activeDialog()


def open_report(obj):
    FreeCADGui.doCommand("Gui.getDocument(%r).setEdit(%r, 0)" % (obj.Document.Name, obj.Name))


def set_error_map(objects, mode):
    for obj in objects:
        FreeCADGui.doCommand("Gui.getDocument(%r).getObject(%r).ErrorMap = %r"
                             % (obj.Document.Name, obj.Name, mode))


def export_object(obj, path, fmt=None, force=False):
    """Export the contact surface's patches to `path` (format from the extension when
    fmt is None); recorded as one replayable line."""
    FreeCADGui.addModule("NagataWB.objects.feature")
    FreeCADGui.doCommand("NagataWB.objects.feature.export_contact_surface(%s, %r, %r, force=%r)"
                         % (_doc_expr(obj), os.path.abspath(path), fmt, bool(force)))
    return os.path.abspath(path)


def create_fem_mesh(objects):
    """A Fem::FemMeshObject (quadratic faces, a group per CAD face) for each contact
    surface in objects; one undo step.  Returns the new objects."""
    if not objects:
        raise ValueError("FEM mesh: select a contact surface first")
    doc = objects[0].Document
    before = set(o.Name for o in doc.Objects)
    doc.openTransaction("Create FEM mesh")
    try:
        FreeCADGui.addModule("NagataWB.fem.femmesh")
        for obj in objects:
            FreeCADGui.doCommand("NagataWB.fem.femmesh.make_fem_mesh_object(%s)" % _doc_expr(obj))
    finally:
        doc.commitTransaction()
    return [o for o in doc.Objects if o.Name not in before]


def file_filters():
    """Qt file-dialog filters, one per export format, and their format names."""
    filters, names = [], []
    for name, spec in feature.export_formats().items():
        exts = " ".join("*" + e for e in spec["extensions"])
        filters.append("%s (%s)" % (spec["description"], exts))
        names.append(name)
    return filters, names


class _Command:
    name = ""
    pixmap = ""
    menu = ""
    tooltip = ""

    def GetResources(self):
        return {"Pixmap": icon(self.pixmap), "MenuText": self.menu, "ToolTip": self.tooltip}


class AnalyseFacesCommand(_Command):
    name, pixmap = "Nagata_AnalyseFaces", "Nagata_AnalyseFaces"
    menu = "Analyse faces"
    tooltip = ("Colour the faces of the selected objects by recognised type (plane, cylinder, cone, "
               "sphere, torus, free-form) and list their parameters")

    def IsActive(self):
        return bool(selection_sources())

    def Activated(self):
        analyse_objects(list({o.Name: o for o, _ in selection_sources()}.values()))


class ContactSurfaceCommand(_Command):
    name, pixmap = "Nagata_ContactSurface", "Nagata_ContactSurface"
    menu = "Contact surface"
    tooltip = ("Create a parametric Nagata contact surface from the selected objects or faces, with "
               "the default tolerances and element policy of the preferences")

    def IsActive(self):
        return FreeCAD.ActiveDocument is not None and bool(selection_sources())

    def Activated(self):
        create_contact_surface(selection_sources())
        FreeCADGui.Selection.clearSelection()


class ReportCommand(_Command):
    name, pixmap = "Nagata_Report", "Nagata_Report"
    menu = "Report"
    tooltip = ("Per-face report of the selected contact surface: type, counts, predicted and measured "
               "errors, status; double-click a face to show it")

    def IsActive(self):
        return len(selected_contact_surfaces()) == 1

    def Activated(self):
        open_report(selected_contact_surfaces()[0])


class ErrorMapCommand(_Command):
    name, pixmap = "Nagata_ErrorMap", "Nagata_ErrorMap"
    menu = "Toggle error map"
    tooltip = ("Switch the radial error colour map of the selected contact surfaces on or off "
               "(the view property ErrorMap also offers normal and distance)")

    def IsActive(self):
        return bool(selected_contact_surfaces())

    def Activated(self):
        objs = selected_contact_surfaces()
        on = any(str(o.ViewObject.ErrorMap) == "Off" for o in objs)
        set_error_map(objs, "Radial" if on else "Off")


class ExportCommand(_Command):
    name, pixmap = "Nagata_Export", "Nagata_Export"
    menu = "Export..."
    tooltip = ("Export the selected contact surface: native JSON, Gmsh, VTU, Abaqus, LS-DYNA, "
               "STEP/IGES Bezier patches and every other format of the exporters")

    def IsActive(self):
        return len(selected_contact_surfaces()) == 1

    def Activated(self):
        from PySide import QtGui
        obj = selected_contact_surfaces()[0]
        filters, names = file_filters()
        start = os.path.join(os.path.dirname(obj.Document.FileName or os.path.expanduser("~/")), obj.Label)
        path, chosen = QtGui.QFileDialog.getSaveFileName(FreeCADGui.getMainWindow(), "Export contact surface",
                                                         start, ";;".join(filters))
        if not path:
            return
        fmt = names[filters.index(chosen)] if chosen in filters else None
        if fmt is not None:
            exts = feature.export_formats()[fmt]["extensions"]
            if not any(path.lower().endswith(e.lower()) for e in exts):
                path += exts[0]
        # the dialog has already asked before replacing an existing file
        export_object(obj, path, fmt, force=True)


class FemMeshCommand(_Command):
    name, pixmap = "Nagata_FemMesh", "Nagata_FemMesh"
    menu = "FEM mesh"
    tooltip = ("Create a FEM mesh object from the selected contact surfaces: the exact patches as "
               "8-node quads and 6-node triangles, a group FACE_<n> per CAD face")

    def IsActive(self):
        objs = selected_contact_surfaces()
        return bool(objs) and all(feature.contact_model(o) is not None for o in objs)

    def Activated(self):
        import FemGui  # noqa: F401  (the view provider of Fem::FemMeshObject)
        create_fem_mesh(selected_contact_surfaces())


class PreferencesCommand(_Command):
    name, pixmap = "Nagata_Preferences", "Nagata"
    menu = "Preferences..."
    tooltip = "Default tolerances and element policy of new contact surfaces"

    def IsActive(self):
        return True

    def Activated(self):
        FreeCADGui.showPreferences("Nagata")


COMMANDS = [AnalyseFacesCommand, ContactSurfaceCommand, ReportCommand, ErrorMapCommand, ExportCommand,
            FemMeshCommand, PreferencesCommand]
TOOLBAR = [c.name for c in COMMANDS[:-1]]
MENU = [c.name for c in COMMANDS]

_registered = False


def register():
    global _registered
    if _registered:
        return
    for cls in COMMANDS:
        FreeCADGui.addCommand(cls.name, cls())
    from NagataWB.gui import progress
    progress.install()
    _registered = True
