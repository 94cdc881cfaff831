# SPDX-License-Identifier: LGPL-2.1-or-later
"""Generate the bad-input corpus of the reliability tests into a folder.

    /usr/bin/python3 tests/reliability/make_bad_inputs.py DIR     (prints one line per entry)
    from make_bad_inputs import generate; corpus = generate(DIR)   # {name: Entry}

Every entry is a file (or a path that is deliberately missing) plus the outcome a forming
engineer expects from `nagata convert` on it: "error" (exit 2, one line naming the input
and the cause, nothing written), "converted" (exit 0), "missed" (exit 1, the outputs
written, the faces named in the entry reported failed with their reason) or
"converted-or-missed" (exit 0, or 1 with the outputs written and the missed faces reported).  docs/reliability.md
explains each expectation.  The models are built with FreeCAD's Part API, deterministic
(fixed seeds), and small so that the whole corpus converts in well under a minute.
"""
import os
import sys
from dataclasses import dataclass, field

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)
for _lib in ("/usr/lib/freecad-python3/lib", "/usr/lib/freecad/lib"):
    if os.path.isdir(_lib) and _lib not in sys.path:
        sys.path.append(_lib)


# name -> expected outcome of `nagata convert` (see docs/reliability.md); generate()
# builds exactly these entries, in this order
EXPECT = {
    "missing": "error", "directory": "error", "empty": "error", "random_bytes": "error",
    "truncated": "error", "curves_only_iges": "error", "no_faces_brep": "error",
    "zero_area_face": "error", "box_with_zero_area_face": "missed",
    "sliver_face": "converted", "box_with_sliver": "converted-or-missed",
    "open_shell": "converted", "nonmanifold_shell": "converted",
    "degenerate_apex": "converted", "degenerate_pole": "converted",
    "enormous": "converted", "tiny": "converted", "micro": "converted",
    "over_cap": "error",
    "option_radial_zero": "error", "option_radial_negative": "error", "option_radial_nan": "error",
    "option_normal_zero": "error", "option_normal_negative": "error",
    "option_distance_nan": "error", "option_distance_inf": "error",
    "option_unknown_policy": "error", "option_unknown_format": "error",
    "option_max_patches_zero": "error",
    "option_time_limit_negative": "error",
}
NAMES = tuple(EXPECT)
# entries made from a Part.Shape (Entry.shape set): the document object can be given those
SHAPE_ENTRIES = frozenset(n for n in NAMES if n not in
                          ("missing", "directory", "empty", "random_bytes", "truncated"))


@dataclass
class Entry:
    name: str
    path: str
    expect: str                     # error | converted | missed | converted-or-missed
    words: tuple = ()               # lower-case words the error line (missed: the failed
                                    # faces' reasons) must contain
    failed: tuple = ()              # missed: the faces reported failed
    inner: tuple = ()               # converted: the faces reported inner walls (no patches)
    args: tuple = ()                # extra command-line options for this entry
    options: dict = field(default_factory=dict)   # the same as pipeline.Options fields
    shape: object = None            # the Part.Shape written (None for non-shape entries)
    note: str = ""


def _part():
    from NagataWB.cadinput.cad import import_freecad
    return import_freecad()


def _sample_step_text(folder):
    from NagataWB import models
    path = os.path.join(folder, ".sample_for_truncation.step")
    models.cone_frustum().exportStep(path)
    with open(path, "rb") as fh:
        data = fh.read()
    os.remove(path)
    return data


def zero_area_face():
    """A B-spline face whose poles all lie on one line: a valid-looking face of area 0."""
    FreeCAD, Part = _part()
    V = FreeCAD.Vector
    poles = [[V(10.0 * i, 0, 0) for _ in range(2)] for i in range(2)]
    surf = Part.BSplineSurface()
    surf.buildFromPolesMultsKnots(poles, [2, 2], [2, 2], [0, 1], [0, 1], False, False, 1, 1)
    return surf.toShape()


def box_with_zero_area_face():
    """A closed box plus a face of zero area (the sort of debris CAD exports contain)."""
    _, Part = _part()
    box = Part.makeBox(20, 20, 20)
    return Part.Compound([box, zero_area_face()])


def sliver_face():
    """A 50 x 0.001 planar strip: a legitimate face, very thin."""
    _, Part = _part()
    return Part.makePlane(50.0, 0.001)


def box_with_sliver():
    """A 30 mm box with a sliver step: a 0.005 mm high ledge along one side."""
    FreeCAD, Part = _part()
    V = FreeCAD.Vector
    box = Part.makeBox(30, 20, 10)
    ledge = Part.makeBox(30, 5, 0.005, V(0, 0, 10))
    return box.fuse(ledge).removeSplitter()


def open_shell():
    """A box without its top: an open shell (a die cavity is modelled like this)."""
    from NagataWB import models
    _, Part = _part()
    solid = models.filleted_box(30, 20, 15, 3)
    top = max(solid.Faces, key=lambda f: f.CenterOfMass.z if type(f.Surface).__name__ == "Plane" else -1e9)
    return Part.Shell([f for f in solid.Faces if not f.isSame(top)])


def nonmanifold_shell():
    """Two boxes side by side that share their common face (a general fuse, as CAD
    exports of multi-body parts give): the 4 edges of that face each have 3 faces."""
    FreeCAD, Part = _part()
    a = Part.makeBox(20, 20, 20)
    b = Part.makeBox(20, 20, 20, FreeCAD.Vector(20, 0, 0))
    return a.generalFuse([b])[0]


def pointed_cone():
    """A pointed punch: a cone whose apex is a degenerate edge of its face."""
    _, Part = _part()
    return Part.makeCone(10.0, 0.0, 15.0)


def sphere_cap():
    """A hemispherical indenter tip: the pole is a degenerate edge of the sphere face."""
    FreeCAD, Part = _part()
    return Part.makeSphere(8.0).common(Part.makeBox(20, 20, 10, FreeCAD.Vector(-10, -10, -10)))


def scaled_punch(factor):
    """models.punch (plane, nose torus, cylinder, plane) scaled by factor."""
    from NagataWB import models
    FreeCAD, _ = _part()
    shape = models.punch()
    m = FreeCAD.Matrix()
    m.scale(factor, factor, factor)
    return shape.transformGeometry(m)


def curves_only():
    FreeCAD, Part = _part()
    V = FreeCAD.Vector
    return Part.Compound([Part.makeLine(V(0, 0, 0), V(10, 0, 0)),
                          Part.makeCircle(5.0, V(0, 0, 5)),
                          Part.makeLine(V(0, 0, 0), V(0, 10, 3))])


def generate(folder):
    """Write the corpus into folder (created if missing); returns {name: Entry}."""
    import numpy as np
    os.makedirs(folder, exist_ok=True)
    j = lambda name: os.path.join(folder, name)
    out = {}

    def add(e):
        out[e.name] = e

    add(Entry("missing", j("missing.step"), "error", ("missing.step", "no such file")))
    os.makedirs(j("a_directory.step"), exist_ok=True)
    add(Entry("directory", j("a_directory.step"), "error", ("a_directory.step", "directory")))
    open(j("empty.step"), "wb").close()
    add(Entry("empty", j("empty.step"), "error", ("empty.step", "empty file")))
    with open(j("random_bytes.step"), "wb") as fh:
        fh.write(np.random.default_rng(20261213).integers(0, 256, 4096, dtype=np.uint8).tobytes())
    add(Entry("random_bytes", j("random_bytes.step"), "error", ("random_bytes.step", "step")))
    data = _sample_step_text(folder)
    with open(j("truncated.step"), "wb") as fh:
        fh.write(data[: len(data) // 2])
    add(Entry("truncated", j("truncated.step"), "error", ("truncated.step", "step")))

    shape = curves_only()
    shape.exportIges(j("curves_only.igs"))
    add(Entry("curves_only_iges", j("curves_only.igs"), "error", ("curves_only.igs", "no faces"), shape=shape))
    shape = curves_only()
    shape.exportBrep(j("no_faces.brep"))
    add(Entry("no_faces_brep", j("no_faces.brep"), "error", ("no_faces.brep", "no faces"), shape=shape))

    shape = zero_area_face()
    shape.exportBrep(j("zero_area_face.brep"))
    add(Entry("zero_area_face", j("zero_area_face.brep"), "error", ("zero_area_face.brep", "zero area"), shape=shape))
    shape = box_with_zero_area_face()
    shape.exportBrep(j("box_with_zero_area_face.brep"))
    add(Entry("box_with_zero_area_face", j("box_with_zero_area_face.brep"), "missed",
              ("zero area",), failed=(7,), shape=shape))
    shape = sliver_face()
    shape.exportBrep(j("sliver_face.brep"))
    add(Entry("sliver_face", j("sliver_face.brep"), "converted", shape=shape))
    shape = box_with_sliver()
    shape.exportStep(j("box_with_sliver.step"))
    add(Entry("box_with_sliver", j("box_with_sliver.step"), "converted-or-missed", shape=shape))
    shape = open_shell()
    shape.exportBrep(j("open_shell.brep"))
    add(Entry("open_shell", j("open_shell.brep"), "converted", shape=shape))
    shape = nonmanifold_shell()
    shape.exportBrep(j("nonmanifold_shell.brep"))
    # the common face is the one plane at x = 20 (found here from the geometry alone)
    wall = tuple(i for i, f in enumerate(shape.Faces, start=1)
                 if abs(f.CenterOfMass.x - 20.0) < 1e-9 and abs(f.normalAt(0, 0).x) > 0.999)
    add(Entry("nonmanifold_shell", j("nonmanifold_shell.brep"), "converted",
              ("inner wall",), inner=wall, shape=shape))
    shape = pointed_cone()
    shape.exportBrep(j("pointed_cone.brep"))
    add(Entry("degenerate_apex", j("pointed_cone.brep"), "converted", shape=shape))
    shape = sphere_cap()
    shape.exportBrep(j("sphere_cap.brep"))
    add(Entry("degenerate_pole", j("sphere_cap.brep"), "converted", shape=shape))
    # unit mix-ups: a millimetre model read as micrometres, a metre model read as mm
    shape = scaled_punch(1.0e3)
    shape.exportStep(j("enormous.step"))
    add(Entry("enormous", j("enormous.step"), "converted", shape=shape,
              note="models.punch (R20 x 40, nose R5) scaled by 1e3: 40 m tall in mm"))
    shape = scaled_punch(1.0e-3)
    shape.exportBrep(j("tiny.brep"))
    add(Entry("tiny", j("tiny.brep"), "converted", shape=shape,
              note="models.punch scaled by 1e-3: 0.04 units tall (a metre model)"))
    shape = scaled_punch(1.0e-4)
    shape.exportBrep(j("micro.brep"))
    add(Entry("micro", j("micro.brep"), "converted", shape=shape,
              note="models.punch scaled by 1e-4: nose radius 5e-4, still 5000 x OCC's 1e-7"))

    from NagataWB import models
    shape = models.filleted_box()
    shape.exportStep(j("over_cap.step"))
    add(Entry("over_cap", j("over_cap.step"), "error", ("over_cap.step", "cap of 50", "patches"),
              args=("--max-patches", "50"), options={"max_patches": 50}, shape=shape))

    # option errors, on a valid input
    shape = models.cone_frustum()
    shape.exportStep(j("good.step"))
    for name, args, options, words in (
            ("radial_zero", ("--radial", "0"), {"radial_percent": 0.0}, ("radial",)),
            ("radial_negative", ("--radial", "-1"), {"radial_percent": -1.0}, ("radial",)),
            ("radial_nan", ("--radial", "nan"), {"radial_percent": float("nan")}, ("radial",)),
            ("normal_zero", ("--normal", "0"), {"normal_deg": 0.0}, ("normal",)),
            ("normal_negative", ("--normal", "-0.5"), {"normal_deg": -0.5}, ("normal",)),
            ("distance_nan", ("--distance", "nan"), {"distance": float("nan")}, ("distance",)),
            ("distance_inf", ("--distance", "inf"), {"distance": float("inf")}, ("distance",)),
            ("unknown_policy", ("--elements", "hex"), {"elements": "hex"}, ("elements", "hex")),
            ("unknown_format", ("--formats", "json,stl"), {}, ("format", "stl")),
            ("max_patches_zero", ("--max-patches", "0"), {"max_patches": 0}, ("max-patches",)),
            ("time_limit_negative", ("--time-limit", "-5"), {"time_limit": -5.0}, ("time-limit",))):
        add(Entry("option_" + name, j("good.step"), "error", words, args=args, options=options, shape=shape))
    assert tuple(out) == NAMES and all(e.expect == EXPECT[n] for n, e in out.items())
    assert all((e.shape is not None) == (n in SHAPE_ENTRIES) for n, e in out.items())
    return out


def main(argv):
    if len(argv) != 1:
        sys.stderr.write("usage: make_bad_inputs.py DIR\n")
        return 2
    for e in generate(argv[0]).values():
        print("%-28s %-20s %s %s" % (e.name, e.expect, os.path.basename(e.path), " ".join(e.args)))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
