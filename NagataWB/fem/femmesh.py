# SPDX-License-Identifier: LGPL-2.1-or-later
"""A contact model as a FreeCAD FEM mesh, no GUI.

fem_mesh(model) -> Fem.FemMesh with the exact Nagata patches as quadratic faces, the
nodes and elements of the CalculiX deck (exporters.calculix, without its reference and
rotation nodes): 8-node quads and 6-node triangles whose mid-edge nodes make each face
its patch, element p + first_element for patch p, one face group FACE_<n> per CAD face.
make_fem_mesh_object(obj) adds a Fem::FemMeshObject holding it to obj's document.

The nodes and faces reach the mesh through FemMesh.read of a node/element-only Abaqus
file written by the deck's own code: FemMesh has no bulk add, and addFace from Python
costs about 0.1 ms a face (30 000 faces: 3.3 s measured here), the C++ reader a small
part of that."""
import os
import tempfile

from NagataWB.errors import InputError, NagataError
from NagataWB.exporters.abaqus import Deck
from NagataWB.exporters.calculix import CCX_TYPE


def fem_mesh(model, first_node=None, first_element=None):
    """Fem.FemMesh of the model's patches (see the module docstring)."""
    import Fem
    if model is None or model.patch_count() == 0:
        raise InputError("FEM mesh: the contact surface has no patches (recompute it first)")
    deck = Deck(model, True, CCX_TYPE, first_node, first_element, extra=0, distinct_corners=True)
    mesh = Fem.FemMesh()
    with tempfile.TemporaryDirectory(prefix="nagata-fem-") as tmp:
        path = os.path.join(tmp, "mesh.inp")
        with open(path, "w") as fh:
            fh.write(deck.nodes() + deck.elements())
        mesh.read(path)
    if mesh.NodeCount != len(deck.points) or mesh.FaceCount != len(deck.element_ids):
        raise NagataError("FEM mesh: FreeCAD read %d nodes and %d faces of %d and %d"
                          % (mesh.NodeCount, mesh.FaceCount, len(deck.points), len(deck.element_ids)))
    for f in deck.order.faces():
        group = mesh.addGroup("FACE_%d" % f, "Face")
        mesh.addGroupElements(group, deck.element_ids[deck.order.face == f].tolist())
    return mesh


def make_fem_mesh_object(obj, name=None):
    """A Fem::FemMeshObject in obj's document holding fem_mesh of the contact surface
    obj (NagataWB.objects.feature.ContactSurface); returns it.  Not recomputed from obj:
    a snapshot of its current patches."""
    from NagataWB.objects import feature
    if not feature.is_contact_surface(obj):
        raise InputError("FEM mesh: %s is not a contact surface" % obj.Label)
    mesh = fem_mesh(feature.contact_model(obj))
    import FreeCAD
    if FreeCAD.GuiUp:
        import FemGui  # noqa: F401  (the view provider of Fem::FemMeshObject, also when a macro replays this)
    fem = obj.Document.addObject("Fem::FemMeshObject", name or obj.Name + "_FEMMesh")
    fem.Label = obj.Label + " FEM mesh"
    fem.FemMesh = mesh
    return fem
