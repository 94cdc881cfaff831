# SPDX-License-Identifier: LGPL-2.1-or-later
"""GUI tests of the Nagata workbench, under a real (virtual) X display:
    xvfb-run -a freecad -u CFG -M <repo> -t TestNagataGui
Screenshots of the 3D view go to $NAGATA_SCREENSHOTS or <repo>/artifacts/screenshots."""
import os
import shutil
import tempfile
import unittest

import FreeCAD
import FreeCADGui
import numpy as np
import Part
from PySide import QtGui

import NagataWB
import NagataWB.objects.feature as nf
from core.model import dumps, loads

TOL = {"radial_percent": 0.5, "normal_deg": 2.0}
SHOTS = os.environ.get("NAGATA_SCREENSHOTS") or os.path.join(NagataWB.ROOT, "artifacts", "screenshots")
SHARED_CAD = os.path.join(os.path.dirname(NagataWB.ROOT), "shared", "cad")   # as tests/conftest.py
BACKGROUND = (255, 255, 255)


def sample_tool_shape():
    """Cylinder R10 x 20 with a R3 fillet on its top rim: cylinder, torus, two planes."""
    cyl = Part.makeCylinder(10.0, 20.0)
    top = [e for e in cyl.Edges if abs(e.BoundBox.ZMin - 20.0) < 1e-9 and e.Curve.__class__.__name__ == "Circle"]
    return cyl.makeFillet(3.0, top)


def image_pixels(path):
    """(H, W, 3) uint8 RGB of an image file, read with Qt."""
    img = QtGui.QImage(path)
    if img.isNull():
        raise AssertionError("%s: not a readable image" % path)
    img = img.convertToFormat(QtGui.QImage.Format_RGB32)
    w, h = img.width(), img.height()
    bits = img.constBits()
    raw = np.frombuffer(bits, dtype=np.uint8, count=img.bytesPerLine() * h)
    bgra = raw.reshape(h, img.bytesPerLine())[:, : 4 * w].reshape(h, w, 4)
    # copy while the QImage still owns the buffer
    return bgra[:, :, 2::-1].copy()


def screenshot(name, width=640, height=480):
    os.makedirs(SHOTS, exist_ok=True)
    view = FreeCADGui.ActiveDocument.ActiveView
    view.viewIsometric()
    view.fitAll()
    FreeCADGui.updateGui()
    path = os.path.join(SHOTS, name)
    view.saveImage(path, width, height, "White")
    return path, image_pixels(path)


def screenshot_with_legend(obj, name, width=640, height=480):
    from NagataWB.gui.legend import save_view_with_legend
    os.makedirs(SHOTS, exist_ok=True)
    view = FreeCADGui.ActiveDocument.ActiveView
    view.viewIsometric()
    view.fitAll()
    FreeCADGui.updateGui()
    path = save_view_with_legend(obj, os.path.join(SHOTS, name), width, height)
    return path, image_pixels(path)


def foreground_fraction(rgb):
    diff = np.abs(rgb.astype(int) - np.array(BACKGROUND)).sum(axis=-1)
    return float((diff > 30).mean())


class NagataGuiTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        FreeCADGui.activateWorkbench("NagataWorkbench")
        cls.tmp = tempfile.mkdtemp(prefix="nagata-gui-")

    @classmethod
    def tearDownClass(cls):
        shutil.rmtree(cls.tmp, ignore_errors=True)

    def setUp(self):
        self.doc = FreeCAD.newDocument("NagataGuiTest")
        FreeCADGui.ActiveDocument = FreeCADGui.getDocument(self.doc.Name)
        self.tool = self.doc.addObject("Part::Feature", "Tool")
        self.tool.Shape = sample_tool_shape()
        self.doc.recompute()
        self._prefs = FreeCAD.ParamGet(nf.PARAM_PATH)
        self._saved = (self._prefs.GetFloat("RadialPercent", -1.0), self._prefs.GetFloat("NormalDeg", -1.0))
        # the command uses the preferences: the sample tolerances keep the test short
        self._prefs.SetFloat("RadialPercent", TOL["radial_percent"])
        self._prefs.SetFloat("NormalDeg", TOL["normal_deg"])

    def tearDown(self):
        for key, val in zip(("RadialPercent", "NormalDeg"), self._saved):
            self._prefs.RemFloat(key) if val == -1.0 else self._prefs.SetFloat(key, val)
        if FreeCADGui.Control.activeDialog():
            FreeCADGui.Control.closeDialog()
        for d in list(FreeCAD.listDocuments()):
            FreeCAD.closeDocument(d)

    def create_by_command(self, subs=None):
        FreeCADGui.Selection.clearSelection()
        if subs:
            for s in subs:
                FreeCADGui.Selection.addSelection(self.tool, s)
        else:
            FreeCADGui.Selection.addSelection(self.tool)
        FreeCADGui.runCommand("Nagata_ContactSurface")
        objs = [o for o in self.doc.Objects if nf.is_contact_surface(o)]
        self.assertEqual(len(objs), 1)
        return objs[0]

    def test_workbench_commands_and_toolbar(self):
        from NagataWB.gui import commands
        self.assertEqual(FreeCADGui.activeWorkbench().name(), "NagataWorkbench")
        listed = FreeCADGui.listCommands()
        for cls in commands.COMMANDS:
            self.assertIn(cls.name, listed)
            res = FreeCADGui.Command.get(cls.name).getInfo()
            self.assertTrue(res["toolTip"], cls.name)
            self.assertTrue(os.path.isfile(cls().GetResources()["Pixmap"]), cls.name)
        bars = [t for t in FreeCADGui.getMainWindow().findChildren(QtGui.QToolBar) if t.windowTitle() == "Nagata"]
        self.assertTrue(bars)
        self.assertTrue(os.path.isfile(FreeCADGui.listWorkbenches()["NagataWorkbench"].Icon))

    def test_analyse_faces_colours_and_lists_types(self):
        FreeCADGui.Selection.clearSelection()
        FreeCADGui.Selection.addSelection(self.tool)
        before = list(self.tool.ViewObject.DiffuseColor)
        FreeCADGui.runCommand("Nagata_AnalyseFaces")
        from NagataWB.gui import analyse
        colours = self.tool.ViewObject.DiffuseColor
        self.assertEqual(len(colours), len(self.tool.Shape.Faces))
        kinds = [f.Surface.__class__.__name__ for f in self.tool.Shape.Faces]
        expect = {"Plane": "plane", "Cylinder": "cylinder", "Toroid": "torus"}
        for c, k in zip(colours, kinds):
            self.assertEqual(tuple(round(v, 3) for v in c[:3]),
                             tuple(round(v, 3) for v in analyse.kind_colour(expect[k])))
        self.assertTrue(FreeCADGui.Control.activeDialog())
        # the panel is the one the command opened: its table lists every face
        tables = [w for w in QtGui.QApplication.allWidgets() if isinstance(w, QtGui.QTableWidget)
                  and w.horizontalHeaderItem(0) is not None and w.horizontalHeaderItem(0).text() == "Object"]
        self.assertTrue(any(t.rowCount() == len(kinds) for t in tables))
        FreeCADGui.Selection.clearSelection()
        path, rgb = screenshot("analyse-faces.png")
        # the face colours are in the image: blue cylinder, green torus, grey planes
        blue = ((rgb[:, :, 2].astype(int) - rgb[:, :, 0]) > 80).mean()
        green = ((rgb[:, :, 1].astype(int) - rgb[:, :, 0]) > 60).mean()
        self.assertGreater(blue, 0.02)
        self.assertGreater(green, 0.005)
        self.assertGreater(foreground_fraction(rgb), 0.05)
        FreeCADGui.Control.closeDialog()
        FreeCADGui.updateGui()

    def test_contact_surface_command_result_and_undo(self):
        obj = self.create_by_command()
        self.assertNotIn("Invalid", obj.State, obj.Status)
        self.assertEqual(obj.Status, nf.STATUS_OK)
        self.assertAlmostEqual(obj.RadialPercent, TOL["radial_percent"])
        self.assertGreater(obj.PatchCount, 0)
        self.assertLessEqual(obj.MaxRadialPercent, TOL["radial_percent"])
        self.assertLessEqual(obj.MaxNormalDeg, TOL["normal_deg"])
        self.assertFalse(self.tool.ViewObject.Visibility)
        vp = obj.ViewObject.Proxy
        self.assertGreater(vp.coords.point.getNum(), obj.PatchCount)
        # the command wrote replayable lines to the Python console (what macros record)
        console = [w for w in QtGui.QApplication.allWidgets()
                   if isinstance(w, QtGui.QPlainTextEdit) and w.objectName() == "Python console"][0]
        lines = [l.lstrip(">. ") for l in console.toPlainText().splitlines()]
        made = [l for l in lines if "NagataWB.objects.feature.makeContactSurface(App.getDocument('%s')" % self.doc.Name in l]
        self.assertTrue(made)
        self.assertIn("App.getDocument('%s').recompute()" % self.doc.Name, lines)
        namespace = {"App": FreeCAD, "Gui": FreeCADGui, "NagataWB": NagataWB}
        exec(made[-1], namespace)
        self.doc.recompute()
        self.assertEqual(namespace["_cs"].PatchCount, obj.PatchCount)
        self.doc.removeObject(namespace["_cs"].Name)
        name = obj.Name
        self.doc.undo()
        self.assertIsNone(self.doc.getObject(name))
        self.assertTrue(self.tool.ViewObject.Visibility)
        self.doc.redo()
        self.assertIsNotNone(self.doc.getObject(name))
        # deleting it from the GUI shows the source again
        self.tool.ViewObject.Visibility = False
        FreeCADGui.Selection.clearSelection()
        FreeCADGui.Selection.addSelection(self.doc.getObject(name))
        FreeCADGui.runCommand("Std_Delete")
        self.assertIsNone(self.doc.getObject(name))
        self.assertTrue(self.tool.ViewObject.Visibility)

    def test_contact_surface_from_selected_faces(self):
        obj = self.create_by_command(["Face1", "Face3"])
        self.assertEqual(obj.Source, [(self.tool, ("Face1", "Face3"))])
        self.assertEqual(obj.FaceMap, ["Tool.Face1", "Tool.Face3"])
        self.assertEqual(obj.FaceCount, 2)
        self.assertNotIn("Invalid", obj.State, obj.Status)
        faces = sorted({int(i) for i in nf.contact_model(obj).blocks["quad"]["face"]}
                       | {int(i) for i in nf.contact_model(obj).blocks["tri"]["face"]})
        self.assertEqual(faces, [1, 2])

    def test_report_panel_and_jump_to_face(self):
        from NagataWB.gui import taskpanels
        obj = self.create_by_command()
        FreeCADGui.Selection.clearSelection()
        FreeCADGui.Selection.addSelection(obj)
        FreeCADGui.runCommand("Nagata_Report")
        self.assertTrue(FreeCADGui.Control.activeDialog())
        panel = taskpanels.ReportPanel(obj)
        rows = panel.rows()
        self.assertEqual(len(rows), obj.FaceCount)
        self.assertEqual(panel.table.rowCount(), obj.FaceCount)
        self.assertEqual(sorted(r[2] for r in rows), ["cylinder", "plane", "plane", "torus"])
        for r in rows:
            self.assertEqual(r[-1], "ok")
            self.assertIsNotNone(r[8])                      # measured normal error
            self.assertEqual(r[6] is None, r[2] == "plane")  # planes have no radius
        src, sub = panel.show_face(1)
        sel = FreeCADGui.Selection.getSelectionEx()
        self.assertEqual(sel[0].Object, self.tool)
        self.assertEqual(list(sel[0].SubElementNames), [sub])
        self.assertEqual(sub, obj.FaceMap[int(panel.table.item(1, 0).text()) - 1].split(".")[1])
        FreeCADGui.ActiveDocument.resetEdit()

    def test_error_map_and_screenshots(self):
        obj = self.create_by_command()
        FreeCADGui.Selection.clearSelection()
        path, plain = screenshot("contact-surface.png")
        self.assertGreater(foreground_fraction(plain), 0.05)
        FreeCADGui.Selection.addSelection(obj)
        FreeCADGui.runCommand("Nagata_ErrorMap")
        self.assertEqual(obj.ViewObject.ErrorMap, "Radial")
        vp = obj.ViewObject.Proxy
        values = vp.vertex_values
        self.assertEqual(len(values), vp.coords.point.getNum())
        finite = values[np.isfinite(values)]
        kinds = {f["index"]: f["type"] for f in nf.contact_report(obj)["faces"]}
        curved = np.array([kinds[int(i)] != "plane" for i in vp.mesh.face])
        # radial error is defined on every curved vertex, nowhere on a plane
        self.assertTrue(np.isfinite(values[curved]).all())
        self.assertTrue(np.isnan(values[~curved]).all())
        self.assertLessEqual(finite.max(), obj.MaxRadialPercent * 1.0001)
        self.assertEqual(vp.material.diffuseColor.getNum(), len(values))
        FreeCADGui.Selection.clearSelection()
        path, radial = screenshot_with_legend(obj, "error-map-radial.png")
        # the legend's bar runs blue to red along the bottom left of the image
        row = radial[480 - 16 - 40 + 5, 16:16 + 360]
        self.assertGreater(int(row[2, 2]) - int(row[2, 0]), 150)      # blue end
        self.assertGreater(int(row[-3, 0]) - int(row[-3, 2]), 150)    # red end
        self.assertGreater(foreground_fraction(radial), 0.05)
        # the map is coloured: green-dominant pixels (mid-scale errors), which the plain
        # blue-grey surface does not have
        def greenish(rgb):
            r, g, b = (rgb[:, :, i].astype(int) for i in range(3))
            return float(((g > b + 30) & (g > r + 60)).mean())
        self.assertLess(greenish(plain), 0.001)
        self.assertGreater(greenish(radial[:400]), 0.005)   # above the legend
        obj.ViewObject.ErrorMap = "Normal"
        self.assertLessEqual(np.nanmax(vp.vertex_values), obj.MaxNormalDeg * 1.0001)
        path, normal = screenshot_with_legend(obj, "error-map-normal.png")
        self.assertGreater(foreground_fraction(normal), 0.05)
        obj.ViewObject.ShowPatchEdges = False
        self.assertEqual(vp.edge_switch.whichChild.getValue(), -1)
        obj.ViewObject.Resolution = 3
        self.assertEqual(vp.coords.point.getNum(), obj.QuadCount * 16 + obj.TriangleCount * 10)

    def test_export_with_path(self):
        from NagataWB.gui import commands
        obj = self.create_by_command()
        filters, names = commands.file_filters()
        self.assertEqual(set(names), set(nf.export_formats()))
        self.assertEqual(len(filters), len(names))
        path = os.path.join(self.tmp, "gui-export.json")
        commands.export_object(obj, path)
        with open(path, encoding="utf-8") as fh:
            self.assertEqual(loads(fh.read()).patch_count(), obj.PatchCount)
        step = os.path.join(self.tmp, "gui-export.step")
        commands.export_object(obj, step, "step")
        back = Part.read(step)
        self.assertGreater(len(back.Faces), 0)

    def test_fem_mesh_command_macro_and_undo(self):
        obj = self.create_by_command()
        FreeCADGui.Selection.clearSelection()
        FreeCADGui.Selection.addSelection(obj)
        self.assertTrue(FreeCADGui.Command.get("Nagata_FemMesh").isActive())
        FreeCADGui.runCommand("Nagata_FemMesh")
        fems = [o for o in self.doc.Objects if o.TypeId == "Fem::FemMeshObject"]
        self.assertEqual(len(fems), 1)
        self.assertEqual(fems[0].FemMesh.FaceCount, obj.PatchCount)
        self.assertEqual(fems[0].FemMesh.GroupCount, obj.FaceCount)
        self.assertIsNotNone(fems[0].ViewObject)
        # the macro line, replayed, makes the same mesh
        console = [w for w in QtGui.QApplication.allWidgets()
                   if isinstance(w, QtGui.QPlainTextEdit) and w.objectName() == "Python console"][0]
        lines = [l.lstrip(">. ") for l in console.toPlainText().splitlines()]
        made = [l for l in lines if l.startswith("NagataWB.fem.femmesh.make_fem_mesh_object(App.getDocument('%s')"
                                                 % self.doc.Name)]
        self.assertTrue(made)
        namespace = {"App": FreeCAD, "Gui": FreeCADGui, "NagataWB": NagataWB}
        exec("import NagataWB.fem.femmesh\n" + made[-1], namespace)
        fems = [o for o in self.doc.Objects if o.TypeId == "Fem::FemMeshObject"]
        self.assertEqual(len(fems), 2)
        self.assertEqual(fems[1].FemMesh.FaceCount, fems[0].FemMesh.FaceCount)
        self.doc.removeObject(fems[1].Name)
        # one undo step removes the command's object
        name = fems[0].Name
        self.doc.undo()
        self.assertIsNone(self.doc.getObject(name))
        self.doc.redo()
        self.assertIsNotNone(self.doc.getObject(name))

    def test_save_and_reopen_with_view(self):
        obj = self.create_by_command()
        obj.ViewObject.ErrorMap = "Radial"
        text = dumps(nf.contact_model(obj))
        name = obj.Name
        path = os.path.join(self.tmp, "gui-tool.FCStd")
        self.doc.saveAs(path)
        FreeCAD.closeDocument(self.doc.Name)
        self.doc = FreeCAD.openDocument(path)
        obj = self.doc.getObject(name)
        self.assertTrue(nf.is_contact_surface(obj))
        self.assertNotIn("Touched", obj.State)
        self.assertEqual(dumps(nf.contact_model(obj)), text)
        vp = obj.ViewObject.Proxy
        rebuilds = []
        original = vp.rebuild
        vp.rebuild = lambda: rebuilds.append(1) or original()
        FreeCADGui.updateGui()     # the view is built once, after the restore
        self.assertLessEqual(len(rebuilds), 1)
        from NagataWB.gui.viewprovider import ViewProviderContactSurface
        self.assertIsInstance(vp, ViewProviderContactSurface)
        self.assertEqual(obj.ViewObject.ErrorMap, "Radial")
        self.assertGreater(vp.coords.point.getNum(), 0)
        FreeCADGui.ActiveDocument = FreeCADGui.getDocument(self.doc.Name)
        path, rgb = screenshot_with_legend(obj, "reopened-error-map.png")
        self.assertGreater(foreground_fraction(rgb), 0.05)

    def test_bad_source_shows_error_not_a_broken_document(self):
        obj = nf.makeContactSurface(self.doc, [(self.tool, ["Edge1"])], **TOL)
        self.doc.recompute()
        self.assertIn("Invalid", obj.State)
        self.assertIn("not a face", obj.Status)
        self.assertEqual(obj.ViewObject.Proxy.coords.point.getNum(), 0)
        path = os.path.join(self.tmp, "gui-bad.FCStd")
        self.doc.saveAs(path)
        self.assertTrue(os.path.getsize(path) > 0)

    def test_progress_dialog_cancel_stops_the_recompute(self):
        from NagataWB.gui import progress

        class UserCancels(progress.RecomputeProgress):
            pumps = 0

            def pump(self):
                super().pump()
                self.pumps += 1
                if len(self.messages) >= 2 and not self.dialog.wasCanceled():
                    self.dialog.cancel()   # what the Cancel button does
        made = []
        obj = nf.makeContactSurface(self.doc, [self.tool], **TOL)
        try:
            nf.set_progress_factory(lambda o: made.append(UserCancels(o)) or made[-1])
            self.doc.recompute()
        finally:
            progress.install()
        self.assertEqual(len(made), 1)
        # the GUI thread kept running while the conversion worked (its pump pressed Cancel,
        # which reaches a running mesher within 0.2 s), and the work stopped early
        self.assertGreaterEqual(made[0].pumps, 1)
        self.assertGreaterEqual(len(made[0].messages), 2)
        self.assertLess(made[0].messages[-1][2], 1.0)
        self.assertEqual(obj.Status, nf.STATUS_CANCELLED)
        self.assertIn("Invalid", obj.State)
        # and the next recompute, not cancelled, works
        obj.touch()
        self.doc.recompute()
        self.assertEqual(obj.Status, nf.STATUS_OK)

    def test_real_step_file_end_to_end(self):
        """A third-party STEP (gmsh's filleted cube: 17 cylinders, 8 spheres) through the
        command, the error map and a screenshot."""
        path = os.path.join(SHARED_CAD, "gmsh_cube_filet.stp")
        if not os.path.isfile(path):
            self.skipTest("shared CAD file not available: %s" % path)
        tool = self.doc.addObject("Part::Feature", "CubeFilet")
        tool.Shape = Part.read(path)
        self.doc.removeObject("Tool")
        self.tool = tool
        self.doc.recompute()
        obj = self.create_by_command()
        self.assertNotIn("Invalid", obj.State, obj.Status)
        self.assertEqual(obj.FaceCount, 25)
        kinds = sorted(f["type"] for f in nf.contact_report(obj)["faces"])
        self.assertEqual(kinds, ["cylinder"] * 17 + ["sphere"] * 8)
        self.assertGreater(obj.TriangleCount, 0)     # spheres: triangles under the auto policy
        obj.ViewObject.ErrorMap = "Normal"
        values = obj.ViewObject.Proxy.vertex_values
        self.assertTrue(np.isfinite(values).all())
        self.assertLessEqual(values.max(), obj.MaxNormalDeg * 1.0001)
        FreeCADGui.Selection.clearSelection()
        _, rgb = screenshot_with_legend(obj, "cube-filet-error-map-normal.png")
        self.assertGreater(foreground_fraction(rgb), 0.05)

    def test_preferences_page_and_defaults(self):
        ui = os.path.join(NagataWB.RESOURCES, "ui", "preferences-nagata.ui")
        form = FreeCADGui.PySideUic.loadUi(ui)
        for key, default in nf.PREFERENCE_DEFAULTS.items():
            widget = form.findChild(QtGui.QWidget, key)
            self.assertIsNotNone(widget, key)
            self.assertTrue(widget.toolTip(), key)
            self.assertEqual(bytes(widget.property("prefPath")).decode(), "Mod/Nagata")
            self.assertEqual(bytes(widget.property("prefEntry")).decode(), key)
            if key == "ElementPolicy":
                self.assertEqual([widget.itemText(i) for i in range(widget.count())], nf.ELEMENT_POLICIES)
                self.assertEqual(widget.currentIndex(), default)
            else:
                self.assertAlmostEqual(widget.value(), default)
        self._prefs.SetInt("ElementPolicy", 1)
        try:
            obj = nf.makeContactSurface(self.doc, [self.tool])
            self.assertEqual(obj.ElementPolicy, "quad")
            self.assertAlmostEqual(obj.NormalDeg, TOL["normal_deg"])
        finally:
            self._prefs.RemInt("ElementPolicy")
