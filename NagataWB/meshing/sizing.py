# SPDX-License-Identifier: LGPL-2.1-or-later
"""Face sizing by the core rules, turned into node counts per CAD edge (pipeline stage 3).

The rules (core.rules) give element counts per direction for a face's measured extents.
Those become a largest element step per direction of the face's natural coordinates
(azimuth and axial length on a cylinder, azimuth and slant length on a cone, toroidal
and poloidal angle on a torus, great-circle angle on a sphere, length on planes and
free-form faces); every CAD edge of the face then asks for enough elements that no
step along it exceeds those, measured on the edge itself, so any edge shape (arcs,
generators, helices, trimmed boundaries) is sized by what it spans.
"""
import math

import numpy as np

from core import rules
from core.surfaces import Cone, Cylinder, Sphere, Torus

EDGE_SAMPLES = 33
CURVE_SAMPLES = 257            # curvature samples along a sharp edge (_largest_curvature)
SPIKE_SHARE = 0.01             # its most curved share of the length not counted


def _frame(axis):
    a = np.asarray(axis, float)
    helper = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(a, helper)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(a, e1)


def natural_coordinates(surface, points):
    """Per-kind coordinates whose steps the rules bound: dict name -> (n,) arrays."""
    p = np.asarray(points, float)
    if isinstance(surface, Sphere):
        return {"arc": p - surface.center}  # vectors: measured as angles by _extent
    if isinstance(surface, (Cylinder, Cone, Torus)):
        rel = p - surface.center
        e1, e2 = _frame(surface.axis)
        theta = np.unwrap(np.arctan2(rel @ e2, rel @ e1))
        z = rel @ surface.axis
        rho = np.linalg.norm(rel - np.outer(z, surface.axis), axis=1)
        if isinstance(surface, Cylinder):
            return {"circumferential": theta, "axial": z}
        if isinstance(surface, Cone):
            return {"circumferential": theta, "axial": z / math.cos(surface.semi_angle)}
        return {"toroidal": theta, "poloidal": np.unwrap(np.arctan2(z, rho - surface.major_radius))}
    return {"length": p}


def _extent(name, values):
    """Total variation along a polyline of samples (angles for 'arc', lengths for 'length')."""
    if name == "arc":
        u = values / np.linalg.norm(values, axis=1, keepdims=True)
        dots = np.clip(np.einsum("ij,ij->i", u[1:], u[:-1]), -1.0, 1.0)
        return float(np.arccos(dots).sum())
    if name == "length":
        return float(np.linalg.norm(np.diff(values, axis=0), axis=1).sum())
    return float(np.abs(np.diff(values)).sum())


def edge_points(edge, n=EDGE_SAMPLES):
    return np.array([(p.x, p.y, p.z) for p in edge.discretize(n)])


def face_steps(info, sizing):
    """Largest step per natural direction for a face: {name: step}. A direction the rule
    leaves free (one element suffices) gets an infinite step."""
    ext = info.extents
    counts = sizing.counts
    kind = info.kind
    if kind == "cylinder" or kind == "cone":
        length = ext.get("length", ext.get("slant_length"))
        return {"circumferential": ext["angle"] / counts["circumferential"],
                "axial": length / counts["axial"]}
    if kind == "torus":
        return {"toroidal": ext["toroidal_angle"] / counts["toroidal"],
                "poloidal": abs(ext["poloidal_v1"] - ext["poloidal_v0"]) / counts["poloidal"]}
    if kind == "sphere":
        return {"arc": sizing.step}
    if kind == "freeform" and "u_span" in ext:
        # steps in the face's own parameters: the curvature law sizes u and v apart
        return {"u": ext["u_span"] / counts["u"], "v": ext["v_span"] / counts["v"]}
    return {"length": sizing.step}


def face_parameters(face, points, reference=None, polyline=True):
    """(u, v) of points on a face, continuous along the polyline of points (unless
    polyline is False); reference: the face's numpy verify.FaceReference, if it has one
    (OCC's Surface.parameter took 8.5 s of the 21 s planning of gmsh_Top.brep, 30 875
    points)."""
    S = face.Surface
    if reference is not None:
        u, v = reference.foot(np.asarray(points, float).reshape(-1, 3))[:2]
        uv = np.column_stack([u, v])
    else:
        import FreeCAD
        uv = np.array([S.parameter(FreeCAD.Vector(*p)) for p in points]).reshape(-1, 2)
    if polyline and S.isUPeriodic():
        uv[:, 0] = np.unwrap(uv[:, 0], period=S.UPeriod())
    if polyline and S.isVPeriodic():
        uv[:, 1] = np.unwrap(uv[:, 1], period=S.VPeriod())
    return uv


def edge_request(info, steps, points, uv=None):
    """Elements an edge (its sample points; on a free-form face also their (u, v))
    needs on a face with the given steps."""
    if info.surface is not None:
        coords = natural_coordinates(info.surface, points)
    elif "u" in steps and uv is not None:
        coords = {"u": uv[:, 0], "v": uv[:, 1]}
    else:
        coords = {"length": points}
    n = 1
    for name, values in coords.items():
        step = steps.get(name, math.inf)
        if step and math.isfinite(step):
            n = max(n, int(math.ceil(_extent(name, values) / step - 1e-9)))
    return n


def size_face(info, options):
    """Call the core rule for one recognised face."""
    return rules.size_face(info.kind, info.extents, radial_percent=options.radial_percent,
                           distance=options.distance, normal_deg=options.normal_deg,
                           elements=options.elements, max_aspect=options.max_aspect)


def face_element_size(info, steps):
    """Target element length for a face the mesher cannot grid (unstructured): the
    smallest step turned into a length on the face (arc steps times their radius)."""
    ext = info.extents
    kind = info.kind
    lengths = []
    if kind == "cylinder":
        lengths = [ext["radius"] * steps["circumferential"], steps["axial"]]
    elif kind == "cone":
        lengths = [max(ext["radius_max"], 1e-300) * steps["circumferential"], steps["axial"]]
    elif kind == "torus":
        outer = abs(ext["major_radius"]) + ext["minor_radius"]
        lengths = [outer * steps["toroidal"], ext["minor_radius"] * steps["poloidal"]]
    elif kind == "sphere":
        lengths = [ext["radius"] * steps["arc"]] if steps.get("arc") else []
    elif "u" in steps:
        # parameter steps of a free-form face as lengths along its longest iso-lines
        lengths = [ext["u_length"] * steps["u"] / ext["u_span"] if ext["u_span"] > 0 else None,
                   ext["v_length"] * steps["v"] / ext["v_span"] if ext["v_span"] > 0 else None]
    else:
        lengths = [steps["length"]] if steps.get("length") else []
    lengths = [v for v in lengths if v and math.isfinite(v) and v > 0]
    return min(lengths) if lengths else None


# the face's own surface types whose (u, v) are the natural coordinates of its kind
# (angle and axial or slant length, toroidal and poloidal angle)
_NATIVE = {"cylinder": ("Cylinder", "circumferential", "axial"),
           "cone": ("Cone", "circumferential", "axial"),
           "torus": ("Toroid", "toroidal", "poloidal")}


def has_rule_metric(face, info, steps):
    """Whether a curved face can be meshed freely by its rule's metric (rule_metric): its
    own (u, v) are its kind's natural coordinates (not a B-spline recognised as a
    cylinder) and the steps are finite.  The steps are the rule's own, for triangles too:
    long along a cylinder's generators they are as good as its quads (the seed's triangle
    normal error tends to the quad value as the aspect grows, 2.2.1)."""
    native = _NATIVE.get(info.kind)
    if native is None or type(face.Surface).__name__ != native[0]:
        return False
    if info.kind == "torus":
        # one scale of the toroidal angle fits the face's circles only where they are of
        # about one width: a thread root of occt_screw.step (circles 1.2 to 10 wide)
        # came out 8 to 1 anisotropic at its narrow end and missed by 0.42 deg
        narrow, wide = toroidal_radius_range(info.extents)
        if not narrow > 0 or wide > TORUS_METRIC_SPREAD * narrow:
            return False
    return all(h and math.isfinite(h) and h > 0 for h in (steps.get(native[1]), steps.get(native[2])))


def isotropic_steps(info, steps):
    """The rule's steps capped so that its element is no longer in 3D across the circle
    law's direction than along it (aspect one): the layout of a face whose boundary is
    too fine for the rule's anisotropy (see rule_metric)."""
    native = _NATIVE[info.kind]
    out = dict(steps)
    length = _metric_length(info, steps)
    if info.kind == "torus":
        # the toroidal angle's length is longest on the outer equator
        ext = info.extents
        out[native[1]] = min(out[native[1]], length / (abs(ext["major_radius"]) + ext["minor_radius"]))
    else:
        out[native[2]] = min(out[native[2]], length)      # (length per unit v is 1)
    return out


# the seed's triangle rule holds down to an aspect (across / along) of 0.5 (2.2.1)
TRIANGLE_MIN_ASPECT = 0.5


def triangle_steps(info, steps):
    """The rule's steps for triangles laid out in its metric: the step along the circle
    law's direction no longer than the element across allows at TRIANGLE_MIN_ASPECT, the
    element across being the rule's step or the face's own extent that way, if less (a
    thin band).  Tori keep theirs (both their directions are curved)."""
    if info.kind == "torus":
        return dict(steps)
    native = _NATIVE[info.kind]
    ext = info.extents
    across = min(steps[native[2]], ext.get("length", ext.get("slant_length", math.inf)))
    out = dict(steps)
    out[native[1]] = min(out[native[1]], across / TRIANGLE_MIN_ASPECT / _circle_radius(info))
    return out


# a torus face is laid out in its rule's metric only where its widest toroidal circle is
# at most this many times its narrowest (has_rule_metric)
TORUS_METRIC_SPREAD = 2.0


def toroidal_radius_range(ext):
    """(narrowest, widest) radius of a torus face's toroidal circles (extents ext): |R +
    r cos v| over its poloidal range, v from the outer equator (the widest |R| + r where
    the range holds the outer equator).  A spindle torus's inner part is far narrower: a
    thread root of occt_screw.step, R 8.25 and r 54.9, has circles 1.2 to 10 wide,
    where |R| + r is 63."""
    R, r = ext["major_radius"], ext["minor_radius"]
    v0, v1 = ext.get("poloidal_v0"), ext.get("poloidal_v1")
    if v0 is None or v1 is None or not (math.isfinite(v0) and math.isfinite(v1)) or v1 - v0 >= 2 * math.pi:
        return (0.0 if abs(R) <= r else abs(R) - r), abs(R) + r
    vs = [v0, v1] + [k * math.pi for k in range(math.ceil(v0 / math.pi), math.floor(v1 / math.pi) + 1)]
    rho = [R + r * math.cos(v) for v in vs]
    # (a face whose circles pass through the axis has a narrowest of 0)
    crosses = abs(R) <= r and any(a * b <= 0 for a in rho for b in rho)
    # the extremes of R + r cos v lie at the range's ends or at multiples of pi
    narrow = 0.0 if crosses else min(abs(x) for x in rho)
    return narrow, max(abs(x) for x in rho)


def _circle_radius(info):
    """The radius of the circles the rule's circle law sizes (a cone's largest)."""
    ext = info.extents
    if info.kind == "torus":
        return ext["minor_radius"]
    return ext["radius"] if info.kind == "cylinder" else max(ext["radius_max"], 1e-300)


def _metric_length(info, steps):
    """The rule's element length across the circle law's direction (see rule_metric)."""
    step = steps["poloidal"] if info.kind == "torus" else steps["circumferential"]
    return _circle_radius(info) * step


def metric_span(info, steps, points):
    """How many of the rule's elements a polyline of points on the face spans in its
    metric (rule_metric): its length with each natural coordinate in units of its step."""
    native = _NATIVE[info.kind]
    coords = natural_coordinates(info.surface, points)
    du = np.diff(coords[native[1]]) / steps[native[1]]
    dv = np.diff(coords[native[2]]) / steps[native[2]]
    return float(np.hypot(du, dv).sum())


def rule_metric(face, info, steps):
    """(su, sv, length) for meshing a curved face of any outline by its rule, given its
    has_rule_metric: in the plane (su u, sv v) of the face's own parameters the rule's
    element is a square of side `length`, so that a unit isotropic mesh of that plane
    (size `length`) is the rule's layout, anisotropic where the rule is (one element
    along a cylinder's whole length)."""
    native = _NATIVE[info.kind]
    length = _metric_length(info, steps)
    return length / steps[native[1]], length / steps[native[2]], length


def face_normals_at(face, info, points, reference=None):
    """Oriented normals of a face at points on it (its boundary, say); NaN where the
    face has none.  reference: the face's verify.FaceReference on the numpy path, if
    the caller keeps one (all the feet at once: OCC's Surface.parameter point by point
    took 7.3 s of occt_linkrods.step's sizing)."""
    if info.surface is not None:
        return info.surface.normal(points)
    if reference is not None and reference.vectorised and len(points):
        return np.array(reference.foot(np.asarray(points, float).reshape(-1, 3))[3], float)
    import FreeCAD
    out = np.full((len(points), 3), np.nan)
    for k, p in enumerate(points):
        try:
            u, v = face.Surface.parameter(FreeCAD.Vector(*p))
            n = face.normalAt(u, v)
        except Exception:     # "normal not defined" (a degenerate point): NaN, not a crash
            continue
        out[k] = (n.x, n.y, n.z)
    return out


def sharp_edge_request(edge, points, infos, options, outline=False):
    """Elements a sharp CAD edge needs for its own curve.

    Along a sharp edge both faces share the tangent-based curve of the edge (planar for
    a circle), whose error is the edge's own Nagata arc error, not the face's: on a cone
    or a torus that planar arc is further from the face than the face's normal-based
    arcs.  The edge therefore meets the tolerance as a curve: its distance error within
    the smallest admissible distance of its faces (radial percent times each face's
    radius there, and the distance limit), its tangent (so the patch normals along it)
    within the normal tolerance.  Circles use the circle closed forms, other curved
    edges the curvature law from their largest sampled curvature."""
    curve = type(edge.Curve).__name__
    if curve == "Line" or edge.Length <= 0:
        return 1
    allowed = [] if options.distance is None else [options.distance]
    if options.radial_percent is not None:
        for info in infos:
            if info.surface is not None and info.kind != "plane":
                r = float(np.min(info.surface.char_radius(points)))
                if math.isfinite(r) and r > 0:
                    allowed.append(options.radial_percent / 100.0 * r)
    if outline and options.radial_percent is not None:
        # a free edge: the outline's own radius of curvature is the radius there
        if curve == "Circle":
            allowed.append(options.radial_percent / 100.0 * edge.Curve.Radius)
        else:
            kappa = _largest_curvature(edge)
            if kappa > 0:
                allowed.append(options.radial_percent / 100.0 / kappa)
    distance = min(allowed) if allowed else None
    if distance is None and options.normal_deg is None:
        return 1
    if curve == "Circle":
        radius = edge.Curve.Radius
        return rules.arc_elements(radius, edge.Length / radius, distance=distance,
                                  normal_deg=options.normal_deg)
    kappa = _largest_curvature(edge)
    if kappa <= 0:
        return 1
    n, _ = rules.curvature_elements(kappa, edge.Length,
                                    rules.Tolerance(distance=distance, normal_deg=options.normal_deg))
    return n


# ---------------------------------------------------------------- free-form size maps
#
# A free-form face is meshed freely (triangles) with a background size field: the map
# gives a target element length h at points on the face, from the curvature law of
# SEED.md section 4 at each point.  An element of length l along a direction of normal
# curvature k is a circle arc of half-angle a = k l / 2 to leading order, whose radial
# error (1 - cos a)^2 / (2 cos a) ~ (k l)^4 / 128 (fraction of 1/k, the distance error
# that over k) and normal error ~ (k l / 2)^3 / (3 sqrt 3) rad; so h = 2 a / k with a the
# largest half-angle every given tolerance admits there, k the larger principal
# curvature (the elements are isotropic: some edge runs along the most curved direction).
#
# That law is the circle's, of constant curvature.  Where the curvature varies (the flanks
# of a bump, its inflection lines) a quadratic patch misses by a lower order: measured on
# structured Nagata meshes of NagataWB.models.bspline_sheet (1 152 to 10 082 patches, exact
# normals), the normal error goes like |grad k| l^2 and the distance like |grad k| l^3, up
# to 500 times the circle law's at the default tolerances.  90 % of the patches lie below
# the two constants here (the largest ratios are 10 to 20 times them, on a few patches
# that refinement then takes, see refine_size_map).
GRADIENT_NORMAL = 0.2          # normal error (rad) / (|grad k| l^2)
GRADIENT_DISTANCE = 0.015      # distance error / (|grad k| l^3)

MAP_GRID = 24                  # map samples per parameter direction (before trimming)
MIN_SIZE_FRACTION = 1e-3       # no target below this share of the face's size ...
MAX_SIZE_FRACTION = 1.0        # ... nor above the face's size
# free triangles: a triangle's longest edge runs up to about this much over the target
# length gmsh is given (and the law holds for the longest edge)
FREE_EDGE_EXCESS = 1.25
MAP_NEIGHBOURS = 4             # map points an interpolated size is taken from
# sizes grow by at most this much per unit of distance from a map point: the curvature is
# only seen at the map's points, and a flat sample next to a curved one must not spread a
# large size over the slope between them (nor make gmsh jump from one size to the other)
SIZE_GRADING = 0.25
CURVATURE_SPREAD = 10.0        # first sizes: curvature at most this times the face's median


def _half_angles_for(curvature, options, element="tri"):
    """Largest half-angle a (rad) of a circle element of curvature k meeting every given
    tolerance (the strictest), at most 45 deg; vectorised over curvature (P,)."""
    k = np.abs(np.asarray(curvature, dtype=float))
    cap = 0.5 * rules.MAX_ELEMENT_ANGLE
    normal = options.normal_deg
    if normal is not None and element == "tri":
        normal = normal / rules.tri_normal_factor(1.0)     # the 4-per-quad excess at Ra = 1 (fig. 10)
    a = np.full(k.shape, cap)
    if options.radial_percent is not None or normal is not None:
        # radial percent and normal angle: independent of the radius
        a[:] = rules.max_half_angle(rules.Tolerance(radial_percent=options.radial_percent, normal_deg=normal))
    if options.distance is not None:
        # (1 - c)^2 / (2 c) = f, f = distance k: c = 1 / (1 + f + sqrt(f^2 + 2 f)), the
        # root written without cancellation
        f = options.distance * k
        c = 1.0 / (1.0 + f + np.sqrt(f * f + 2.0 * f))
        a = np.fmin(a, np.arccos(np.clip(c, 0.0, 1.0)))
    return a


def freeform_sizes(curvature, options, face_size, element="tri", gradient=None):
    """Target element lengths h (P,) at points of principal curvature magnitude
    `curvature` (P,) and curvature gradient magnitude `gradient` (P,, 1 / length^2, or
    None): the smallest of 2 a / k by the circle law and the lengths the gradient terms
    admit (GRADIENT_NORMAL, GRADIENT_DISTANCE), the target for a free mesh
    (FREE_EDGE_EXCESS below the law's length), clipped to [MIN_SIZE_FRACTION,
    MAX_SIZE_FRACTION] x face_size.  NaN curvature (no curvature defined, as at a pole)
    gives NaN."""
    k = np.abs(np.asarray(curvature, dtype=float))
    a = _half_angles_for(np.nan_to_num(k, nan=0.0), options, element)
    with np.errstate(divide="ignore", invalid="ignore"):
        h = np.where(k > 0, 2.0 * a / np.where(k > 0, k, 1.0), np.inf)
        if gradient is not None:
            g = np.nan_to_num(np.abs(np.asarray(gradient, dtype=float)), nan=0.0)
            g = np.where(g > 0, g, np.nan)
            if options.normal_deg is not None:
                h = np.fmin(h, np.sqrt(math.radians(options.normal_deg) / (GRADIENT_NORMAL * g)))
            allowed = np.full(k.shape, np.inf)
            if options.distance is not None:
                allowed[:] = options.distance
            if options.radial_percent is not None:
                allowed = np.fmin(allowed, np.where(k > 0, options.radial_percent / 100.0 / np.where(k > 0, k, 1.0), np.inf))
            h = np.fmin(h, np.cbrt(allowed / (GRADIENT_DISTANCE * g)))
        h = h / FREE_EDGE_EXCESS
    h = np.clip(h, MIN_SIZE_FRACTION * face_size, MAX_SIZE_FRACTION * face_size)
    return np.where(np.isnan(np.asarray(curvature, dtype=float)), np.nan, h)


def face_curvatures(face, u, v):
    """Points (P, 3) and the larger principal curvature magnitude (P,) of a face at
    parameters u, v (P,): numpy (NagataWB.verification.bspline) for B-spline and Bezier
    surfaces, FreeCAD's curvatureAt point by point otherwise.  NaN where the curvature
    is not defined (a pole, a degenerate point)."""
    from NagataWB.verification import bspline
    u, v = np.asarray(u, dtype=float), np.asarray(v, dtype=float)
    nurbs = None
    if bspline.supports(face.Surface):
        try:
            nurbs = bspline.from_freecad(face.Surface, box=face.ParameterRange)
        except bspline.BSplineError:
            nurbs = None
    if nurbs is not None:
        x, xu, xv, xuu, xuv, xvv = nurbs.evaluate(u, v, 2)
        area = np.linalg.norm(np.cross(xu, xv), axis=1)
        normal, degenerate = bspline.unit_normals(xu, xv, float(np.median(area)) if len(area) else 1.0)
        k1, k2 = bspline.principal_curvatures(xu, xv, xuu, xuv, xvv, normal)
        k = np.fmax(np.abs(k1), np.abs(k2))
        k[degenerate] = np.nan
        return x, k
    x = np.empty((len(u), 3))
    k = np.full(len(u), np.nan)
    for i, (a, b) in enumerate(zip(u, v)):
        x[i] = tuple(face.valueAt(float(a), float(b)))
        try:
            c = face.curvatureAt(float(a), float(b))
            k[i] = max(abs(c[0]), abs(c[1]))
        except Exception:     # OCC raises where the curvature is undefined
            pass
    return x, k


def freeform_size_map(face, info, options, n=MAP_GRID, reference=None):
    """Size map of a free-form face: (P, 4) rows [x, y, z, h], h the target element
    length at (x, y, z) (see freeform_sizes), on an n x n grid over the face's parameter
    range (boundaries included), the points inside its trimmed domain.  A face whose
    grid has no inside point (a thin trimmed sliver) is sampled at the points of its
    boundary edges instead (reference: see face_parameters)."""
    u0, u1, v0, v1 = face.ParameterRange
    us, vs = np.meshgrid(np.linspace(u0, u1, n), np.linspace(v0, v1, n), indexing="ij")
    us, vs = us.ravel(), vs.ravel()
    # the whole parameter box is evaluated (the surface exists beyond the trimming): the
    # curvature gradient by differences along its grid lines
    x, k = face_curvatures(face, us, vs)
    size = face.BoundBox.DiagonalLength
    # a spike of curvature far above the rest of the face (a corner where a blend's pole
    # row nearly collapses: 11 390 against a median of 1.04 on a 2 mm face of the housing
    # top, which asked for 89 849 patches) sets the first sizes by the face's typical
    # curvature, at most CURVATURE_SPREAD times it; refinement then goes where patches
    # miss.  The cap comes before the gradient, and no first size is below the circle
    # law's at the cap: the spike's own slope asked 46 651 patches of a 1.4 mm2 blend of
    # 1 mm radius.
    # the grid lines on the parameter box's sides lie on the boundary of an untrimmed
    # face: isPartOfDomain answers for them with the face's own tolerance
    inside = np.array([face.isPartOfDomain(float(a), float(b)) for a, b in zip(us, vs)], dtype=bool)
    # (the median of the face's own points: the untrimmed surface may curve far more)
    k, cap = _cap_spikes(k, size, k[inside] if inside.any() else None)
    X, K = x.reshape(n, n, 3), k.reshape(n, n)
    with np.errstate(invalid="ignore", divide="ignore"):
        grad = np.hypot(np.gradient(K, axis=0) / np.linalg.norm(np.gradient(X, axis=0), axis=2),
                        np.gradient(K, axis=1) / np.linalg.norm(np.gradient(X, axis=1), axis=2)).ravel()
    if not inside.any():
        pts = np.concatenate([edge_points(e) for e in face.Edges if not e.Degenerated])
        uv = face_parameters(face, pts, reference)
        x, k = face_curvatures(face, uv[:, 0], uv[:, 1])
        k, cap = _cap_spikes(k, size)
        grad = None
    else:
        x, k, grad = x[inside], k[inside], grad[inside]
    h = freeform_sizes(k, options, size, gradient=grad)
    if cap is not None:
        h = np.fmax(h, freeform_sizes(np.array([cap]), options, size)[0])
    keep = np.isfinite(h) & np.isfinite(x).all(axis=1)
    return graded(np.column_stack([x[keep], h[keep]]))


# a free-form face's metric layout keeps its elements' 3D aspect (long over short) under
# this: the seed's triangle rule is studied up to the aspects of its cylinders, and a
# longer element beside a finer boundary is a sliver
FREEFORM_MAX_ASPECT = 8.0
# ... and is taken only where it needs fewer than this share of the isotropic 3D map's
# patches (the same sum over the face's samples).  At 1.25 times, four B-spline flanks of
# gmsh_wrenchnut.stp estimated at 0.93 to 1.02 times their 3D map's came out at twice
# their estimates on the plane route (154 374 patches for the part against 86 537)
FREEFORM_METRIC_GAIN = 0.8


def freeform_metric(face, options, n=MAP_GRID):
    """The layout of a free-form face sized by its curvature in each direction: (su, sv,
    plane map, patches).  In the plane (su u, sv v) of its own parameters a unit of
    length is the typical element, and the plane map ([x, y, 0, h] rows at the sample
    points inside the face, graded) gives the size each point asks for there, so that an
    isotropic mesh of that plane is anisotropic on the face where its curvature is: long
    along a blend, short across it.  The size along u is the circle law's for the rate at
    which the normal turns along u, |dn/du| / |S_u| (twist included), and the gradient
    term's (freeform_sizes) for the change of the curvature along u; the same along v;
    their parametric steps are h_u / |S_u| and h_v / |S_v|.  Of that layout and the
    isotropic one in such a plane, the one with fewer patches is taken.  patches: the
    triangles it has, about.  None where the surface is not evaluated with numpy
    (bspline.supports), has too few regular points inside the face, or gains too little
    over the isotropic 3D size map (FREEFORM_METRIC_GAIN); such faces keep that map.
    (One size from the larger principal curvature everywhere put 0.09 mm triangles along
    the 19 mm of a crankshaft's free-form blend, whose radius asks for that across it.)"""
    from NagataWB.verification import bspline
    if not bspline.supports(face.Surface):
        return None
    try:
        nurbs = bspline.from_freecad(face.Surface, box=face.ParameterRange)
    except bspline.BSplineError:
        return None
    u0, u1, v0, v1 = face.ParameterRange
    us, vs = np.meshgrid(np.linspace(u0, u1, n), np.linspace(v0, v1, n), indexing="ij")
    us, vs = us.ravel(), vs.ravel()
    x, xu, xv, xuu, xuv, xvv = nurbs.evaluate(us, vs, 2)
    cross = np.cross(xu, xv)
    area = np.linalg.norm(cross, axis=1)
    normal, degenerate = bspline.unit_normals(xu, xv, float(np.median(area)) if len(area) else 1.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        def turn(dN):
            # |d(unit normal)| from the derivative of the unnormalised normal
            tangential = dN - normal * np.einsum("ij,ij->i", normal, dN)[:, None]
            return np.linalg.norm(tangential, axis=1) / area
        lu, lv = np.linalg.norm(xu, axis=1), np.linalg.norm(xv, axis=1)
        ku = turn(np.cross(xuu, xv) + np.cross(xu, xuv)) / lu
        kv = turn(np.cross(xuv, xv) + np.cross(xu, xvv)) / lv
        k1, k2 = bspline.principal_curvatures(xu, xv, xuu, xuv, xvv, normal)
    kmax = np.fmax(np.abs(k1), np.abs(k2))
    inside = np.array([face.isPartOfDomain(float(a), float(b)) for a, b in zip(us, vs)], dtype=bool)
    regular = ~degenerate & np.isfinite(ku) & np.isfinite(kv) & np.isfinite(kmax) & (lu > 0) & (lv > 0)
    ok = inside & regular
    if ok.sum() < 4:
        return None
    size = face.BoundBox.DiagonalLength
    # (spikes capped as in freeform_size_map, by the face's own typical curvature)
    _, cap = _cap_spikes(kmax, size, kmax[ok])
    if cap is not None:
        ku, kv, kmax = np.fmin(ku, cap), np.fmin(kv, cap), np.fmin(kmax, cap)
    X, K = x.reshape(n, n, 3), np.where(regular, kmax, np.nan).reshape(n, n)
    # the curvature's change along each direction limits the elements along it (along a
    # blend its radius changes slowly, across it the curvature ends at its edges)
    with np.errstate(invalid="ignore", divide="ignore"):
        grad_u = np.abs(np.gradient(K, axis=0) / np.linalg.norm(np.gradient(X, axis=0), axis=2)).ravel()
        grad_v = np.abs(np.gradient(K, axis=1) / np.linalg.norm(np.gradient(X, axis=1), axis=2)).ravel()
    grad_u = np.where(np.isfinite(grad_u), grad_u, 0.0)
    grad_v = np.where(np.isfinite(grad_v), grad_v, 0.0)
    hu = freeform_sizes(ku[ok], options, size, gradient=grad_u[ok])
    hv = freeform_sizes(kv[ok], options, size, gradient=grad_v[ok])
    if cap is not None:
        # (no first size below the circle law's at the cap, as in freeform_size_map)
        floor = freeform_sizes(np.array([cap]), options, size)[0]
        hu, hv = np.fmax(hu, floor), np.fmax(hv, floor)
    hu = np.fmin(hu, FREEFORM_MAX_ASPECT * hv)
    hv = np.fmin(hv, FREEFORM_MAX_ASPECT * hu)
    # each inside sample stands for one cell of the grid: triangles of side h in the
    # plane, against those of the isotropic 3D map (side min(h_u, h_v))
    cell = (u1 - u0) / (n - 1) * (v1 - v0) / (n - 1)
    triangle = math.sqrt(3.0) / 4.0
    h3 = np.fmin(hu, hv)
    isotropic = float(np.sum(cell * area[ok] / (triangle * h3 ** 2)))
    best = None
    # anisotropic, and isotropic on the face but laid out in the same plane (where the
    # anisotropy turns across the face, one scale of the plane fits it nowhere well:
    # four B-spline flanks of gmsh_wrenchnut.stp asked 2.2 times the isotropic map's)
    for a, b in ((hu, hv), (h3, h3)):
        du, dv = a / lu[ok], b / lv[ok]
        su, sv = 1.0 / float(np.median(du)), 1.0 / float(np.median(dv))
        plane = graded(np.column_stack([us[ok] * su, vs[ok] * sv, np.zeros(int(ok.sum())),
                                        np.fmin(du * su, dv * sv)]))
        patches = float(np.sum(cell * su * sv / (triangle * plane[:, 3] ** 2)))
        if best is None or patches < best[3]:
            best = (su, sv, plane, patches)
    if not best[3] < FREEFORM_METRIC_GAIN * isotropic:
        # no clear gain: the face is not anisotropic enough, or its parameters distort it
        # too much for one plane
        return None
    return best[:3] + (int(math.ceil(best[3])),)


def _cap_spikes(k, size, typical=None):
    """(curvatures (P,) at most the cap, the cap): CURVATURE_SPREAD times the median of
    `typical` (default: k itself), or 1 / size; the cap None where none is finite."""
    typical = k if typical is None else typical
    if not np.isfinite(typical).any():
        return k, None
    cap = CURVATURE_SPREAD * max(float(np.median(typical[np.isfinite(typical)])), 1.0 / size)
    return np.where(np.isfinite(k) & (k > cap), cap, k), cap


def graded(size_map, grading=SIZE_GRADING, neighbours=12):
    """The map with every size at most min_j (h_j + grading |x - x_j|) over its nearest
    map points j, relaxed until nothing changes (a discrete distance transform)."""
    from scipy.spatial import cKDTree
    out = np.array(size_map, dtype=float)
    if len(out) < 2:
        return out
    k = min(neighbours + 1, len(out))
    d, i = cKDTree(out[:, :3]).query(out[:, :3], k=k)
    for _ in range(len(out)):
        h = np.minimum(out[:, 3], (out[i, 3] + grading * d).min(axis=1))
        if np.array_equal(h, out[:, 3]):
            break
        out[:, 3] = h
    return out


def size_map_patches(size_map, area):
    """Triangles a free mesh of a face of this area at the map's sizes has, about:
    area over the mean equilateral-triangle area sqrt(3)/4 h^2 of the map's points
    (the map samples its face about evenly)."""
    h = np.asarray(size_map, dtype=float)[:, 3]
    return int(math.ceil(float(area) * float(np.mean(4.0 / (math.sqrt(3.0) * h * h)))))


def map_sizes(size_map, points, neighbours=MAP_NEIGHBOURS):
    """Target sizes (Q,) of a size map (P, 4) at points (Q, 3): inverse-distance weights
    of the nearest map points, the size of a map point the query falls on exactly."""
    from scipy.spatial import cKDTree
    size_map = np.asarray(size_map, dtype=float)
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    k = min(neighbours, len(size_map))
    d, i = cKDTree(size_map[:, :3]).query(pts, k=k)
    d, i = d.reshape(len(pts), k), i.reshape(len(pts), k)
    h = size_map[i, 3]
    # distances relative to each query's farthest neighbour: finite weights also where
    # all its neighbours lie on it (map points at a collapsed pole: 1 / 0**2 made NaN)
    scale = d.max(axis=1, keepdims=True)
    dn = np.divide(d, scale, out=np.zeros_like(d), where=scale > 0)
    w = 1.0 / np.maximum(dn, 1e-12) ** 2
    return (w * h).sum(axis=1) / w.sum(axis=1)


def size_map_edge_request(size_map, points):
    """Elements a CAD edge (its sample points (Q, 3), in order) needs on a face meshed
    with a size map: the integral of ds / h along it, h the map's size at each segment's
    middle, rounded up."""
    pts = np.asarray(points, dtype=float)
    if len(pts) < 2:
        return 1
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    mid = 0.5 * (pts[1:] + pts[:-1])
    h = map_sizes(size_map, mid)
    return max(1, int(math.ceil(float((seg / h).sum()) - 1e-9)))


def refine_size_map(size_map, patch_centres, patch_ratio, order=3.0, max_factor=2.0, min_size=None,
                    reach=2.0):
    """A size map refined where the last mesh missed: every patch whose worst tolerance
    ratio exceeds 1 asks for sizes ratio^(1/order) smaller (on canonical faces errors fall
    like h^3 for the normal, h^4 for the radial error; free-form patches' normal error as
    h^2, but the pipeline keeps 3, see conversion.settings.MAP_ORDER; at most max_factor
    per pass)
    within `reach` times the local size of its centre; the map elsewhere is left as it
    was.  The failing
    centres join the map as points of their own (so a map sparser than the patches still
    refines where they are).  min_size: floor of the sizes (default: the map's smallest
    size / 10).  Returns the new map (P', 4)."""
    size_map = np.asarray(size_map, dtype=float)
    centres = np.asarray(patch_centres, dtype=float).reshape(-1, 3)
    ratio = np.asarray(patch_ratio, dtype=float).ravel()
    miss = np.flatnonzero(np.isfinite(ratio) & (ratio > 1.0))
    if not len(miss):
        return size_map.copy()
    from scipy.spatial import cKDTree
    floor = float(size_map[:, 3].min()) / 10.0 if min_size is None else float(min_size)
    c = centres[miss]
    factor = np.minimum(ratio[miss] ** (1.0 / order), max_factor)
    # the size the last mesh had there, shrunk by each patch's own factor
    target = np.maximum(map_sizes(size_map, c) / factor, floor)
    merged = np.vstack([size_map, np.column_stack([c, target])])
    # every map point within reach of a failing centre takes at most that centre's target
    pairs = cKDTree(merged[:, :3]).sparse_distance_matrix(cKDTree(c), reach * float(target.max()),
                                                          output_type="coo_matrix")
    rows, cols, dist = pairs.row, pairs.col, pairs.data
    close = dist <= reach * target[cols]
    out = merged.copy()
    np.minimum.at(out[:, 3], rows[close], target[cols[close]])
    return out


def _curvatures(edge, params):
    """|curvature| of an edge at its parameters, 0 where OCC defines none (a cusp)."""
    k = np.zeros(len(params))
    for i, x in enumerate(params):
        try:
            k[i] = abs(edge.curvatureAt(float(x)))
        except Exception:  # OCC raises where the curvature is undefined
            k[i] = 0.0
    k[~np.isfinite(k)] = 0.0
    return k


def _largest_curvature(edge, samples=CURVE_SAMPLES, spike=SPIKE_SHARE):
    """The largest curvature of an edge but for its most curved `spike` share of the length
    (0 where undefined): a kink or a spike of a B-spline edge (522 at one point of a
    bottle's thread edge, 0.13 along the rest) must not set a uniform count for the whole
    edge (it asked for 127 000 elements); refinement takes what the spike misses."""
    t = np.linspace(edge.FirstParameter, edge.LastParameter, samples)
    k = _curvatures(edge, t)
    pts = np.array([tuple(edge.valueAt(float(x))) for x in t])
    ds = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    w = np.concatenate([[0.0], ds]) + np.concatenate([ds, [0.0]])     # length around each sample
    if not w.sum() > 0:
        return float(k.max())
    order = np.argsort(k)
    share = np.cumsum(w[order]) / w.sum()
    return float(k[order][min(np.searchsorted(share, 1.0 - spike), samples - 1)])


# ---------------------------------------------------------------- extrusions
#
# A free-form face swept along a straight direction (SurfaceOfExtrusion, or a B-spline
# surface of degree 1 between two rows of poles one vector apart) has the same normal all
# along each line in that direction: one element across that way is exact (the Nagata
# edge between equal normals is the straight line), and along the profile its elements
# are circle arcs of the profile's curvature, as on a cylinder.  So such a face is a grid
# whose nodes along the profile follow the curvature law there (graded), one element
# along the sweep, instead of a free mesh at the smallest size of the whole face (the
# extruded blade profiles of gmsh_mesh_T106_V3: 902 uniform nodes along a 270 mm side for
# its 1 mm leading edge).
PROFILE_SAMPLES = 2049         # curvature samples along a profile edge
SWEEP_TOL = 1e-9               # relative: pole rows one vector apart, generators parallel


def extrusion_direction(face):
    """Unit vector (3,) along which the face is an extrusion, or None."""
    s = face.Surface
    kind = type(s).__name__
    d = None
    if kind == "SurfaceOfExtrusion":
        d = np.array(tuple(s.Direction), float)
    elif kind == "BSplineSurface":
        poles = np.array([[tuple(p) for p in row] for row in s.getPoles()], float)
        weights = np.array(s.getWeights(), float)
        scale = max(float(np.ptp(poles.reshape(-1, 3), axis=0).max()), 1e-300)
        for degree, count, axis in ((s.VDegree, s.NbVPoles, 1), (s.UDegree, s.NbUPoles, 0)):
            if degree != 1 or count != 2:
                continue
            rows = np.moveaxis(poles, axis, 0)          # (2, n, 3)
            w = np.moveaxis(weights, axis, 0)
            step = rows[1] - rows[0]
            if np.ptp(w, axis=0).max() > SWEEP_TOL * max(float(w.max()), 1e-300):
                continue        # rational and weighted apart: not a translation
            if np.ptp(step, axis=0).max() <= SWEEP_TOL * scale:
                d = step[0]
                break
    if d is None:
        return None
    n = float(np.linalg.norm(d))
    return d / n if n > 0 else None


# A free-form face turned about an axis (SurfaceOfRevolution of a B-spline profile, a
# vase-like punch wall in IGES) is the same kind of grid: along its meridians graded by
# the profile's curvature, along its parallels (circles about the axis) uniform by the
# circle law at each parallel's own radius, as on a cylinder (the normal turns there by
# sin(angle to the axis) per radian, at most by one).  It was a free mesh of triangles:
# models.bspline_revolution 9 596 of them after five passes, still 0.14 deg.
def revolution_axis(face):
    """(point (3,), unit axis (3,)) the face is a SurfaceOfRevolution about, or None."""
    s = face.Surface
    if type(s).__name__ != "SurfaceOfRevolution":
        return None
    d = np.array(tuple(s.Direction), float)
    n = float(np.linalg.norm(d))
    return (np.array(tuple(s.Location), float), d / n) if n > 0 else None


def is_parallel(edge, point, axis, tol=SWEEP_TOL, samples=9):
    """True if the edge is an arc of a circle about the axis through point (its points
    all at one height along the axis and one distance from it)."""
    if edge.Degenerated or edge.Length <= 0:
        return False
    t = np.linspace(edge.FirstParameter, edge.LastParameter, samples)
    x = np.array([tuple(edge.valueAt(float(a))) for a in t], float) - point
    height = x @ axis
    radius = np.linalg.norm(x - np.outer(height, axis), axis=1)
    scale = max(float(radius.max()), float(edge.Length))
    return float(np.ptp(height)) <= 1e3 * tol * scale and float(np.ptp(radius)) <= 1e3 * tol * scale \
        and float(radius.min()) > 1e3 * tol * scale


def is_generator(edge, direction, tol=SWEEP_TOL):
    """True if the edge is a straight segment along the sweep direction."""
    if edge.Degenerated or edge.Length <= 0:
        return False
    a = np.array(tuple(edge.valueAt(edge.FirstParameter)), float)
    b = np.array(tuple(edge.valueAt(edge.LastParameter)), float)
    m = np.array(tuple(edge.valueAt(0.5 * (edge.FirstParameter + edge.LastParameter))), float)
    chord = b - a
    length = float(np.linalg.norm(chord))
    if length <= 0 or abs(edge.Length - length) > 1e3 * tol * length:
        return False        # curved (its length exceeds its chord)
    off = np.linalg.norm(np.cross(m - a, chord)) / length
    return float(np.linalg.norm(np.cross(chord / length, direction))) <= 1e3 * tol and off <= 1e3 * tol * length


def graded_spacing(s, h, grading=SIZE_GRADING):
    """h limited to min_j (h_j + grading |s - s_j|) along s (sorted): no jump in size."""
    fwd = np.minimum.accumulate(h - grading * s) + grading * s
    bwd = (np.minimum.accumulate((h + grading * s)[::-1]))[::-1] - grading * s
    return np.minimum(h, np.minimum(fwd, bwd))


def profile_curvature(edge, samples=PROFILE_SAMPLES):
    """(arc length fractions t (S,) from 0 to 1, curvature (S,)) along an edge: the largest
    curvature of each sample and its two neighbours, so that a narrow peak between samples
    (a leading edge) is not stepped over."""
    length = float(edge.Length)
    t = np.linspace(0.0, 1.0, samples)
    k = _curvatures(edge, [edge.getParameterByLength(float(x) * length) for x in t])
    return t, np.maximum(k, np.maximum(np.concatenate([k[1:], k[-1:]]), np.concatenate([k[:1], k[:-1]])))


def profile_spacing(length, t, k, options, refinement=1.0, floor=0.0):
    """(arc lengths (S,), target spacings (S,)) along a profile edge of an extrusion of
    this length and curvature k at arc length fractions t: the circle law at k, h = 2 a / k
    with a the half-angle the tolerance admits (SEED.md 4, as a cylinder's elements per
    angle), and the gradient terms of freeform_sizes, divided by `refinement`, at least
    `floor`, at most the edge's length, graded (SIZE_GRADING)."""
    s = np.asarray(t, float) * float(length)
    k = np.asarray(k, float)
    # with the gradient terms of the free-form law: where the curvature changes along the
    # profile (an inflection, the end of a leading-edge circle) a quadratic element misses
    # by |dk/ds| l^2, not by the circle law (measured on models.bspline_extrusion:
    # 0.19 deg at its inflections at the circle law's lengths)
    gradient = None
    if len(s) > 1:
        # the change of curvature an element of the circle law's length sees, over that
        # length (a jump of curvature where a leading-edge circle meets the rest of a
        # blade profile is no infinite gradient: its error is that of the jump)
        h0 = freeform_sizes(k, options, length, element="quad") * FREE_EDGE_EXCESS
        half = 0.5 * np.nan_to_num(h0, nan=length, posinf=length)
        ahead, behind = np.minimum(s + half, s[-1]), np.maximum(s - half, s[0])
        gradient = np.abs(np.interp(ahead, s, k) - np.interp(behind, s, k)) / np.maximum(ahead - behind, 1e-300)
    h = freeform_sizes(k, options, length, element="quad", gradient=gradient) * FREE_EDGE_EXCESS
    h = np.nan_to_num(h, nan=length, posinf=length) / max(refinement, 1e-300)
    h = np.clip(h, max(floor, 1e-12 * length), length)
    return s, graded_spacing(s, h)


def profile_count(profile):
    """Elements along an edge whose spacing follows profile (arc lengths, spacings)."""
    s, h = profile
    return max(1, int(math.ceil(float(np.trapz(1.0 / h, s)) - 1e-9)))


# ---------------------------------------------------------------- free-form tensor grids
#
# A free-form face of four sides is meshed as a grid, as a cylinder is: the transfinite
# (Coons) map of its four sides' (u, v) carries a square (xi, eta) onto it, and each
# xi-line of the grid is placed by the smallest step along xi that the face asks anywhere
# along it, each eta-line likewise, so that every quad meets the law in both directions.
# Quads, not triangles: a Nagata quad with exact normals has the circle law's error (the
# study's), and a grid graded this way needs no refinement where a free mesh would
# (the B-spline sheets of bench/uv_grid_sweep.py: met at 2 070 to 4 608 quads in one pass,
# where free triangles missed at 3 616 to 9 880 after five).
TENSOR_GRID = 49               # samples per direction of the (xi, eta) square


def tensor_steps(face, sides, options, refinement=1.0, n=TENSOR_GRID):
    """((xi (n,), steps along xi (n,)), (eta (n,), steps along eta (n,))) of a face laid
    out as a grid of the transfinite map of its sides (bottom, right, top, left: (S, 2)
    (u, v) at equal shares of each side's length, bottom and top along xi, left and right
    along eta; boundary.coons_uv): at each xi, the smallest step along xi that the
    circle law and the gradient terms (profile_spacing, quads) ask along any xi-line of
    the map, from the angle its normals turn between samples over their distance, in
    units of xi; the same along eta.  Divided by `refinement`.  None where the face's
    normal is undefined at a sample (a pole) or the map collapses."""
    from NagataWB.cadinput import faceeval
    from NagataWB.meshing import boundary
    from NagataWB.verification import bspline
    t = np.linspace(0.0, 1.0, n)

    def resample(side):
        side = np.asarray(side, float)
        f = np.linspace(0.0, 1.0, len(side))
        return np.column_stack([np.interp(t, f, side[:, 0]), np.interp(t, f, side[:, 1])])

    bottom, right, top, left = (resample(x) for x in sides)
    uv = boundary.coons_uv(bottom, top, left, right).reshape(-1, 2)
    X = N = None
    if bspline.supports(face.Surface):
        # (numpy: OCC point by point took 50 ms a face, 6 s for gmsh_Top.brep's)
        try:
            nurbs = bspline.from_freecad(face.Surface, box=face.ParameterRange)
            x, xu, xv = nurbs.evaluate(uv[:, 0], uv[:, 1], 1)
            X, N = x.reshape(n, n, 3), np.cross(xu, xv).reshape(n, n, 3)
        except bspline.BSplineError:
            X = N = None
    if X is None:
        X = faceeval.values(face, uv).reshape(n, n, 3)
        N = faceeval.normals(face, uv).reshape(n, n, 3)
    length = np.linalg.norm(N, axis=2)
    if not np.all(length > 1e-9 * max(float(np.median(length)), 1e-300)) or not np.isfinite(X).all():
        return None
    N = N / length[:, :, None]
    size = face.BoundBox.DiagonalLength
    floor = MIN_SIZE_FRACTION * size

    def steps(X, N):
        # X, N (lines, samples, 3) along each line: the smallest step over the lines
        seg = np.linalg.norm(np.diff(X, axis=1), axis=2)
        turn = np.arccos(np.clip(np.einsum("ijk,ijk->ij", N[:, 1:], N[:, :-1]), -1.0, 1.0))
        k_seg = np.where(seg > 0, turn / np.where(seg > 0, seg, 1.0), 0.0)
        # each sample: the larger curvature of its two segments (a blend narrower than the
        # samples' spacing keeps its whole turn in the segments that hold it)
        k = np.maximum(np.concatenate([k_seg[:, :1], k_seg], axis=1),
                       np.concatenate([k_seg, k_seg[:, -1:]], axis=1))
        s = np.concatenate([np.zeros((len(X), 1)), np.cumsum(seg, axis=1)], axis=1)
        out = np.full(n, np.inf)
        for j in range(len(X)):
            total = s[j, -1]
            if not total > 0:
                continue
            h = profile_spacing(total, s[j] / total, k[j], options, refinement, floor)[1]
            speed = np.gradient(s[j], t)
            with np.errstate(divide="ignore", invalid="ignore"):
                out = np.fmin(out, np.where(speed > 0, h / speed, np.inf))
        return out if np.isfinite(out).all() else None

    along_xi = steps(X.transpose(1, 0, 2), N.transpose(1, 0, 2))
    along_eta = steps(X, N)
    if along_xi is None or along_eta is None:
        return None
    return (t, np.fmin(along_xi, 1.0)), (t, np.fmin(along_eta, 1.0))


def tensor_count(params, steps):
    """Grid lines along one direction: the integral of 1 / step over the parameter."""
    return max(1, int(math.ceil(float(np.trapz(1.0 / steps, params)) - 1e-9)))


GEODESIC_SAMPLES = 65          # points along a grid's side for its turn within the face


def geodesic_curvature(edge, face, n=GEODESIC_SAMPLES, reference=None):
    """(arc lengths (n,), geodesic curvatures (n,)) along an edge on a face: its
    curvature vector (second differences of n points at equal arc lengths) less the part
    along the face's normal; None where it does not turn within the face (its chord's
    sag under 1e-3 of its length, noise of the samples).  reference: see face_parameters."""
    from NagataWB.cadinput import faceeval
    length = float(edge.Length)
    if not length > 0:
        return None
    pts = np.array([tuple(p) for p in edge.discretize(n)])
    # (OCC may end the points with a second copy of the last, 5e-9 mm from it: a
    # B-spline side of surf114.igs of pythonocc-demos gave 66 points for 65, and the
    # spacing's arrays then differed in length, an internal error of the whole input)
    pts = pts[np.r_[True, np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-9 * length]]
    n = len(pts)
    if n < 3:
        return None
    step = length / (n - 1)
    K = np.zeros_like(pts)
    K[1:-1] = (pts[2:] - 2.0 * pts[1:-1] + pts[:-2]) / step ** 2
    K[0], K[-1] = K[1], K[-2]
    normal = faceeval.normals(face, face_parameters(face, pts, reference))
    size = np.linalg.norm(normal, axis=1)
    normal = normal / np.where(size > 0, size, 1.0)[:, None]
    kg = np.linalg.norm(K - normal * np.einsum("ij,ij->i", K, normal)[:, None], axis=1)
    if not np.any(kg * length > 1e-3):
        return None
    return np.linspace(0.0, length, n), kg


def geodesic_spacing(curve, options, refinement=1.0):
    """(arc lengths, spacings) along a side of a free-form face's grid by its turn
    within the face (curve: geodesic_curvature's (arc lengths, k_g)), or None where no
    tolerance bounds it.  The normals a Nagata curve is given say nothing of that turn:
    its chord runs inside the face by k_g l^2 / 8, which the radial tolerance bounds as a
    fraction of 1 / k_g (and a distance tolerance outright), so l <= sqrt(8 e / k_g).
    (A thread flank's helical sides, sized by the normal's turn alone, left 2.7 % of its
    area uncovered.)"""
    s, kg = curve
    length = float(s[-1])
    allowed = np.full(len(s), np.inf)
    if options.radial_percent is not None:
        allowed = np.fmin(allowed, options.radial_percent / 100.0 / np.maximum(kg, 1e-300))
    if options.distance is not None:
        allowed = np.fmin(allowed, options.distance)
    if not np.isfinite(allowed).any():
        return None
    with np.errstate(divide="ignore", invalid="ignore"):
        h = np.where(kg > 0, np.sqrt(8.0 * allowed / np.maximum(kg, 1e-300)), length)
    h = np.clip(np.nan_to_num(h, nan=length, posinf=length) / max(refinement, 1e-300),
                MIN_SIZE_FRACTION * length, length)
    return s, graded_spacing(s, h)
