# SPDX-License-Identifier: LGPL-2.1-or-later
"""CalculiX (ccx 2.20) deck "ccx", to be read through *INCLUDE, INPUT=<stem>.ccx.inp in a
user's job: model data only (no *HEADING, no *STEP, no *BOUNDARY).

The exact Nagata patches as ccx quadratic shells, S8R for quads (QUAD8) and S6 for
triangles (TRI6), on the mid-edge nodes of common.QuadraticMesh, so every element is its
patch (a collapsed quad [P, B, C, P] gets a node of its own at P for its last corner:
ccx stops on a node twice in one element); *NORMAL lines (element, node, nx, ny, nz) with
one normal per node, the mean of the patch normals there; element sets FACE_<n> per CAD face and TOOL of all; a shell section of thickness t
(default 1e-3 of the bounding-box diagonal) with OFFSET=0.5 so the node surface, the exact
geometry, is the positive face of the shell (ccx expands shells to solids; without the
offset the contact face would stand t/2 off the patches); material TOOL_MATERIAL (steel,
only mass matters in a rigid body); *RIGID BODY on the node set TOOL_NODES (every node of
the elements) with the reference node (node set TOOL_REF, translations) and the rotation
node (TOOL_ROT, rotations), the two last nodes, both at the centre of the bounding box; the contact surface TOOL_SURFACE on the SPOS face
of every element, the side the contact normals point to.  Every real number is written
by common.FE_REAL (14 significant digits in at most 20 characters: ccx cuts a number
after 20).

Why a node set, not ELSET=TOOL, in *RIGID BODY: measured with ccx 2.20 (a flat S8R plate
pressed 0.2 mm into a C3D8 block), ELSET=TOOL left some mid-edge nodes out of the rigid
body (they moved 0.06 to 0.16 mm of the 0.3 mm imposed) and the contact force came out 31 %
low; NSET=TOOL_NODES gave the force of the same plate with every node driven directly
(743.3 N against 743.4 N).

Why one normal per node: where the normals of a node's elements differ (a sharp CAD edge)
ccx ties the solid expansions of the elements by a "knot" with a rotation node of its own;
in a rigid body those knot nodes were left undetermined, the displacement corrections never
fell and a punch pressed into a block stopped with "too many cutbacks" (exit 201) after
50 s; with one normal per node it converged in 4 increments, 3.5 s.  The normal only
places the shell's back face: with OFFSET=0.5 the contact face is the node surface
itself, whatever the normal."""
from NagataWB.exporters.abaqus import FE_REAL, Deck, _header, material_cards, thickness_of

CCX_TYPE = {"tri": "S6", "quad": "S8R"}
# OFFSET=0.5: the nodes lie on the top (SPOS) face of the expanded shell
OFFSET = 0.5


def to_text(model, thickness=None, material=None, first_node=None, first_element=None):
    deck = Deck(model, True, CCX_TYPE, first_node, first_element, extra=2, distinct_corners=True)
    ref, rot = deck.extra
    sets, names = deck.face_sets()
    t = thickness_of(deck.points, thickness)
    first_e, last_e = int(deck.element_ids[0]), int(deck.element_ids[-1])
    out = [_header(model, "CalculiX S8R/S6 exact"),
           "** model data for *INCLUDE: nodes %d..%d (TOOL_REF %d, TOOL_ROT %d), elements %d..%d,\n"
           "** node set TOOL_NODES, element sets FACE_<n> and TOOL, material TOOL_MATERIAL, surface TOOL_SURFACE (SPOS)\n"
           % (deck.node_ids[0], deck.node_ids[-1], ref, rot, first_e, last_e),
           deck.nodes(),
           "*NSET, NSET=TOOL_NODES, GENERATE\n%d, %d, 1\n" % (deck.node_ids[0], ref - 1),
           "*NSET, NSET=TOOL_REF\n%d\n*NSET, NSET=TOOL_ROT\n%d\n" % (ref, rot),
           deck.elements(), sets,
           "*NORMAL\n" + deck.normals(per_node=True),
           material_cards(model, "TOOL_MATERIAL", material),
           "*SHELL SECTION, ELSET=TOOL, MATERIAL=TOOL_MATERIAL, OFFSET=%g\n%s\n" % (OFFSET, FE_REAL % t),
           "*RIGID BODY, NSET=TOOL_NODES, REF NODE=%d, ROT NODE=%d\n" % (ref, rot),
           "*SURFACE, TYPE=ELEMENT, NAME=TOOL_SURFACE\n",
           "".join("%s, SPOS\n" % n for n in names)]
    return "".join(out)
