# SPDX-License-Identifier: LGPL-2.1-or-later
"""Gmsh MSH 4.1: 6-node triangles (type 9) and 8-node quads (type 16) whose mid-edge nodes
make each element exactly its Nagata patch, one discrete surface and one physical group
("face_<n>") per CAD face.  Written through gmsh's own API so the file is what gmsh
itself writes; gmsh is imported here, not at module import."""
import signal

import numpy as np

from NagataWB.exporters.common import PatchOrder, QuadraticMesh, first_id, id_range

GMSH_TYPE = {"tri": 9, "quad": 16}


def _initialized(gmsh):
    # gmsh 4.8 has no isInitialized(): the version option is empty before initialize()
    # and raises after finalize()
    try:
        return bool(gmsh.option.getString("General.Version"))
    except Exception:
        return False


def _restore_sigint(handler):
    try:
        if handler is not None and signal.getsignal(signal.SIGINT) != handler:
            signal.signal(signal.SIGINT, handler)
    except ValueError:
        pass  # not the main thread: signals are not ours to set


class _GmshSession:
    """Use gmsh in a process that may already use it: initialise (and finalise) only if
    nobody did, otherwise work in a private model and give back the current model and
    the options touched."""

    OPTIONS = ("General.Terminal", "Mesh.MshFileVersion", "Mesh.Binary", "Mesh.SaveAll")

    def __enter__(self):
        handler = signal.getsignal(signal.SIGINT)
        import gmsh
        self.gmsh = gmsh
        self.owner = not _initialized(gmsh)
        if self.owner:
            gmsh.initialize([], False)   # no user config files: output must not depend on them
            self.previous_model = None
        else:
            self.previous_model = gmsh.model.getCurrent()
        _restore_sigint(handler)         # importing gmsh resets SIGINT: keep Ctrl-C a KeyboardInterrupt
        self.saved = {k: gmsh.option.getNumber(k) for k in self.OPTIONS}
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add("nagata_export")
        return gmsh

    def __exit__(self, *exc):
        gmsh = self.gmsh
        if self.owner:
            gmsh.finalize()
            return False
        try:
            gmsh.model.setCurrent("nagata_export")
            gmsh.model.remove()
        finally:
            for k, v in self.saved.items():
                gmsh.option.setNumber(k, v)
            if self.previous_model is not None:
                try:
                    gmsh.model.setCurrent(self.previous_model)
                except Exception:
                    pass
        return False


def write(model, path, binary=False, first_node=None, first_element=None):
    """Write model to path (a .msh name; gmsh picks the format from it); node and element
    tags from first_node and first_element (default 1)."""
    mesh = QuadraticMesh(model)
    order = PatchOrder(model)
    node_tag = id_range(first_id(first_node, "first node number"), len(mesh.points), "node")
    elem_tag = id_range(first_id(first_element, "first element number"), len(order), "element")
    faces = order.faces()
    # every node belongs to exactly one entity in MSH: the lowest CAD face that uses it
    owner = np.full(len(mesh.points), np.iinfo(np.int64).max)
    for kind in ("tri", "quad"):
        conn = mesh.conn[kind]
        face = model.blocks[kind]["face"]
        np.minimum.at(owner, conn.ravel(), np.repeat(face, conn.shape[1]))
    with _GmshSession() as gmsh:
        for f in faces:
            gmsh.model.addDiscreteEntity(2, int(f))
        for f in faces:
            ids = np.nonzero(owner == f)[0]
            gmsh.model.mesh.addNodes(2, int(f), node_tag[ids].tolist(), mesh.points[ids].ravel().tolist())
        for start, stop, kind, f in order.runs():
            local = order.local[start:stop]
            conn = node_tag[mesh.conn[kind][local]]
            tags = elem_tag[start:stop]
            gmsh.model.mesh.addElementsByType(int(f), GMSH_TYPE[kind], tags.tolist(), conn.ravel().tolist())
        for f in faces:
            gmsh.model.addPhysicalGroup(2, [int(f)], int(f))
            gmsh.model.setPhysicalName(2, int(f), "face_%d" % f)
        gmsh.option.setNumber("Mesh.MshFileVersion", 4.1)
        gmsh.option.setNumber("Mesh.Binary", 1 if binary else 0)
        gmsh.option.setNumber("Mesh.SaveAll", 0)
        gmsh.write(str(path))
