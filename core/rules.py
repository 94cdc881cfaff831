# SPDX-License-Identifier: LGPL-2.1-or-later
"""Sizing rules (seed chapter 2, SEED.md section 4): element type and minimum element
counts per direction for one face and an admissible error.  Pure numpy.

    size_face(kind, dims, radial_percent=None, distance=None, normal_deg=None,
              elements="auto", max_aspect=None) -> Sizing
    arc_elements(radius, angle, radial_percent=None, distance=None, normal_deg=None) -> int
    curvature_elements(curvature, length, tol, normal_factor=1.0) -> (n, half_angle)
    circle_radial_fraction(half_angle), circle_normal_deg(half_angle)   (closed forms)
    sphere_octant_errors(divisions, element) -> maxima of the octant mesh

Tolerances (at least one): radial_percent (percent of the local radius r: r' on cones,
the minor radius on tori), distance (absolute, model units), normal_deg.  A count meets
them when every given maximum is <= its tolerance.

elements: "auto" takes the seed's choice (quads for plane, cylinder, cone and torus;
triangles for the sphere; triangles for free-form faces, which the pipeline meshes
unstructured); "quad" or "tri" forces it ("tri" on a cylinder, cone or torus means the
seed's 4 triangles per quad around a centre node on the surface).

max_aspect caps Ra = axial / circumferential element length (toroidal / poloidal on
tori; longer / shorter side on planes and free-form faces) so a caller can force more
axial elements.  Tori and triangles on cones default to a cap of 2 (the largest ratio
the seed studied); elsewhere there is none (one quad axially suffices).

dims per kind (the names NagataWB.cadinput.recognize produces; aliases in brackets):
  plane     size [a, b]  (or u_length, v_length)
  cylinder  radius, angle (circumferential span, rad), length (axial)
  cone      radius_min, radius_max (distance from the axis at the face's two ends),
            semi_angle (rad, sign ignored, < 90 deg), angle, slant_length
            (slant_length may be omitted when semi_angle > 0)
  sphere    radius; optional lat_min, lat_max (rad) and angle (azimuth span) for the
            per-edge counts "polar" and "azimuthal"
  torus     major_radius, minor_radius, toroidal_angle [angle], poloidal_v0 [v0],
            poloidal_v1 [v1] (rad; 0 = outer equator, pi/2 = top, pi = inner equator,
            so [0, pi/2] is elliptic and [pi/2, pi] hyperbolic)
  freeform  k1_max [max_curvature] (largest principal curvature magnitude), optional
            curvature_u, curvature_v (largest normal curvature along each direction,
            default k1_max), u_length, v_length

Sizing.counts: cylinder, cone {"circumferential", "axial"}; torus {"poloidal",
"toroidal"}; sphere {"divisions"} (elements per 90 deg arc; plus "polar", "azimuthal");
plane {"long", "short"}; freeform {"u", "v"}.

How the counts are found: a first estimate from the circle closed forms (max radial
error (1 - cos a)^2 / (2 cos a), max normal error near t = 0.2113, a = element
half-angle; on a cone a = cos(semi) phi / 2 since r' = rho / cos(semi)), then
confirmation by measuring, with core.errors.measure, a representative strip of the
face's structured mesh (core.elementary) and stepping the count down or up until it
passes and one fewer fails.  The strips carry the whole mesh's maxima by symmetry:
  cylinder  one element (all are congruent);
  cone      one circumferential column, all axial elements (rotational symmetry);
  torus     one toroidal column, all poloidal rows (rotational symmetry);
  sphere    the octant mesh's elements in one of its six symmetric copies.
Several candidate counts are measured in one vectorised call, and results are cached
per strip and per face, so repeated faces cost nothing.  Free-form faces use the
curvature law per direction (exact circle forms at half-angle kappa l / 2, whose leading
terms are SEED.md's (kappa l)^4 / 128 and (kappa l / 2)^3 / (3 sqrt 3)).  No element
spans more than 90 deg of arc.  See docs/rules.md for which seed finding each rule
encodes.
"""
import functools
from dataclasses import dataclass, field

import numpy as np

from . import elementary, errors


def circle_radial_fraction(half_angle):
    """Maximum radial error of a Nagata circle arc of half-angle a, fraction of r:
    (1 - cos a)^2 / (2 cos a), at mid-element; the arc lies outside the circle."""
    c = np.cos(np.asarray(half_angle, dtype=float))
    return (1.0 - c) ** 2 / (2.0 * c)


def _circle_normal_rad_at(t, half_angle):
    """Normal error (rad) at parameter t of the Nagata arc of half-angle a with exact
    normals.  That arc is the quadratic Bezier curve between (cos a, -+sin a) whose middle
    control point (1/cos a, 0) is where the end tangents meet.  Resolving its tangent
    along and across the radius gives, exactly and without cancellation,
        tan(error) = 2 t (1 - t) (1 - 2 t) sin^3 a / cos^2 a
                     / (cos a + sin^2 a (1 - 2 t + 2 t^2) / cos a),
    about 2 t (1 - t) (1 - 2 t) a^3: largest at t = (3 - sqrt 3) / 6 = 0.2113, a^3 / (3 sqrt 3)."""
    ca, sa = np.cos(half_angle), np.sin(half_angle)
    along = 2.0 * t * (1.0 - t) * (1.0 - 2.0 * t) * sa ** 3 / ca ** 2
    across = ca + sa * sa * (1.0 - 2.0 * t + 2.0 * t * t) / ca
    return np.abs(np.arctan2(along, across))


def circle_normal_deg(half_angle):
    """Maximum normal error (degrees) of a Nagata circle arc of half-angle a, found by a
    dense search over t in [0, 1/2] (the arc is symmetric) refined by golden section;
    near a^3 / (3 sqrt 3) rad at t = 0.2113 for small a."""
    a = np.asarray(half_angle, dtype=float)
    flat = a.reshape(-1, 1)
    t = np.linspace(0.0, 0.5, 101)[None, :]
    k = np.argmax(_circle_normal_rad_at(t, flat), axis=1)
    lo = np.clip(t[0, k] - 0.005, 0.0, 0.5)
    hi = np.clip(t[0, k] + 0.005, 0.0, 0.5)
    g = 0.5 * (np.sqrt(5.0) - 1.0)
    aa = flat[:, 0]
    for _ in range(36):
        t1 = hi - g * (hi - lo)
        t2 = lo + g * (hi - lo)
        left = _circle_normal_rad_at(t1, aa) > _circle_normal_rad_at(t2, aa)
        hi = np.where(left, t2, hi)
        lo = np.where(left, lo, t1)
    return np.degrees(_circle_normal_rad_at(0.5 * (lo + hi), aa)).reshape(a.shape)


# ---------------------------------------------------------------- tolerances

class Tolerance:
    """Admissible maxima; None = not asked.  radial_percent: percent of the local radius r
    (r' on cones, the minor radius on tori); distance: absolute (model units); normal_deg."""

    def __init__(self, radial_percent=None, distance=None, normal_deg=None):
        self.radial_percent = _positive("radial_percent", radial_percent)
        self.distance = _positive("distance", distance)
        self.normal_deg = _positive("normal_deg", normal_deg)
        if self.radial_percent is None and self.distance is None and self.normal_deg is None:
            raise ValueError("tolerance: give at least one of radial_percent, distance, normal_deg")

    def key(self):
        return (self.radial_percent, self.distance, self.normal_deg)

    def passes(self, e):
        """e: dict with max_abs_radial_percent, max_distance, max_normal_deg."""
        ok = True
        if self.radial_percent is not None:
            ok &= not (e["max_abs_radial_percent"] > self.radial_percent)
        if self.distance is not None:
            ok &= not (e["max_distance"] > self.distance)
        if self.normal_deg is not None:
            ok &= not (e["max_normal_deg"] > self.normal_deg)
        return bool(ok)

    def growth(self, e):
        """Factor on the element count that would meet the tolerance if the errors scale as
        the circle's (radial ~ n^-4, normal ~ n^-3): > 1 needs more elements."""
        f = []
        if self.radial_percent is not None:
            f.append((e["max_abs_radial_percent"] / self.radial_percent) ** 0.25)
        if self.distance is not None:
            f.append((e["max_distance"] / self.distance) ** 0.25)
        if self.normal_deg is not None:
            f.append((e["max_normal_deg"] / self.normal_deg) ** (1.0 / 3.0))
        f = [x for x in f if np.isfinite(x)]
        return max(f) if f else 1.0


def _positive(name, value):
    if value is None:
        return None
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError("%s: must be a positive number, got %r" % (name, value)) from None
    if not (np.isfinite(v) and v > 0):
        raise ValueError("%s: must be a positive number, got %r" % (name, value))
    return v


# ---------------------------------------------------------------- circle law

MAX_ELEMENT_ANGLE = 0.5 * np.pi  # no element spans more than 90 deg of arc (2 half-angles)


_NORMAL_TABLE = {}


def _circle_normal_fast(alpha):
    """circle_normal_deg by log-log interpolation in a table of 2000 half-angles (relative
    accuracy ~2e-6), with the alpha^3 law below the table (exact there to ~1e-8); for the
    rules' many look-ups."""
    if not _NORMAL_TABLE:
        a = np.geomspace(1e-4, 0.5 * MAX_ELEMENT_ANGLE, 2000)
        _NORMAL_TABLE["log_a"] = np.log(a)
        _NORMAL_TABLE["log_e"] = np.log(circle_normal_deg(a))
    la, le = _NORMAL_TABLE["log_a"], _NORMAL_TABLE["log_e"]
    x = np.log(np.maximum(np.asarray(alpha, dtype=float), 1e-300))
    inside = np.interp(x, la, le)
    return np.exp(np.where(x < la[0], le[0] + 3.0 * (x - la[0]), inside))


def _circle_fraction_ok(alpha, tol, radius):
    ok = np.ones(np.shape(alpha), dtype=bool)
    if tol.radial_percent is not None:
        ok &= circle_radial_fraction(alpha) * 100.0 <= tol.radial_percent
    if tol.distance is not None:
        ok &= circle_radial_fraction(alpha) * radius <= tol.distance
    if tol.normal_deg is not None:
        ok &= _circle_normal_fast(alpha) <= tol.normal_deg
    return ok


def max_half_angle(tol, radius=1.0):
    """Largest half-angle of a Nagata circle element meeting `tol` (bisection on the
    closed forms, which grow monotonically with the half-angle), at most 45 deg."""
    # (one answer per tolerance and radius: the sizing asks the same thousands of times
    # a part, 1 ms each)
    return _max_half_angle(tol.key(), float(radius))


@functools.lru_cache(maxsize=4096)      # (a distance tolerance asks at every radius)
def _max_half_angle(key, radius):
    tol = Tolerance(*key)
    lo, hi = 0.0, 0.5 * MAX_ELEMENT_ANGLE
    if _circle_fraction_ok(np.array(hi), tol, radius):
        return hi
    # bracket on a log grid in one vectorised pass, then bisect
    grid = np.geomspace(1e-7, hi, 400)
    ok = _circle_fraction_ok(grid, tol, radius)
    if ok.any():
        k = int(np.nonzero(ok)[0].max())
        lo, hi = grid[k], grid[min(k + 1, len(grid) - 1)]
    else:
        lo, hi = 0.0, grid[0]
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        if _circle_fraction_ok(np.array(mid), tol, radius):
            lo = mid
        else:
            hi = mid
    return lo


def arc_elements(radius, angle, radial_percent=None, distance=None, normal_deg=None):
    """Minimum number of equal Nagata elements (exact radial normals) on a circular arc of
    `radius` spanning `angle` (rad) that meets the tolerances, by the circle closed forms;
    for CAD edges.  Never fewer than one element per 90 deg."""
    r = _positive("radius", radius)
    a = _positive("angle", angle)
    tol = Tolerance(radial_percent, distance, normal_deg)
    return _arc_count(r, a, tol)


def _arc_count(radius, angle, tol):
    alpha = max_half_angle(tol, radius)
    n = max(1, int(np.ceil(angle / (2.0 * alpha) - 1e-9)))
    while n > 1 and _circle_fraction_ok(np.array(angle / (2.0 * (n - 1))), tol, radius) \
            and angle / (n - 1) <= MAX_ELEMENT_ANGLE * (1 + 1e-12):
        n -= 1
    while not _circle_fraction_ok(np.array(angle / (2.0 * n)), tol, radius) or angle / n > MAX_ELEMENT_ANGLE * (1 + 1e-12):
        n += 1
    return n


def curvature_elements(curvature, length, tol, normal_factor=1.0):
    """Free-form law (SEED.md section 4) along one direction: elements of arc length l
    with kappa l = 2 alpha, alpha the largest circle half-angle meeting the tolerance
    (relative radial error (kappa l)^4 / 128 and normal error (kappa l / 2)^3 / (3 sqrt 3)
    to leading order; the exact circle forms are used, so a circle gets arc_elements).
    normal_factor > 1 tightens the normal tolerance (triangles)."""
    k = abs(float(curvature))
    L = float(length)
    if L <= 0:
        return 1, 0.0
    if k * L == 0:
        return 1, 0.0
    t = tol if normal_factor == 1.0 or tol.normal_deg is None else \
        Tolerance(tol.radial_percent, tol.distance, tol.normal_deg / normal_factor)
    n = _arc_count(1.0 / k, k * L, t)
    return n, k * L / (2.0 * n)


# ---------------------------------------------------------------- the triangle excess (figure 10)

# Relative excess of the 4-triangles-per-quad normal error over the circle's on a cylinder,
# e_tri = e_circle (1 + A + B (1/Ra)^2), fitted by core.study (resources/study/regression.csv,
# checked against it by tests/unit/test_rules.py); used for first estimates and the free-form
# triangle rule only, every canonical count is confirmed by measurement.
TRI_EXCESS_INTERCEPT = -0.0032
TRI_EXCESS_SLOPE = 0.4045


def tri_normal_factor(ratio):
    return 1.0 + TRI_EXCESS_INTERCEPT + TRI_EXCESS_SLOPE / float(ratio) ** 2


# ---------------------------------------------------------------- measured strips

_EVAL_CACHE = {}
CACHE_LIMIT = 200000  # entries (a few floats each) before the caches start afresh
SCREEN_GRID = 16


def _screen(patches, surface):
    """Per-patch maxima on a uniform local grid only (16 intervals, edges included): a lower
    bound of what core.errors.measure finds, at a fraction of its cost."""
    u, v = errors.local_grid(patches.kind, SCREEN_GRID)
    x, _, _, n = patches.evaluate(u, v, derivatives=True)
    d, radial, normal = errors.SurfaceReference(surface).deviation(x, n)

    def top(v):  # NaN samples (undefined radius, degenerate normal) do not count
        v = np.where(np.isnan(v), -np.inf, np.abs(v)).max(axis=1)
        return np.where(np.isinf(v), np.nan, v)
    return top(radial), top(d), top(normal)


def _errors_of(strips, screen=False):
    """Maxima of a list of (key, mesh factory) on one surface, all in one vectorised pass:
    with core.errors.measure, or with the cheaper grid-only _screen; cached by key (a
    mesh is only built when its key is not cached)."""
    if len(_EVAL_CACHE) > CACHE_LIMIT:
        _EVAL_CACHE.clear()
    todo = [(k, make()) for k, make in strips if (k, screen) not in _EVAL_CACHE]
    if todo:
        sets = [m.patches() for _, m in todo]
        cls = type(sets[0])
        merged = cls(np.concatenate([s.nodes for s in sets]), np.concatenate([s.c for s in sets]))
        if screen:
            radial, distance, normal = _screen(merged, todo[0][1].surface)
        else:
            e = errors.measure(merged, todo[0][1].surface)
            radial, distance, normal = e.max_abs_radial_percent, e.max_abs_distance, e.max_normal_deg
        start = 0
        for (k, m), s in zip(todo, sets):
            sl = slice(start, start + len(s))
            start += len(s)
            _EVAL_CACHE[k, screen] = {"max_abs_radial_percent": float(np.nanmax(radial[sl])),
                                      "max_normal_deg": float(np.nanmax(normal[sl])),
                                      "max_distance": float(np.nanmax(distance[sl]))}
    return [_EVAL_CACHE[k, screen] for k, _ in strips]


def _minimal_1d(evaluate, guess, tol, floor):
    """Smallest count meeting tol: searched on the screen (which never overestimates, so a
    count failing there fails), then confirmed upwards with core.errors.measure.
    evaluate(counts, screen) -> maxima."""
    k, _ = _search(lambda ks: evaluate(ks, True), guess, tol, lower=floor)
    e = evaluate([k], False)[0]
    if tol.passes(e):
        return k, e
    return _search(lambda ks: evaluate(ks, False), k + 1, tol, lower=k + 1)


def _minimal_2d(evaluate_nm, guess, tol, n_floor, m_path, m_cap):
    """_pareto on the screen, confirmed with core.errors.measure; if the measured maxima
    miss the tolerance there, _pareto again with measurements only."""
    n, m, _ = _pareto(lambda pairs: evaluate_nm(pairs, True), guess, tol, n_floor, m_path, m_cap)
    e = evaluate_nm([(n, m)], False)[0]
    if tol.passes(e):
        return n, m, e
    return _pareto(lambda pairs: evaluate_nm(pairs, False), n, tol, n_floor, m_path, m_cap)


def _search(evaluate, guess, tol, lower=1, known_pass=None, limit=100000):
    """Smallest integer k >= lower with tol.passes(evaluate(k)), errors falling with k.
    Batches of 3 around a guess, the next guess extrapolated with Tolerance.growth;
    ends when k passes and k - 1 fails (or k == lower).  evaluate takes a list of ints."""
    lo_fail = lower - 1
    hi_pass = known_pass
    found = {}
    guess = max(lower, int(guess))
    for _ in range(40):
        if hi_pass is not None and hi_pass == lo_fail + 1:
            return hi_pass, found.get(hi_pass) or evaluate([hi_pass])[0]
        if hi_pass is not None and hi_pass - lo_fail <= 4:
            window = list(range(lo_fail + 1, hi_pass))
        else:
            window = [k for k in (guess - 1, guess, guess + 1)
                      if k > lo_fail and (hi_pass is None or k < hi_pass)] or [lo_fail + 1]
        for k, e in zip(window, evaluate(window)):
            found[k] = e
            if tol.passes(e):
                hi_pass = k if hi_pass is None else min(hi_pass, k)
            else:
                lo_fail = max(lo_fail, k)
        if hi_pass is not None and lo_fail >= hi_pass:  # not monotone: trust the larger count
            lo_fail = hi_pass - 1
        if hi_pass is None:
            k = max(window)
            guess = max(k + 2, int(np.ceil(k * tol.growth(found[k]))) + 1)
            if guess > limit:
                raise ValueError("tolerance: not reachable with fewer than %d elements per direction" % limit)
        else:
            base = found.get(hi_pass)
            guess = hi_pass - 1 if base is None else int(np.ceil(hi_pass * tol.growth(base)))
            guess = min(max(guess, lo_fail + 2), hi_pass - 1)
    # the extrapolation keeps missing (errors that do not fall smoothly with k, as on a
    # thin torus): plain doubling, then bisection, assuming only that they fall
    k = lo_fail + 1
    while hi_pass is None:
        e = found[k] if k in found else evaluate([k])[0]
        found[k] = e
        if tol.passes(e):
            hi_pass = k
        else:
            lo_fail, k = k, 2 * k
            if k > limit:
                raise ValueError("tolerance: not reachable with fewer than %d elements per direction" % limit)
    while hi_pass - lo_fail > 1:
        k = (lo_fail + hi_pass) // 2
        e = found[k] if k in found else evaluate([k])[0]
        found[k] = e
        if tol.passes(e):
            hi_pass = k
        else:
            lo_fail = k
    return hi_pass, found.get(hi_pass) or evaluate([hi_pass])[0]


# ---------------------------------------------------------------- sizing

@dataclass(frozen=True)
class Sizing:
    """element: "quad" or "tri"; counts: elements per named direction; predicted: maxima
    measured on a representative strip of the structured mesh with these counts (equal to
    the whole structured mesh's by symmetry) or, for free-form faces, the circle law;
    rule: the rule and seed finding used; step: the largest element step the mesher should
    use along the face's natural coordinate where counts alone do not fix the mesh (sphere:
    great-circle angle in rad; plane, free-form: length), else None; aspect: the element's
    axial (toroidal) over circumferential (poloidal) length; limits: per direction, what
    fixed its count ("tolerance", "aspect", "max_element_angle", "one element")."""
    element: str
    counts: dict
    predicted: dict
    rule: str
    step: float = None
    aspect: float = None
    limits: dict = field(default_factory=dict)


KINDS = ("plane", "cylinder", "cone", "sphere", "torus", "freeform")
AUTO_ELEMENT = {"plane": "quad", "cylinder": "quad", "cone": "quad", "torus": "quad", "sphere": "tri",
                "freeform": "tri"}
TORUS_TARGET_ASPECT = 1.0   # seed 2.2.4: Ra = 1 is never the worse choice
TORUS_DEFAULT_CAP = 2.0     # the largest ratio the seed studied


def _dim(dims, *names, default=None, positive=True, kind=""):
    for n in names:
        if n in dims and dims[n] is not None:
            try:
                v = float(dims[n])
            except (TypeError, ValueError):
                raise ValueError("dims[%r]: must be a number, got %r" % (n, dims[n])) from None
            if not np.isfinite(v) or (positive and v <= 0):
                raise ValueError("dims[%r]: must be a positive number, got %r" % (n, dims[n]))
            return v
    if default is not None:
        return float(default)
    raise ValueError("dims: %s needs %s" % (kind, " or ".join(repr(n) for n in names)))


def _axial_for_aspect(length, lc, cap):
    """Axial elements so that (length / m) / lc <= cap (1 without a cap)."""
    if cap is None or length <= 0 or lc <= 0:
        return 1
    return max(1, int(np.ceil(length / (cap * lc) - 1e-9)))


def _angle_floor(angle):
    """Fewest elements keeping every element within MAX_ELEMENT_ANGLE."""
    return max(1, int(np.ceil(angle / MAX_ELEMENT_ANGLE - 1e-9)))


def size_face(kind, dims, radial_percent=None, distance=None, normal_deg=None, elements="auto",
              max_aspect=None):
    """Element type and minimum element counts per direction for one face (see module doc)."""
    if kind not in KINDS:
        raise ValueError("kind: must be one of %s, got %r" % (", ".join(KINDS), kind))
    if not isinstance(dims, dict):
        raise ValueError("dims: must be a dict, got %r" % type(dims).__name__)
    if elements in (None, "auto"):
        element = AUTO_ELEMENT[kind]
    elif elements in ("quad", "tri"):
        element = elements
    else:
        raise ValueError("elements: must be 'auto', 'quad' or 'tri', got %r" % (elements,))
    cap = _positive("max_aspect", max_aspect)
    tol = Tolerance(radial_percent, distance, normal_deg)
    key = (kind, tuple(sorted((k, _hashable(v)) for k, v in dims.items())), tol.key(), element, cap)
    if len(_SIZE_CACHE) > CACHE_LIMIT:
        _SIZE_CACHE.clear()
    hit = _SIZE_CACHE.get(key)
    if hit is None:
        hit = _RULES[kind](dims, tol, element, cap)
        _SIZE_CACHE[key] = hit
    return Sizing(hit.element, dict(hit.counts), dict(hit.predicted), hit.rule, hit.step, hit.aspect,
                  dict(hit.limits))


_SIZE_CACHE = {}


def _hashable(v):
    if isinstance(v, (list, tuple, np.ndarray)):
        return tuple(_hashable(x) for x in v)
    return v


def _plane(dims, tol, element, cap):
    size = dims.get("size")
    if size is not None:
        a, b = sorted((abs(float(size[0])), abs(float(size[1]))), reverse=True)
    else:
        a, b = sorted((_dim(dims, "u_length", "length_u", default=0.0, positive=False),
                       _dim(dims, "v_length", "length_v", default=0.0, positive=False)), reverse=True)
    long_count = 1
    if cap is not None and b > 0:
        long_count = max(1, int(np.ceil(a / (max(cap, 1.0) * b) - 1e-9)))
    step = a / long_count if a > 0 else None
    counts = {"long": long_count, "short": 1}
    zero = {"max_abs_radial_percent": 0.0, "max_normal_deg": 0.0, "max_distance": 0.0}
    return Sizing(element, counts, zero, "plane: exact with any mesh, 1 element per direction"
                  + (" (aspect cap)" if long_count > 1 else ""), step,
                  (a / long_count) / b if b > 0 else None,
                  {"long": "aspect" if long_count > 1 else "one element", "short": "one element"})


def _cylinder(dims, tol, element, cap):
    r = _dim(dims, "radius", kind="cylinder")
    angle = _dim(dims, "angle", kind="cylinder")
    length = _dim(dims, "length", kind="cylinder")
    floor = _angle_floor(angle)

    def axial(n):
        return _axial_for_aspect(length, r * angle / n, cap)

    def evaluate(ns, screen):
        return _errors_of([(("cyl", r, angle / n, length / axial(n), element),
                            lambda n=n: elementary.cylinder_mesh(1, 1, r, angle / n, length / axial(n), element))
                           for n in ns], screen)

    guess = _arc_count(r, angle, tol)
    n, e = _minimal_1d(evaluate, guess, tol, floor)
    m = axial(n)
    rule = ("cylinder %s: circumferential count from the Nagata circle error (seed 2.2.1: the maximum "
            "errors depend only on it, one quad axially suffices)" % element) if element == "quad" else \
        ("cylinder tri (4 per quad): radial error = circle's; normal error grows as Ra falls "
         "(seed fig. 10), so 1 axial element unless the aspect cap forces more")
    return Sizing(element, {"circumferential": n, "axial": m}, e, rule, None, (length / m) / (r * angle / n),
                  {"circumferential": "tolerance" if n > floor else "max_element_angle",
                   "axial": "aspect" if m > 1 else "one element"})


def _cone_geometry(dims):
    semi = abs(_dim(dims, "semi_angle", positive=False, kind="cone"))
    if not semi < 0.5 * np.pi * (1 - 1e-9):
        raise ValueError("dims['semi_angle']: must be below 90 deg (a cone, not a plane), got %r" % dims["semi_angle"])
    angle = _dim(dims, "angle", kind="cone")
    r0 = _dim(dims, "radius_min", default=0.0, positive=False, kind="cone")
    if "slant_length" in dims and dims["slant_length"] is not None:
        slant = _dim(dims, "slant_length", kind="cone")
    elif semi > 0 and "radius_max" in dims:
        slant = (_dim(dims, "radius_max", kind="cone") - r0) / np.sin(semi)
    else:
        raise ValueError("dims: cone needs 'slant_length' (or 'radius_max' with a non-zero semi_angle)")
    if r0 < 0 or slant <= 0:
        raise ValueError("dims: cone needs radius_min >= 0 and a positive slant length")
    r1 = r0 + slant * np.sin(semi)
    if r1 <= 0:
        raise ValueError("dims: cone face has no extent away from the axis")
    # relative errors are the same at every height (the cone is self-similar about its
    # apex), so a face reaching the apex is measured from 1e-3 of its largest radius on
    start = max(r0, 1e-3 * r1) if semi > 0 else r0
    cut = (start - r0) / np.sin(semi) if semi > 0 else 0.0
    return semi, angle, r0, r1, slant, start, slant - cut


def _cone(dims, tol, element, cap):
    semi, angle, r0, r1, slant, start, slant_s = _cone_geometry(dims)
    floor = _angle_floor(angle)
    r_mid = 0.5 * (r0 + r1)

    def aspect(n, m):
        return (slant / m) / (r_mid * angle / n)

    def evaluate_nm(pairs, screen):
        def strip(n, m):
            return elementary.cone_mesh(1, m, start, semi, slant_s, angle / n, element)
        return _errors_of([(("cone", start, semi, slant_s, angle / n, m, element),
                            lambda n=n, m=m: strip(n, m)) for n, m in pairs], screen)

    # first estimate: the circle law on r' = rho / cos(semi), element half-angle cos(semi) phi / 2
    guess = _arc_count(r1 / np.cos(semi), angle * np.cos(semi), tol)
    if element == "quad":
        def axial(n):
            return _axial_for_aspect(slant, r_mid * angle / n, cap)
        n, e = _minimal_1d(lambda ns, screen: evaluate_nm([(k, axial(k)) for k in ns], screen), guess, tol, floor)
        m = axial(n)
        rule = ("cone quad: circumferential count from the element length in units of r' (seed 2.2.2: the "
                "errors do not depend on the axial count, one quad axially suffices)")
        limits = {"circumferential": "tolerance" if n > floor else "max_element_angle",
                  "axial": "aspect" if m > 1 else "one element"}
    else:
        # a triangle spanning a long generator sees the radius change along it: unlike on
        # the cylinder, both directions matter, as on the torus
        cap_eff = cap if cap is not None else TORUS_DEFAULT_CAP
        target = min(TORUS_TARGET_ASPECT, cap_eff)
        n, m, e = _minimal_2d(evaluate_nm, guess, tol, floor,
                          lambda k: _axial_for_aspect(slant, r_mid * angle / k, target),
                          lambda k: _axial_for_aspect(slant, r_mid * angle / k, cap_eff))
        rule = ("cone tri (4 per quad): circumferential count on the Ra = %g path, then the fewest axial "
                "and circumferential elements with Ra <= %g (seed 2.2.2: triangles similar to quads at 4x "
                "the elements)" % (target, cap_eff))
        limits = {"circumferential": "tolerance" if n > floor else "max_element_angle",
                  "axial": "aspect" if m == _axial_for_aspect(slant, r_mid * angle / n, cap_eff) and m > 1
                  else ("tolerance" if m > 1 else "one element")}
    return Sizing(element, {"circumferential": n, "axial": m}, e, rule, None, aspect(n, m), limits)


def _pareto(evaluate_nm, guess, tol, n_floor, m_path, m_cap):
    """Counts (n, m) for faces where both directions matter (tori, triangles on cones).
    1) smallest n on the path m = m_path(n) (the seed's preferred aspect ratio);
    2) coordinate descent to a Pareto minimum: fewest m at this n (down to m_cap(n), the
       aspect cap), then fewest n at that m, until stable.  At the result (n - 1, m)
       fails and (n, m - 1) fails or breaks the aspect cap."""
    n, _ = _search(lambda ns: evaluate_nm([(k, m_path(k)) for k in ns]), guess, tol, lower=n_floor)
    m = m_path(n)
    for _ in range(8):
        lo_m = m_cap(n)
        m_new = m if m <= lo_m else _search(lambda ms: evaluate_nm([(n, k) for k in ms]), m - 1, tol,
                                            lower=lo_m, known_pass=m)[0]
        n_new = n if n <= n_floor else _search(lambda ns: evaluate_nm([(k, m_new) for k in ns]), n - 1, tol,
                                               lower=n_floor, known_pass=n)[0]
        if (n_new, m_new) == (n, m):
            break
        n, m = n_new, m_new
    return n, m, evaluate_nm([(n, m)])[0]


def _torus(dims, tol, element, cap):
    # a negative major radius is the inner (lemon) part of a spindle torus, whose tube
    # centres lie across the axis (OCC writes such faces; core.surfaces.Torus measures them)
    R = _dim(dims, "major_radius", positive=False, kind="torus")
    r = _dim(dims, "minor_radius", kind="torus")
    if R == 0:
        raise ValueError("dims['major_radius']: a torus needs a non-zero major radius (zero is a sphere)")
    angle = _dim(dims, "toroidal_angle", "angle", kind="torus")
    v0 = _dim(dims, "poloidal_v0", "v0", positive=False, kind="torus")
    v1 = _dim(dims, "poloidal_v1", "v1", positive=False, kind="torus")
    if v1 < v0:
        v0, v1 = v1, v0
    span = v1 - v0
    if not span > 0:
        raise ValueError("dims: torus needs poloidal_v1 > poloidal_v0, got %r, %r" % (v0, v1))
    # the longest toroidal edges: largest distance from the axis within [v0, v1]
    vs = np.append(np.linspace(v0, v1, 65), [v for v in (0.0, 2 * np.pi, -2 * np.pi) if v0 <= v <= v1])
    rho_max = float(np.max(R + r * np.cos(vs)))
    cap_eff = cap if cap is not None else TORUS_DEFAULT_CAP
    target = min(TORUS_TARGET_ASPECT, cap_eff)
    p_floor = _angle_floor(span)
    t_floor = _angle_floor(angle)

    def aspect(n, m):
        return (rho_max * angle / m) / (r * span / n)

    def m_path(n):
        return max(t_floor, _axial_for_aspect(rho_max * angle, r * span / n, target))

    def m_cap(n):
        return max(t_floor, _axial_for_aspect(rho_max * angle, r * span / n, cap_eff))

    def evaluate_nm(pairs, screen):
        def strip(n, m):
            return elementary.torus_mesh(n, 1, R, r, v0, v1, angle / m, element)
        return _errors_of([(("torus", R, r, v0, v1, angle / m, n, element),
                            lambda n=n, m=m: strip(n, m)) for n, m in pairs], screen)

    # first estimate: the circle law on the poloidal circle (radius r)
    n, m, e = _minimal_2d(evaluate_nm, _arc_count(r, span, tol), tol, p_floor, m_path, m_cap)
    side = "elliptic" if np.all(np.cos(vs) >= -1e-12) else ("hyperbolic" if np.all(np.cos(vs) <= 1e-12) else "both sides")
    rule = ("torus %s (%s): poloidal count on the Ra = %g path, then the fewest toroidal and poloidal "
            "elements meeting the tolerance with Ra <= %g (seed 2.2.4: error tracks (lc/r) Ra; Ra = 0.5 "
            "costs more elements)" % (element, side, target, cap_eff))
    return Sizing(element, {"poloidal": n, "toroidal": m}, e, rule, None, aspect(n, m),
                  {"poloidal": "tolerance" if n > p_floor else "max_element_angle",
                   "toroidal": "aspect" if m == m_cap(n) and m > t_floor else
                   ("tolerance" if m > t_floor else "max_element_angle")})


def _sphere_strip(divisions, element):
    """The octant mesh restricted to one of its six symmetric copies (elements whose node
    centroid has x >= y >= z): the octant subdivision is invariant under permuting the
    coordinates, so these elements carry every maximum of the whole octant."""
    mesh = elementary.sphere_octant_mesh(divisions, element)
    c = mesh.nodes[mesh.conn].mean(axis=1)
    keep = (c[:, 0] >= c[:, 1] - 1e-9) & (c[:, 1] >= c[:, 2] - 1e-9)
    return elementary.Mesh(mesh.surface, mesh.nodes, mesh.normals, mesh.conn[keep], mesh.kind, mesh.meta)


def sphere_octant_errors(divisions, element, screen=False):
    """Maxima of the unit-sphere octant mesh with `divisions` per 90 deg arc (cached)."""
    return _errors_of([(("sphere", divisions, element), lambda: _sphere_strip(divisions, element))], screen)[0]


def _sphere(dims, tol, element, cap):
    radius = _dim(dims, "radius", kind="sphere")
    # the octant study is dimensionless: a distance is a radial percentage of this radius
    radial = [v for v in (tol.radial_percent, None if tol.distance is None else tol.distance / radius * 100.0)
              if v is not None]
    unit = Tolerance(min(radial) if radial else None, None, tol.normal_deg)
    step_per = 2 if element == "quad" else 1

    def evaluate(ks, screen):
        return _errors_of([(("sphere", step_per * k, element), lambda k=k: _sphere_strip(step_per * k, element))
                           for k in ks], screen)

    guess = max(1, _arc_count(1.0, 0.5 * np.pi, unit) // step_per)
    k, e = _minimal_1d(evaluate, guess, unit, 1)
    n = step_per * k
    e = dict(e, max_distance=e["max_distance"] * radius)
    counts = {"divisions": n}
    lat_min = dims.get("lat_min")
    lat_max = dims.get("lat_max")
    if lat_min is not None and lat_max is not None:
        counts["polar"] = max(1, int(np.ceil(n * (float(lat_max) - float(lat_min)) / (0.5 * np.pi) - 1e-9)))
        if dims.get("angle") is not None:
            widest = 1.0 if float(lat_min) <= 0.0 <= float(lat_max) else \
                max(np.cos(float(lat_min)), np.cos(float(lat_max)))
            counts["azimuthal"] = max(1, int(np.ceil(n * float(dims["angle"]) * widest / (0.5 * np.pi) - 1e-9)))
    rule = ("sphere %s: divisions per 90 deg arc from the measured octant mesh (seed 2.2.3: triangles give "
            "lower errors at equal l/r and are easier to lay out)" % element)
    return Sizing(element, counts, e, rule, 0.5 * np.pi / n, None, {"divisions": "tolerance" if k > 1 else "one element"})


def _freeform(dims, tol, element, cap):
    k1 = _dim(dims, "k1_max", "max_curvature", default=0.0, positive=False, kind="freeform")
    ku = abs(_dim(dims, "curvature_u", default=k1, positive=False))
    kv = abs(_dim(dims, "curvature_v", default=k1, positive=False))
    lu = abs(_dim(dims, "u_length", "length_u", positive=False, kind="freeform"))
    lv = abs(_dim(dims, "v_length", "length_v", positive=False, kind="freeform"))
    # triangles: the 4-per-quad normal excess at Ra = 1 (figure-10 fit)
    factor = tri_normal_factor(1.0) if element == "tri" else 1.0
    nu, au = curvature_elements(ku, lu, tol, factor)
    nv, av = curvature_elements(kv, lv, tol, factor)
    if cap is not None:
        # cap the ratio of the longer element side to the shorter one
        nu = max(nu, int(np.ceil((lu / max(cap, 1.0)) / (lv / nv) - 1e-9)))
        nv = max(nv, int(np.ceil((lv / max(cap, 1.0)) / (lu / nu) - 1e-9)))
    alpha = max(ku * lu / (2 * nu), kv * lv / (2 * nv))
    kmax = max(ku, kv)
    frac = float(circle_radial_fraction(alpha))
    pred = {"max_abs_radial_percent": frac * 100.0, "max_normal_deg": float(circle_normal_deg(alpha)) * factor,
            "max_distance": frac / kmax if kmax > 0 else 0.0}
    sides = [x for x in (lu / nu, lv / nv) if x > 0]
    step = min(sides) if sides else None
    return Sizing(element, {"u": nu, "v": nv}, pred,
                  "freeform %s: curvature law of SEED.md 4 per direction from the largest curvature" % element
                  + (" (x%.3f on the normal error for triangles, fig. 10 at Ra = 1)" % factor if factor != 1 else ""),
                  step, (lu / nu) / (lv / nv) if lv > 0 else None,
                  {"u": "tolerance" if nu > 1 else "one element", "v": "tolerance" if nv > 1 else "one element"})


_RULES = {"plane": _plane, "cylinder": _cylinder, "cone": _cone, "torus": _torus, "sphere": _sphere,
          "freeform": _freeform}
