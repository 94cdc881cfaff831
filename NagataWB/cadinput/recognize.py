# SPDX-License-Identifier: LGPL-2.1-or-later
"""Recognise each CAD face as plane, cylinder, cone, sphere, torus or free-form.

Native canonical surfaces (Plane, Cylinder, Cone, Sphere, Toroid, also inside a
RectangularTrimmedSurface) are read directly.  Everything else (SurfaceOfRevolution from
IGES, SurfaceOfExtrusion, Bezier and B-spline surfaces, offsets) is fitted from points and
normals sampled on the face, tried in the order plane, sphere, cylinder, cone, torus, and a
candidate is kept only when the face's samples (an interior grid and its dense boundary)
lie on it within `rel_tol` of its size (the radius; the face size for a plane) and its
normals agree within sqrt(rel_tol) rad.  See docs/recognition.md.

The returned core.surfaces object has its `sense` (a plane: its normal) chosen so that
surface.normal(p) equals face.normalAt(u, v): the face orientation is respected.
"""
import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from core import surfaces as S
from NagataWB.cadinput.cad import import_freecad

KINDS = ("plane", "cylinder", "cone", "sphere", "torus", "freeform")
TWO_PI = 2.0 * math.pi
NATIVE = {"Plane", "Cylinder", "Cone", "Sphere", "Toroid"}
FLAT_CONE_RAD = 1e-7      # a native cone this close to a 90 deg semi-angle is a plane
GRID = 16          # samples per parameter direction for fitting and verification
# (a surface OCC names needs no fit: its grid only checks it and gives its sense; with
# 16 x 16 there recognising pyocc_11752.stp's 1 018 faces took 11.0 s, with 6 x 6 4.0 s)
GRID_NATIVE = 6
EDGE_SAMPLES = 64  # points per boundary edge for extents and verification


@dataclass
class FaceInfo:
    """What a face is.  `params` and `extents` are JSON-ready; `surface` is the
    core.surfaces object (None for free-form) oriented like the face."""
    kind: str
    params: dict
    surface: object
    source_type: str
    extents: dict
    parameter_range: tuple
    u_periodic: bool
    v_periodic: bool
    u_period: float = None
    v_period: float = None
    fitted: bool = False            # found by fitting samples, not read from the surface
    deviation: float = 0.0          # max distance of the interior samples from `surface`
    boundary_deviation: float = 0.0  # same for the boundary (edge curves: edge tolerance)
    normal_deviation_deg: float = 0.0
    area: float = 0.0
    index: int = None               # 1-based face number (FaceN) when known
    closest: dict = None            # free-form: best rejected candidate {kind, deviation, relative}
    notes: list = field(default_factory=list)

    def to_dict(self):
        return {"index": self.index, "kind": self.kind, "params": self.params,
                "sense": None if self.surface is None else float(self.surface.sense),
                "source_type": self.source_type, "extents": self.extents,
                "parameter_range": list(self.parameter_range),
                "u_periodic": self.u_periodic, "v_periodic": self.v_periodic,
                "u_period": self.u_period, "v_period": self.v_period,
                "fitted": self.fitted, "deviation": self.deviation,
                "boundary_deviation": self.boundary_deviation,
                "normal_deviation_deg": self.normal_deviation_deg, "area": self.area,
                "closest": self.closest, "notes": list(self.notes)}


def _vec(v):
    return np.array([v.x, v.y, v.z], dtype=float)


def _unwrap(surface):
    while type(surface).__name__ == "RectangularTrimmedSurface":
        surface = surface.BasisSurface
    return surface


# ---------------------------------------------------------------- sampling on the face

def _grid_samples(face, n=GRID):
    """Points and oriented normals on an n x n grid inside the face's parameter box
    (cell centres, so poles and apexes on the box border are avoided)."""
    u0, u1, v0, v1 = face.ParameterRange
    us = u0 + (np.arange(n) + 0.5) / n * (u1 - u0)
    vs = v0 + (np.arange(n) + 0.5) / n * (v1 - v0)
    U, V = np.meshgrid(us, vs, indexing="ij")
    return _face_samples(face, U.ravel(), V.ravel())


def _face_samples(face, u, v):
    """(uv, points, oriented unit normals) of a face at the parameters (u, v) where its
    normal is defined: by numpy for B-splines and revolutions (FreeCAD's valueAt and
    normalAt point by point were 4 of the fusee's 13 s of recognition), else FreeCAD."""
    P, N = _numpy_samples(face, u, v)
    if P is None:
        pts, nrm = [], []
        for a, b in zip(u, v):
            try:
                p, q = _vec(face.valueAt(a, b)), _vec(face.normalAt(a, b))
            except Exception:  # singular point of the parametrisation: no normal
                p = q = np.full(3, np.nan)
            pts.append(p)
            nrm.append(q)
        P, N = np.array(pts).reshape(-1, 3), np.array(nrm).reshape(-1, 3)
    good = np.all(np.isfinite(N), axis=1) & (np.abs(np.linalg.norm(N, axis=1) - 1.0) <= 1e-6)
    return np.column_stack([u, v])[good], P[good], N[good]


def _boundary_points(face):
    """Dense points on the face's edges (and its vertices): the extremes of axial and
    angular coordinates of a canonical face lie on its boundary."""
    pts = [_vec(v.Point) for v in face.Vertexes]
    for edge in face.Edges:
        if edge.Degenerated:
            continue
        try:
            pts.extend(_vec(p) for p in edge.discretize(Number=EDGE_SAMPLES))
        except Exception:  # tiny or odd edges: their vertices are already in
            continue
    return np.array(pts).reshape(-1, 3)


def _on_face(face, p, tol):
    FreeCAD, Part = import_freecad()
    return face.distToShape(Part.Vertex(FreeCAD.Vector(*map(float, p))))[0] <= tol


# ---------------------------------------------------------------- fitting candidates

def _fit_plane(P, N):
    c = P.mean(axis=0)
    n = np.linalg.svd(P - c, full_matrices=False)[2][-1]
    if np.dot(n, N.sum(axis=0)) < 0:
        n = -n
    return S.Plane(c, n)


def _fit_sphere(P, N):
    # centre nearest to every normal line: sum (I - n n^T)(c - p) = 0
    proj = np.eye(3)[None] - N[:, :, None] * N[:, None, :]
    A = proj.sum(axis=0)
    b = np.einsum("kij,kj->i", proj, P)
    c = np.linalg.lstsq(A, b, rcond=None)[0]
    r = np.linalg.norm(P - c, axis=1).mean()
    return S.Sphere(c, r)


def _axis_from_normal_plane(P, N):
    """Axis of a cylinder or cone: its normals make a constant angle with the axis, so
    their tips lie on a plane whose normal is the axis direction; the axis point is the
    least-squares meeting point of the normal lines with it."""
    d = np.linalg.svd(N - N.mean(axis=0), full_matrices=False)[2][-1]
    c0 = P.mean(axis=0)
    B = np.cross(N, d)
    a = np.linalg.lstsq(B, np.einsum("ij,ij->i", B, P - c0), rcond=None)[0]
    return c0 + a, d


def _axis_from_normal_lines(P, N, scale):
    """Axis of a surface of revolution: the line meeting every normal line.  In Plücker
    coordinates (d, m) the condition N_i.m + (P_i x N_i).d = 0 is linear: the axis is the
    null vector of that system (points centred and scaled for conditioning)."""
    c0 = P.mean(axis=0)
    Q = (P - c0) / scale
    A = np.hstack([np.cross(Q, N), N])
    v = np.linalg.svd(A, full_matrices=False)[2][-1]
    d, m = v[:3], v[3:]
    nd = np.linalg.norm(d)
    if nd < 1e-9:
        return None
    d, m = d / nd, m / nd
    return c0 + scale * np.cross(d, m), d


def _meridian(P, a, d):
    rel = P - a
    z = rel @ d
    radial = rel - z[:, None] * d
    rho = np.linalg.norm(radial, axis=1)
    return z, rho, radial


def _orient_axis(d, source):
    """Fitted axes get a reproducible direction: that of the revolution/extrusion the
    file wrote, else the largest component positive."""
    ref = getattr(source, "Direction", None)
    if ref is not None:
        return d if np.dot(d, _vec(ref)) >= 0 else -d
    return d if d[np.argmax(np.abs(d))] >= 0 else -d


def _candidates(P, N, F, size, source):
    """Yield (surface, scale) candidates in the order plane, sphere, cylinder, cone, torus."""
    yield _fit_plane(P, N), size
    sphere = _fit_sphere(P, N)
    if np.isfinite(sphere.radius) and sphere.radius < 1e6 * size:
        yield sphere, min(sphere.radius, size)
    # fit on the interior samples only: boundary edges of some files are approximations
    # within their (larger) edge tolerance
    a, d = _axis_from_normal_plane(P, N)
    d = _orient_axis(d, source)
    z, rho, _ = _meridian(P, a, d)
    yield S.Cylinder(a, d, rho.mean()), min(rho.mean(), size)
    slope, r0 = np.polyfit(z, rho, 1)
    z_small = z[np.argmin(rho)]
    yield S.Cone(a + z_small * d, d, r0 + slope * z_small, math.atan(slope)), \
        min(rho.max(), size)
    axis = _axis_from_normal_lines(P, N, size)
    if axis is not None:
        a, d = axis
        d = _orient_axis(d, source)
        z, rho, radial = _meridian(P, a, d)
        e = radial / np.where(rho > 0, rho, 1.0)[:, None]
        nr, nz = np.einsum("ij,ij->i", N, e), N @ d
        # meridian normals all pass through the tube centre (R, z0)
        t = np.stack([-nz, nr], axis=1)   # 2D direction perpendicular to each normal
        A = np.einsum("ki,kj->ij", t, t)
        b = np.einsum("ki,kj,kj->i", t, t, np.stack([rho, z], axis=1))
        R, z0 = np.linalg.lstsq(A, b, rcond=None)[0]
        r = np.hypot(rho - R, z - z0).mean()
        if R > 0 and np.isfinite(r):
            yield S.Torus(a + z0 * d, d, R, r), min(r, size)


def _check(surface, P, N, F):
    """(interior deviation, boundary deviation, max normal angle in degrees, sense) of the
    samples against surface."""
    dev = float(np.max(np.abs(surface.signed_distance(P)))) if len(P) else 0.0
    dev_b = float(np.max(np.abs(surface.signed_distance(F)))) if len(F) else 0.0
    if surface.kind == "plane":
        sense = 1.0 if np.dot(surface.n, N.sum(axis=0)) >= 0 else -1.0
        exact = sense * surface.normal(P)
    else:
        base = surface.normal(P) * surface.sense   # normal with sense +1
        sense = 1.0 if np.einsum("ij,ij->", base, N) >= 0 else -1.0
        exact = sense * base
    ang = float(np.max(S.angle_deg(N, exact))) if len(N) else 0.0
    return dev, dev_b, ang, sense


def _with_sense(surface, sense):
    if surface.kind == "plane":
        return S.Plane(surface.point, sense * surface.n)
    surface.sense = sense
    return surface


def _native_surface(surface, P):
    """core surface of a native one.  OCC cones and tori are parametrised across the axis
    (radius + v sin(a) < 0: the other nappe; major < minor radius: a spindle torus) where
    core's are not: such faces get the equivalent core form."""
    name = type(surface).__name__
    if name == "Plane":
        return S.Plane(_vec(surface.Position), _vec(surface.Axis))
    if name == "Cylinder":
        return S.Cylinder(_vec(surface.Center), _vec(surface.Axis), surface.Radius)
    if name == "Cone" and abs(abs(surface.SemiAngle) - 0.5 * math.pi) < FLAT_CONE_RAD:
        # a cone opened to a plane (-89.999999 deg on the housing top): its sense and
        # normals are ill-conditioned as a cone, and it is a plane to 1e-7 of its radius
        return S.Plane(_vec(surface.Center), _vec(surface.Axis))
    if name == "Cone":
        cone = S.Cone(_vec(surface.Center), _vec(surface.Axis), surface.Radius,
                      surface.SemiAngle)
        z = (P - cone.center) @ cone.axis
        if len(z) and np.median(cone.radius + z * math.tan(cone.semi_angle)) < 0:
            cone = S.Cone(cone.center, -cone.axis, -cone.radius, cone.semi_angle)
        return cone
    if name == "Sphere":
        return S.Sphere(_vec(surface.Center), surface.Radius)
    torus = S.Torus(_vec(surface.Center), _vec(surface.Axis), surface.MajorRadius,
                    surface.MinorRadius)
    if surface.MajorRadius < surface.MinorRadius and len(P):
        # spindle torus: the part across the axis has its tube centre at -major radius
        lemon = S.Torus(torus.center, torus.axis, -surface.MajorRadius, surface.MinorRadius)
        if np.abs(lemon.signed_distance(P)).max() < np.abs(torus.signed_distance(P)).max():
            return lemon
    return torus


# ---------------------------------------------------------------- extents

def _frame(axis):
    e1 = S._any_perpendicular(axis)
    return e1, np.cross(axis, e1)


def _angular_span(theta, point_at, face, slack):
    """Span (rad) and start of a set of angles on a circle, from the largest gap between
    them; the gap is probed on the face itself (a full, seamed face gives 2 pi)."""
    t = np.sort(np.mod(theta, TWO_PI))
    if len(t) < 2:
        return 0.0, float(t[0]) if len(t) else 0.0
    gaps = np.diff(np.append(t, t[0] + TWO_PI))
    k = int(np.argmax(gaps))
    gap = gaps[k]
    start = t[(k + 1) % len(t)]
    probe, radius = point_at(t[k] + 0.5 * gap, k)
    if _on_face(face, probe, max(0.2 * radius * gap, slack)):
        return TWO_PI, 0.0
    return float(TWO_PI - gap), float(start)


def _param_span(face, which):
    u0, u1, v0, v1 = face.ParameterRange
    return min((u1 - u0) if which == "u" else (v1 - v0), TWO_PI)


def _wrap(v0):
    """Angle in [-pi, pi)."""
    return (v0 + math.pi) % TWO_PI - math.pi


def _extents(kind, surf, face, F, native, source, slack):
    if kind == "plane":
        rel = F - F.mean(axis=0)
        inplane = rel - np.outer(rel @ surf.n, surf.n)
        axes = np.linalg.svd(inplane, full_matrices=False)[2][:2]
        coords = inplane @ axes.T
        span = coords.max(axis=0) - coords.min(axis=0)
        return {"size": [float(span[0]), float(span[1])]}
    if kind == "sphere":
        axis = _vec(native.Axis) if native is not None else \
            (_vec(source.Direction) if hasattr(source, "Direction") else np.array([0., 0., 1.]))
        axis = axis / np.linalg.norm(axis)
        e1, e2 = _frame(axis)
        rel = F - surf.center
        lat = np.arcsin(np.clip(rel @ axis / surf.radius, -1.0, 1.0))
        if native is not None:
            u0, u1, v0, v1 = face.ParameterRange
            angle, lat_min, lat_max = _param_span(face, "u"), v0, v1
        else:
            lon = np.arctan2(rel @ e2, rel @ e1)
            order = np.argsort(np.mod(lon, TWO_PI))

            def point_at(phi, k):
                la = 0.5 * (lat[order[k]] + lat[order[(k + 1) % len(order)]])
                rad = surf.radius * math.cos(la)
                return surf.center + rad * (math.cos(phi) * e1 + math.sin(phi) * e2) \
                    + surf.radius * math.sin(la) * axis, rad
            angle = _angular_span(lon, point_at, face, slack)[0]
            lat_min, lat_max = float(lat.min()), float(lat.max())
            # a pole inside the face is not on its boundary
            if _on_face(face, surf.center + surf.radius * axis, slack):
                lat_max = math.pi / 2
            if _on_face(face, surf.center - surf.radius * axis, slack):
                lat_min = -math.pi / 2
        return {"radius": surf.radius, "solid_angle": face.Area / surf.radius ** 2,
                "axis": axis.tolist(), "angle": float(angle),
                "lat_min": float(lat_min), "lat_max": float(lat_max)}

    axis = surf.axis
    e1, e2 = _frame(axis)
    rel = F - surf.center
    z = rel @ axis
    radial = rel - np.outer(z, axis)
    theta = np.arctan2(radial @ e2, radial @ e1)
    order = np.argsort(np.mod(theta, TWO_PI))

    def circumferential():
        if native is not None or type(source).__name__ == "SurfaceOfRevolution":
            return _param_span(face, "u")   # u is the angle about the axis there

        def point_at(phi, k):
            i, j = order[k], order[(k + 1) % len(order)]
            zz = 0.5 * (z[i] + z[j])
            rad = 0.5 * (np.linalg.norm(radial[i]) + np.linalg.norm(radial[j]))
            return surf.center + zz * axis + rad * (math.cos(phi) * e1 + math.sin(phi) * e2), rad
        return _angular_span(theta, point_at, face, slack)[0]

    if kind == "cylinder":
        return {"radius": surf.radius, "angle": float(circumferential()),
                "length": float(z.max() - z.min())}
    if kind == "cone":
        r = surf.radius + z * math.tan(surf.semi_angle)
        return {"radius_min": float(max(r.min(), 0.0)), "radius_max": float(r.max()),
                "semi_angle": surf.semi_angle, "angle": float(circumferential()),
                "slant_length": float((z.max() - z.min()) / math.cos(surf.semi_angle))}
    # torus: poloidal angle v measured from the outer equator towards +axis
    rho = np.linalg.norm(radial, axis=1)
    v = np.arctan2(z, rho - surf.major_radius)
    if native is not None:
        u0, u1, v0, v1 = face.ParameterRange
        if surf.major_radius * native.MajorRadius < 0:
            # the lemon form (-R) of a spindle torus: OCC's v becomes pi - v
            v0, v1 = math.pi - v1, math.pi - v0
        v_span = min(v1 - v0, TWO_PI)
        v_start = _wrap(v0) if v_span < TWO_PI else -math.pi
    else:
        vorder = np.argsort(np.mod(v, TWO_PI))

        def tube_point(psi, k):
            i, j = vorder[k], vorder[(k + 1) % len(vorder)]
            phi = math.atan2(*(0.5 * (radial[i] + radial[j]) @ np.stack([e2, e1], 1)))
            e = math.cos(phi) * e1 + math.sin(phi) * e2
            return surf.center + (surf.major_radius + surf.minor_radius * math.cos(psi)) * e \
                + surf.minor_radius * math.sin(psi) * axis, surf.minor_radius
        v_span, v_start = _angular_span(v, tube_point, face, slack)
        v_start = _wrap(v_start) if v_span < TWO_PI else -math.pi
    return {"major_radius": surf.major_radius, "minor_radius": surf.minor_radius,
            "toroidal_angle": float(circumferential()),
            "poloidal_v0": float(v_start), "poloidal_v1": float(v_start + v_span)}


def _freeform_extents(face):
    """Largest principal curvatures (by magnitude) and the longest u and v iso-lengths,
    sampled on the grid points that lie on the face."""
    u0, u1, v0, v1 = face.ParameterRange
    n = GRID
    us = u0 + (np.arange(n) + 0.5) / n * (u1 - u0)
    vs = v0 + (np.arange(n) + 0.5) / n * (v1 - v0)
    pts = np.full((n, n, 3), np.nan)
    k_big, k_small, k_u, k_v = [], [], [], []
    S = face.Surface
    for i, u in enumerate(us):
        for j, v in enumerate(vs):
            if not face.isPartOfDomain(u, v):
                continue
            try:
                k = face.curvatureAt(u, v)
                # normal curvatures along the parameter lines: the mesh's two directions
                nrm = _vec(S.normal(u, v))
                su, sv = _vec(S.getDN(u, v, 1, 0)), _vec(S.getDN(u, v, 0, 1))
                suu, svv = _vec(S.getDN(u, v, 2, 0)), _vec(S.getDN(u, v, 0, 2))
            except Exception:
                continue
            pts[i, j] = _vec(face.valueAt(u, v))
            k = sorted((abs(k[0]), abs(k[1])), reverse=True)
            k_big.append(k[0])
            k_small.append(k[1])
            if su @ su > 0 and sv @ sv > 0:
                k_u.append(abs(suu @ nrm) / (su @ su))
                k_v.append(abs(svv @ nrm) / (sv @ sv))
    seg_u = np.linalg.norm(np.diff(pts, axis=0), axis=2)   # along u at fixed v
    seg_v = np.linalg.norm(np.diff(pts, axis=1), axis=2)
    u_len = np.nansum(seg_u, axis=0).max() if np.isfinite(seg_u).any() else 0.0
    v_len = np.nansum(seg_v, axis=1).max() if np.isfinite(seg_v).any() else 0.0
    return {"k1_max": float(max(k_big, default=0.0)), "k2_max": float(max(k_small, default=0.0)),
            "curvature_u": float(max(k_u, default=0.0)), "curvature_v": float(max(k_v, default=0.0)),
            "u_length": float(u_len), "v_length": float(v_len),
            "u_span": float(u1 - u0), "v_span": float(v1 - v0)}


# ---------------------------------------------------------------- public API

def recognize(face, rel_tol=1e-6):
    """Recognise one Part.Face; returns a FaceInfo (see the module docstring)."""
    if not rel_tol > 0:
        raise ValueError(f"rel_tol: must be positive, got {rel_tol}")
    surface_obj = face.Surface
    source_type = type(surface_obj).__name__
    base = _unwrap(surface_obj)
    native = base if type(base).__name__ in NATIVE else None
    uv, P, N = _grid_samples(face, GRID if native is None else GRID_NATIVE)
    F = _boundary_points(face)
    allpts = np.vstack([P, F]) if len(P) else F
    size = float(np.linalg.norm(allpts.max(axis=0) - allpts.min(axis=0))) if len(allpts) else 0.0
    size = size or 1.0
    ang_tol = math.degrees(math.sqrt(rel_tol))

    # boundary points come from the edge curves, which files store within the edge
    # tolerance only
    edge_tol = max([e.Tolerance for e in face.Edges] + [v.Tolerance for v in face.Vertexes]
                   + [0.0])
    kind, surf, dev, dev_b, ang, notes = "freeform", None, 0.0, 0.0, 0.0, []
    closest = None
    if len(P) < 6:
        notes.append(f"only {len(P)} regular sample points")
    if native is not None:
        surf = _native_surface(native, P)
        dev, dev_b, ang, sense = _check(surf, P, N, F)
        surf = _with_sense(surf, sense)
        kind = surf.kind
    elif len(P) >= 6:
        best = None
        with np.errstate(all="ignore"):
            for cand, scale in _candidates(P, N, F, size, base):
                if not (np.isfinite(scale) and scale > 0):
                    continue
                d, db, a, sense = _check(cand, P, N, F)
                tol = rel_tol * scale
                if d <= tol and db <= max(tol, 1.5 * edge_tol) and a <= ang_tol:
                    kind, surf, dev, dev_b, ang = cand.kind, _with_sense(cand, sense), d, db, a
                    break
                if np.isfinite(d) and (best is None or d / scale < best[0]):
                    best = (d / scale, cand.kind, d, a)
        if surf is None and best is not None:
            closest = {"kind": best[1], "deviation": best[2], "relative": best[0],
                       "normal_deg": best[3]}
            notes.append(f"closest canonical form: {best[1]}, deviation {best[2]:.3g} "
                         f"({best[0]:.3g} of its size), normals within {best[3]:.3g} deg")

    slack = max(10.0 * dev, 1e-9 * size)
    if surf is None:
        params, extents = {}, _freeform_extents(face)
    else:
        params = surf.params()
        if kind == "cone" and surf.radius < 0:
            notes.append("cone centre beyond the apex")
        extents = _extents(kind, surf, face, F, native, base, slack)
    extents["area"] = face.Area
    return FaceInfo(
        kind=kind, params=params, surface=surf, source_type=source_type, extents=extents,
        parameter_range=tuple(face.ParameterRange),
        u_periodic=bool(surface_obj.isUPeriodic()), v_periodic=bool(surface_obj.isVPeriodic()),
        u_period=surface_obj.UPeriod() if surface_obj.isUPeriodic() else None,
        v_period=surface_obj.VPeriod() if surface_obj.isVPeriodic() else None,
        fitted=native is None and surf is not None, deviation=dev, boundary_deviation=dev_b,
        normal_deviation_deg=ang, area=face.Area, closest=closest, notes=notes)


# samples per parameter direction of a fitted face's check against its fit (fit_deviation)
FIT_CHECK_GRID = 32


def fit_deviation(face, info, n=FIT_CHECK_GRID):
    """(largest distance, largest normal angle in degrees, largest distance relative to
    the local radius) of a fitted face's own surface from its fit, on an n x n grid of its
    parameter box borders included: recognition's samples are cell centres only (a fit
    may hold there and not between them or at the borders; the fusee's fitted faces
    are all exact to about 1e-10 deg)."""
    u0, u1, v0, v1 = face.ParameterRange
    U, V = np.meshgrid(np.linspace(u0, u1, n), np.linspace(v0, v1, n), indexing="ij")
    _, P, N = _face_samples(face, U.ravel(), V.ravel())
    if not len(P):
        return 0.0, 0.0, 0.0
    d = np.abs(info.surface.signed_distance(P))
    ang = S.angle_deg(N, info.surface.normal(P))
    relative = 0.0
    if info.kind != "plane":
        relative = float(np.max(d / np.maximum(np.abs(info.surface.char_radius(P)), 1e-300)))
    return float(d.max()), float(np.nanmax(ang)), relative


def _numpy_samples(face, u, v):
    """Points and oriented unit normals of a face at (u, v) by the numpy evaluator of its
    surface (verification.bspline: B-splines, Beziers, revolutions), or (None, None)."""
    from NagataWB.verification import bspline
    if not bspline.supports(face.Surface):
        return None, None
    try:
        ev = bspline.from_freecad(face.Surface, box=face.ParameterRange)
    except bspline.BSplineError:
        return None, None
    x, xu, xv = ev.evaluate(u, v, 1)[:3]
    n = np.cross(xu, xv)
    length = np.linalg.norm(n, axis=1)
    # no normal where the parametrisation degenerates (a pole: FreeCAD's normalAt
    # raises there; the rounding noise of a zero cross product points anywhere)
    scale = np.maximum(np.linalg.norm(xu, axis=1), np.linalg.norm(xv, axis=1)) ** 2
    with np.errstate(invalid="ignore", divide="ignore"):
        n = np.where((length > 1e-8 * scale)[:, None], n / length[:, None], np.nan)
    return x, (-n if face.Orientation == "Reversed" else n)


def as_freeform(face, info, why):
    """The FaceInfo of a face whose fit is refused: free-form, with the refused fit and
    why in its notes and `closest`."""
    closest = {"kind": info.kind, "deviation": info.deviation, "relative": None,
               "normal_deg": info.normal_deviation_deg}
    return dataclasses.replace(info, kind="freeform", params={}, surface=None, fitted=False,
                               extents=dict(_freeform_extents(face), area=face.Area),
                               closest=closest, notes=list(info.notes) + [why])


def classify_shape(shape, rel_tol=1e-6):
    """FaceInfo of every face of a Part.Shape, `index` = its 1-based FaceN."""
    infos = []
    for i, face in enumerate(shape.Faces):
        info = recognize(face, rel_tol)
        info.index = i + 1
        infos.append(info)
    return infos


def summary(infos):
    """Count of faces per kind (every kind present, zeros included) and the total."""
    counts = {kind: 0 for kind in KINDS}
    for info in infos:
        counts[info.kind] += 1
    counts["total"] = len(infos)
    return counts
