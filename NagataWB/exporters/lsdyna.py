# SPDX-License-Identifier: LGPL-2.1-or-later
"""LS-DYNA keyword files in the fixed (short) column format.

"k": the patches as quadratic shells, exactly the Nagata patches: 8-node quads
(ELFORM 23) and 6-node triangles (ELFORM 24) on *ELEMENT_SHELL cards of ten I8 fields
EID PID N1..N8, N5..N8 the mid-edge nodes of sides 12, 23, 34, 41; a 6-node triangle is
written N1 N2 N3 N3 N12 N23 N31 with N8 blank (the keyword manual's convention for
quadratic triangular segments).
"k-flat": 4-node shells on the corners (triangles N1 N2 N3 N3), ELFORM 2; no normals.

*NODE cards are I8, 3E16.0, 2F8.0 (NID, X, Y, Z, TC, RC); coordinates are written in
fixed-point with as many decimals as 16 columns allow for the largest coordinate.  One
*PART per CAD face and element kind, titled face_<n>_<kind>, all *MAT_RIGID and merged into
one rigid body (the first part) with *CONSTRAINED_RIGID_BODIES."""
import numpy as np

from NagataWB.errors import InputError
from NagataWB.exporters.common import PatchOrder, QuadraticMesh, first_id, format_mixed, format_rows, id_range

ELFORM = {"tri": 24, "quad": 23}
ELFORM_FLAT = 2
I8_MAX = 99999999   # node and element numbers are I8 fields
DEFAULT_MATERIAL = {"mm": (7.85e-9, 210000.0, 0.3), "m": (7850.0, 2.1e11, 0.3)}


def fixed_width(values, width=16):
    """Fixed-point format "%{width}.{d}f" with the most decimals d that keep every value
    (sign included) within width columns; returns the format."""
    values = np.asarray(values, dtype=float)
    top = float(np.abs(values).max(initial=0.0))
    digits = len("%d" % int(top)) if top >= 1 else 1
    dec = width - 2 - digits
    while dec > 0:
        fmt = "%%%d.%df" % (width, dec)
        if all(len(fmt % x) <= width for x in (top, -top)):
            return fmt
        dec -= 1
    raise InputError("LS-DYNA export: coordinate %g does not fit in %d columns" % (top, width))


def _card10(*fields):
    out = []
    for f in fields:
        out.append("%10d" % f if isinstance(f, (int, np.integer)) else "%10.4g" % f)
    return "".join(out) + "\n"


def to_text(model, exact=True, thickness=None, material=None, first_node=None, first_element=None):
    order = PatchOrder(model)
    if exact:
        mesh = QuadraticMesh(model)
        points, conn = mesh.points, mesh.conn
    else:
        points = model.nodes
        conn = {k: model.blocks[k]["conn"] for k in ("tri", "quad")}
    ids = id_range(first_id(first_node, "first node number"), len(points), "LS-DYNA node", I8_MAX)
    eids = id_range(first_id(first_element, "first element number"), len(order), "LS-DYNA element", I8_MAX)
    size = float(np.linalg.norm(np.ptp(points, axis=0))) if len(points) else 1.0
    t = thickness if thickness is not None else 1e-3 * (size or 1.0)
    rho, e_mod, nu = material or DEFAULT_MATERIAL.get(model.length_unit, DEFAULT_MATERIAL["mm"])
    out = ["*KEYWORD\n*TITLE\n", ("Nagata contact surface %s" % (model.source or ""))[:80] + "\n",
           "$ %d patches, length unit %s, %s; format: docs/formats.md of the Nagata workbench\n"
           % (model.patch_count(), model.length_unit, "quadratic shells (exact)" if exact else "4-node shells (flat)")]
    fmt = fixed_width(points) if len(points) else "%16.8f"
    out.append("*NODE\n$#   nid               x               y               z      tc      rc\n")
    rows = np.column_stack([ids, points, np.zeros((len(points), 2))])
    out.append(format_rows("%8d" + fmt * 3 + "%8d%8d\n", rows))
    # sections: exact -> one per kind (its ELFORM), flat -> one
    sections = {"tri": 2, "quad": 1} if exact else {"tri": 1, "quad": 1}
    used = sorted({(sections[k], ELFORM[k] if exact else ELFORM_FLAT) for k in ("tri", "quad") if len(conn[k])})
    for sid, elform in used:
        out.append("*SECTION_SHELL\n$#   secid    elform      shrf       nip\n")
        out.append(_card10(sid, elform, 1.0, 2))
        out.append("$#      t1        t2        t3        t4\n" + _card10(t, t, t, t))
    out.append("*MAT_RIGID\n$#     mid        ro         e        pr\n" + _card10(1, rho, e_mod, nu))
    out.append("$#     cmo      con1      con2\n" + _card10(0.0, 0, 0))
    out.append("$# lco or a1      a2        a3        v1        v2        v3\n" + _card10(0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    runs = order.runs()
    pid_of = {}
    for _, _, kind, f in runs:
        if (f, kind) not in pid_of:
            pid_of[(f, kind)] = len(pid_of) + 1
    for (f, kind), pid in pid_of.items():
        out.append("*PART\nface_%d_%s\n$#     pid     secid       mid\n" % (f, kind) + _card10(pid, sections[kind], 1))
    out.append("*ELEMENT_SHELL\n$#   eid     pid      n1      n2      n3      n4      n5      n6      n7      n8\n")
    for start, stop, kind, f in runs:
        c = ids[conn[kind][order.local[start:stop]]]
        eid = eids[start:stop]
        pid = np.full(len(c), pid_of[(f, kind)])
        if kind == "tri":
            if exact:
                c = np.column_stack([c[:, :3], c[:, 2], c[:, 3:6]])
            else:
                c = np.column_stack([c, c[:, 2]])
        out.append(format_mixed("%8d" * (2 + c.shape[1]) + "\n", [eid, pid, c]))
    if len(pid_of) > 1:
        out.append("*CONSTRAINED_RIGID_BODIES\n$#    pidl      pidc     iflag\n")
        out.append("".join(_card10(1, pid, 0) for pid in list(pid_of.values())[1:]))
    out.append("*END\n")
    return "".join(out)
