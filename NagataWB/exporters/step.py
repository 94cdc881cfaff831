# SPDX-License-Identifier: LGPL-2.1-or-later
"""STEP AP214 (ISO 10303-21) writer of the patches as B-spline faces, written with numpy:
OpenCASCADE's STEP writer (through FreeCAD) needs about 2 ms per face (measured: 22 s for
10^4 patches), this one writes 10^5 patches in seconds.

Each patch is an ADVANCED_FACE on a B_SPLINE_SURFACE_WITH_KNOTS of degree 2x2 (one span,
knots (0, 1) with multiplicities (3, 3), its 3x3 Bezier net as control points, list index
i along u), bounded by one loop of B-spline edge curves on its boundary (the net's border
rows: exact).  Quads: four edges v = 0, u = 1, v = 1, u = 0.  Triangles (the degenerate
net of core.convert.tri_to_tensor_net, row u = 0 collapsed onto node 1): three edges, the
collapsed side left out, as OpenCASCADE writes such faces itself.  The faces of one CAD face
form an OPEN_SHELL in a SHELL_BASED_SURFACE_MODEL, both named "face_<n>", items of one
MANIFOLD_SURFACE_SHAPE_REPRESENTATION of one product."""

import numpy as np

from NagataWB.errors import InputError
from NagataWB.exporters.common import file_stamp, patch_nets

SI_PREFIX = {"mm": ".MILLI.", "m": "$", "cm": ".CENTI.", "um": ".MICRO.", "km": ".KILO."}
QUAD_ENTITIES = 29
TRI_ENTITIES = 25

# one record per patch; ids are base + offset, written with one % per record.  Offsets:
# 0-8 control points P(i, j) at 3 i + j; 9 surface; then vertices, curves, edges,
# oriented edges, loop, bound, face.
_PT = "#%d=CARTESIAN_POINT('',(%.16E,%.16E,%.16E));\n"
_SURF = ("#%d=B_SPLINE_SURFACE_WITH_KNOTS('',2,2,((#%d,#%d,#%d),(#%d,#%d,#%d),(#%d,#%d,#%d)),"
         ".UNSPECIFIED.,.F.,.F.,.F.,(3,3),(3,3),(0.,1.),(0.,1.),.PIECEWISE_BEZIER_KNOTS.);\n")
_VERT = "#%d=VERTEX_POINT('',#%d);\n"
_CURVE = ("#%d=B_SPLINE_CURVE_WITH_KNOTS('',2,(#%d,#%d,#%d),.UNSPECIFIED.,.F.,.F.,(3,3),(0.,1.),"
          ".PIECEWISE_BEZIER_KNOTS.);\n")
_EDGE = "#%d=EDGE_CURVE('',#%d,#%d,#%d,.T.);\n"
_OEDGE = "#%d=ORIENTED_EDGE('',*,*,#%d,%s);\n"


def _layout(kind):
    """(format of one record, offsets) for a patch kind: the id fields of the record as
    offsets from the record's base id, None where a coordinate goes."""
    fmt, fields = [], []
    for i in range(3):
        for j in range(3):
            fmt.append(_PT)
            fields += [3 * i + j, None, None, None]
    fmt.append(_SURF)
    fields += [9] + list(range(9))
    corners = [0, 6, 8, 2] if kind == "quad" else [0, 6, 8]          # P00 P20 P22 (P02)
    # boundary curves as control-point offsets, and whether the loop runs along them
    curves = [((0, 3, 6), True), ((6, 7, 8), True), ((2, 5, 8), False), ((0, 1, 2), False)]
    if kind == "tri":
        curves = curves[:3]
    ends = [(0, 1), (1, 2), (3, 2), (0, 3)] if kind == "quad" else [(0, 1), (1, 2), (0, 2)]
    k = len(corners)
    v0 = 10
    c0 = v0 + k
    e0 = c0 + k
    o0 = e0 + k
    loop, bound, face = o0 + k, o0 + k + 1, o0 + k + 2
    for a, p in enumerate(corners):
        fmt.append(_VERT)
        fields += [v0 + a, p]
    for a, (pts, _) in enumerate(curves):
        fmt.append(_CURVE)
        fields += [c0 + a] + list(pts)
    for a, (s, t) in enumerate(ends):
        fmt.append(_EDGE)
        fields += [e0 + a, v0 + s, v0 + t, c0 + a]
    for a, (_, forward) in enumerate(curves):
        fmt.append(_OEDGE.replace("%s", ".T." if forward else ".F."))
        fields += [o0 + a, e0 + a]
    fmt.append("#%d=EDGE_LOOP('',(" + ",".join(["#%d"] * k) + "));\n")
    fields += [loop] + [o0 + a for a in range(k)]
    fmt.append("#%d=FACE_OUTER_BOUND('',#%d,.T.);\n")
    fields += [bound, loop]
    fmt.append("#%d=ADVANCED_FACE('',(#%d),#%d,.T.);\n")
    fields += [face, bound, 9]
    assert face + 1 == (QUAD_ENTITIES if kind == "quad" else TRI_ENTITIES)
    return "".join(fmt), fields, face


def _records(kind, bases, nets):
    """Text of the records of patches with these base ids and nets (n, 3, 3, 3)."""
    fmt, fields, _ = _layout(kind)
    offsets = np.array([-1 if f is None else f for f in fields])
    coord = offsets < 0
    n = len(bases)
    table = np.empty((n, len(fields)), dtype=object)
    ids = bases[:, None] + offsets[None, ~coord]
    table[:, ~coord] = ids.astype(object)
    table[:, coord] = nets.reshape(n, 27).astype(object)
    out = []
    step = 20000
    for s in range(0, n, step):
        block = table[s:s + step]
        out.append((fmt * len(block)) % tuple(block.ravel().tolist()))
    return "".join(out)


def _refs(ids, per_line=8):
    refs = ["#%d" % i for i in ids]
    return ",\n  ".join(",".join(refs[s:s + per_line]) for s in range(0, len(refs), per_line))


def _units(unit):
    unit = str(unit).lower()
    if unit in SI_PREFIX:
        return ["( LENGTH_UNIT() NAMED_UNIT(*) SI_UNIT(%s,.METRE.) )" % SI_PREFIX[unit]]
    if unit in ("in", "inch"):
        return ["( CONVERSION_BASED_UNIT('INCH',#{1}) LENGTH_UNIT() NAMED_UNIT(#{2}) )",
                "LENGTH_MEASURE_WITH_UNIT(LENGTH_MEASURE(25.4),#{3})",
                "DIMENSIONAL_EXPONENTS(1.,0.,0.,0.,0.,0.,0.)",
                "( LENGTH_UNIT() NAMED_UNIT(*) SI_UNIT(.MILLI.,.METRE.) )"]
    raise InputError("STEP export: length unit %r is not one of %s, in" % (unit, ", ".join(SI_PREFIX)))


def to_text(model, name="nagata.step"):
    order, nets = patch_nets(model)
    n = len(order)
    size = float(np.linalg.norm(np.ptp(nets.reshape(-1, 3), axis=0))) if n else 1.0
    stamp = file_stamp().strftime("%Y-%m-%dT%H:%M:%S")
    safe = lambda s: str(s).replace("\\", "/").replace("'", "''")   # noqa: E731
    head = ["ISO-10303-21;\nHEADER;\n",
            "FILE_DESCRIPTION(('Nagata contact surface: degree-2 Bezier patches as B-spline faces'),'2;1');\n",
            "FILE_NAME('%s','%s',('Nagata'),('Nagata workbench'),'NagataWB STEP writer 1','NagataWB','');\n"
            % (safe(name), stamp),
            "FILE_SCHEMA(('AUTOMOTIVE_DESIGN { 1 0 10303 214 1 1 1 1 }'));\nENDSEC;\nDATA;\n"]
    # fixed header entities #1-#19; unit entities from #20
    units = _units(model.length_unit)
    unit_ids = list(range(20, 20 + len(units)))
    # {k} in a unit entity refers to the k-th unit entity
    unit_text = "".join("#%d=%s;\n" % (i, u.format(*unit_ids)) for i, u in zip(unit_ids, units))
    length = unit_ids[0]
    product = safe(model.source or "nagata contact surface")[:200]
    fixed = ("#1=APPLICATION_PROTOCOL_DEFINITION('international standard','automotive_design',2000,#2);\n"
             "#2=APPLICATION_CONTEXT('core data for automotive mechanical design processes');\n"
             "#3=SHAPE_DEFINITION_REPRESENTATION(#4,#10);\n"
             "#4=PRODUCT_DEFINITION_SHAPE('','',#5);\n"
             "#5=PRODUCT_DEFINITION('design','',#6,#9);\n"
             "#6=PRODUCT_DEFINITION_FORMATION('','',#7);\n"
             "#7=PRODUCT('%s','%s','',(#8));\n"
             "#8=PRODUCT_CONTEXT('',#2,'mechanical');\n"
             "#9=PRODUCT_DEFINITION_CONTEXT('part definition',#2,'design');\n"
             "#11=AXIS2_PLACEMENT_3D('',#12,#13,#14);\n"
             "#12=CARTESIAN_POINT('',(0.,0.,0.));\n"
             "#13=DIRECTION('',(0.,0.,1.));\n"
             "#14=DIRECTION('',(1.,0.,0.));\n"
             "#15=( GEOMETRIC_REPRESENTATION_CONTEXT(3) GLOBAL_UNCERTAINTY_ASSIGNED_CONTEXT((#16)) "
             "GLOBAL_UNIT_ASSIGNED_CONTEXT((#%d,#17,#18)) REPRESENTATION_CONTEXT('Context #1',"
             "'3D Context with UNIT and UNCERTAINTY') );\n"
             "#16=UNCERTAINTY_MEASURE_WITH_UNIT(LENGTH_MEASURE(%.6E),#%d,'distance_accuracy_value',"
             "'confusion accuracy');\n"
             "#17=( NAMED_UNIT(*) PLANE_ANGLE_UNIT() SI_UNIT($,.RADIAN.) );\n"
             "#18=( NAMED_UNIT(*) SI_UNIT($,.STERADIAN.) SOLID_ANGLE_UNIT() );\n"
             "#19=PRODUCT_RELATED_PRODUCT_CATEGORY('part',$,(#7));\n"
             % (product, product, length, 1e-12 * (size or 1.0), length))
    # patch records, in patch order
    counts = np.where(order.kind == 1, QUAD_ENTITIES, TRI_ENTITIES)
    first = 100 + (unit_ids[-1] // 100) * 100
    bases = first + np.concatenate([[0], np.cumsum(counts)[:-1]]) if n else np.zeros(0, dtype=np.int64)
    face_offset = {kind: _layout(kind)[2] for kind in ("tri", "quad")}
    body = []
    for start, stop, kind, f in order.runs():
        sl = slice(start, stop)
        body.append(_records(kind, bases[sl], nets[sl]))
    nxt = int(bases[-1] + counts[-1]) if n else first
    items = []
    tail = []
    for f in order.faces():
        sel = np.nonzero(order.face == f)[0]
        faces = [int(bases[p] + face_offset["quad" if order.kind[p] == 1 else "tri"]) for p in sel]
        shell, model_id = nxt, nxt + 1
        nxt += 2
        tail.append("#%d=OPEN_SHELL('face_%d',(%s));\n" % (shell, f, _refs(faces)))
        tail.append("#%d=SHELL_BASED_SURFACE_MODEL('face_%d',(#%d));\n" % (model_id, f, shell))
        items.append(model_id)
    rep = "#10=MANIFOLD_SURFACE_SHAPE_REPRESENTATION('',(#11,%s),#15);\n" % _refs(items)
    return "".join(head) + fixed + rep + unit_text + "".join(body) + "".join(tail) + "ENDSEC;\nEND-ISO-10303-21;\n"
