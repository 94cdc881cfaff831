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


# ---------------------------------------------------------------- degenerate geometry
# Models for the cases that break meshers (issue 11, item 3): poles, seams, apexes,
# degenerate edges, tiny edges, slivers, loose faces and non-canonical surface types.

def _one_solid(shape):
    """The solid of a compound that holds exactly one (booleans and chamfers return one)."""
    return shape.Solids[0] if shape.ShapeType == "Compound" and len(shape.Solids) == 1 else shape


def sphere(radius=10.0):
    """A full sphere: one face with a seam edge and a degenerate edge at each pole (u is
    free there, every u maps to the pole point)."""
    _, Part = _fc()
    return _checked(Part.makeSphere(radius), "sphere")


def hemisphere(radius=10.0):
    """A hemisphere solid: a spherical face with one pole (a degenerate edge), a seam from
    the pole to the equator, and the equator disc (a plane bounded by the seamed circle)."""
    V, Part = _fc()
    return _checked(Part.makeSphere(radius, V(0, 0, 0), V(0, 0, 1), 0, 90), "hemisphere")


def bullet(tip="ogive", radius=8.0, length=30.0, nose=14.0):
    """A revolved projectile whose profile touches its axis at the tip (a degenerate edge
    and a pole or apex there), body cylinder and base disc.

    tip="ogive": a tangent ogive, an arc of radius (R^2 + L^2) / (2 R) from the tip to the
    body, tangent to the cylinder: revolving it about an axis the arc's centre is not on
    sweeps a spindle torus (its centre is on the other side of the axis) meeting the axis
    at an angle, so the tip is a cone-like point; OpenCASCADE stores it as a
    SurfaceOfRevolution of the arc, not as a Toroid.
    tip="sphere": a spherical cap at the tip blending into a cone tangent to it, the cone
    meeting the body cylinder at a crease (a pole of a sphere on the axis).
    tip="cone": a plain cone with its apex on the axis (apex, degenerate edge)."""
    V, Part = _fc()
    R, L, N = float(radius), float(length), float(nose)
    tip_z = L + N
    if tip == "ogive":
        rho = (R * R + N * N) / (2.0 * R)
        cx = R - rho                      # arc centre (cx, L): tangent to the body at (R, L)
        ang = math.atan2(N, R - cx)       # angle of the tip point seen from the centre
        mid = (cx + rho * math.cos(0.5 * ang), L + rho * math.sin(0.5 * ang))
        nose_edge = Part.Arc(V(R, 0, L), V(mid[0], 0, mid[1]), V(0, 0, tip_z)).toShape()
    elif tip == "sphere":
        half = math.atan2(R, N)                      # cone semi-angle of a plain cone
        r_cap = 0.3 * R                               # cap tangent to the cone
        d = r_cap / math.sin(half)                    # tip of the cone to the cap's centre
        centre = tip_z - d
        cap_top = centre + r_cap
        touch = (r_cap * math.cos(half), centre + r_cap * math.sin(half))
        mid = 0.5 * (0.5 * math.pi + half)           # halfway from the touch to the top
        m = (r_cap * math.cos(mid), centre + r_cap * math.sin(mid))
        nose_edge = Part.Wire([
            Part.makeLine(V(R, 0, L), V(touch[0], 0, touch[1])),
            Part.Arc(V(touch[0], 0, touch[1]), V(m[0], 0, m[1]), V(0, 0, cap_top)).toShape()])
        tip_z = cap_top
    elif tip == "cone":
        nose_edge = Part.makeLine(V(R, 0, L), V(0, 0, tip_z))
    else:
        raise ValueError("bullet: tip must be ogive, sphere or cone, got %r" % (tip,))
    edges = [Part.makeLine(V(0, 0, 0), V(R, 0, 0)), Part.makeLine(V(R, 0, 0), V(R, 0, L))]
    edges += nose_edge.Edges
    edges.append(Part.makeLine(V(0, 0, tip_z), V(0, 0, 0)))
    profile = Part.Face(Part.Wire(Part.__sortEdges__(edges)))
    solid = profile.revolve(V(0, 0, 0), V(0, 0, 1), 360)
    return _checked(Part.Solid(solid.Shells[0]) if solid.ShapeType != "Solid" else solid,
                    "bullet (%s)" % tip)


def bspline_sphere(radius=10.0, shell=True):
    """A sphere as a single B-spline face (Part.Sphere().toBSpline(), as modellers such as
    Rhino write spheres): a non-periodic B-spline whose first and last pole rows each
    collapse onto a pole point, so the surface normal is not defined by its derivatives
    there; a seam where u = 0 and u = 2 pi meet.  shell=True: the face closed into a
    solid; False: the bare face."""
    _, Part = _fc()
    s = Part.Sphere()
    s.Radius = radius
    face = Part.Face(s.toBSpline())
    if not shell:
        return _checked(face, "bspline_sphere")
    solid = Part.Solid(Part.Shell([face]))
    if solid.Volume < 0:
        solid.reverse()
    return _checked(solid, "bspline_sphere")


def _profile_curve(points):
    V, Part = _fc()
    c = Part.BSplineCurve()
    c.interpolate([V(*p) for p in points])
    return c


def bspline_revolution(angle=360.0):
    """A face of Part.SurfaceOfRevolution of an interpolated B-spline profile about z (a
    vase-like wall between radii 6 and 12 mm, 30 mm high): not a B-spline surface (on
    FreeCAD's evaluation path), with a seam edge when angle is 360."""
    V, Part = _fc()
    curve = _profile_curve([(10, 0, 0), (12, 0, 8), (7, 0, 16), (6, 0, 22), (9, 0, 30)])
    surf = Part.SurfaceOfRevolution(curve, V(0, 0, 0), V(0, 0, 1))
    face = surf.toShape(0.0, math.radians(angle), curve.FirstParameter, curve.LastParameter)
    return _checked(face, "bspline_revolution")


def bspline_extrusion(height=20.0):
    """A face of Part.SurfaceOfExtrusion of an open wavy B-spline curve along a slanted
    direction (a blade-like ruled wall): not a B-spline surface, curved in one direction
    only, with its straight rulings along the extrusion."""
    V, Part = _fc()
    curve = _profile_curve([(0, 0, 0), (10, 6, 0), (20, -3, 0), (30, 4, 0), (40, 0, 0)])
    surf = Part.SurfaceOfExtrusion(curve, V(0.2, 0.1, 1))
    face = surf.toShape(curve.FirstParameter, curve.LastParameter, 0.0, height)
    return _checked(face, "bspline_extrusion")


def bezier_faces(nx=2, ny=2, size=20.0, bump=0.2):
    """nx x ny bicubic Part.BezierSurface patches as loose faces (a compound, no shell):
    neighbouring patches share their boundary poles, so their edges coincide and sewing
    joins them into one open shell; heights of about bump x size."""
    V, Part = _fc()
    n = 3
    X, Y = nx * n + 1, ny * n + 1
    s, t = np.meshgrid(np.linspace(0, 1, X), np.linspace(0, 1, Y), indexing="ij")
    z = bump * size * (np.sin(2.2 * s + 0.5) * np.cos(1.7 * t) + 0.3 * s * t)
    faces = []
    for i in range(nx):
        for j in range(ny):
            poles = [[V(size * (i * n + a) / n, size * (j * n + b) / n, float(z[i * n + a, j * n + b]))
                      for b in range(n + 1)] for a in range(n + 1)]
            surf = Part.BezierSurface()
            surf.increase(n, n)
            for a in range(n + 1):
                for b in range(n + 1):
                    surf.setPole(a + 1, b + 1, poles[a][b])
            faces.append(Part.Face(surf))
    return _checked(Part.Compound(faces), "bezier_faces")


def thread_flank(turns=6, radius=3.0, depth=0.5, pitch=1.0, per_turn=24):
    """One flank of a screw thread as a ruled B-spline face between two interpolated
    helices (radii radius and radius - depth, the inner one half a pitch lower): long
    and narrow in its parameters (turns x 2 pi r by about depth), its turns a pitch
    apart, as thread faces come from build123d and other modellers."""
    V, Part = _fc()

    def helix(r, dz):
        t = np.linspace(0.0, 2.0 * math.pi * turns, per_turn * turns + 1)
        curve = Part.BSplineCurve()
        curve.interpolate([V(r * math.cos(a), r * math.sin(a), pitch * a / (2 * math.pi) + dz) for a in t])
        return curve.toShape()

    face = Part.makeRuledSurface(helix(radius, 0.0), helix(radius - depth, -0.5 * pitch)).Faces[0]
    return _checked(face, "thread_flank")


def tiny_chamfer_box(size=(40.0, 30.0, 20.0), chamfer=0.02):
    """A box whose three edges at one corner are chamfered by `chamfer` (0.02 mm on a
    54 mm part, 4e-4 of its diagonal): three chamfer faces 0.02 mm wide and up to 40 mm
    long (slivers) and, where they meet, a tiny corner triangle whose edges are about
    0.03 mm, shorter than 1e-3 of the part."""
    V, Part = _fc()
    box = Part.makeBox(*size)
    corner = V(*size)
    edges = [e for e in box.Edges if min((v.Point - corner).Length for v in e.Vertexes) < 1e-9]
    return _checked(_one_solid(box.makeChamfer(chamfer, edges)), "tiny_chamfer_box")


def sliver_step(size=(40.0, 30.0, 10.0), step=0.05):
    """Two boxes fused with a step of `step` between their tops (a half-length box 0.05 mm
    higher): the step face is 0.05 x 30 mm (aspect 600), a thin sliver between two large
    planes, with two 0.05 mm edges."""
    V, Part = _fc()
    lx, ly, lz = size
    a = Part.makeBox(lx, ly, lz)
    b = Part.makeBox(0.5 * lx, ly, lz + step)
    return _checked(_one_solid(a.fuse(b).removeSplitter()), "sliver_step")


def loose_faces_sewable(shift=None):
    """The 5 faces of a chamfered cylinder (models.chamfered_cylinder) as loose copies in a
    compound, the top disc moved along z by `shift` (default 1e-6 of the diagonal, a tenth
    of the default sewing tolerance): no shell, no solid, edges that coincide only within
    tolerance; sewing rebuilds the closed solid."""
    V, Part = _fc()
    solid = chamfered_cylinder()
    d = 1e-6 * solid.BoundBox.DiagonalLength if shift is None else shift
    faces = [f.copy() for f in solid.Faces]
    top = max(range(len(faces)), key=lambda k: faces[k].BoundBox.ZMin)
    faces[top].translate(V(0, 0, d))
    return _checked(Part.Compound(faces), "loose_faces_sewable")


def loose_faces_gap(gap=0.5):
    """An open box of 5 loose faces (40 x 30 x 20, no top) whose +x wall is moved out by
    `gap` (0.5 mm, 1e-2 of the diagonal, 1000 times the default sewing tolerance): the
    other 4 faces sew into an open shell, the moved wall cannot be sewn and stays a
    loose face with all 4 edges free."""
    V, Part = _fc()
    box = Part.makeBox(40.0, 30.0, 20.0)
    faces = [f.copy() for f in box.Faces if f.BoundBox.ZMin < 20.0 - 1e-9]
    for f in faces:
        if f.BoundBox.XMin > 40.0 - 1e-9:
            f.translate(V(gap, 0, 0))
    return _checked(Part.Compound(faces), "loose_faces_gap")


def slit_plate(size=10.0, slit=4.0):
    """A square face with a slit: an inner wire of one open edge (a crack), which
    OpenCASCADE cannot put in order (gmsh's crack1.brep has such a face)."""
    V, Part = _fc()
    face = Part.makePlane(size, size)
    cut = Part.makeLine(V(0.5 * (size - slit), 0.5 * size, 0), V(0.5 * (size + slit), 0.5 * size, 0))
    return _checked(face.generalFuse([cut])[0], "slit_plate")


def edge_off_face(lift=0.05, bump=3.0, size=40.0):
    """A free-form face (a B-spline saddle of `size`, `bump` high) whose boundary leaves
    its surface: two of its four edges rise linearly to `lift` off the surface at one
    corner (0.05 mm on 40 mm), and the face's tolerance is raised to make it valid, as
    files written with a loose tolerance are (gmsh_capot.brep's edges lie up to 0.06 mm
    off its Bezier faces)."""
    V, Part = _fc()
    surface = Part.BSplineSurface()
    half = 0.5 * size
    surface.interpolate([[V(half * i, half * j, bump * ((i - 1) ** 2 - 0.5 * (j - 1) ** 2))
                          for j in range(3)] for i in range(3)])
    corners = [surface.value(u, v) for u, v in ((0.05, 0.05), (0.95, 0.05), (0.95, 0.95), (0.05, 0.95))]
    up = surface.normal(0.95, 0.95) * lift
    edges = []
    for k in range(4):
        a, b = corners[k], corners[(k + 1) % 4]
        points = []
        for i in range(21):
            t = i / 20.0
            x = a * (1 - t) + b * t
            x = surface.value(*surface.parameter(x))
            if k in (1, 2):               # the two edges at corner 2 rise towards it
                x = x + up * (t if k == 1 else 1 - t)
            points.append(x)
        curve = Part.BSplineCurve()
        curve.interpolate(points)
        edges.append(curve.toShape())
    wire = Part.Wire(edges)
    face = Part.Face(surface, wire)
    if face.Area < 1e-9 * size * size:
        face = Part.Face(surface, wire.reversed())
    face.validate()
    face.fixTolerance(1.5 * lift)
    return _checked(face, "edge_off_face")


def wall_on_gapped_floor(gap=0.3, height=20.0):
    """A wavy wall (Part.SurfaceOfExtrusion of a B-spline along z, as
    models.bspline_extrusion) standing on a plane floor, their shared edge the wall's
    profile moved across in the floor's plane by up to `gap` (0.3 mm) midway, by nothing
    at its ends: on the floor, off the wall, within the tolerance the wall's edges are
    given (as the blade of gmsh_mesh_T106_V3.step stands up to 0.73 mm off its end
    walls)."""
    V, Part = _fc()
    curve = _profile_curve([(0, 0, 0), (10, 6, 0), (14, 7, 0), (16, 4, 0), (20, -3, 0), (30, 4, 0), (40, 0, 0)])
    surface = Part.SurfaceOfExtrusion(curve, V(0, 0, 1))
    t0, t1 = curve.FirstParameter, curve.LastParameter
    moved = Part.BSplineCurve()
    moved.interpolate([curve.value(t0 + (t1 - t0) * k / 60.0) + V(0, gap * math.sin(math.pi * k / 60.0), 0)
                       for k in range(61)])
    top = curve.copy()
    top.translate(V(0, 0, height))
    bottom = moved.toShape()
    a, b = curve.value(t0), curve.value(t1)
    wall = Part.Face(surface, Part.Wire([bottom, Part.makeLine(b, b + V(0, 0, height)),
                                         top.toShape().reversed(), Part.makeLine(a + V(0, 0, height), a)]))
    wall.validate()
    wall.fixTolerance(1.5 * gap)
    corners = [b, V(b.x, -20, 0), V(a.x, -20, 0), a]
    floor = Part.Face(Part.Wire([bottom] + [Part.makeLine(corners[k], corners[k + 1]) for k in range(3)]))
    return _checked(Part.Compound([wall, floor]), "wall_on_gapped_floor")


def sphere_seam_hole(radius=10.0, hole=0.25, latitude=45.0, offset=0.96):
    """A sphere with a blind radial hole (a cylinder from the centre out, of angular radius
    `hole` in radians) whose centre lies `offset` x its radius east of the seam: the hole's
    outline crosses the seam nearly along it, 18 deg off at both crossings, and the
    sphere face keeps both poles (occt_Ball.brep's sphere has such a hole). The outline
    runs straight on through the crossings, so the face's corners there are 180 deg
    wide: no cusps, although seam and outline leave them 18 deg apart."""
    V, Part = _fc()
    lat = math.radians(latitude)
    lon = offset * hole / math.cos(lat)
    axis = V(math.cos(lat) * math.cos(lon), math.cos(lat) * math.sin(lon), math.sin(lat))
    tool = Part.makeCylinder(radius * math.sin(hole), 2 * radius, V(0, 0, 0), axis)
    return _checked(_one_solid(Part.makeSphere(radius).cut(tool)), "sphere_seam_hole")


def half_cylinder_boss(length=40.0, width=20.0, thickness=5.0, radius=1.6):
    """A plate with a half-cylinder boss across it (a bead of radius `radius`): the
    cylinder face has six edges (its arcs split at the seam), so it is no four-sided
    grid, though its rule is a few quads along the whole bead."""
    V, Part = _fc()
    plate = Part.makeBox(length, width, thickness)
    bead = Part.makeCylinder(radius, width, V(0.5 * length, 0, thickness), V(0, 1, 0))
    return _checked(_one_solid(plate.fuse(bead).removeSplitter()), "half_cylinder_boss")


def cylinder_with_hole(radius=10.0, height=20.0, hole=2.0):
    """A solid cylinder drilled through across its axis: its side face has two holes."""
    V, Part = _fc()
    body = Part.makeCylinder(radius, height)
    drill = Part.makeCylinder(hole, 3 * radius, V(0, -1.5 * radius, 0.5 * height), V(0, 1, 0))
    return _checked(_one_solid(body.cut(drill)), "cylinder_with_hole")


def fillet_chain(length=60.0, width=40.0, height=20.0, corner=6.0, edge=2.5):
    """A block with rounded vertical corners whose top edges are filleted all round: a
    chain of cylinders and tori (where the top fillet turns round a corner) between
    planes."""
    _, Part = _fc()
    block = Part.makeBox(length, width, height)
    block = block.makeFillet(corner, [e for e in block.Edges
                                      if abs(e.Vertexes[0].Point.z - e.Vertexes[-1].Point.z) > 0.5 * height])
    top = [e for e in block.Edges if all(abs(v.Point.z - height) < 1e-6 for v in e.Vertexes)]
    return _checked(block.makeFillet(edge, top), "fillet_chain")


def trimmed_bspline(size=50.0, bump=0.06, radius=18.0):
    """A B-spline sheet (bspline_sheet) trimmed to a circular outline (its common with a
    cylinder across it): one free-form face bounded by two B-spline edges."""
    V, Part = _fc()
    sheet = bspline_sheet(length=size, width=size, bump=bump)
    drum = Part.makeCylinder(radius, 200.0, V(0.5 * size, 0.5 * size, -100.0), V(0, 0, 1))
    return _checked(sheet.common(drum).Faces[0], "trimmed_bspline")


def tapered_trough(length=80.0, width=20.0, depth=6.0, taper=0.5, points=9):
    """A free-form face curved across and nearly straight along: a B-spline trough
    (heights depth (1 - (2 y / width - 1)^2) grown by `taper` along its length), which no
    canonical surface fits and no sweep makes (its section changes along it).  Its
    curvature asks for short elements across it and long ones along it."""
    V, Part = _fc()
    n = int(points)
    grid = [[V(length * i / (n - 1), width * j / (n - 1),
               depth * (1.0 + taper * i / (n - 1)) * (1.0 - (2.0 * j / (n - 1) - 1.0) ** 2))
             for j in range(n)] for i in range(n)]
    surface = Part.BSplineSurface()
    surface.interpolate(grid)
    return _checked(Part.Face(surface), "tapered_trough")


def nurbs_cylinder(radius=5.0, height=12.0):
    """A cylinder whose side is stored as a B-spline (toNurbs): recognised by fitting."""
    _, Part = _fc()
    return _checked(Part.makeCylinder(radius, height).toNurbs(), "nurbs_cylinder")


DEGENERATE = {
    "sphere": sphere,
    "sphere_seam_hole": sphere_seam_hole,
    "hemisphere": hemisphere,
    "bullet_ogive": lambda: bullet("ogive"),
    "bullet_sphere": lambda: bullet("sphere"),
    "bullet_cone": lambda: bullet("cone"),
    "bspline_sphere": bspline_sphere,
    "bspline_revolution": bspline_revolution,
    "bspline_extrusion": bspline_extrusion,
    "bezier_faces": bezier_faces,
    "thread_flank": thread_flank,
    "tiny_chamfer_box": tiny_chamfer_box,
    "sliver_step": sliver_step,
    "loose_faces_sewable": loose_faces_sewable,
    "loose_faces_gap": loose_faces_gap,
    "slit_plate": slit_plate,
    "edge_off_face": edge_off_face,
    "wall_on_gapped_floor": wall_on_gapped_floor,
}
