# SPDX-License-Identifier: LGPL-2.1-or-later
"""Nagata edge curves and patch sets (SEED.md section 2), vectorised with numpy.

Every function works on stacks: leading axes are "many edges" or "many patches".

Edge curve between x0 and x1:  x(t) = x0 + (d - c) t + c t^2,  d = x1 - x0.

Degenerate cases, handled in this order (the rules are part of the file format,
because the exported c vectors are the ones computed here; docs/core.md has them too):

R0  coincident end points (|d| = 0, or every |d_i| below MIN_CHORD = 2^-969, about
    2e-292, where c would be a subnormal number too coarse for the bounds below), a zero
    or non-finite input vector: c = 0.
    (The normals need not be unit vectors: they are normalised first.)
R1  parallel or antiparallel normals (|n0 - n1| or |n0 + n1| below PARALLEL_TOL, i.e.
    an angle below about 1e-9 rad from 0 or pi): c = 0, straight edge.  The formula is
    0/0 there; a straight edge is what a plane or a cylinder generator needs.
R2  both normals tilt the same way along the chord, (n0.d)(n1.d) > 0: the data ask for
    an S-curve, which a parabola cannot be, and whose minimum-norm c blows up as the
    normals become parallel; c keeps only its part along the mean normal m = unit(n0 + n1),
    c.m = (n0.d - n1.d) / |n0 + n1|, the arc whose end tangents miss the two tangent planes
    by the same angle (foam-extend's nagataPatch makes c = 0 there, a straight edge that
    misses them by n0.b and n1.b, twice as much at worst: on a free-form sheet that rule
    left edges whose normals turned 3.4 degrees straight, 1.0 deg of normal error where
    this one has 0.67 at the same mesh).
R3  a curve that would fold back (x'(t).d < 0 for some t, which happens exactly when
    |c.d| > |d|^2): c is scaled down to |c.d| = |d|^2, so the curve stays monotone
    along its chord.
R4  |c| is capped at C_MAX |d| by scaling (C_MAX = 2: the curve then never bulges more
    than |d|/2 from its chord, which is a half circle's bulge).  Only nearly antiparallel
    normals reach it (a cusp, no surface a quadratic can follow); a circular arc whose
    normals turn by phi has |c| = |d| tan(phi/2), so arcs up to 126.9 degrees are untouched.
R5  (normal-based curves) normals all but parallel: |c| is capped at
    C_TILT (|n0.d| + |n1.d| + |d| s) + C_MAX |d| min(1, (s / PHI_NOISE)^2) by scaling,
    s = sin of the angle between the normals (C_TILT = 2, PHI_NOISE = 1e-4 rad).  Normals
    within rounding of each other that turn across the chord while one tilts along it
    (3e-7 rad where a cylinder generator's end node took the mean normal of a tangent
    blend, gmsh_Top.brep) make the minimum-norm c about |d| tilt / angle: 0.6 |d| there,
    a fold across the patch.  The cap grows to R4's as s reaches PHI_NOISE: a smooth
    surface's twist makes large c from real data (up to 0.23 |d| at s = 0.002 on coarse
    Bezier faces; PHI_NOISE = 3e-2 failed those faces, and 3e-3 left a periodic B-spline
    face folded over itself, its patches 20 % over the CAD area), and an arc's
    |d| tan(phi/2) is never touched.
R6  (normal-based curves) the part of c off the mean normal m = unit(n0 + n1), along
    the chord or sideways, is capped at C_TANGENTIAL |d| (0.3); c.m is kept.  Normals
    that turn a little while tilting against the chord by very different amounts (0.018
    and 0.0004 rad over 2.6 mm on gmsh_capot.brep, beside a CAD edge 0.04 mm off its
    face) make the minimum-norm c 0.9 |d|, nearly along the chord: its end tangent
    swings 63 degrees off the chord and the patch folds at that corner.  An arc's c lies
    along m; a parabola whose end tangents make angles a0, a1 with the chord has
    |d| |a0 - a1| / (a0 + a1) along it, untouched up to a0/a1 of about 1.9.
R7  (normal-based curves) the sideways part of c, along w = unit(m x d), is capped at
    C_SIDE |d| s (C_SIDE = 0.5, s = sin of the angle between the normals).  Where the
    normals turn mostly across the chord (a twisted surface) while tilting along it by
    slightly different amounts, the minimum-norm c takes that difference over the small
    turn, (n0.d + n1.d) / |n0 - n1|, sideways: 0.1 to 0.3 |d| on a B-spline sheet however
    fine its mesh, so that its worst patches' normal error fell only 2.5 times when their
    size halved (1.43 to 0.56 deg, 4 864 to 19 456 triangles of a structured grid; 4
    times is the square law), and not at all on the pipeline's free meshes.  On a smooth surface the true sideways bulge is of the order
    of |d| s; capped there, the error falls as the square of the size (0.67 to 0.17 deg).
    An arc or a helix has no sideways part.
Order: R0 and R1 zero c; R2 keeps its part along m; R7, R5 and R6 cap it; R3 and R4 last.
The result is always finite, and continuous in the data except across the R1/R2 switches.

The c vector is computed in the basis {n0 + n1, n0 - n1} (orthogonal for unit normals),
Gram-Schmidt-corrected against rounding, instead of with the textbook division by 1 - a^2:
the formulas are algebraically identical, but this one keeps full relative precision for
nearly parallel normals (fine meshes of gently curved faces), where 1 - a^2 loses all
digits.
"""
import numpy as np

PARALLEL_TOL = 1e-9
C_MAX = 2.0
C_TILT = 2.0
PHI_NOISE = 1e-4
C_TANGENTIAL = 0.3
C_SIDE = 0.5
CORNER_TURN_SHARE = 0.1    # see inverted_corners
STRAIGHT_TURN = 1e-6       # rad: a corner's tangents this close to opposite run straight on
MIN_CHORD = 2.0 ** -969    # R0 below this (np.finfo(float).tiny * 2^53)


def _dot(a, b):
    return np.einsum("...i,...i->...", a, b)


def _unit(v):
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.divide(v, n, out=np.zeros_like(v), where=n > 0)


def _finite_rows(*vs):
    ok = np.ones(vs[0].shape[:-1], dtype=bool)
    for v in vs:
        ok &= np.isfinite(v).all(axis=-1)
    return ok


def _inputs(x0, x1, a0, a1):
    """Broadcast float stacks; zero the rows that R0 will reject so no NaN/inf travels on.

    The chord is returned scaled by a power of two per edge (exact), with that factor:
    c is homogeneous of degree one in d and every rule is scale-free, so computing on
    the scaled chord and scaling back gives the same c without overflow or underflow
    for tiny or huge coordinates."""
    x0, x1, a0, a1 = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (x0, x1, a0, a1)))
    if x0.shape[-1:] != (3,):
        raise ValueError("edge vectors must have shape (..., 3), got %s" % (x0.shape,))
    finite = _finite_rows(x0, x1, a0, a1)
    with np.errstate(over="ignore", invalid="ignore"):
        d = np.where(finite[..., None], x1 - x0, 0.0)
    finite &= np.isfinite(d).all(axis=-1)
    d = np.where(finite[..., None], d, 0.0)
    # a chord this short has a c that scales back into subnormal numbers, too coarse to
    # keep the rules' bounds: R0
    representable = np.abs(d).max(axis=-1) >= MIN_CHORD
    _, exponent = np.frexp(np.abs(d).max(axis=-1))
    d = np.ldexp(d, -exponent[..., None])
    a0 = _unit(np.where(finite[..., None], a0, 0.0) / _safe_max(a0, finite))
    a1 = _unit(np.where(finite[..., None], a1, 0.0) / _safe_max(a1, finite))
    usable = finite & representable & (_dot(d, d) > 0) & (_dot(a0, a0) > 0) & (_dot(a1, a1) > 0)
    return d, a0, a1, usable, exponent


def _safe_max(a, finite):
    """Largest |component| per row (1 where zero or non-finite), to normalise without overflow."""
    big = np.abs(np.where(finite[..., None], a, 0.0)).max(axis=-1, keepdims=True)
    return np.where(big > 0, big, 1.0)


def _split(s, m):
    """The longer of s, m as p and the shorter one Gram-Schmidt corrected against it as
    e: returns p, e, |p|^2, |e|^2, mu = p.q / |p|^2 (e = q - mu p) and whether m was longer."""
    ss, mm = _dot(s, s), _dot(m, m)
    swap = (mm > ss)[..., None]
    p = np.where(swap, m, s)
    q = np.where(swap, s, m)
    pp = np.maximum(ss, mm)
    mu = _dot(p, q) / np.where(pp > 0, pp, 1.0)
    e = q - mu[..., None] * p
    return p, e, pp, _dot(e, e), mu, swap[..., 0]


def _limit(c, d):
    """R3 and R4: scale c so that |c.d| <= |d|^2 and |c| <= C_MAX |d|."""
    dd = _dot(d, d)
    cd = np.abs(_dot(c, d))
    cc = np.sqrt(_dot(c, c))
    scale = np.ones_like(dd)
    fold = cd > dd
    scale = np.where(fold, dd / np.where(fold, cd, 1.0), scale)
    cap = C_MAX * np.sqrt(dd)
    big = cc * scale > cap
    scale = np.where(big, cap / np.where(big, cc, 1.0), scale)
    return c * scale[..., None]


def normal_edge_c(x0, x1, n0, n1):
    """c vector of the normal-based Nagata curve for edges (..., 3).

    n0, n1 are the normals at x0, x1 (normalised here).  Satisfies n0.c = n0.d and
    n1.c = -n1.d (the curve is orthogonal to n0 at t=0 and to n1 at t=1), with the
    minimum norm, outside the degenerate cases R0-R7 of the module docstring.
    """
    d, n0, n1, usable, exponent = _inputs(x0, x1, n0, n1)
    s = n0 + n1
    m = n0 - n1
    # c.n0 = n0.d and c.n1 = -n1.d  <=>  c.s = d.m and c.m = d.s
    ts, tm = _dot(d, m), _dot(d, s)
    p, e, pp, ee, mu, swap = _split(s, m)
    tp = np.where(swap, tm, ts)
    tq = np.where(swap, ts, tm)
    parallel = ee < PARALLEL_TOL ** 2
    alpha = tp / np.where(pp > 0, pp, 1.0)
    beta = (tq - mu * tp) / np.where(parallel, 1.0, ee)
    # the parts along n0 + n1 (the mean normal) and along n0 - n1 (off it)
    on_p = alpha[..., None] * p
    on_e = beta[..., None] * e
    along = np.where(swap[..., None], on_e, on_p)
    off = np.where(swap[..., None], on_p, on_e)
    # R2: an S-curve keeps its arc along the mean normal
    same_tilt = _dot(n0, d) * _dot(n1, d) > 0
    off = np.where(same_tilt[..., None], 0.0, off)
    degenerate = ~usable | parallel
    c = np.where(degenerate[..., None], 0.0, along + off)
    length = np.sqrt(_dot(d, d))
    turn = np.linalg.norm(np.cross(n0, n1), axis=-1)          # sin(phi)
    # R7: no more sideways bulge than a smooth surface's normals turning by phi give
    mean = _unit(n0 + n1)
    w = _unit(np.cross(mean, d))
    sideways = _dot(c, w)
    cap = C_SIDE * length * turn
    c = c + (np.clip(sideways, -cap, cap) - sideways)[..., None] * w
    # R5: all but parallel normals bend no more than their tilts and turn ask
    tilt = C_TILT * (np.abs(_dot(n0, d)) + np.abs(_dot(n1, d)) + length * turn) \
        + C_MAX * length * np.minimum(1.0, (turn / PHI_NOISE) ** 2)
    cc = np.sqrt(_dot(c, c))
    over = cc > tilt
    c = c * np.where(over, tilt / np.where(over, cc, 1.0), 1.0)[..., None]
    # R6: the part of c across the mean normal (along the chord, or sideways) at most
    # C_TANGENTIAL |d|
    along = _dot(c, mean)[..., None] * mean
    side = c - along
    ss = np.sqrt(_dot(side, side))
    over = ss > C_TANGENTIAL * length
    c = along + side * np.where(over, C_TANGENTIAL * length / np.where(over, ss, 1.0), 1.0)[..., None]
    return np.ldexp(_limit(c, d), exponent[..., None])


def tangent_edge_c(x0, x1, t0, t1):
    """c vector of the tangent-based curve for sharp CAD edges (SEED.md section 2).

    t0, t1 are the tangents of the CAD edge at x0 and x1 (normalised here), oriented
    from x0 to x1.  With d's projection on the plane of the tangents written as
    p t0 + q t1, c = q t1 - p t0, so x'(0) = 2 p t0 and x'(1) = 2 q t1: the end
    derivatives are parallel to the tangents when d lies in their plane.
    Degenerate rules: R0; parallel or antiparallel tangents give c = 0 (as R1); a chord
    outside the cone of the two tangents (p <= 0 or q <= 0: an S or a loop) gives c = 0;
    R3; R4.
    """
    d, t0, t1, usable, exponent = _inputs(x0, x1, t0, t1)
    s = t0 + t1
    m = t1 - t0
    p, e, pp, ee, mu, swap = _split(s, m)
    parallel = ee < PARALLEL_TOL ** 2
    # d_proj = a_p p + a_e e with p, e orthogonal; rewritten on (p, q): (a_p - mu a_e) p + a_e q
    a_p = _dot(d, p) / np.where(pp > 0, pp, 1.0)
    a_e = _dot(d, e) / np.where(parallel, 1.0, ee)
    on_p = a_p - mu * a_e
    on_q = a_e
    x = np.where(swap, on_q, on_p)   # d_proj = x s + y m
    y = np.where(swap, on_p, on_q)
    # t0 = (s - m)/2, t1 = (s + m)/2: d_proj = (x - y) t0 + (x + y) t1, c = y s + x m
    c = y[..., None] * s + x[..., None] * m
    degenerate = ~usable | parallel | (x - y <= 0) | (x + y <= 0)
    c = np.where(degenerate[..., None], 0.0, c)
    return np.ldexp(_limit(c, d), exponent[..., None])


def edge_points(x0, x1, c, t):
    """Points of edge curves (E, 3) at parameters t (K,) -> (E, K, 3)."""
    x0, x1, c = (np.asarray(v, dtype=float) for v in (x0, x1, c))
    t = np.asarray(t, dtype=float)
    d = x1 - x0
    return (x0[..., None, :] + (d - c)[..., None, :] * t[:, None]
            + c[..., None, :] * (t * t)[:, None])


# Edge order of SEED.md section 2: which corner pairs each c belongs to.
TRI_EDGES = ((0, 1), (1, 2), (0, 2))           # c1: 12, c2: 23, c3: 13
QUAD_EDGES = ((0, 1), (1, 2), (3, 2), (0, 3))  # c1: 12, c2: 23, c3: 43, c4: 14


def inverted_corners(nodes, c, normals, edges):
    """(P, k) True where a patch corner folds: the edge curves leaving the corner turn
    about its normal by less than CORNER_TURN_SHARE of the angle their chords make, or
    cross over each other, or turn by pi or more (straight on, or reflex).  A sliver
    whose curved sides bulge as much as its corner angle does this (an ear of three
    nodes on a curved boundary: the arc's tangent runs along the chord, and the patch
    has no normal at that corner; a skewed grid cell beside a curved edge).  nodes, c, normals: (P, k, 3) in SEED.md order; edges:
    TRI_EDGES or QUAD_EDGES.  A collapsed side (an apex quad's) is never flagged."""
    nodes, c, normals = (np.asarray(a, dtype=float) for a in (nodes, c, normals))
    k = nodes.shape[1]
    leaving = {}
    for e, (i, j) in enumerate(edges):
        d = nodes[:, j] - nodes[:, i]
        leaving[(i, j)] = (d - c[:, e], d)          # x'(0): from i towards j
        leaving[(j, i)] = (-(d + c[:, e]), -d)      # -x'(1): from j towards i

    def turn(a, b, n):
        return np.arctan2(_dot(np.cross(a, b), n), _dot(a, b))

    out = np.zeros(nodes.shape[:2], dtype=bool)
    for v in range(k):
        t_next, d_next = leaving[(v, (v + 1) % k)]
        t_prev, d_prev = leaving[(v, (v - 1) % k)]
        n = normals[:, v]
        chord = turn(d_next, d_prev, n)
        tangent = turn(t_next, t_prev, n)
        # an obtuse corner's tangents may turn past pi (reflex: the corner's normal turns
        # over); at pi the boundary runs straight on through the corner (an ear's middle
        # node, both sides on one smooth CAD edge): no normal there, and the patch folds
        # beside it (180 deg measured on an OpenCASCADE-triangulated disc)
        tangent = np.where((tangent < 0) & (chord > 0.5 * np.pi), tangent + 2 * np.pi, tangent)
        out[:, v] = (chord > 0) & ((tangent < CORNER_TURN_SHARE * chord) | (tangent > np.pi - STRAIGHT_TURN))
    return out

# Points per evaluation block (patches x points of each): a block's work arrays stay in
# the L2 cache, which is what makes the in-place arithmetic below fast.
BLOCK_POINTS = 20480
# Patches whose derivative coefficients are outside 2^+-SAFE_EXPONENT would overflow or
# underflow |x_u x x_v|^2: their normals are computed from rescaled derivatives.
SAFE_EXPONENT = 200


class PatchSet:
    """Many Nagata patches of one kind (triangles or quads).

    nodes:   (P, k, 3) corner positions, k = 3 or 4, in SEED.md order.
    c:       (P, k, 3) edge vectors in SEED.md edge order (TRI_EDGES / QUAD_EDGES).
    normals: (P, k, 3) unit corner normals (kept for export; the geometry is
             fully defined by nodes and c).
    """

    kind = None
    edges = None

    def __init__(self, nodes, c, normals=None):
        self.nodes = np.ascontiguousarray(nodes, dtype=float)
        self.c = np.ascontiguousarray(c, dtype=float)
        k = len(self.edges)
        if self.nodes.ndim != 3 or self.nodes.shape[1:] != (k, 3) or self.c.shape != self.nodes.shape:
            raise ValueError("%s needs nodes and c of shape (P, %d, 3), got %s and %s"
                             % (type(self).__name__, k, self.nodes.shape, self.c.shape))
        for name, a in (("nodes", self.nodes), ("c", self.c)):
            if not np.isfinite(a).all():
                bad = int(np.flatnonzero(~np.isfinite(a).all(axis=(1, 2)))[0])
                raise ValueError("%s: %s of patch %d is not finite" % (type(self).__name__, name, bad))
        self.normals = None if normals is None else np.ascontiguousarray(normals, dtype=float)
        self._coeff = None
        self._coeff_t = None
        self._deriv_scale = None

    @classmethod
    def from_normals(cls, nodes, normals):
        """Patches whose edge curves all come from the corner normals."""
        nodes = np.asarray(nodes, dtype=float)
        normals = np.asarray(normals, dtype=float)
        k = len(cls.edges)
        if nodes.ndim != 3 or nodes.shape[1:] != (k, 3) or normals.shape != nodes.shape:
            raise ValueError("%s.from_normals needs nodes and normals of shape (P, %d, 3), got %s and %s"
                             % (cls.__name__, k, nodes.shape, normals.shape))
        i = [e[0] for e in cls.edges]
        j = [e[1] for e in cls.edges]
        c = normal_edge_c(nodes[:, i], nodes[:, j], normals[:, i], normals[:, j])
        return cls(nodes, c, normals)

    def __len__(self):
        return self.nodes.shape[0]

    def subset(self, index):
        """The patches selected by `index` (slice, integer array or boolean mask)."""
        return type(self)(self.nodes[index], self.c[index],
                          None if self.normals is None else self.normals[index])

    @property
    def coefficients(self):
        """Power-basis coefficients (P, m, 3) of SEED.md section 2, cached."""
        if self._coeff is None:
            self._coeff = self._coefficients()
        return self._coeff

    def _coefficients_by_component(self):
        """(m, 3, P) contiguous copy of the coefficients: rows run over patches."""
        if self._coeff_t is None:
            self._coeff_t = np.ascontiguousarray(self.coefficients.transpose(1, 2, 0))
            # a power of two per patch, so the rescaling is exact
            size = np.abs(self.coefficients[:, 1:]).max(axis=(1, 2), initial=0.0)
            _, exponent = np.frexp(size)
            exponent = np.where(size > 0, exponent, 0)
            self._deriv_scale = np.ldexp(1.0, -exponent)
            self._deriv_unsafe = np.abs(exponent) > SAFE_EXPONENT
        return self._coeff_t

    def _points(self, u, v):
        u = np.asarray(u, dtype=float)
        v = np.asarray(v, dtype=float)
        if u.shape != v.shape or u.ndim not in (1, 2) or (u.ndim == 2 and u.shape[0] != len(self)):
            raise ValueError("%s.evaluate: u and v must both have shape (K,) or (%d, K), got %s and %s"
                             % (type(self).__name__, len(self), u.shape, v.shape))
        return u, v

    def evaluate(self, u, v, derivatives=False):
        """Positions (and optionally derivatives and unit normals) at local coordinates.

        u, v: shape (K,) (the same points on every patch) or (P, K) (per patch).
        Triangles: u = eta, v = zeta with 0 <= zeta <= eta <= 1.  Quads: u = xi, v = eta.
        Returns x (P, K, 3), or (x, x_u, x_v, n) when derivatives is True; n is the
        unit normal of x_u x x_v (zero where the patch is singular).
        """
        u, v = self._points(u, v)
        if derivatives:
            return self._run(u, v, ("x", "xu", "xv", "n"))
        return self._run(u, v, ("x",))[0]

    def position_normal(self, u, v):
        """(x, n), both (P, K, 3): what error measures need, without storing derivatives."""
        u, v = self._points(u, v)
        return self._run(u, v, ("x", "n"))

    def _run(self, u, v, wanted):
        """Blocked evaluation: each block of patches and points is computed component by
        component with rows running over patches (long contiguous loops, in place, in
        cache), then transposed once into the (P, K, 3) results.  Shared points: one
        matrix product per component and block (basis values times coefficients);
        per-patch points: the Horner forms of the kernels."""
        P = len(self)
        K = u.shape[-1]
        outs = {name: np.empty((P, K, 3)) for name in wanted}
        if P == 0 or K == 0:
            return tuple(outs[name] for name in wanted)
        Ct = self._coefficients_by_component()
        need_d = "n" in wanted or "xu" in wanted or "xv" in wanted
        rows = 3 if need_d else 1
        # about BLOCK_POINTS points per block, whatever the split between patches and points
        kb_max = min(K, BLOCK_POINTS)
        nb_max = min(P, max(1, BLOCK_POINTS // kb_max))
        work = np.empty((3, rows * kb_max, nb_max))      # x, x_u, x_v stacked along the rows
        normal = np.empty((3, kb_max, nb_max)) if "n" in wanted else None
        tmp = np.empty((7, kb_max, nb_max))
        shared = u.ndim == 1
        if shared:
            basis = self._basis(u, v, need_d).reshape(3 if need_d else 1, K, -1)[:rows]
        for k0 in range(0, K, kb_max):
            k1 = min(K, k0 + kb_max)
            kb = k1 - k0
            if shared:
                bk = basis[:, k0:k1].reshape(rows * kb, -1)       # (rows kb, m)
            for p0 in range(0, P, nb_max):
                p1 = min(P, p0 + nb_max)
                nb = p1 - p0
                w = work[:, :rows * kb, :nb]
                t = tmp[:, :kb, :nb]
                C = Ct[:, :, p0:p1]
                if shared:
                    for comp in range(3):
                        np.matmul(bk, C[:, comp], out=w[comp])
                else:
                    ub = np.ascontiguousarray(u[p0:p1, k0:k1].T)
                    vb = np.ascontiguousarray(v[p0:p1, k0:k1].T)
                    self._kernel(C, ub, vb, w[:, :kb], w[:, kb:2 * kb] if need_d else None,
                                 w[:, 2 * kb:] if need_d else None, t)
                blocks = {"x": w[:, :kb]}
                if need_d:
                    blocks["xu"] = w[:, kb:2 * kb]
                    blocks["xv"] = w[:, 2 * kb:]
                if normal is not None:
                    n = normal[:, :kb, :nb]
                    scale = self._deriv_scale[p0:p1] if self._deriv_unsafe[p0:p1].any() else None
                    _unit_cross(blocks["xu"], blocks["xv"], n, t, scale)
                    blocks["n"] = n
                for name, out in outs.items():
                    block = blocks[name]
                    for comp in range(3):
                        out[p0:p1, k0:k1, comp] = block[comp].T
        return tuple(outs[name] for name in wanted)


def _unit_cross(a, b, n, tmp, scale=None):
    """n = unit(a x b) for component-first arrays (3, ...); zero where a x b vanishes.
    scale (per patch, last axis) rescales a and b first, against overflow/underflow."""
    if scale is not None:
        a = a * scale
        b = b * scale
    t, s = tmp[0], tmp[1]
    np.multiply(a[1], b[2], out=n[0])
    np.multiply(a[2], b[1], out=t)
    n[0] -= t
    np.multiply(a[2], b[0], out=n[1])
    np.multiply(a[0], b[2], out=t)
    n[1] -= t
    np.multiply(a[0], b[1], out=n[2])
    np.multiply(a[1], b[0], out=t)
    n[2] -= t
    np.multiply(n[0], n[0], out=t)
    np.multiply(n[1], n[1], out=s)
    t += s
    np.multiply(n[2], n[2], out=s)
    t += s
    np.sqrt(t, out=t)
    # where |a x b| = 0 the components are 0 already; leave t there so n stays 0
    np.divide(1.0, t, out=t, where=t > 0)
    n *= t


class TriPatches(PatchSet):
    kind = "tri"
    edges = TRI_EDGES

    def _coefficients(self):
        x1, x2, x3 = self.nodes[:, 0], self.nodes[:, 1], self.nodes[:, 2]
        c1, c2, c3 = self.c[:, 0], self.c[:, 1], self.c[:, 2]
        return np.stack([x1, x2 - x1 - c1, x3 - x2 + c1 - c3, c3 - c1 - c2, c1, c2], axis=1)

    @staticmethod
    def _basis(eta, zeta, derivatives):
        """Power-basis values (K, 6), stacked with d/d eta and d/d zeta (3K, 6)."""
        one, zero = np.ones_like(eta), np.zeros_like(eta)
        b = [np.stack([one, eta, zeta, eta * zeta, eta * eta, zeta * zeta], axis=-1)]
        if derivatives:
            b.append(np.stack([zero, one, zero, zeta, 2 * eta, zero], axis=-1))
            b.append(np.stack([zero, zero, one, eta, zero, 2 * zeta], axis=-1))
        return np.concatenate(b)

    @staticmethod
    def _kernel(C, eta, zeta, x, xu, xv, tmp):
        """x = C1 + C2 eta + C3 zeta + C4 eta zeta + C5 eta^2 + C6 zeta^2, per component,
        in Horner form; C (6, 3, nb), eta/zeta (K, nb) or (K, 1), outputs (3, K, nb)."""
        t = tmp[0]
        for comp in range(3):
            C1, C2, C3, C4, C5, C6 = (C[j, comp] for j in range(6))
            X = x[comp]
            # x = C1 + eta (C2 + C5 eta + C4 zeta) + zeta (C3 + C6 zeta)
            np.multiply(eta, C5, out=X)
            X += C2
            np.multiply(zeta, C4, out=t)
            X += t
            X *= eta
            np.multiply(zeta, C6, out=t)
            t += C3
            t *= zeta
            X += t
            X += C1
            if xu is None:
                continue
            XU, XV = xu[comp], xv[comp]
            # x_eta = C2 + C4 zeta + 2 C5 eta ; x_zeta = C3 + C4 eta + 2 C6 zeta
            np.multiply(eta, 2.0 * C5, out=XU)
            XU += C2
            np.multiply(zeta, C4, out=t)
            XU += t
            np.multiply(zeta, 2.0 * C6, out=XV)
            XV += C3
            np.multiply(eta, C4, out=t)
            XV += t


class QuadPatches(PatchSet):
    kind = "quad"
    edges = QUAD_EDGES

    def _coefficients(self):
        x1, x2, x3, x4 = (self.nodes[:, i] for i in range(4))
        c1, c2, c3, c4 = (self.c[:, i] for i in range(4))
        return np.stack([x1, x2 - x1 - c1, x4 - x1 - c4,
                         x1 - x2 + x3 - x4 + c1 - c2 - c3 + c4,
                         c1, c4, c3 - c1, c2 - c4], axis=1)

    @staticmethod
    def _basis(xi, eta, derivatives):
        """Power-basis values (K, 8), stacked with d/d xi and d/d eta (3K, 8)."""
        one, zero = np.ones_like(xi), np.zeros_like(xi)
        b = [np.stack([one, xi, eta, xi * eta, xi * xi, eta * eta, xi * xi * eta, xi * eta * eta], axis=-1)]
        if derivatives:
            b.append(np.stack([zero, one, zero, eta, 2 * xi, zero, 2 * xi * eta, eta * eta], axis=-1))
            b.append(np.stack([zero, zero, one, xi, zero, 2 * eta, xi * xi, 2 * xi * eta], axis=-1))
        return np.concatenate(b)

    @staticmethod
    def _kernel(C, xi, eta, x, xu, xv, tmp):
        """x = C1 + C2 xi + C3 eta + C4 xi eta + C5 xi^2 + C6 eta^2 + C7 xi^2 eta
        + C8 xi eta^2, per component, with shared products; C (8, 3, nb).

        With A = C4 + C7 xi, B = C6 + C8 xi, P = C5 xi, I = C2 + P + eta A and
        Y = C3 + eta B:
          x     = C1 + xi I + eta Y
          x_xi  = I + P + eta (C7 xi + C8 eta)
          x_eta = Y + eta B + xi A
        """
        t, a7, a, b, p, inner, y = (tmp[i] for i in range(7))
        for comp in range(3):
            C1, C2, C3, C4, C5, C6, C7, C8 = (C[j, comp] for j in range(8))
            X = x[comp]
            np.multiply(xi, C7, out=a7)
            np.add(a7, C4, out=a)
            np.multiply(xi, C8, out=b)
            b += C6
            np.multiply(xi, C5, out=p)
            np.add(p, C2, out=inner)
            np.multiply(eta, a, out=t)
            inner += t
            np.multiply(eta, b, out=b)          # b is eta B from here on
            np.add(b, C3, out=y)
            np.multiply(xi, inner, out=X)
            np.multiply(eta, y, out=t)
            X += t
            X += C1
            if xu is None:
                continue
            XU, XV = xu[comp], xv[comp]
            np.multiply(eta, C8, out=XU)
            XU += a7
            XU *= eta
            XU += p
            XU += inner
            np.add(y, b, out=XV)
            np.multiply(xi, a, out=t)
            XV += t


def patch_class(kind):
    return {"tri": TriPatches, "quad": QuadPatches}[kind]


# where folded_inside looks: a 5 x 5 grid of local coordinates kept off the corners
FOLD_GRID = np.linspace(0.02, 0.98, 5)


def folded_inside(patches):
    """(P,) True where a patch's own normal points against the mean of its corner normals
    somewhere on a grid of points inside it, while its flat element does not (a sliver
    whose curved side crosses the side across it: a tapered grid cell along a curved CAD
    edge of gmsh_Top.brep, 0.035 mm wide where that edge bulges 0.023 mm).  An element
    turned over as a whole is the mesh's, not its curves', and is not flagged."""
    if len(patches) == 0:
        return np.zeros(0, dtype=bool)
    u, v = (a.ravel() for a in np.meshgrid(FOLD_GRID, FOLD_GRID))
    if patches.kind == "tri":
        u, v = u[v <= u], v[v <= u]
    mean = patches.normals.sum(axis=1)
    x = patches.nodes
    if patches.kind == "tri":
        flat = np.cross(x[:, 1] - x[:, 0], x[:, 2] - x[:, 0])
    else:
        flat = np.cross(x[:, 2] - x[:, 0], x[:, 3] - x[:, 1])
    _, n = patches.position_normal(u, v)
    against = (np.einsum("pkd,pd->pk", n, mean) <= 0).any(axis=1)
    return against & (_dot(flat, mean) > 0)
