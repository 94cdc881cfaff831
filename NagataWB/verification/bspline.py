# SPDX-License-Identifier: LGPL-2.1-or-later
"""Vectorised evaluation of FreeCAD B-spline and Bezier surfaces (NURBS included).

FreeCAD answers Surface.value/getDN/normal/curvature one point at a time, about 10-30 us
each from Python; free-form verification needs millions of them.  Here the surface's
poles, weights and knots are read once and the point with its first and second
derivatives is evaluated at whole arrays of (u, v).

Evaluation per knot span: on span [t_l, t_l+1) of each direction the k+1 B-splines that
act there are polynomials, whose Taylor coefficients at the span's middle come from
scipy's BSpline basis (derivatives of an identity-coefficient spline, as
PPoly.from_spline does).  With the poles of a span pair they give the surface there as
one bivariate polynomial in local coordinates s = (u - middle) / half-width in [-1, 1]
(better conditioned than [0, 1]); points are grouped by span pair and each group is a
matrix product with that polynomial's coefficients.

Rational surfaces are evaluated in homogeneous coordinates (w P, w) and divided out with
the quotient rule.  Periodic surfaces are read from a copy turned non-periodic by OCC
(same geometry and parameters over one period, checked against the original at
construction), and parameters are wrapped into that period before evaluation.
"""
import numpy as np
from scipy.interpolate import BSpline

SUPPORTED = ("BSplineSurface", "BezierSurface", "SurfaceOfExtrusion")
# an extrusion C(u) + v d is read as the B-spline surface of degree 1 in v through the
# curve's poles at the two ends of the face's v range (exact: linear in v, weights of u only)
EXTRUDED_CURVES = ("BSplineCurve", "BezierCurve")
# a surface of revolution turns its profile C(v) about its axis by the angle u (OCC's
# parameters): the profile evaluated with numpy, the turn in closed form, as exact
REVOLVED_CURVES = ("BSplineCurve", "BezierCurve", "Line", "LineSegment", "Circle",
                   "ArcOfCircle", "Ellipse", "ArcOfEllipse")
# relative agreement of the non-periodic copy with the original surface
COPY_RTOL = 1e-9
# a foot whose |S_u x S_v| is below this fraction of the face's typical value has no
# normal of its own (a pole of a sphere, the apex of a cone): OCC finds the normal there
# from higher derivatives and defines no curvature
DEGENERATE_RTOL = 1e-9
# points per evaluation block: bounds the intermediate arrays
BLOCK_POINTS = 200_000


class BSplineError(ValueError):
    pass


def supports(surface):
    kind = type(surface).__name__
    if kind == "SurfaceOfExtrusion":
        return type(surface.BasisCurve).__name__ in EXTRUDED_CURVES
    if kind == "SurfaceOfRevolution":
        return type(surface.BasisCurve).__name__ in REVOLVED_CURVES
    return kind in SUPPORTED


def from_freecad(surface, box=None, check=True):
    """The numpy evaluator of a FreeCAD surface that supports() accepts: a NurbsSurface,
    or a RevolutionSurface for a SurfaceOfRevolution; box: its face's parameter box."""
    if type(surface).__name__ == "SurfaceOfRevolution":
        out = RevolutionSurface.from_freecad(surface)
        if check:
            out.check_against(surface, box=box)
        return out
    return NurbsSurface.from_freecad(surface, check=check, box=box)


class NurbsSurface:
    """A tensor-product NURBS surface: poles (nu, nv, 3), weights (nu, nv) or None,
    flat knot vectors, degrees, and the period of each direction (None if not periodic).
    The parameter domain of direction u is [uknots[udegree], uknots[nu]]."""

    def __init__(self, poles, weights, uknots, vknots, udegree, vdegree, uperiod=None, vperiod=None):
        poles = np.asarray(poles, dtype=float)
        if poles.ndim != 3 or poles.shape[2] != 3:
            raise BSplineError("poles: expected an (nu, nv, 3) array, got shape %s" % (poles.shape,))
        nu, nv = poles.shape[:2]
        self.degrees = (int(udegree), int(vdegree))
        self.knots = (np.asarray(uknots, dtype=float), np.asarray(vknots, dtype=float))
        for name, t, n, k in (("u", self.knots[0], nu, self.degrees[0]), ("v", self.knots[1], nv, self.degrees[1])):
            if len(t) != n + k + 1:
                raise BSplineError("%s knots: %d knots for %d poles of degree %d (need %d)"
                                   % (name, len(t), n, k, n + k + 1))
            if np.any(np.diff(t) < 0):
                raise BSplineError("%s knots: not non-decreasing" % name)
        self.rational = weights is not None and not np.allclose(weights, np.ravel(weights)[0], rtol=0, atol=0)
        if self.rational:
            w = np.asarray(weights, dtype=float)
            if w.shape != (nu, nv) or np.any(w <= 0):
                raise BSplineError("weights: expected positive (nu, nv) = (%d, %d) values" % (nu, nv))
            coef = np.concatenate([poles * w[..., None], w[..., None]], axis=2)
        else:
            coef = poles
        self.poles = poles
        self.weights = None if not self.rational else np.asarray(weights, dtype=float)
        self.coef = coef
        self.width = coef.shape[2]
        ku, kv = self.degrees
        self.domain = ((self.knots[0][ku], self.knots[0][nu]), (self.knots[1][kv], self.knots[1][nv]))
        self.periods = (uperiod, vperiod)
        self._spans = (_SpanBasis(self.knots[0], ku), _SpanBasis(self.knots[1], kv))
        self._v_first = kv > ku
        self._patches = {}

    @classmethod
    def from_freecad(cls, surface, check=True, box=None):
        """From a Part.BSplineSurface or Part.BezierSurface, or a Part.SurfaceOfExtrusion
        of a B-spline or Bezier curve over the parameter box (u0, u1, v0, v1) of its face
        (an extrusion is unbounded in v).  A Bezier surface is read as the B-spline with
        its poles and end knots of multiplicity degree + 1 (FreeCAD 0.20's
        BezierSurface.toBSpline() approximates: 44 x 16 poles for a rational 4 x 3 net,
        3e-10 off)."""
        kind = type(surface).__name__
        if kind not in SUPPORTED or not supports(surface):
            raise BSplineError("surface: a %s is not a B-spline or Bezier surface" % kind)
        if kind == "SurfaceOfExtrusion":
            out = cls._extrusion(surface, box)
            if check:
                out.check_against(surface, box=box)
            return out
        original = surface
        bezier = kind == "BezierSurface"
        periods = (None, None) if bezier else (surface.UPeriod() if surface.isUPeriodic() else None,
                                               surface.VPeriod() if surface.isVPeriodic() else None)
        if periods != (None, None):
            surface = surface.copy()
            if periods[0] is not None:
                surface.setUNotPeriodic()
            if periods[1] is not None:
                surface.setVNotPeriodic()
        poles = np.array([[tuple(p) for p in row] for row in surface.getPoles()], dtype=float)
        weights = np.array(surface.getWeights(), dtype=float)
        if bezier:
            uknots = np.repeat([0.0, 1.0], surface.UDegree + 1)
            vknots = np.repeat([0.0, 1.0], surface.VDegree + 1)
        else:
            uknots = np.repeat(surface.getUKnots(), surface.getUMultiplicities())
            vknots = np.repeat(surface.getVKnots(), surface.getVMultiplicities())
        out = cls(poles, weights, uknots, vknots, surface.UDegree, surface.VDegree, *periods)
        if check:
            out.check_against(original)
        return out

    @classmethod
    def _extrusion(cls, surface, box):
        if box is None:
            raise BSplineError("surface: an extrusion needs its face's parameter box")
        _, _, v0, v1 = box
        if not (np.isfinite(v0) and np.isfinite(v1) and v1 > v0):
            raise BSplineError("surface: extrusion over an empty or unbounded v range [%g, %g]" % (v0, v1))
        poles, weights, knots, degree, period = _curve_poles(surface.BasisCurve)
        d = np.array(tuple(surface.Direction), dtype=float)
        net = np.stack([poles + v0 * d, poles + v1 * d], axis=1)
        return cls(net, np.stack([weights, weights], axis=1), knots, [v0, v0, v1, v1], degree, 1, period, None)

    def check_against(self, surface, n=5, box=None):
        """Raise BSplineError unless this agrees with the FreeCAD surface on an n x n grid
        over its parameter bounds, or the box (u0, u1, v0, v1) given (the unperiodic copy
        and the knot reading)."""
        _check_values(self, surface, surface.bounds() if box is None else box, n,
                      float(np.ptp(self.poles.reshape(-1, 3), axis=0).max()))

    def wrap(self, u, v):
        """Parameters of periodic directions moved into the evaluated period."""
        out = []
        for t, (a, _), period in zip((u, v), self.domain, self.periods):
            t = np.asarray(t, dtype=float)
            if period is not None:
                t = a + np.mod(t - a, period)
            out.append(t)
        return out

    def evaluate(self, u, v, order=1):
        """Point and derivatives at arrays u, v of one shape: order 0 (S,), 1 (S, Su, Sv),
        2 (S, Su, Sv, Suu, Suv, Svv), each of shape u.shape + (3,).  Parameters outside
        the domain are clamped to it (after wrapping periodic ones)."""
        u, v = np.broadcast_arrays(*self.wrap(u, v))
        shape = u.shape
        u = np.clip(u.ravel(), *self.domain[0])
        v = np.clip(v.ravel(), *self.domain[1])
        out = [np.empty((len(u), 3)) for _ in range((1, 3, 6)[order])]
        for s in range(0, len(u), BLOCK_POINTS):
            parts = self._evaluate_block(u[s:s + BLOCK_POINTS], v[s:s + BLOCK_POINTS], order)
            for o, p in zip(out, parts):
                o[s:s + BLOCK_POINTS] = p
        return tuple(o.reshape(shape + (3,)) for o in out)

    def _patch(self, i, j):
        """Coefficients of the surface on span pair (i, j) as a polynomial in the local
        coordinates, C[p, q] multiplying s^p t^q, laid out for _evaluate_block: rows of
        the direction with more terms (the matrix product's inner dimension) first."""
        key = (i, j)
        if key not in self._patches:
            bu, bv = self._spans
            A, B = bu.degree + 1, bv.degree + 1
            a0, b0 = bu.first[i], bv.first[j]
            poles = self.coef[a0:a0 + A, b0:b0 + B]
            C = np.einsum("pa,qb,abw->pqw", bu.taylor[i], bv.taylor[j], poles)
            if self._v_first:
                C = C.transpose(1, 0, 2)
            self._patches[key] = np.ascontiguousarray(C.reshape(C.shape[0], -1))
        return self._patches[key]

    def _evaluate_block(self, u, v, order):
        bu, bv = self._spans
        width = self.width
        iu, Pu = bu.powers(u, order)
        iv, Pv = bv.powers(v, order)
        pairs = ((0, 0), (1, 0), (0, 1), (2, 0), (1, 1), (0, 2))[:(1, 3, 6)[order]]
        # the matrix product runs over the direction with more terms, the rest is a
        # short sum per point
        if self._v_first:
            first, second, pairs_fs = Pv, Pu, [(e, d) for d, e in pairs]
            inner = bu.degree + 1
        else:
            first, second, pairs_fs = Pu, Pv, pairs
            inner = bv.degree + 1
        # grouped by span pair: a whole group is one matrix product per derivative
        key = iu * len(bv.first) + iv
        single = len(key) == 0 or np.all(key == key[0])
        if not single:
            perm = np.argsort(key, kind="stable")
            key = key[perm]
            first = [p[perm] for p in first]
            second = [p[perm] for p in second]
            iu, iv = iu[perm], iv[perm]
        bounds = np.flatnonzero(np.r_[True, key[1:] != key[:-1], True])
        H = [np.empty((len(u), width)) for _ in pairs]
        for lo, hi in zip(bounds[:-1], bounds[1:]):
            C = self._patch(iu[lo], iv[lo])
            R = [_thin_product(first[d][lo:hi], C).reshape(-1, inner, width) for d in range(order + 1)]
            for h, (d, e) in zip(H, pairs_fs):
                h[lo:hi] = np.einsum("gb,gbw->gw", second[e][lo:hi], R[d])
        if not single:
            inverse = np.empty_like(perm)
            inverse[perm] = np.arange(len(perm))
            H = [h[inverse] for h in H]
        if not self.rational:
            return H
        # quotient rule on homogeneous A = w S, W = w
        A = [h[:, :3] for h in H]
        W = [h[:, 3:] for h in H]
        S = A[0] / W[0]
        out = [S]
        if order >= 1:
            Su = (A[1] - W[1] * S) / W[0]
            Sv = (A[2] - W[2] * S) / W[0]
            out += [Su, Sv]
        if order >= 2:
            out.append((A[3] - 2 * W[1] * Su - W[3] * S) / W[0])
            out.append((A[4] - W[1] * Sv - W[2] * Su - W[4] * S) / W[0])
            out.append((A[5] - 2 * W[2] * Sv - W[5] * S) / W[0])
        return out


def _curve_poles(curve):
    """(poles (n, 3), weights (n,), flat knots, degree, period or None) of a B-spline or
    Bezier curve (a periodic one read from a non-periodic copy over one period)."""
    period = None
    if type(curve).__name__ == "BezierCurve":
        knots = np.repeat([0.0, 1.0], curve.Degree + 1)
    else:
        if curve.isPeriodic():
            period = curve.period()
            curve = curve.copy()
            curve.setNotPeriodic()
        knots = np.repeat(curve.getKnots(), curve.getMultiplicities())
    poles = np.array([tuple(p) for p in curve.getPoles()], dtype=float)
    weights = np.array(curve.getWeights(), dtype=float)
    return poles, weights, knots, curve.Degree, period


class ProfileCurve:
    """A FreeCAD curve C(t) with C' and C'' at arrays of t, in its own parameter: a
    B-spline or Bezier curve through NurbsSurface (a surface of degree 1 across whose two
    pole rows are the curve's: its u derivatives are the curve's), a line as a point and
    a direction, a circle or ellipse as centre + a cos t + b sin t (each read back from
    FreeCAD's own values, so the parameter is FreeCAD's)."""

    def __init__(self, curve):
        kind = type(curve).__name__
        if kind not in REVOLVED_CURVES:
            raise BSplineError("curve: a %s is not evaluated with numpy" % kind)
        self.period = None
        self.nurbs = None
        self.domain = (-np.inf, np.inf)
        value = lambda t: np.array(tuple(curve.value(t)), dtype=float)
        if kind in ("BSplineCurve", "BezierCurve"):
            poles, weights, knots, degree, self.period = _curve_poles(curve)
            self.nurbs = NurbsSurface(np.stack([poles, poles], axis=1), np.stack([weights, weights], axis=1),
                                      knots, [0.0, 0.0, 1.0, 1.0], degree, 1, self.period, None)
            self.domain = self.nurbs.domain[0]
            self.kind = "nurbs"
        elif kind in ("Line", "LineSegment"):
            self.origin = value(0.0)
            self.direction = value(1.0) - self.origin
            self.kind = "line"
        else:
            self.centre = 0.5 * (value(0.0) + value(np.pi))
            self.a = value(0.0) - self.centre
            self.b = value(0.5 * np.pi) - self.centre
            self.period = 2.0 * np.pi
            self.kind = "conic"

    def evaluate(self, t, order=2):
        """(C, C', C'') at t (m,), each (m, 3); t clamped to a B-spline's domain."""
        t = np.asarray(t, dtype=float).ravel()
        if self.kind == "nurbs":
            ev = self.nurbs.evaluate(t, np.zeros_like(t), order)
            return tuple(ev[k] for k in (0, 1, 3)[:order + 1])
        if self.kind == "line":
            c = self.origin + t[:, None] * self.direction
            d = np.broadcast_to(self.direction, c.shape)
            return (c, d, np.zeros_like(c))[:order + 1]
        cos, sin = np.cos(t)[:, None], np.sin(t)[:, None]
        c = self.centre + cos * self.a + sin * self.b
        return (c, -sin * self.a + cos * self.b, self.centre - c)[:order + 1]


class RevolutionSurface:
    """A Part.SurfaceOfRevolution S(u, v) = L + R(u) (C(v) - L): the profile C turned by
    the angle u about the axis through L along the unit A.  The turn's derivatives are
    cross products with A: S_u = A x (S - L), S_uu = A x S_u, S_v = R(u) C', S_uv =
    A x S_v, S_vv = R(u) C''.  The same interface as NurbsSurface (domain, periods,
    evaluate); u is periodic, v as its profile."""

    def __init__(self, profile, location, axis):
        self.profile = profile
        self.location = np.asarray(location, dtype=float)
        a = np.asarray(axis, dtype=float)
        self.axis = a / np.linalg.norm(a)
        self.domain = ((-np.inf, np.inf), profile.domain)
        self.periods = (2.0 * np.pi, profile.period)

    @classmethod
    def from_freecad(cls, surface):
        if not supports(surface) or type(surface).__name__ != "SurfaceOfRevolution":
            raise BSplineError("surface: a %s is not a revolution of a curve evaluated with "
                               "numpy" % type(surface).__name__)
        return cls(ProfileCurve(surface.BasisCurve), tuple(surface.Location), tuple(surface.Direction))

    def _turn(self, p, cos, sin):
        """Vectors p (m, 3) turned by the angles whose cos, sin (m, 1) are given."""
        a = self.axis
        return p * cos + np.cross(a, p) * sin + np.outer(p @ a, a) * (1.0 - cos)

    def evaluate(self, u, v, order=1):
        """As NurbsSurface.evaluate (v clamped to the profile's domain)."""
        u, v = np.broadcast_arrays(np.asarray(u, dtype=float), np.asarray(v, dtype=float))
        shape = u.shape
        u, v = u.ravel(), v.ravel()
        if self.profile.period is None:
            v = np.clip(v, *self.profile.domain)
        curve = self.profile.evaluate(v, order)
        cos, sin = np.cos(u)[:, None], np.sin(u)[:, None]
        arm = self._turn(curve[0] - self.location, cos, sin)
        out = [self.location + arm]
        a = self.axis
        if order >= 1:
            su = np.cross(a, arm)
            sv = self._turn(curve[1], cos, sin)
            out += [su, sv]
        if order >= 2:
            out += [np.cross(a, su), np.cross(a, sv), self._turn(curve[2], cos, sin)]
        return tuple(o.reshape(shape + (3,)) for o in out)

    def check_against(self, surface, n=5, box=None):
        """Raise BSplineError unless this agrees with FreeCAD on an n x n grid of the box
        (u0, u1, v0, v1), by default the surface's bounds."""
        box = surface.bounds() if box is None else box
        if not all(np.isfinite(box)):
            raise BSplineError("surface: revolution over an unbounded box")
        _check_values(self, surface, box, n)


def _check_values(ours, surface, box, n, size=None):
    """Raise BSplineError unless evaluator `ours` gives FreeCAD's points on an n x n grid
    of the box (u0, u1, v0, v1), within COPY_RTOL of size (default: FreeCAD's points'
    extent)."""
    u0, u1, v0, v1 = box
    us, vs = np.meshgrid(np.linspace(u0, u1, n), np.linspace(v0, v1, n), indexing="ij")
    mine = ours.evaluate(us.ravel(), vs.ravel(), 0)[0]
    theirs = np.array([tuple(surface.value(a, b)) for a, b in zip(us.ravel(), vs.ravel())])
    size = max(float(np.ptp(theirs, axis=0).max()) if size is None else size, 1e-300)
    err = float(np.abs(mine - theirs).max())
    if not err <= COPY_RTOL * size:
        raise BSplineError("surface: the numpy evaluation differs from FreeCAD's by %.3g "
                           "(size %.3g)" % (err, size))


# rows per matrix product: cache-sized, and below OpenBLAS's threading threshold
# (m n k < 65536 * 4), above which it starts threads for these thin products and spins a
# second core for little gain (measured on the U-channel's free-form faces, 2 shared cores:
# 1.5 to 2.2 times the CPU time for at most 1.3x less wall time)
PRODUCT_ROWS = 2048


def _thin_product(a, b):
    """a (m, k) @ b (k, n) in blocks of PRODUCT_ROWS rows."""
    out = np.empty((a.shape[0], b.shape[1]))
    for s in range(0, a.shape[0], PRODUCT_ROWS):
        np.matmul(a[s:s + PRODUCT_ROWS], b, out=out[s:s + PRODUCT_ROWS])
    return out


class _SpanBasis:
    """The B-splines of one direction span by span: for every non-empty knot span
    [t_l, t_l+1) of the domain, the first B-spline acting there (first[i]) and the
    Taylor coefficients of the k+1 acting ones in s = (x - middle) / half-width
    (taylor[i][p, a] multiplies s^p in B-spline first[i] + a)."""

    def __init__(self, t, k):
        n = len(t) - k - 1
        self.t, self.degree = t, k
        spans = np.array([l for l in range(k, n) if t[l + 1] > t[l]], dtype=np.intp)
        if not len(spans):
            raise BSplineError("knots: the domain [%g, %g] is empty" % (t[k], t[n]))
        self.left = t[spans]
        self.middle = 0.5 * (t[spans] + t[spans + 1])
        self.width = 0.5 * (t[spans + 1] - t[spans])         # half widths
        self.first = spans - k
        # B-spline derivatives inside the span: the polynomial of that span
        basis = BSpline(t, np.eye(n), k, extrapolate=True)
        window = self.first[:, None] + np.arange(k + 1)
        taylor = np.empty((len(spans), k + 1, k + 1))
        factorial = 1.0
        for p in range(k + 1):
            if p:
                factorial *= p
            values = basis(self.middle, nu=p) if p else basis(self.middle)
            taylor[:, p, :] = np.take_along_axis(values, window, axis=1) * (self.width[:, None] ** p / factorial)
        self.taylor = taylor
        # span number of every knot interval (clamped to the domain's spans)
        self._edges = self.left[1:]

    def powers(self, x, order):
        """Span number (m,) of each x and the local power rows [d^j/dx^j (s^0 .. s^k)]
        for j = 0..order, each (m, k+1)."""
        i = np.searchsorted(self._edges, x, side="right")
        s = (x - self.middle[i]) / self.width[i]
        k = self.degree
        # rows (k+1, m) while building: contiguous products
        pw = np.empty((k + 1, len(x)))
        pw[0] = 1.0
        for p in range(1, k + 1):
            np.multiply(pw[p - 1], s, out=pw[p])
        out = [pw.T]
        scale = 1.0 / self.width[i]
        for j in range(1, order + 1):
            # d^j/dx^j s^p = p!/(p-j)! s^(p-j) / h^j
            d = np.zeros((k + 1, len(x)))
            factor = scale ** j
            for p in range(j, k + 1):
                falling = float(np.prod(np.arange(p - j + 1, p + 1)))
                np.multiply(pw[p - j], falling * factor, out=d[p])
            out.append(d.T)
        return i, out


def unit_normals(Su, Sv, scale):
    """Su x Sv normalised, and a mask of the degenerate ones (|Su x Sv| <= DEGENERATE_RTOL
    * scale), whose normal is left NaN."""
    n = np.cross(Su, Sv)
    length = np.linalg.norm(n, axis=-1)
    degenerate = ~(length > DEGENERATE_RTOL * scale)
    with np.errstate(invalid="ignore", divide="ignore"):
        n = n / np.where(degenerate, np.nan, length)[..., None]
    return n, degenerate


def principal_curvatures(Su, Sv, Suu, Suv, Svv, normal):
    """(k_max, k_min) from the first and second fundamental forms, signed against
    `normal` (unit, (..., 3)); NaN where the first form is singular."""
    E = np.einsum("...i,...i->...", Su, Su)
    F = np.einsum("...i,...i->...", Su, Sv)
    G = np.einsum("...i,...i->...", Sv, Sv)
    L = np.einsum("...i,...i->...", Suu, normal)
    M = np.einsum("...i,...i->...", Suv, normal)
    N = np.einsum("...i,...i->...", Svv, normal)
    with np.errstate(invalid="ignore", divide="ignore"):
        det = E * G - F * F
        det = np.where(det > 0, det, np.nan)
        gauss = (L * N - M * M) / det
        mean = (E * N - 2 * F * M + G * L) / (2 * det)
        root = np.sqrt(np.maximum(mean * mean - gauss, 0.0))
    return mean + root, mean - root
