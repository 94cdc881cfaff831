# SPDX-License-Identifier: LGPL-2.1-or-later
"""IGES 5.3 writer of the patches as untrimmed rational B-spline surfaces (entity 128,
form 0, polynomial), written with numpy in fixed 80-column records: OpenCASCADE's IGES
writer (through FreeCAD) takes time quadratic in the number of faces (measured: 13 s for
1600 patches, 525 s for 10^4), this one is linear.

Each patch is one entity 128: K1 = K2 = 2, M1 = M2 = 2, knots 0 0 0 1 1 1 in u and v,
weights 1, the 3x3 Bezier net of the patch as control points (u index fastest), parameter
range [0, 1] x [0, 1]; triangles use the degenerate net of core.convert.tri_to_tensor_net.
The directory entry labels every surface "FACE" with the CAD face index as its subscript
(columns 65-72 and 73-80 of the second DE line); entities are in patch order."""

import numpy as np

from NagataWB.errors import InputError
from NagataWB.exporters.common import file_stamp, patch_nets

UNIT_FLAGS = {"in": (1, "IN"), "inch": (1, "IN"), "mm": (2, "MM"), "ft": (4, "FT"), "m": (6, "M"),
              "km": (7, "KM"), "um": (9, "UM"), "cm": (10, "CM")}
P_LINES = 17   # parameter lines per surface: fixed layout below


def _hollerith(text):
    return "%dH%s" % (len(text), text)


def _section(lines, letter):
    return "".join("%-72s%s%7d\n" % (line, letter, i + 1) for i, line in enumerate(lines))


def _wrap(tokens, width=72):
    lines, cur = [], ""
    for tok in tokens:
        if cur and len(cur) + len(tok) > width:
            lines.append(cur)
            cur = ""
        cur += tok
    if cur:
        lines.append(cur)
    return lines


def _global(model, name, nets):
    unit_name = str(model.length_unit).lower()
    if unit_name not in UNIT_FLAGS:
        raise InputError("IGES export: length unit %r is not one of %s" % (model.length_unit, ", ".join(UNIT_FLAGS)))
    flag, unit = UNIT_FLAGS[unit_name]
    stamp = file_stamp().strftime("%Y%m%d.%H%M%S")
    top = float(np.abs(nets).max(initial=1.0))
    size = float(np.linalg.norm(np.ptp(nets.reshape(-1, 3), axis=0))) if nets.size else 1.0
    params = [_hollerith(","), _hollerith(";"), _hollerith("Nagata contact surface"), _hollerith(name),
              _hollerith("Nagata workbench"), _hollerith("NagataWB.exporters.iges 1"),
              "32", "38", "6", "308", "15", _hollerith("Nagata contact surface"), "1.0",
              str(flag), _hollerith(unit), "1", "1.0", _hollerith(stamp),
              "%.6E" % (1e-12 * (size or 1.0)), "%.6E" % top, _hollerith("Nagata"), _hollerith("Nagata"),
              "11", "0", _hollerith(stamp)]
    tokens = [p + "," for p in params[:-1]] + [params[-1] + ";"]
    return _wrap(tokens)


def to_text(model, name="nagata.igs"):
    order, nets = patch_nets(model)
    n = len(order)
    start = ["Nagata contact surface (degree-2 Bezier patches as B-spline surfaces)",
             ("source: %s" % (model.source or "-"))[:72],
             "format: docs/formats.md of the Nagata workbench"]
    glob = _global(model, name, nets)
    # parameter data: the same 17 lines for every surface
    head = "128,2,2,2,2,0,0,1,0,0,0.,0.,0.,1.,1.,1.,0.,0.,0.,1.,1.,1.,"
    weights = "1.," * 9
    poles = nets.transpose(0, 2, 1, 3).reshape(n, 27)     # (i u fastest, j) x, y, z
    record = head + "\n" + weights + "\n" + ("%.16E,%.16E,\n" * 13) + "%.16E,\n" + "0.,1.,0.,1.;\n"
    chunks = []
    step = 20000
    for s in range(0, n, step):
        block = poles[s:s + step]
        chunks.append((record * len(block)) % tuple(block.ravel().tolist()))
    p_lines = "".join(chunks).split("\n")[:-1]
    assert len(p_lines) == P_LINES * n
    de_pointer = np.repeat(2 * np.arange(n) + 1, P_LINES)
    seq = np.arange(P_LINES * n) + 1
    table = np.empty((P_LINES * n, 3), dtype=object)
    table[:, 0] = p_lines
    table[:, 1] = de_pointer.tolist()
    table[:, 2] = seq.tolist()
    param = "".join(("%-64s %7dP%7d\n" * len(t)) % tuple(t.ravel().tolist())
                    for t in (table[s:s + 100000] for s in range(0, len(table), 100000)))
    # directory entries: two lines per surface
    p_start = P_LINES * np.arange(n) + 1
    de = np.column_stack([p_start, 2 * np.arange(n) + 1, order.face, 2 * np.arange(n) + 2]).astype(np.int64)
    de_fmt = ("     128%8d       0       0       0       0       0       000000000D%7d\n"
              "     128       0       0%8d       0                    FACE%8dD%7d\n")
    rows = np.column_stack([de[:, 0], de[:, 1], np.full(n, P_LINES), de[:, 2], de[:, 3]])
    directory = "".join((de_fmt * len(r)) % tuple(r.ravel().tolist())
                        for r in (rows[s:s + 100000] for s in range(0, n, 100000)))
    term = "S%7dG%7dD%7dP%7d" % (len(start), len(glob), 2 * n, P_LINES * n)
    return (_section(start, "S") + _section(glob, "G") + directory + param
            + "%-72sT%7d\n" % (term, 1))
