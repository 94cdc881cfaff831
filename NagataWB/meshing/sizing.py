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


def face_parameters(face, points):
    """(u, v) of points on a face, continuous along the polyline of points."""
    import FreeCAD
    S = face.Surface
    uv = np.array([S.parameter(FreeCAD.Vector(*p)) for p in points])
    if S.isUPeriodic():
        uv[:, 0] = np.unwrap(uv[:, 0], period=S.UPeriod())
    if S.isVPeriodic():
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


def face_normals_at(face, info, points):
    """Oriented normals of a face at points on it (its boundary, say)."""
    if info.surface is not None:
        return info.surface.normal(points)
    import FreeCAD
    out = np.empty((len(points), 3))
    for k, p in enumerate(points):
        u, v = face.Surface.parameter(FreeCAD.Vector(*p))
        n = face.normalAt(u, v)
        out[k] = (n.x, n.y, n.z)
    return out


def sharp_edge_request(edge, points, infos, options):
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
    distance = min(allowed) if allowed else None
    if distance is None and options.normal_deg is None:
        return 1
    if curve == "Circle":
        radius = edge.Curve.Radius
        return rules.arc_elements(radius, edge.Length / radius, distance=distance,
                                  normal_deg=options.normal_deg)
    kappa = 0.0
    t0, t1 = edge.FirstParameter, edge.LastParameter
    for k in range(EDGE_SAMPLES):
        try:
            kappa = max(kappa, abs(edge.curvatureAt(t0 + (t1 - t0) * k / (EDGE_SAMPLES - 1))))
        except Exception:  # OCC raises where the curvature is undefined (a cusp)
            continue
    if kappa <= 0:
        return 1
    n, _ = rules.curvature_elements(kappa, edge.Length,
                                    rules.Tolerance(distance=distance, normal_deg=options.normal_deg))
    return n
