# SPDX-License-Identifier: LGPL-2.1-or-later
"""Generated tool models (Part API, no GUI) with known faces, for tests and samples.

Every builder returns a valid Part.Shape; `SAMPLES` maps a name to (builder, expected face
counts per kind) with the counts that follow from the construction (a box with all edges
filleted has 6 planes, 12 cylinders and 8 corner spheres, and so on).  `random_solid(rng)`
draws random combinations of fillets, chamfers, holes, revolved profiles and cross-shaped
punches for property tests.
"""
import math

import numpy as np

from NagataWB.cadinput.cad import import_freecad


def _fc():
    FreeCAD, Part = import_freecad()
    return FreeCAD.Vector, Part


def _circle_edges(shape, radius=None, z=None, tol=1e-7):
    """Circular edges of a shape, optionally with a given radius and centre height."""
    out = []
    for edge in shape.Edges:
        curve = edge.Curve if not edge.Degenerated else None
        if type(curve).__name__ != "Circle":
            continue
        if radius is not None and abs(curve.Radius - radius) > tol:
            continue
        if z is not None and abs(curve.Center.z - z) > tol:
            continue
        out.append(edge)
    return out


def _checked(shape, what):
    if shape.isNull() or not shape.isValid():
        raise RuntimeError(f"{what}: OpenCASCADE built an invalid shape")
    return shape


def filleted_box(length=40.0, width=30.0, height=20.0, radius=4.0):
    """Box with every edge filleted: 6 planes, 12 quarter cylinders, 8 corner octant spheres."""
    _, Part = _fc()
    box = Part.makeBox(length, width, height)
    return _checked(box.makeFillet(radius, box.Edges), "filleted_box")


def chamfered_cylinder(radius=10.0, height=20.0, chamfer=2.0):
    """Cylinder with both rims chamfered at 45 degrees: 2 planes, 1 cylinder, 2 cones
    (|semi-angle| = pi/4, radii radius - chamfer .. radius)."""
    _, Part = _fc()
    cyl = Part.makeCylinder(radius, height)
    return _checked(cyl.makeChamfer(chamfer, _circle_edges(cyl, radius)), "chamfered_cylinder")


def punch(radius=20.0, nose_radius=5.0, height=40.0):
    """Cylindrical punch with a nose radius: bottom plane (disc of radius radius -
    nose_radius), torus (major radius - nose_radius, minor nose_radius, quarter tube on
    the elliptic side), cylinder, top plane."""
    _, Part = _fc()
    cyl = Part.makeCylinder(radius, height)
    return _checked(cyl.makeFillet(nose_radius, _circle_edges(cyl, radius, z=0.0)), "punch")


def die(hole_radius=22.0, entry_radius=6.0, outer_radius=50.0, thickness=30.0):
    """Die ring with a rounded entry: 2 planes, torus (major hole + entry, minor entry,
    quarter tube on the hyperbolic side), inner hole cylinder (normals towards the axis),
    outer cylinder."""
    _, Part = _fc()
    ring = Part.makeCylinder(outer_radius, thickness).cut(Part.makeCylinder(hole_radius, thickness))
    edges = _circle_edges(ring, hole_radius, z=thickness)
    return _checked(ring.makeFillet(entry_radius, edges), "die")


def cross_punch(arm=60.0, width=20.0, height=30.0, corner_radius=4.0, edge_radius=3.0):
    """Cross-shaped punch: vertical edges filleted (8 convex, 4 concave cylinders), then
    the bottom outline filleted (12 straight-edge cylinders, 12 corner tori): 14 planes,
    24 cylinders, 12 tori.  Needs edge_radius < corner_radius."""
    Vector, Part = _fc()
    a = Part.makeBox(arm, width, height, Vector(-arm / 2, -width / 2, 0))
    b = Part.makeBox(width, arm, height, Vector(-width / 2, -arm / 2, 0))
    cross = a.fuse(b).removeSplitter()
    vertical = [e for e in cross.Edges
                if abs(abs(e.tangentAt(e.FirstParameter).z) - 1.0) < 1e-9]
    rounded = cross.makeFillet(corner_radius, vertical)
    bottom = [e for e in rounded.Edges if abs(e.BoundBox.ZMax) < 1e-9]
    return _checked(rounded.makeFillet(edge_radius, bottom), "cross_punch")


def plate_with_holes(length=80.0, width=50.0, thickness=10.0,
                     holes=((20.0, 25.0, 6.0), (55.0, 20.0, 4.0), (60.0, 36.0, 3.0))):
    """Plate with through holes (x, y, radius): 6 planes, one full inner cylinder per hole."""
    Vector, Part = _fc()
    plate = Part.makeBox(length, width, thickness)
    for x, y, r in holes:
        plate = plate.cut(Part.makeCylinder(r, thickness, Vector(x, y, 0)))
    return _checked(plate, "plate_with_holes")


def sphere_indenter_quarter(radius=10.0, shank_length=20.0):
    """Quarter (90 degree) model of a hemispherical indenter, tip at the origin, axis +z:
    a sphere octant, a quarter cylinder, the top quarter disc and two symmetry planes."""
    Vector, Part = _fc()
    r, s = radius, radius * math.sqrt(0.5)
    profile = Part.Wire([
        Part.Arc(Vector(0, 0, 0), Vector(s, 0, r - s), Vector(r, 0, r)).toShape(),
        Part.makeLine(Vector(r, 0, r), Vector(r, 0, r + shank_length)),
        Part.makeLine(Vector(r, 0, r + shank_length), Vector(0, 0, r + shank_length)),
        Part.makeLine(Vector(0, 0, r + shank_length), Vector(0, 0, 0))])
    solid = Part.Face(profile).revolve(Vector(0, 0, 0), Vector(0, 0, 1), 90)
    return _checked(solid, "sphere_indenter_quarter")


def cone_frustum(radius1=20.0, radius2=10.0, height=15.0):
    """Cone frustum: 2 planes and one full cone with semi-angle atan((r2 - r1) / h)."""
    _, Part = _fc()
    return _checked(Part.makeCone(radius1, radius2, height), "cone_frustum")


def torus(major_radius=20.0, minor_radius=5.0):
    """A full torus: one face, toroidal and poloidal spans 2 pi."""
    _, Part = _fc()
    return _checked(Part.makeTorus(major_radius, minor_radius), "torus")


def chamfered_hex_nut(circumradius=16.0, height=10.0, chamfer_deg=30.0):
    """A hexagonal prism whose top is chamfered by a cone touching the across-flats circle:
    6 lune-shaped cone faces, each with two cusp corners (its arc and its side leave
    tangentially), as on real nuts and hexagon-headed punches."""
    V, Part = _fc()
    pts = [V(circumradius * math.cos(math.radians(60 * k)),
             circumradius * math.sin(math.radians(60 * k)), 0) for k in range(7)]
    prism = Part.Face(Part.makePolygon(pts)).extrude(V(0, 0, height))
    flats = circumradius * math.cos(math.radians(30))
    outer = circumradius + 4.0                      # beyond the corners
    drop = (outer - flats) * math.tan(math.radians(chamfer_deg))
    cone = Part.makeCone(outer, flats, drop, V(0, 0, height - drop))
    body = cone.fuse(Part.makeCylinder(2 * outer, height - drop))
    return _checked(prism.common(body).removeSplitter(), "chamfered hex nut")


def bspline_sheet(length=100.0, width=60.0, bump=0.12, seed=None, points=5):
    """A single free-form face: the B-spline surface OCC interpolates through a points x
    points grid over length x width, heights of about bump times the longer side.  Without
    a seed the heights are a fixed pattern (a hump near one corner, a dip near the middle
    of the opposite side, a flat strip), so the curvature varies over the face; with one,
    they are drawn at random in [-bump, bump] times the longer side."""
    V, Part = _fc()
    n = int(points)
    if n < 4:
        raise ValueError("bspline_sheet: points must be at least 4, got %r" % points)
    size = max(length, width)
    if seed is None:
        s, t = np.meshgrid(np.linspace(0.0, 1.0, n), np.linspace(0.0, 1.0, n), indexing="ij")
        z = (np.exp(-((s - 0.25) ** 2 + (t - 0.3) ** 2) / 0.04)
             - 0.8 * np.exp(-((s - 0.75) ** 2 + (t - 0.7) ** 2) / 0.03) * (t > 0.2))
        z = bump * size * z
    else:
        z = np.random.default_rng(seed).uniform(-bump, bump, (n, n)) * size
    grid = [[V(length * i / (n - 1), width * j / (n - 1), float(z[i, j])) for j in range(n)]
            for i in range(n)]
    surface = Part.BSplineSurface()
    surface.interpolate(grid)
    return _checked(Part.Face(surface), "bspline_sheet")


SAMPLES = {
    "filleted_box": (filleted_box, {"plane": 6, "cylinder": 12, "sphere": 8}),
    "chamfered_cylinder": (chamfered_cylinder, {"plane": 2, "cylinder": 1, "cone": 2}),
    "punch": (punch, {"plane": 2, "cylinder": 1, "torus": 1}),
    "die": (die, {"plane": 2, "cylinder": 2, "torus": 1}),
    "cross_punch": (cross_punch, {"plane": 14, "cylinder": 24, "torus": 12}),
    "plate_with_holes": (plate_with_holes, {"plane": 6, "cylinder": 3}),
    "sphere_indenter_quarter": (sphere_indenter_quarter, {"plane": 3, "cylinder": 1, "sphere": 1}),
    "cone_frustum": (cone_frustum, {"plane": 2, "cone": 1}),
    "torus": (torus, {"torus": 1}),
}


# ---------------------------------------------------------------- random solids

def _rng(rng):
    if isinstance(rng, np.random.Generator):
        return rng
    return np.random.default_rng(rng)


def _random_box_part(g):
    Vector, Part = _fc()
    lx, ly, lz = g.uniform(20.0, 80.0, size=3)
    shape = Part.makeBox(lx, ly, lz)
    recipe = {"base": "box", "size": [lx, ly, lz]}
    # through holes along z, kept apart from each other and from the sides
    n_holes = int(g.integers(0, 3))
    holes = []
    for _ in range(n_holes):
        r = g.uniform(1.0, 0.15 * min(lx, ly))
        x, y = g.uniform(r + 0.2 * lx, lx - r - 0.2 * lx), g.uniform(r + 0.2 * ly, ly - r - 0.2 * ly)
        if all(math.hypot(x - hx, y - hy) > r + hr + 2.0 for hx, hy, hr in holes):
            holes.append((x, y, r))
            shape = shape.cut(Part.makeCylinder(r, lz, Vector(x, y, 0)))
    recipe["holes"] = holes
    limit = 0.2 * min(lx, ly, lz)
    outer = [e for e in shape.Edges if type(e.Curve).__name__ == "Line"]
    edges = [e for e in outer if g.random() < 0.6]
    if edges:
        size = g.uniform(0.5, limit)
        if g.random() < 0.5:
            shape = shape.makeFillet(size, edges)
            recipe["fillet"] = size
        else:
            shape = shape.makeChamfer(size, edges)
            recipe["chamfer"] = size
    recipe["n_edges"] = len(edges)
    return shape, recipe


def _random_revolved_part(g):
    _, Part = _fc()
    r = g.uniform(5.0, 40.0)
    h = g.uniform(5.0, 60.0)
    shape = Part.makeCylinder(r, h)
    recipe = {"base": "cylinder", "radius": r, "height": h}
    for z, tag in ((0.0, "bottom"), (h, "top")):
        choice = g.random()
        edges = _circle_edges(shape, r, z=z)
        size = g.uniform(0.2, 0.4) * min(r, h)
        if choice < 0.4:
            shape = shape.makeFillet(size, edges)
            recipe[tag] = ("fillet", size)
        elif choice < 0.7:
            shape = shape.makeChamfer(size, edges)
            recipe[tag] = ("chamfer", size)
    return shape, recipe


def _random_cross_part(g):
    width = g.uniform(10.0, 30.0)
    arm = width * g.uniform(2.2, 4.0)
    height = g.uniform(10.0, 40.0)
    corner = g.uniform(0.15, 0.35) * width
    edge = g.uniform(0.2, 0.8) * corner
    recipe = {"base": "cross", "arm": arm, "width": width, "height": height,
              "corner_radius": corner, "edge_radius": edge}
    return cross_punch(arm, width, height, corner, edge), recipe


def _random_tool_part(g):
    recipe = {"base": "tool"}
    if g.random() < 0.5:
        radius = g.uniform(10.0, 40.0)
        nose = g.uniform(0.1, 0.4) * radius
        recipe.update(kind="punch", radius=radius, nose_radius=nose)
        return punch(radius, nose, g.uniform(1.2, 3.0) * nose + 10.0), recipe
    hole = g.uniform(10.0, 40.0)
    entry = g.uniform(0.1, 0.3) * hole
    outer = hole + entry + g.uniform(5.0, 30.0)
    recipe.update(kind="die", hole_radius=hole, entry_radius=entry, outer_radius=outer)
    return die(hole, entry, outer, entry + g.uniform(5.0, 30.0)), recipe


def random_solid(rng, describe=False, attempts=20):
    """A random valid solid from `rng` (an int seed or a numpy Generator): a box with holes
    and random fillets or chamfers, a cylinder with filleted/chamfered rims, a punch or die
    profile, or a cross-shaped punch.  Draws again when OpenCASCADE fails or builds an
    invalid shape.  With describe=True returns (shape, recipe)."""
    g = _rng(rng)
    builders = (_random_box_part, _random_revolved_part, _random_cross_part, _random_tool_part)
    failures = []
    for _ in range(attempts):
        build = builders[int(g.integers(len(builders)))]
        try:
            shape, recipe = build(g)
        except Exception as exc:  # OCC fillet/boolean failure: draw again
            failures.append(f"{build.__name__}: {exc}")
            continue
        if not shape.isNull() and shape.isValid() and shape.Solids and shape.Faces:
            return (shape, recipe) if describe else shape
        failures.append(f"{build.__name__}: invalid shape")
    raise RuntimeError(f"random_solid: no valid shape in {attempts} draws ({failures[-1]})")
