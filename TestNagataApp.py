# SPDX-License-Identifier: LGPL-2.1-or-later
"""App-side tests of the contact-surface document object (no GUI):
    freecadcmd -t TestNagataApp -M <repo>"""
import json
import os
import shutil
import tempfile
import unittest

import FreeCAD
import Part

import NagataWB.objects.feature as nf
from core.model import dumps, loads

TOL = {"radial_percent": 0.5, "normal_deg": 2.0}


def sample_tool_shape():
    """A punch-like solid: cylinder R10 x 20 with a R3 fillet on its top rim
    (faces: cylinder, torus, two planes)."""
    cyl = Part.makeCylinder(10.0, 20.0)
    top = [e for e in cyl.Edges if abs(e.BoundBox.ZMin - 20.0) < 1e-9 and e.Curve.__class__.__name__ == "Circle"]
    return cyl.makeFillet(3.0, top)


class ContactSurfaceTest(unittest.TestCase):
    def setUp(self):
        self.tmp = tempfile.mkdtemp(prefix="nagata-app-")
        self.doc = FreeCAD.newDocument("NagataAppTest")
        self.tool = self.doc.addObject("Part::Feature", "Tool")
        self.tool.Shape = sample_tool_shape()
        self.doc.recompute()

    def tearDown(self):
        FreeCAD.closeDocument(self.doc.Name)
        shutil.rmtree(self.tmp, ignore_errors=True)

    def make(self, sources=None, **kw):
        opts = dict(TOL)
        opts.update(kw)
        return nf.makeContactSurface(self.doc, sources or [self.tool], **opts)

    def test_properties_and_preference_defaults(self):
        params = FreeCAD.ParamGet(nf.PARAM_PATH)
        saved = {k: (params.GetFloat(k, -1.0) if k != "ElementPolicy" else params.GetInt(k, -1))
                 for k in nf.PREFERENCE_DEFAULTS}
        try:
            params.SetFloat("RadialPercent", 0.07)
            params.SetFloat("NormalDeg", 0.3)
            params.SetFloat("Distance", 0.005)
            params.SetInt("ElementPolicy", 2)
            obj = nf.makeContactSurface(self.doc, [(self.tool, ["Face1", "Face2"])])
        finally:
            for k, v in saved.items():
                if k == "ElementPolicy":
                    params.RemInt(k) if v == -1 else params.SetInt(k, v)
                else:
                    params.RemFloat(k) if v == -1.0 else params.SetFloat(k, v)
        self.assertAlmostEqual(obj.RadialPercent, 0.07)
        self.assertAlmostEqual(obj.NormalDeg, 0.3)
        self.assertAlmostEqual(obj.Distance.Value, 0.005)
        self.assertEqual(obj.ElementPolicy, "tri")
        self.assertEqual(obj.Status, nf.STATUS_NOT_COMPUTED)
        self.assertEqual(obj.Source, [(self.tool, ("Face1", "Face2"))])
        self.assertTrue(nf.is_contact_surface(obj))
        for name, _, _, tip in nf.INPUTS + nf.OUTPUTS + nf.HIDDEN:
            self.assertIn(name, obj.PropertiesList)
            self.assertTrue(obj.getDocumentationOfProperty(name), name)
        for name, *_ in nf.OUTPUTS:
            self.assertIn("ReadOnly", obj.getEditorMode(name), name)
        for name, *_ in nf.HIDDEN:
            self.assertIn("Hidden", obj.getEditorMode(name), name)
        with self.assertRaises(nf.InputError):
            nf.makeContactSurface(self.doc, [self.tool], elements="hex")

    def test_recompute_whole_solid(self):
        obj = self.make()
        self.doc.recompute()
        self.assertNotIn("Invalid", obj.State, obj.Status)
        self.assertEqual(obj.Status, nf.STATUS_OK)
        self.assertEqual(obj.FaceCount, len(self.tool.Shape.Faces))
        self.assertEqual(obj.FaceMap, ["Tool.Face%d" % (i + 1) for i in range(len(self.tool.Shape.Faces))])
        self.assertGreater(obj.PatchCount, 0)
        self.assertEqual(obj.PatchCount, obj.TriangleCount + obj.QuadCount)
        model = nf.contact_model(obj)
        self.assertEqual(model.patch_count(), obj.PatchCount)
        self.assertEqual(len(model.nodes), obj.NodeCount)
        # measured maxima: real numbers within the asked tolerance
        self.assertGreater(obj.MaxRadialPercent, 0.0)
        self.assertLessEqual(obj.MaxRadialPercent, TOL["radial_percent"])
        self.assertGreater(obj.MaxNormalDeg, 0.0)
        self.assertLessEqual(obj.MaxNormalDeg, TOL["normal_deg"])
        self.assertGreater(obj.MaxDistance, 0.0)
        report = nf.contact_report(obj)
        self.assertEqual(len(report["faces"]), obj.FaceCount)
        kinds = sorted(f["type"] for f in report["faces"])
        self.assertEqual(kinds, ["cylinder", "plane", "plane", "torus"])
        # the patch corners lie on the tool: the nodes are on its faces
        shape = self.tool.Shape
        for p in model.nodes[:: max(1, len(model.nodes) // 25)]:
            self.assertLess(shape.distToShape(Part.Vertex(FreeCAD.Vector(*p)))[0], 1e-6)

    def test_tighter_tolerance_gives_more_patches_and_policy_is_used(self):
        coarse = self.make()
        fine = self.make(radial_percent=0.05, normal_deg=0.5)
        tri = self.make(elements="tri")
        self.doc.recompute()
        self.assertGreater(fine.PatchCount, coarse.PatchCount)
        self.assertLessEqual(fine.MaxRadialPercent, 0.05)
        self.assertEqual(tri.QuadCount, 0)
        self.assertGreater(tri.TriangleCount, 0)
        # changing a tolerance touches the object; recompute follows it
        n = coarse.PatchCount
        coarse.NormalDeg = 0.5
        self.assertIn("Touched", coarse.State)
        self.doc.recompute()
        self.assertGreater(coarse.PatchCount, n)
        self.assertLessEqual(coarse.MaxNormalDeg, 0.5)

    def test_face_subset_and_flip(self):
        cyl_index = [i for i, f in enumerate(self.tool.Shape.Faces, 1) if f.Surface.__class__.__name__ == "Cylinder"][0]
        obj = self.make([(self.tool, ["Face%d" % cyl_index])])
        flipped = self.make([(self.tool, ["Face%d" % cyl_index])], flip=True)
        self.doc.recompute()
        self.assertEqual(obj.FaceMap, ["Tool.Face%d" % cyl_index])
        self.assertEqual(obj.FaceCount, 1)
        self.assertEqual(nf.contact_report(obj)["faces"][0]["type"], "cylinder")
        m, mf = nf.contact_model(obj), nf.contact_model(flipped)
        self.assertEqual(m.patch_count(), mf.patch_count())
        # normals point away from the axis, or towards it when flipped
        radial = m.nodes[m.blocks["quad"]["conn"][:, 0]].copy()
        radial[:, 2] = 0.0
        out = (m.blocks["quad"]["normals"][:, 0] * radial).sum(axis=1)
        radial_f = mf.nodes[mf.blocks["quad"]["conn"][:, 0]].copy()
        radial_f[:, 2] = 0.0
        out_f = (mf.blocks["quad"]["normals"][:, 0] * radial_f).sum(axis=1)
        self.assertTrue((out > 0).all())
        self.assertTrue((out_f < 0).all())

    def test_save_and_reopen_keeps_result_without_recompute(self):
        obj = self.make()
        self.doc.recompute()
        text = dumps(nf.contact_model(obj))
        values = {p: getattr(obj, p) for p in ("PatchCount", "MaxRadialPercent", "MaxNormalDeg", "Status",
                                               "FaceMap", "ReportJson", "ElementPolicy", "RadialPercent")}
        name = obj.Name
        path = os.path.join(self.tmp, "tool.FCStd")
        self.doc.saveAs(path)
        FreeCAD.closeDocument(self.doc.Name)
        self.doc = FreeCAD.openDocument(path)
        obj = self.doc.getObject(name)
        self.assertTrue(nf.is_contact_surface(obj))
        self.assertIsInstance(obj.Proxy, nf.ContactSurface)
        self.assertNotIn("Touched", obj.State)
        for p, v in values.items():
            if isinstance(v, float):   # the document stores floats with 15 significant digits
                self.assertAlmostEqual(getattr(obj, p), v, delta=1e-12 * abs(v), msg=p)
            else:
                self.assertEqual(getattr(obj, p), v, p)
        self.assertEqual(dumps(nf.contact_model(obj)), text)
        self.assertEqual(obj.Source[0][0].Name, "Tool")
        # still parametric after reopening
        obj.RadialPercent = 0.1
        self.doc.recompute()
        self.assertNotIn("Invalid", obj.State)
        self.assertGreater(obj.PatchCount, values["PatchCount"])

    def test_bad_sources_mark_the_object_in_error(self):
        empty = self.doc.addObject("Part::Feature", "Empty")
        bad = self.make([empty])
        edge = self.make([(self.tool, ["Edge1"])])
        negative = self.make(radial_percent=-1.0)
        none = self.make(radial_percent=0.0, normal_deg=0.0, distance=0.0)
        self.doc.recompute()
        for obj, words in ((bad, "Empty has no shape"), (edge, "Tool.Edge1 is not a face"),
                           (negative, "RadialPercent: must not be negative"), (none, "no tolerance set")):
            self.assertIn("Invalid", obj.State, obj.Name)
            self.assertTrue(obj.Status.startswith(nf.STATUS_ERROR), obj.Status)
            self.assertIn(words, obj.Status)
            self.assertEqual(obj.PatchCount, 0)
            self.assertIsNone(nf.contact_model(obj))
        # the document stays whole: it saves and reopens with the objects
        edge_name = edge.Name
        path = os.path.join(self.tmp, "bad.FCStd")
        self.doc.saveAs(path)
        FreeCAD.closeDocument(self.doc.Name)
        self.doc = FreeCAD.openDocument(path)
        obj = self.doc.getObject(edge_name)
        self.assertTrue(nf.is_contact_surface(obj))
        self.assertIn("not a face", obj.Status)
        # a fixed source recovers
        obj.Source = [(self.doc.getObject("Tool"), ("Face1",))]
        self.doc.recompute()
        self.assertNotIn("Invalid", obj.State)
        self.assertGreater(obj.PatchCount, 0)

    def test_an_error_after_a_result_clears_it(self):
        obj = self.make()
        self.doc.recompute()
        self.assertGreater(obj.PatchCount, 0)
        obj.Source = [(self.tool, ("Face99",))]
        self.doc.recompute()
        self.assertIn("Invalid", obj.State)
        self.assertIn("Face99 does not exist", obj.Status)
        self.assertEqual(obj.PatchCount, 0)
        self.assertIsNone(nf.contact_model(obj))

    def test_undo_of_creation(self):
        self.doc.UndoMode = 1
        self.doc.openTransaction("create")
        obj = self.make()
        name = obj.Name
        self.doc.commitTransaction()
        self.assertIsNotNone(self.doc.getObject(name))
        self.doc.undo()
        self.assertIsNone(self.doc.getObject(name))
        self.doc.redo()
        self.assertIsNotNone(self.doc.getObject(name))

    def test_export_every_format(self):
        obj = self.make()
        self.doc.recompute()
        formats = nf.export_formats()
        self.assertIn("json", formats)
        for name, spec in formats.items():
            path = os.path.join(self.tmp, "tool-%s%s" % (name, spec["extensions"][0]))
            nf.export_contact_surface(obj, path, name)
            self.assertTrue(os.path.getsize(path) > 0, name)
            self.assertEqual(nf.format_for_path(path), name)
        native = "json"
        path = os.path.join(self.tmp, "tool-%s%s" % (native, formats[native]["extensions"][0]))
        with open(path, encoding="utf-8") as fh:
            back = loads(fh.read())
        self.assertEqual(back.patch_count(), obj.PatchCount)
        with self.assertRaises(Exception):   # no overwrite without force
            nf.export_contact_surface(obj, path, native)
        nf.export_contact_surface(obj, path, native, force=True)

    def test_progress_reaches_the_hooks_and_cancel_stops_the_recompute(self):
        class Hooks:
            """Cancels at the n-th progress message, as a user pressing Cancel would."""
            made = []

            def __init__(self, obj, stop_at):
                self.messages, self.stop_at, self.closed = [], stop_at, False
                Hooks.made.append(self)

            def progress(self, message, fraction):
                self.messages.append((message, fraction))

            def cancel(self):
                return self.stop_at is not None and len(self.messages) >= self.stop_at

            def close(self):
                self.closed = True

        obj = self.make()
        try:
            nf.set_progress_factory(lambda o: Hooks(o, None))
            self.doc.recompute()
            done = Hooks.made[-1]
            self.assertEqual(obj.Status, nf.STATUS_OK)
            self.assertTrue(done.closed)
            fractions = [f for _, f in done.messages]
            self.assertEqual(fractions, sorted(fractions))
            self.assertEqual(fractions[-1], 1.0)
            nf.set_progress_factory(lambda o: Hooks(o, 2))
            obj.touch()
            self.doc.recompute()
        finally:
            nf.set_progress_factory(None)
        stopped = Hooks.made[-1]
        self.assertEqual(len(stopped.messages), 2)
        self.assertTrue(stopped.closed)
        self.assertEqual(obj.Status, nf.STATUS_CANCELLED)
        self.assertIn("Invalid", obj.State)
        self.assertEqual(obj.PatchCount, 0)

    def test_report_json_is_plain_json(self):
        obj = self.make()
        self.doc.recompute()
        report = json.loads(obj.ReportJson)
        self.assertEqual(report["format"], "nagata-report")
        self.assertEqual(report["totals"]["patches"], obj.PatchCount)

    def test_fem_mesh_object_of_a_contact_surface(self):
        import numpy as np
        from NagataWB.exporters import common
        from NagataWB.fem import femmesh
        obj = self.make()
        self.doc.recompute()
        model = nf.contact_model(obj)
        self.doc.UndoMode = 1
        self.doc.openTransaction("fem mesh")
        fem = femmesh.make_fem_mesh_object(obj)
        self.doc.commitTransaction()
        self.assertEqual(fem.TypeId, "Fem::FemMeshObject")
        mesh = fem.FemMesh
        tri, quad = len(model.blocks["tri"]["conn"]), len(model.blocks["quad"]["conn"])
        self.assertEqual((mesh.FaceCount, mesh.TriangleCount, mesh.QuadrangleCount), (tri + quad, tri, quad))
        # every face: 6 or 8 nodes on the exact patch's nodes, in patch order from 1
        order, qm = common.PatchOrder(model), common.QuadraticMesh(model)
        nodes = mesh.Nodes
        for kind in ("tri", "quad"):
            for local, pos in enumerate(order.position[kind]):
                ids = mesh.getElementNodes(int(pos) + 1)
                self.assertEqual(len(ids), 6 if kind == "tri" else 8)
                got = np.array([tuple(nodes[i]) for i in ids])
                self.assertLess(np.abs(got - qm.points[qm.conn[kind][local]]).max(), 1e-12 * (1 + np.abs(qm.points).max()))
        # a group per CAD face holding exactly that face's patches
        self.assertEqual(mesh.GroupCount, len(order.faces()))
        for g in mesh.Groups:
            f = int(mesh.getGroupName(g).split("_")[1])
            self.assertEqual(mesh.getGroupElementType(g), "Face")
            self.assertEqual(sorted(mesh.getGroupElements(g)), (np.nonzero(order.face == f)[0] + 1).tolist())
        # undoable, and saved with the document
        name = fem.Name
        self.doc.undo()
        self.assertIsNone(self.doc.getObject(name))
        self.doc.redo()
        self.assertEqual(self.doc.getObject(name).FemMesh.FaceCount, tri + quad)
        path = os.path.join(self.tmp, "fem.FCStd")
        self.doc.saveAs(path)
        FreeCAD.closeDocument(self.doc.Name)
        self.doc = FreeCAD.openDocument(path)   # tearDown closes it
        self.assertEqual(self.doc.getObject(name).FemMesh.FaceCount, tri + quad)
        self.assertEqual(self.doc.getObject(name).FemMesh.GroupCount, len(order.faces()))

    def test_fem_mesh_needs_a_computed_contact_surface(self):
        from NagataWB.errors import InputError
        from NagataWB.fem import femmesh
        obj = self.make()   # not recomputed: no patches yet
        with self.assertRaises(InputError):
            femmesh.make_fem_mesh_object(obj)
        with self.assertRaises(InputError):
            femmesh.make_fem_mesh_object(self.tool)
        self.assertEqual([o for o in self.doc.Objects if o.TypeId == "Fem::FemMeshObject"], [])
