# SPDX-License-Identifier: LGPL-2.1-or-later
"""Exact reference surfaces and the seed's error measures (SEED.md section 3).

Every surface answers, for points x (..., 3):
  foot(x)           nearest point of the (untrimmed) surface,
  normal(x)         unit normal there, oriented by `sense` (+1: away from the axis or
                    centre, as the seed's radial direction; -1: towards it; planes:
                    +1 is the given normal),
  signed_distance(x) distance from the surface along that oriented normal,
  char_radius(x)    the seed's r: cylinder and sphere radius, the cone's r' (distance
                    from the axis to the surface measured along the surface normal),
                    the torus minor radius; inf for a plane,
and the measures
  radial_error_percent(x) = ((x - o).n_radial - r) / r * 100   (seed eq. 9; positive
                    outside, i.e. away from the axis or centre, whatever `sense` is;
                    NaN where r is undefined: planes, a cone's apex),
  radial_origin(x)  that o (axis point, centre, tube centre),
  normal_error_deg(x, n)  = angle between n and the oriented exact normal (seed eq. 10).
"""
import abc

import numpy as np


def _norm(v):
    """|v| over the last axis of size 3, component-wise (faster than linalg.norm here)."""
    return np.sqrt(_dot(v, v))


def _dot(a, b):
    a = np.asarray(a)
    b = np.asarray(b)
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def _cross(a, b):
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def _unit(v):
    n = _norm(v)[..., None]
    return np.divide(v, n, out=np.zeros_like(v), where=n > 0)


def angle_deg(a, b):
    """Angle between vectors in degrees, accurate for tiny angles (atan2 of |a x b|, a.b);
    0 or 180 where a vector is zero, by the sign of that zero (see normal_angle_deg for the
    error measure's rule)."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    return np.degrees(np.arctan2(_norm(_cross(a, b)), _dot(a, b)))


def normal_angle_deg(n, exact):
    """Seed eq. 10 for patch normals n against exact normals: the angle in degrees, NaN
    where n is zero (a singular patch point, e.g. a collapsed corner, has no normal to
    judge; error measures skip NaN)."""
    n = np.asarray(n, dtype=float)
    return np.where(_dot(n, n) == 0, np.nan, angle_deg(n, exact))


DEVIATION_BLOCK = 16384


def _any_perpendicular(axis):
    helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e = np.cross(axis, helper)
    return e / np.linalg.norm(e)


class Surface(abc.ABC):
    kind = None
    sense = 1.0
    # radial error (a ratio to r) is left undefined where r is below this: near a cone
    # apex r' goes to zero and any distance, even the CAD file's own tolerance, becomes
    # an unbounded percentage (the seed studied truncated cones for this reason)
    min_char_radius = 0.0

    @abc.abstractmethod
    def params(self):
        """The defining parameters as a JSON-ready dict."""

    @abc.abstractmethod
    def normal(self, x):
        """Oriented unit normal at the foot point of x."""

    @abc.abstractmethod
    def signed_distance(self, x):
        """Distance of x from the surface along the oriented normal."""

    @abc.abstractmethod
    def char_radius(self, x):
        """The seed's characteristic radius r at the foot point of x."""

    def radial_error_percent(self, x):
        """Seed eq. 9 in percent; NaN where r is not a finite positive number (planes, the
        cone's apex and the far side of it)."""
        x = np.asarray(x, dtype=float)
        r = self.char_radius(x)
        defined = np.isfinite(r) & (r > 0)
        return np.where(defined, self.sense * self.signed_distance(x) / np.where(defined, r, 1.0) * 100.0,
                        np.nan)

    def radial_origin(self, x):
        """The seed's o for eq. 9: the point from which the radius r is measured along the
        exact normal (x - o).n - r is the signed distance).  NaN where r is undefined."""
        x = np.asarray(x, dtype=float)
        r = self.char_radius(x)
        defined = (np.isfinite(r) & (r > 0))[..., None]
        outward = self.sense * self.normal(x)
        return np.where(defined, self.foot(x) - np.where(defined, r[..., None], 0.0) * outward, np.nan)

    def normal_error_deg(self, x, n):
        """Seed eq. 10 in degrees; NaN where the patch normal n is zero."""
        return normal_angle_deg(n, self.normal(x))

    def geometry(self, x):
        """(signed_distance, normal, char_radius) of x in one pass (subclasses share the work)."""
        return self.signed_distance(x), self.normal(x), self.char_radius(x)

    def deviation(self, x, n):
        """(signed distance, radial error %, normal error deg) of points x with normals n:
        what core.errors.measure asks of a reference, in one pass over x, in blocks of
        DEVIATION_BLOCK points (small temporaries stay in cache and are reused)."""
        x, n = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(n, dtype=float))
        shape = x.shape[:-1]
        xf, nf = x.reshape(-1, 3), n.reshape(-1, 3)
        out = np.empty((3, xf.shape[0]))
        for start in range(0, xf.shape[0], DEVIATION_BLOCK):
            sl = slice(start, start + DEVIATION_BLOCK)
            d, normal, r = self.geometry(xf[sl])
            defined = np.isfinite(r) & (r > self.min_char_radius)
            out[0, sl] = d
            out[1, sl] = np.where(defined, self.sense * d / np.where(defined, r, 1.0) * 100.0, np.nan)
            out[2, sl] = normal_angle_deg(nf[sl], normal)
        return tuple(o.reshape(shape) for o in out)

    def foot(self, x):
        x = np.asarray(x, dtype=float)
        return x - self.signed_distance(x)[..., None] * self.normal(x)


class Plane(Surface):
    kind = "plane"

    def __init__(self, point, normal):
        self.point = np.asarray(point, dtype=float)
        self.n = _unit(np.asarray(normal, dtype=float))

    def params(self):
        return {"point": self.point.tolist(), "normal": self.n.tolist()}

    def normal(self, x):
        return np.broadcast_to(self.n, np.shape(x)).copy()

    def signed_distance(self, x):
        return _dot(np.asarray(x, dtype=float) - self.point, self.n)

    def char_radius(self, x):
        return np.full(np.shape(x)[:-1], np.inf)


class _Axial(Surface):
    """Surfaces of revolution about an axis through `center` along unit `axis`."""

    def __init__(self, center, axis, sense=1.0):
        self.center = np.asarray(center, dtype=float)
        self.axis = _unit(np.asarray(axis, dtype=float))
        self.sense = float(sense)

    def _cyl_coords(self, x):
        """Axial coordinate z, distance rho from the axis, unit radial direction e."""
        rel = np.asarray(x, dtype=float) - self.center
        z = _dot(rel, self.axis)
        radial = rel - z[..., None] * self.axis
        rho = _norm(radial)
        e = np.divide(radial, rho[..., None], out=np.zeros_like(radial), where=rho[..., None] > 0)
        # on the axis any radial direction is as good: pick a fixed one, never zero
        on_axis = rho == 0
        if np.any(on_axis):
            e[on_axis] = _any_perpendicular(self.axis)
        return z, rho, e


class Cylinder(_Axial):
    kind = "cylinder"

    def __init__(self, center, axis, radius, sense=1.0):
        super().__init__(center, axis, sense)
        self.radius = float(radius)

    def params(self):
        return {"center": self.center.tolist(), "axis": self.axis.tolist(), "radius": self.radius}

    def normal(self, x):
        return self.sense * self._cyl_coords(x)[2]

    def signed_distance(self, x):
        return self.sense * (self._cyl_coords(x)[1] - self.radius)

    def char_radius(self, x):
        return np.full(np.shape(x)[:-1], self.radius)

    def geometry(self, x):
        _, rho, e = self._cyl_coords(x)
        return self.sense * (rho - self.radius), self.sense * e, np.full(rho.shape, self.radius)


class Cone(_Axial):
    """Cone with radius `radius` at `center`, growing as radius + z tan(semi_angle) along axis.

    The meridian is taken as a whole straight line: for points on the nappe's side of
    the apex the foot is the nearest cone point; r' (char_radius) is <= 0 at and past the
    apex, where the radial error is undefined (NaN)."""
    kind = "cone"

    def __init__(self, center, axis, radius, semi_angle, sense=1.0):
        super().__init__(center, axis, sense)
        self.radius = float(radius)
        self.semi_angle = float(semi_angle)

    def params(self):
        return {"center": self.center.tolist(), "axis": self.axis.tolist(), "radius": self.radius,
                "semi_angle": self.semi_angle}

    def _meridian(self, x):
        z, rho, e = self._cyl_coords(x)
        ca, sa = np.cos(self.semi_angle), np.sin(self.semi_angle)
        # outward meridian normal (cos a, -sin a) in (rho, z); line through (radius, 0)
        dist = (rho - self.radius) * ca - z * sa
        n = ca * e - sa * self.axis
        return dist, n, z, rho

    def normal(self, x):
        return self.sense * self._meridian(x)[1]

    def signed_distance(self, x):
        return self.sense * self._meridian(x)[0]

    def char_radius(self, x):
        dist, _, z, rho = self._meridian(x)
        rho_foot = rho - dist * np.cos(self.semi_angle)
        return rho_foot / np.cos(self.semi_angle)

    def geometry(self, x):
        dist, n, z, rho = self._meridian(x)
        ca = np.cos(self.semi_angle)
        return self.sense * dist, self.sense * n, (rho - dist * ca) / ca


class Sphere(Surface):
    kind = "sphere"

    def __init__(self, center, radius, sense=1.0):
        self.center = np.asarray(center, dtype=float)
        self.radius = float(radius)
        self.sense = float(sense)

    def params(self):
        return {"center": self.center.tolist(), "radius": self.radius}

    def _radial(self, x):
        rel = np.asarray(x, dtype=float) - self.center
        rho = _norm(rel)
        e = np.divide(rel, rho[..., None], out=np.zeros_like(rel), where=rho[..., None] > 0)
        at_centre = rho == 0
        if np.any(at_centre):
            e[at_centre] = np.array([0.0, 0.0, 1.0])
        return rho, e

    def normal(self, x):
        return self.sense * self._radial(x)[1]

    def signed_distance(self, x):
        return self.sense * (self._radial(x)[0] - self.radius)

    def char_radius(self, x):
        return np.full(np.shape(x)[:-1], self.radius)

    def geometry(self, x):
        rho, e = self._radial(x)
        return self.sense * (rho - self.radius), self.sense * e, np.full(rho.shape, self.radius)


class Torus(_Axial):
    kind = "torus"

    def __init__(self, center, axis, major_radius, minor_radius, sense=1.0):
        super().__init__(center, axis, sense)
        self.major_radius = float(major_radius)
        self.minor_radius = float(minor_radius)

    def params(self):
        return {"center": self.center.tolist(), "axis": self.axis.tolist(),
                "major_radius": self.major_radius, "minor_radius": self.minor_radius}

    def _tube(self, x):
        x = np.asarray(x, dtype=float)
        z, rho, e = self._cyl_coords(x)
        tube_centre = self.center + self.major_radius * e
        rel = x - tube_centre
        dist = _norm(rel)
        n = np.divide(rel, dist[..., None], out=np.zeros_like(rel), where=dist[..., None] > 0)
        at_centre = dist == 0
        if np.any(at_centre):
            n[at_centre] = e[at_centre]
        return dist, n

    def normal(self, x):
        return self.sense * self._tube(x)[1]

    def signed_distance(self, x):
        return self.sense * (self._tube(x)[0] - self.minor_radius)

    def char_radius(self, x):
        return np.full(np.shape(x)[:-1], self.minor_radius)

    def geometry(self, x):
        dist, n = self._tube(x)
        return self.sense * (dist - self.minor_radius), self.sense * n, np.full(dist.shape, self.minor_radius)


SURFACE_KINDS = {cls.kind: cls for cls in (Plane, Cylinder, Cone, Sphere, Torus)}


def nearest_common_point(x, surfaces, iterations=4, rcond=0.02):
    """Points nearest to x (N, 3) that lie on every surface of `surfaces`, by repeated
    minimum-norm steps onto their tangent planes (a Gauss-Newton on the constraints
    signed_distance = 0).  Constraints whose normals are within about rcond radians of
    each other (faces meeting tangentially) are merged by the pseudo-inverse, so the
    point lands midway instead of running along the contact line."""
    x = np.array(x, dtype=float, copy=True)
    if not len(surfaces) or not len(x):
        return x
    for _ in range(iterations):
        normals = np.stack([s.normal(x) for s in surfaces], axis=1)             # (N, k, 3)
        residual = -np.stack([s.signed_distance(x) for s in surfaces], axis=1)  # (N, k)
        step = np.einsum("nij,nj->ni", np.linalg.pinv(normals, rcond=rcond), residual)
        x += step
    return x
