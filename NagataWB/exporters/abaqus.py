# SPDX-License-Identifier: LGPL-2.1-or-later
"""Abaqus input files.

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
the SPOS side (the side the normals point to)."""
import numpy as np

from NagataWB.exporters.common import MID_UV, PatchOrder, QuadraticMesh, format_mixed

FLAT_TYPE = {"tri": "R3D3", "quad": "R3D4"}
EXACT_TYPE = {"tri": "STRI65", "quad": "S8R"}
# steel in consistent units for the model's length unit: (density, Young's modulus, Poisson)
DEFAULT_MATERIAL = {"mm": (7.85e-9, 210000.0, 0.3), "m": (7850.0, 2.1e11, 0.3)}


def _header(model, what):
    return ("** Nagata contact surface (%s): %d patches, length unit %s\n"
            "** source: %s\n** format: docs/formats.md of the Nagata workbench\n"
            "*HEADING\nNagata contact surface %s\n"
            % (what, model.patch_count(), model.length_unit, model.source or "-", model.source or ""))


def _name_list(names, per_line=16):
    lines = []
    for s in range(0, len(names), per_line):
        lines.append(", ".join(names[s:s + per_line]) + "\n")
    return "".join(lines)


def to_text(model, exact=False, thickness=None, material=None):
    order = PatchOrder(model)
    if exact:
        mesh = QuadraticMesh(model)
        points, conn = mesh.points, mesh.conn
        etype = EXACT_TYPE
    else:
        points = model.nodes
        conn = {k: model.blocks[k]["conn"] for k in ("tri", "quad")}
        etype = FLAT_TYPE
    out = [_header(model, "S8R/STRI65 exact" if exact else "R3D4/R3D3 flat with normals")]
    # one *NODE block (readers such as meshio keep only the last one), the reference
    # node last, at the centre of the bounding box
    ref = len(points) + 1
    centre = 0.5 * (points.min(axis=0) + points.max(axis=0)) if len(points) else np.zeros(3)
    out.append("*NODE\n")
    out.append(format_mixed("%d, %.17g, %.17g, %.17g\n",
                            [np.arange(ref) + 1, np.vstack([points, centre])]))
    out.append("*NSET, NSET=TOOL_REF\n%d\n" % ref)
    normal_lines = []
    for kind in ("tri", "quad"):
        c = conn[kind]
        if len(c) == 0:
            continue
        eid = order.position[kind] + 1
        k = c.shape[1]
        out.append("*ELEMENT, TYPE=%s\n" % etype[kind])
        out.append(format_mixed("%d" + ", %d" * k + "\n", [eid, c + 1]))
        nrm = model.blocks[kind]["normals"]
        if exact:
            u, v = MID_UV[kind]
            _, _, _, mid_n = model.patches(kind).evaluate(u, v, derivatives=True)
            nrm = np.concatenate([nrm, mid_n], axis=1)
        normal_lines.append((np.repeat(eid, k), (c + 1).ravel(), nrm.reshape(-1, 3)))
    names = []
    for f in order.faces():
        sel = np.nonzero(order.face == f)[0]
        # a face's patches are contiguous in patch order
        out.append("*ELSET, ELSET=FACE_%d, GENERATE\n%d, %d, 1\n" % (f, sel[0] + 1, sel[-1] + 1))
        names.append("FACE_%d" % f)
    out.append("*ELSET, ELSET=TOOL\n" + _name_list(names))
    out.append("*NORMAL, TYPE=ELEMENT\n")
    for e, n, v in normal_lines:
        out.append(format_mixed("%d, %d, %.17g, %.17g, %.17g\n", [e, n, v]))
    if exact:
        t = thickness if thickness is not None else 1e-3 * _size(points)
        rho, e_mod, nu = material or DEFAULT_MATERIAL.get(model.length_unit, DEFAULT_MATERIAL["mm"])
        out.append("*SHELL SECTION, ELSET=TOOL, MATERIAL=TOOL_MATERIAL\n%.17g, 5\n" % t)
        out.append("*MATERIAL, NAME=TOOL_MATERIAL\n*DENSITY\n%.17g\n*ELASTIC\n%.17g, %.17g\n" % (rho, e_mod, nu))
    out.append("*RIGID BODY, REF NODE=%d, ELSET=TOOL\n" % ref)
    out.append("*SURFACE, TYPE=ELEMENT, NAME=TOOL_SURFACE\n")
    out.append("".join("%s, SPOS\n" % n for n in names))
    return "".join(out)


def _size(points):
    if len(points) == 0:
        return 1.0
    d = float(np.linalg.norm(np.ptp(points, axis=0)))
    return d if d > 0 else 1.0
