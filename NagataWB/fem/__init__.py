# SPDX-License-Identifier: LGPL-2.1-or-later
"""FreeCAD FEM bridge: contact surfaces as Fem.FemMesh / Fem::FemMeshObject (femmesh)."""
