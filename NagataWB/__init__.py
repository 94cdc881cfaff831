# SPDX-License-Identifier: LGPL-2.1-or-later
"""FreeCAD-facing layer of the Nagata workbench.  The folders follow the conversion's order:

    cadinput/      1-2  read and sew the shape, recognise each face (cad, recognize)
    meshing/       3-4  sizing rules, edge counts, the conforming gmsh mesh (sizing,
                        meshplan, mesher, mesh_worker)
    patches/       5-6  exact node normals, joined edges, Nagata patches (assemble)
    verification/  7    errors measured against the CAD faces (verify, bspline)
    exporters/     8    every output format, written atomically (export, output, ...)

pipeline.py runs the stages (pipeline.convert), cli.py is the `nagata` command, report.py
the per-face report; objects/ holds the FreeCAD document objects, gui/ the workbench's
commands, panels and view providers; models.py generates test models.  Heavy imports
(FreeCAD, gmsh) happen inside the modules that need them, so `import NagataWB` stays cheap."""
import os

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RESOURCES = os.path.join(ROOT, "resources")
