# SPDX-License-Identifier: LGPL-2.1-or-later
"""Abaqus input files, and the pieces of them the CalculiX deck (calculix.py) shares.

"inp": flat rigid elements R3D4 / R3D3 on the patch corners, with the exact corner
normals given per element and node (*NORMAL, TYPE=ELEMENT), so a node on a sharp CAD edge
keeps one normal per face; Abaqus builds its smoothed rigid contact surface from them.

"inp-exact": the patches themselves as 8-node S8R and 6-node STRI65 shell elements (Abaqus
has no quadratic rigid element: R3D elements are linear), with mid-edge nodes that make
every element exactly its Nagata patch, also with *NORMAL at every element node; the
shells are made rigid with the same *RIGID BODY.  Their section thickness and material
only give mass and inertia (and the contact thickness: use NO THICK on contact pairs).

Both have one element set FACE_<n> per CAD face, the set TOOL of all, a reference node
(node set TOOL_REF, the last node) at the centre of the bounding box, *RIGID BODY and *SURFACE TOOL_SURFACE on
the SPOS side (the side the normals point to).  Nodes and elements are numbered from
first_node and first_element (default 1); every real number is written by common.FE_REAL
(14 significant digits in at most 20 characters, Abaqus's field limit)."""
import numpy as np

from NagataWB.exporters.common import (FE_REAL, MID_EDGES, MID_UV, PatchOrder, QuadraticMesh, fe_reals, first_id,
                                       format_mixed, id_range)

FLAT_TYPE = {"tri": "R3D3", "quad": "R3D4"}
EXACT_TYPE = {"tri": "STRI65", "quad": "S8R"}
# steel in consistent units for the model's length unit: (density, Young's modulus, Poisson)
DEFAULT_MATERIAL = {"mm": (7.85e-9, 210000.0, 0.3), "m": (7850.0, 2.1e11, 0.3)}
R3 = ", ".join([FE_REAL] * 3)


def _header(model, what):
    return ("** Nagata contact surface (%s): %d patches, length unit %s\n"
            "** source: %s\n** format: docs/formats.md of the Nagata workbench\n"
            % (what, model.patch_count(), model.length_unit, model.source or "-"))


def _name_list(names, per_line=16):
    lines = []
    for s in range(0, len(names), per_line):
        lines.append(", ".join(names[s:s + per_line]) + "\n")
    return "".join(lines)


def mid_normals(model, kind):
    """(P, k, 3) patch normals at the mid-edge nodes; on the collapsed edge of a
    degenerate quad [P, B, C, P] the patch has no normal (its derivatives vanish there):
    the mean of the edge's corner normals stands in (ccx refuses a zero normal)."""
    u, v = MID_UV[kind]
    _, _, _, mid = model.patches(kind).evaluate(u, v, derivatives=True)
    nrm = model.blocks[kind]["normals"]
    pairs = np.array(MID_EDGES[kind])
    mean = nrm[:, pairs[:, 0]] + nrm[:, pairs[:, 1]]
    mean /= np.maximum(np.linalg.norm(mean, axis=-1, keepdims=True), 1e-300)
    bad = ~(np.linalg.norm(mid, axis=-1) > 0.5)
    return np.where(bad[..., None], mean, mid)


class Deck:
    """The parts of an Abaqus-dialect deck of a model: nodes (points, then `extra` nodes at
    the centre of the bounding box: reference / rotation nodes), elements of the given
    types numbered by patch order, one element set FACE_<n> per CAD face, the set TOOL,
    and the per element-node normals; node numbers from first_node, elements from
    first_element."""

    def __init__(self, model, exact, etype, first_node=None, first_element=None, extra=1,
                 distinct_corners=False):
        self.order = order = PatchOrder(model)
        if exact:
            mesh = QuadraticMesh(model)
            self.points, self.conn = mesh.points, mesh.conn
        else:
            self.points = model.nodes
            self.conn = {k: model.blocks[k]["conn"] for k in ("tri", "quad")}
        if distinct_corners:
            self._distinct_corners()
        n0 = first_id(first_node, "first node number")
        e0 = first_id(first_element, "first element number")
        self.node_ids = id_range(n0, len(self.points) + extra, "node")
        self.element_ids = id_range(e0, len(order), "element")
        self.extra = [int(i) for i in self.node_ids[len(self.points):]]
        self.model, self.exact, self.etype = model, exact, etype

    def _distinct_corners(self):
        """A collapsed quad [P, B, C, P] gets a node of its own at P for its last
        corner: ccx builds the shell normals of an element per node and stops on a node
        that is twice in one element ("size of estimated shell normal ... smaller than
        1.e-10").  The copy is tied to P by the rigid body of the tool."""
        c = self.conn["quad"].copy()
        copies = []
        for j in (1, 2, 3):
            dup = np.nonzero((c[:, j:j + 1] == c[:, :j]).any(axis=1))[0]
            new = len(self.points) + sum(len(x) for x in copies) + np.arange(len(dup))
            copies.append(self.points[c[dup, j]])
            c[dup, j] = new
        self.points = np.concatenate([self.points] + copies)
        self.conn = dict(self.conn, quad=c)

    def nodes(self):
        # one *NODE block (readers such as meshio keep only the last one), the extra
        # nodes last, at the centre of the bounding box
        pts = self.points
        centre = 0.5 * (pts.min(axis=0) + pts.max(axis=0)) if len(pts) else np.zeros(3)
        xyz = fe_reals(np.vstack([pts] + [centre] * len(self.extra)), "coordinate")
        return "*NODE\n" + format_mixed("%d, " + R3 + "\n", [self.node_ids, xyz])

    def elements(self):
        out = []
        for kind in ("tri", "quad"):
            c = self.conn[kind]
            if len(c):
                out.append("*ELEMENT, TYPE=%s\n" % self.etype[kind])
                eid = self.element_ids[self.order.position[kind]]
                out.append(format_mixed("%d" + ", %d" * c.shape[1] + "\n", [eid, self.node_ids[c]]))
        return "".join(out)

    def face_sets(self):
        """*ELSET FACE_<n> per CAD face (a face's patches are contiguous in patch order),
        then TOOL of all; returns (text, face set names)."""
        out, names = [], []
        for f in self.order.faces():
            sel = np.nonzero(self.order.face == f)[0]
            out.append("*ELSET, ELSET=FACE_%d, GENERATE\n%d, %d, 1\n"
                       % (f, self.element_ids[sel[0]], self.element_ids[sel[-1]]))
            names.append("FACE_%d" % f)
        out.append("*ELSET, ELSET=TOOL\n" + _name_list(names))
        return "".join(out), names

    def normals(self, per_node=False):
        """Lines `element, node, nx, ny, nz`: the patch normal at every element node (the
        CAD normal at corners, the patch's own at mid-edge nodes).  per_node: one normal
        per node, the normalised mean of its elements' normals (kept per element where
        they cancel, as on a knife edge)."""
        kinds = [k for k in ("tri", "quad") if len(self.conn[k])]
        nrm = {}
        for kind in kinds:
            nrm[kind] = self.model.blocks[kind]["normals"]
            if self.exact:
                nrm[kind] = np.concatenate([nrm[kind], mid_normals(self.model, kind)], axis=1)
        if per_node:
            total = np.zeros((len(self.points), 3))
            for kind in kinds:
                np.add.at(total, self.conn[kind].ravel(), nrm[kind].reshape(-1, 3))
            length = np.linalg.norm(total, axis=1)
            ok = length > 1e-6
            mean = total / np.where(ok, length, 1.0)[:, None]
            for kind in kinds:
                c = self.conn[kind]
                nrm[kind] = np.where(ok[c][..., None], mean[c], nrm[kind])
        out = []
        for kind in kinds:
            c = self.conn[kind]
            eid = self.element_ids[self.order.position[kind]]
            out.append(format_mixed("%d, %d, " + R3 + "\n",
                                    [np.repeat(eid, c.shape[1]), self.node_ids[c].ravel(),
                                     fe_reals(nrm[kind].reshape(-1, 3), "normal")]))
        return "".join(out)


def material_cards(model, name, material=None):
    rho, e_mod, nu = material or DEFAULT_MATERIAL.get(model.length_unit, DEFAULT_MATERIAL["mm"])
    rho, e_mod, nu = fe_reals([rho, e_mod, nu], "material constant")
    return ("*MATERIAL, NAME=%s\n*DENSITY\n%s\n*ELASTIC\n%s, %s\n"
            % (name, FE_REAL % rho, FE_REAL % e_mod, FE_REAL % nu))


def thickness_of(points, thickness):
    t = thickness if thickness is not None else 1e-3 * _size(points)
    return float(fe_reals([t], "thickness")[0])


def to_text(model, exact=False, thickness=None, material=None, first_node=None, first_element=None):
    deck = Deck(model, exact, EXACT_TYPE if exact else FLAT_TYPE, first_node, first_element)
    ref = deck.extra[0]
    out = [_header(model, "S8R/STRI65 exact" if exact else "R3D4/R3D3 flat with normals"),
           "*HEADING\nNagata contact surface %s\n" % (model.source or ""),
           deck.nodes(), "*NSET, NSET=TOOL_REF\n%d\n" % ref, deck.elements()]
    sets, names = deck.face_sets()
    out.append(sets)
    out.append("*NORMAL, TYPE=ELEMENT\n" + deck.normals())
    if exact:
        out.append("*SHELL SECTION, ELSET=TOOL, MATERIAL=TOOL_MATERIAL\n%s, 5\n"
                   % (FE_REAL % thickness_of(deck.points, thickness)))
        out.append(material_cards(model, "TOOL_MATERIAL", material))
    out.append("*RIGID BODY, REF NODE=%d, ELSET=TOOL\n" % ref)
    out.append("*SURFACE, TYPE=ELEMENT, NAME=TOOL_SURFACE\n")
    out.append("".join("%s, SPOS\n" % n for n in names))
    return "".join(out)


def _size(points):
    if len(points) == 0:
        return 1.0
    d = float(np.linalg.norm(np.ptp(points, axis=0)))
    return d if d > 0 else 1.0
