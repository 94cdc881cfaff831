# SPDX-License-Identifier: LGPL-2.1-or-later
"""The seed's three forming cases as parametric FreeCAD models (resources/samples).

    /usr/bin/python3 -m NagataWB.objects.samples --out resources/samples

Each case is a set of rigid tools; each tool is built as a solid with Part (extrude,
revolve, boolean cut, fillet), cut to the quarter model the seed simulates (x >= 0,
y >= 0), and reduced to its working surface: the faces that can touch the sheet, as one
open shell whose outward normals point to the sheet side (the converter's default contact
side). Units are millimetres; the sheet's lower face lies on z = 0 (on the die), the punch
waits on the sheet's upper face. Dimensions and their sources: resources/samples/README.md.

Library use:

    from NagataWB.objects import samples
    tools = samples.build("bending")            # {"bending_punch": shell, "bending_die": shell}
    tools = samples.build("crosscup", punch_nose_radius=6.0)
    samples.write("resources/samples")          # STEP per tool, FCStd per case -> [paths]
"""
import argparse
import math
import os
import sys

from NagataWB.cadinput.cad import import_freecad
from NagataWB.objects.proxy import StatelessProxy

# Dimensions in mm. Published values are named in README.md; the rest are assumptions.
DEFAULTS = {
    "indenter": {
        "radius": 5.0,                 # seed 3.2.1: sphere r = 5000 um
    },
    "bending": {                       # NUMISHEET 2002 unconstrained cylindrical bending
        "punch_radius": 23.5,          # R1
        "die_radius": 25.0,            # R2
        "shoulder_radius": 4.0,        # R3
        "die_depth": 29.0,             # H
        "sheet_thickness": 1.0,        # sheet 120 x 30 x 1
        "tool_width": 40.0,            # assumed: 30 mm wide sheet, 5 mm overhang a side
        "punch_height": 30.0,          # assumed: straight flank above the nose centre
        "die_half_length": 70.0,       # assumed: sheet half length 60 + 10
        "die_block_depth": 39.0,       # assumed: H + 10
    },
    "crosscup": {                      # seed 3.2.3; DC06 sheet 250 x 250 x 0.8, travel 60
        "sheet_thickness": 0.8,
        "arm_half_width": 25.0,        # assumed: punch cross arms 50 mm wide
        "arm_half_span": 70.0,         # assumed: cross 140 mm tip to tip
        "punch_corner_radius": 20.0,   # assumed: plan radius at the arm ends (convex)
        "punch_inner_radius": 20.0,    # assumed: plan radius between the arms (concave)
        "punch_nose_radius": 8.0,      # assumed: profile radius of the punch nose
        "punch_height": 80.0,          # assumed: travel 60 + 20
        "clearance": 1.0,              # assumed: gap die - punch = 1.25 x thickness
        "die_shoulder_radius": 8.0,    # assumed
        "die_depth": 70.0,             # assumed: travel 60 + 10, opening through the die
        "tool_half_size": 130.0,       # assumed: blank half size 125 + 5
        "holder_thickness": 20.0,      # assumed
    },
}

# The tools of each case, in the order they are written.
TOOLS = {
    "indenter": ("indenter",),
    "bending": ("bending_punch", "bending_die"),
    "crosscup": ("crosscup_punch", "crosscup_die", "crosscup_holder"),
}

# Surface types a forming tool is made of (type(face.Surface).__name__ in FreeCAD).
TOOL_SURFACE_TYPES = ("Plane", "Cylinder", "Cone", "Sphere", "Toroid")

_EPS = 1e-6


def _Part():
    return import_freecad()[1]


def _V(x, y, z):
    return import_freecad()[0].Vector(x, y, z)


def _quarter(solid, half_size, z_min, z_max):
    """The part of a solid symmetric about x = 0 and y = 0 that lies in x, y >= 0."""
    Part = _Part()
    box = Part.makeBox(half_size, half_size, z_max - z_min, _V(0, 0, z_min))
    return solid.common(box)


def _normal(face):
    u0, u1, v0, v1 = face.ParameterRange
    return face.normalAt(0.5 * (u0 + u1), 0.5 * (v0 + v1))


def _on_plane(face, axis, value):
    """A planar face lying in the plane {axis} = value."""
    if type(face.Surface).__name__ != "Plane":
        return False
    bb = face.BoundBox
    lo, hi = {"x": (bb.XMin, bb.XMax), "y": (bb.YMin, bb.YMax), "z": (bb.ZMin, bb.ZMax)}[axis]
    return abs(lo - value) < _EPS and abs(hi - value) < _EPS


def _working_surface(solid, dropped_planes, keep=None):
    """The faces of `solid` not lying on one of `dropped_planes` [(axis, value)], as a shell."""
    Part = _Part()
    faces = [f for f in solid.Faces
             if not any(_on_plane(f, axis, value) for axis, value in dropped_planes)
             and (keep is None or keep(f))]
    return Part.Shell(faces)


def _prism_edges_parallel_to_z(shape):
    return [e for e in shape.Edges
            if type(e.Curve).__name__ == "Line" and abs(abs(e.Curve.Direction.z) - 1) < 1e-9]


def build_indenter(radius):
    """Sphere indenter: the lower quarter-hemisphere (an octant), tip on the origin."""
    Part = _Part()
    # makeSphere(r, centre, axis, latitude from, latitude to, longitude span)
    solid = Part.makeSphere(radius, _V(0, 0, radius), _V(0, 0, 1), -90, 0, 90)
    shell = _working_surface(solid, [("x", 0.0), ("y", 0.0), ("z", radius)])
    return {"indenter": shell}


def build_bending(punch_radius, die_radius, shoulder_radius, die_depth, sheet_thickness,
                  tool_width, punch_height, die_half_length, die_block_depth):
    """Cylinder-nosed punch over a die with a cylindrical cavity and filleted shoulders.

    The cavity circle (R2) is centred so the cavity is H deep; the shoulder fillet (R3)
    joins it to the die face. Bending axis along y; the quarter keeps x >= 0, y >= 0."""
    Part = _Part()
    if die_depth <= die_radius or die_depth > die_radius + shoulder_radius + _EPS:
        raise ValueError("bending: die depth H=%g must lie in (R2, R2 + R3] = (%g, %g]"
                         % (die_depth, die_radius, die_radius + shoulder_radius))
    half_w = 0.5 * tool_width
    # Punch: the profile (quarter circle nose, straight flank) extruded along the width.
    tip = sheet_thickness
    zc = tip + punch_radius
    top = zc + punch_height
    s45 = punch_radius * math.sqrt(0.5)
    arc = Part.Arc(_V(0, 0, tip), _V(s45, 0, zc - s45), _V(punch_radius, 0, zc)).toShape()
    profile = Part.Wire([arc,
                         Part.makeLine(_V(punch_radius, 0, zc), _V(punch_radius, 0, top)),
                         Part.makeLine(_V(punch_radius, 0, top), _V(0, 0, top)),
                         Part.makeLine(_V(0, 0, top), _V(0, 0, tip))])
    punch = Part.Face(profile).extrude(_V(0, half_w, 0))
    punch_shell = _working_surface(punch, [("x", 0.0), ("y", 0.0), ("y", half_w), ("z", top)])
    # Die: a block, the cavity cut out, its two sharp shoulder edges filleted.
    block = Part.makeBox(2 * die_half_length, tool_width, die_block_depth,
                         _V(-die_half_length, -half_w, -die_block_depth))
    cavity_centre_z = die_radius - die_depth
    cavity = Part.makeCylinder(die_radius, tool_width + 2, _V(0, -half_w - 1, cavity_centre_z),
                               _V(0, 1, 0))
    die = block.cut(cavity)
    shoulders = [e for e in die.Edges
                 if type(e.Curve).__name__ == "Line" and abs(e.Curve.Direction.y) > 0.999
                 and abs(e.BoundBox.ZMax) < _EPS and abs(e.BoundBox.XMin) < die_radius + _EPS]
    die = die.makeFillet(shoulder_radius, shoulders)
    die = _quarter(die, die_half_length, -die_block_depth, 0.0)
    die_shell = _working_surface(die, [("x", 0.0), ("x", die_half_length), ("y", 0.0),
                                       ("y", half_w), ("z", -die_block_depth)])
    return {"bending_punch": punch_shell, "bending_die": die_shell}


def _cross_prism(half_width, half_span, convex_radius, concave_radius, z0, height):
    """A cross-shaped prism (two crossed arms) with rounded vertical edges."""
    Part = _Part()
    a, b = half_width, half_span
    corners = [(a, -b), (a, -a), (b, -a), (b, a), (a, a), (a, b),
               (-a, b), (-a, a), (-b, a), (-b, -a), (-a, -a), (-a, -b)]
    pts = [_V(x, y, z0) for x, y in corners]
    prism = Part.Face(Part.makePolygon(pts + [pts[0]])).extrude(_V(0, 0, height))
    convex, concave = [], []
    for e in _prism_edges_parallel_to_z(prism):
        x, y = e.Vertexes[0].X, e.Vertexes[0].Y
        (concave if abs(abs(x) - a) < _EPS and abs(abs(y) - a) < _EPS else convex).append(e)
    prism = prism.makeFillet(convex_radius, convex)
    return prism.makeFillet(concave_radius, [e for e in prism.Edges if _is_vertical_line_at(e, a, a)])


def _is_vertical_line_at(edge, ax, ay):
    if type(edge.Curve).__name__ != "Line" or abs(abs(edge.Curve.Direction.z) - 1) > 1e-9:
        return False
    v = edge.Vertexes[0]
    return abs(abs(v.X) - ax) < _EPS and abs(abs(v.Y) - ay) < _EPS


def _horizontal_edges_at(shape, z):
    return [e for e in shape.Edges if abs(e.BoundBox.ZMin - z) < _EPS and abs(e.BoundBox.ZMax - z) < _EPS]


def build_crosscup(sheet_thickness, arm_half_width, arm_half_span, punch_corner_radius,
                   punch_inner_radius, punch_nose_radius, punch_height, clearance,
                   die_shoulder_radius, die_depth, tool_half_size, holder_thickness):
    """Cross-shaped cup: punch, die and blank holder, quarter model."""
    Part = _Part()
    if punch_corner_radius <= punch_nose_radius:
        raise ValueError("crosscup: punch corner radius %g must exceed the nose radius %g "
                         "(the nose corner is a ring torus)" % (punch_corner_radius, punch_nose_radius))
    if punch_inner_radius - clearance <= 2 * die_shoulder_radius:
        # the die's shoulder fillet at the corner between two arms is a torus of major radius
        # (inner radius - clearance - shoulder radius): keep it a ring torus (major > minor)
        raise ValueError("crosscup: punch inner radius %g must exceed clearance + twice the die "
                         "shoulder radius (%g)" % (punch_inner_radius, clearance + 2 * die_shoulder_radius))
    if arm_half_span - arm_half_width < punch_corner_radius + punch_inner_radius + clearance:
        raise ValueError("crosscup: arms too short for their plan radii (need half span - half "
                         "width >= corner + inner radius + clearance)")
    t = sheet_thickness
    # Punch: cross prism standing on the sheet, its bottom edge rounded by the nose radius.
    punch = _cross_prism(arm_half_width, arm_half_span, punch_corner_radius, punch_inner_radius,
                         t, punch_height)
    punch = punch.makeFillet(punch_nose_radius, _horizontal_edges_at(punch, t))
    top = t + punch_height
    punch = _quarter(punch, arm_half_span + 1, t, top)
    punch_shell = _working_surface(punch, [("x", 0.0), ("y", 0.0), ("z", top)])
    # Die: a plate with the punch outline offset by the clearance cut through it,
    # the opening's upper edge rounded by the die shoulder radius.
    g = clearance
    S = tool_half_size
    opening = _cross_prism(arm_half_width + g, arm_half_span + g, punch_corner_radius + g,
                           punch_inner_radius - g, -die_depth - 1, die_depth + 2)
    die = Part.makeBox(2 * S, 2 * S, die_depth, _V(-S, -S, -die_depth)).cut(opening)
    die = die.makeFillet(die_shoulder_radius,
                         [e for e in _horizontal_edges_at(die, 0.0)
                          if e.BoundBox.XMax < S - _EPS and e.BoundBox.YMax < S - _EPS
                          and e.BoundBox.XMin > -S + _EPS and e.BoundBox.YMin > -S + _EPS])
    die = _quarter(die, S, -die_depth, 0.0)
    die_shell = _working_surface(die, [("x", 0.0), ("x", S), ("y", 0.0), ("y", S),
                                       ("z", -die_depth)])
    # Blank holder: a plate on the sheet whose opening ends where the die shoulder starts;
    # only its lower face touches the sheet.
    r = die_shoulder_radius
    hole = _cross_prism(arm_half_width + g + r, arm_half_span + g + r,
                        punch_corner_radius + g + r, punch_inner_radius - g - r,
                        t - 1, holder_thickness + 2)
    holder = Part.makeBox(2 * S, 2 * S, holder_thickness, _V(-S, -S, t)).cut(hole)
    holder = _quarter(holder, S, t, t + holder_thickness)
    holder_shell = _working_surface(holder, [], keep=lambda f: _on_plane(f, "z", t))
    return {"crosscup_punch": punch_shell, "crosscup_die": die_shell,
            "crosscup_holder": holder_shell}


BUILDERS = {"indenter": build_indenter, "bending": build_bending, "crosscup": build_crosscup}


def build(case, **overrides):
    """The working surfaces of one case: {tool name: Part.Shell}, defaults overridden by
    keyword. Raises ValueError for an unknown case, parameter or inconsistent dimensions."""
    if case not in BUILDERS:
        raise ValueError("unknown sample case %r (known: %s)" % (case, ", ".join(BUILDERS)))
    unknown = sorted(set(overrides) - set(DEFAULTS[case]))
    if unknown:
        raise ValueError("%s: unknown parameter(s) %s" % (case, ", ".join(unknown)))
    params = dict(DEFAULTS[case], **overrides)
    tools = BUILDERS[case](**params)
    for name, shell in tools.items():
        if shell.isNull() or not shell.isValid():
            raise ValueError("%s: the builder made an invalid shape for %s" % (case, name))
    return tools


def face_types(shape):
    """Surface type name -> face count, e.g. {"Plane": 2, "Cylinder": 1}."""
    counts = {}
    for f in shape.Faces:
        name = type(f.Surface).__name__
        counts[name] = counts.get(name, 0) + 1
    return dict(sorted(counts.items()))


def describe(shape):
    """A comparable summary: face count, face types, tight bounding box and area (both
    rounded to 1e-4 mm: a STEP round trip keeps geometry to about 1e-7 mm)."""
    # BoundBox is enlarged on curved faces by an amount that is not kept through STEP
    bb = shape.optimalBoundingBox()
    return {"faces": len(shape.Faces), "types": face_types(shape),
            "bbox": tuple(round(v, 4) + 0.0 for v in (bb.XMin, bb.YMin, bb.ZMin, bb.XMax, bb.YMax, bb.ZMax)),
            "area": round(shape.Area, 4)}


# --- the parametric FreeCAD document --------------------------------------------------------

class SampleTool(StatelessProxy):
    """FeaturePython proxy: a sample tool whose dimensions are properties; recompute
    rebuilds its Shape with the builder above."""

    def __init__(self, obj, case, tool):
        self._add_properties(obj, case, tool)
        obj.Proxy = self

    @staticmethod
    def _add_properties(obj, case, tool):
        obj.addProperty("App::PropertyString", "Case", "Sample", "seed case this tool belongs to")
        obj.addProperty("App::PropertyString", "Tool", "Sample", "tool name within the case")
        obj.Case, obj.Tool = case, tool
        obj.setEditorMode("Case", 1)
        obj.setEditorMode("Tool", 1)
        for name, value in DEFAULTS[case].items():
            obj.addProperty("App::PropertyLength", name, "Dimensions", "mm (resources/samples/README.md)")
            setattr(obj, name, value)

    def execute(self, obj):
        params = {name: float(getattr(obj, name)) for name in DEFAULTS[obj.Case]}
        obj.Shape = build(obj.Case, **params)[obj.Tool]


def make_document(case, path):
    """Save an FCStd holding one parametric SampleTool object per tool of `case`."""
    FreeCAD, _ = import_freecad()
    doc = FreeCAD.newDocument(case)
    try:
        for tool in TOOLS[case]:
            obj = doc.addObject("Part::FeaturePython", tool)
            SampleTool(obj, case, tool)
        doc.recompute()
        bad = [o.Name for o in doc.Objects if o.State and "Invalid" in o.State]
        if bad:
            raise ValueError("%s: recompute failed for %s" % (case, ", ".join(bad)))
        path = os.path.abspath(path)
        if os.path.exists(path):
            os.remove(path)     # else FreeCAD keeps the old file as a .FCStd1 backup
        doc.saveAs(path)
    finally:
        FreeCAD.closeDocument(doc.Name)
    return path


def write(out, cases=None):
    """Build every case (or `cases`) at the default dimensions and write <tool>.step for
    each tool and <case>.FCStd for each case into `out`. Returns the paths written."""
    os.makedirs(out, exist_ok=True)
    written = []
    for case in cases or list(BUILDERS):
        for name, shell in build(case).items():
            path = os.path.join(out, name + ".step")
            shell.exportStep(path)
            written.append(path)
        written.append(make_document(case, os.path.join(out, case + ".FCStd")))
    return written


def main(argv=None):
    p = argparse.ArgumentParser(prog="python3 -m NagataWB.objects.samples",
                                description="Write the seed's sample tools (STEP + FCStd).")
    p.add_argument("--out", default="resources/samples", help="output folder")
    p.add_argument("--case", action="append", choices=list(BUILDERS),
                   help="only this case (repeatable; default all)")
    args = p.parse_args(argv)
    try:
        paths = write(args.out, args.case)
    except (ValueError, OSError) as exc:
        sys.stderr.write("samples: %s\n" % exc)
        return 2
    for path in paths:
        shape_info = ""
        if path.endswith(".step"):
            d = describe(_Part().read(path))
            shape_info = "  %d faces %s" % (d["faces"], d["types"])
        print(os.path.relpath(path) + shape_info)
    return 0


if __name__ == "__main__":
    # run through the importable module, so saved documents name NagataWB.objects.samples.SampleTool
    # as the proxy class (not __main__.SampleTool, which no later session could restore)
    from NagataWB.objects import samples as _samples
    sys.exit(_samples.main())
