# SPDX-License-Identifier: LGPL-2.1-or-later
"""Error sampling of patch sets against a reference surface (seed eqs. 9 and 10).

The maxima are found in two steps, vectorised over all patches: a uniform grid of local
coordinates, then pattern searches from the best grid-local maxima of every patch (a 3x3
stencil plus a Newton point, moving to the best or halving its step; docs/core.md).
The search matters: the circle maximum of the normal error sits near t = 0.2113,
between grid points of any coarse grid, and on perturbed patches a maximum can sit on
an edge while the best grid sample belongs to another hump.

A reference is anything with `deviation(x, n) -> (distance, radial_percent, normal_deg)`
over arrays of points x (..., 3) and patch normals n (..., 3); `SurfaceReference` wraps
the analytic surfaces of core.surfaces, the FreeCAD layer provides one for CAD faces.
radial_percent may be NaN where it is not defined (planes).
"""
from dataclasses import dataclass, field

import numpy as np


class SurfaceReference:
    def __init__(self, surface):
        self.surface = surface

    def deviation(self, x, n):
        s = self.surface
        if hasattr(s, "deviation"):
            return s.deviation(x, n)
        # a surface-like object without the one-pass method
        return s.signed_distance(x), s.radial_error_percent(x), s.normal_error_deg(x, n)


def local_grid(kind, n):
    """Uniform local coordinates (u, v), each (K,), over a triangle or quad domain."""
    t = np.linspace(0.0, 1.0, n + 1)
    u, v = np.meshgrid(t, t, indexing="ij")
    u, v = u.ravel(), v.ravel()
    if kind == "tri":
        keep = v <= u + 1e-15
        u, v = u[keep], v[keep]
    return u, v


def _clip(kind, u, v):
    u = np.clip(u, 0.0, 1.0)
    v = np.clip(v, 0.0, 1.0)
    if kind == "tri":
        v = np.minimum(v, u)
    return u, v


@dataclass
class PatchErrors:
    """Per-patch maxima (arrays of length P) and means over the uniform samples."""
    max_abs_radial_percent: np.ndarray
    radial_percent_at_max: np.ndarray   # signed value at the maximum
    radial_uv: np.ndarray               # (P, 2)
    max_abs_distance: np.ndarray
    distance_uv: np.ndarray
    max_normal_deg: np.ndarray
    normal_uv: np.ndarray
    mean_abs_radial_percent: float
    mean_abs_distance: float
    extra: dict = field(default_factory=dict)

    def summary(self, patches=None):
        """Global maxima with the patch index (and the point, given the patches) of each."""
        out = {"patches": int(len(self.max_normal_deg)),
               "mean_abs_radial_percent": self.mean_abs_radial_percent,
               "mean_abs_distance": self.mean_abs_distance}
        for name, values, uv in (("max_abs_radial_percent", self.max_abs_radial_percent, self.radial_uv),
                                 ("max_distance", self.max_abs_distance, self.distance_uv),
                                 ("max_normal_deg", self.max_normal_deg, self.normal_uv)):
            if len(values) == 0 or np.all(np.isnan(values)):
                out[name] = None
                continue
            i = int(np.nanargmax(values))
            where = {"patch": i, "uv": uv[i].tolist()}
            if patches is not None:
                where["xyz"] = patches.subset(slice(i, i + 1)).evaluate(uv[i:i + 1, :1], uv[i:i + 1, 1:])[0, 0].tolist()
            out[name] = float(values[i])
            out[name.replace("max_", "where_max_")] = where
        return out


def _objectives(patches, reference, u, v):
    """|radial|, |distance| and normal error at per-patch points u, v (P, K)."""
    x, n = patches.position_normal(u, v)
    d, radial, normal = reference.deviation(x, n)
    return np.abs(radial), np.abs(d), normal, radial


TIE_RTOL = 1e-9
EXTRA_START_FRACTION = 0.8


def _grid_local_maxima(kind, n, vals, starts):
    """Indices (into the local_grid samples) of up to `starts` best grid-local maxima per
    patch (samples not below their axial grid neighbours), as (patch, sample) arrays;
    every patch gets at least its best sample."""
    P = vals.shape[0]
    side = n + 1
    square = np.full((P, side, side), -np.inf)
    if kind == "tri":
        keep = np.flatnonzero((np.arange(side)[None, :] <= np.arange(side)[:, None]).ravel())
    else:
        keep = np.arange(side * side)
    square.reshape(P, -1)[:, keep] = vals
    padded = np.pad(square, ((0, 0), (1, 1), (1, 1)), constant_values=-np.inf)
    # the 4 axial neighbours: on a ridge oblique to the grid this keeps one candidate per
    # hump, where the 8-neighbour test would keep only the highest sample of the ridge.
    # Values equal to within TIE_RTOL count as a tie, won by the lower sample index, so a
    # plateau (a cylinder's error along its axis, up to rounding) gives a single start.
    tol = TIE_RTOL * np.abs(square)
    beaten = np.zeros(square.shape, dtype=bool)
    for di, dj in ((-1, 0), (0, -1), (1, 0), (0, 1)):
        other = padded[:, 1 + di:1 + di + side, 1 + dj:1 + dj + side]
        with np.errstate(invalid="ignore"):
            beaten |= other > square + tol
            if (di, dj) in ((-1, 0), (0, -1)):       # lower sample index
                beaten |= np.abs(other - square) <= tol
    is_max = (~beaten).reshape(P, -1)[:, keep] & np.isfinite(vals)
    ranked = np.where(is_max, vals, -np.inf)
    best = np.argmax(vals, axis=1)
    # a hump whose best sample is well below the patch's best sample cannot win: no start
    top = vals[np.arange(P), best]
    ranked = np.where(ranked >= EXTRA_START_FRACTION * top[:, None], ranked, -np.inf)
    ranked[np.arange(P), best] = np.inf          # the best sample always starts
    order = np.argsort(-ranked, axis=1, kind="stable")[:, :starts]
    chosen = np.take_along_axis(ranked, order, axis=1) > -np.inf
    patch = np.repeat(np.arange(P), order.shape[1]).reshape(order.shape)
    return patch[chosen], order[chosen]


def _pattern_search(patches, reference, which, u0, v0, best0, h0, iterations):
    """Maximise objective which[i] of start i from (u0[i], v0[i]) on patch i of `patches`.

    Each step evaluates a 3x3 stencil of half-width h around the current point, plus the
    Newton point of the previous stencil's quadratic model (when that stencil lay inside
    the domain and the model had a maximum): it moves to the best of them and doubles h
    (up to h0), or halves h when none is better.  The Newton point follows curved ridges
    and converges fast at smooth maxima, where the stencil alone would crawl."""
    kind = patches.kind
    M = len(patches)
    rows = np.arange(M)
    u, v, best = u0.copy(), v0.copy(), best0.copy()
    h = np.full(M, h0)
    du, dv = (a.ravel() for a in np.meshgrid([-1.0, 0.0, 1.0], [-1.0, 0.0, 1.0], indexing="ij"))
    nu, nv = u.copy(), v.copy()
    for _ in range(iterations):
        su, sv = u[:, None] + h[:, None] * du, v[:, None] + h[:, None] * dv
        cu, cv = _clip(kind, su, sv)
        inside = np.all((cu == su) & (cv == sv), axis=1)
        cu = np.concatenate([cu, nu[:, None]], axis=1)
        cv = np.concatenate([cv, nv[:, None]], axis=1)
        objs = _objectives(patches, reference, cu, cv)
        vals = np.choose(which[:, None], objs[:3])
        vals = np.where(np.isnan(vals), -np.inf, vals)
        nu, nv = _newton_point(kind, u, v, h, vals[:, :9], inside)
        k = np.argmax(vals, axis=1)
        cand = vals[rows, k]
        better = cand > best
        u = np.where(better, cu[rows, k], u)
        v = np.where(better, cv[rows, k], v)
        best = np.where(better, cand, best)
        h = np.where(better, h, 0.5 * h)
    return u, v, best


def _newton_point(kind, u, v, h, f, inside):
    """Maximum of the quadratic through a 3x3 stencil (M, 9) of half-width h, limited to
    a step of 4h; the centre itself where the model is unusable."""
    f = f.reshape(-1, 3, 3)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        gu = (f[:, 2, 1] - f[:, 0, 1]) / (2 * h)
        gv = (f[:, 1, 2] - f[:, 1, 0]) / (2 * h)
        huu = (f[:, 2, 1] - 2 * f[:, 1, 1] + f[:, 0, 1]) / (h * h)
        hvv = (f[:, 1, 2] - 2 * f[:, 1, 1] + f[:, 1, 0]) / (h * h)
        huv = (f[:, 2, 2] - f[:, 2, 0] - f[:, 0, 2] + f[:, 0, 0]) / (4 * h * h)
        det = huu * hvv - huv * huv
        ok = inside & np.isfinite(f).all(axis=(1, 2)) & (huu < 0) & (det > 0)
        det = np.where(ok, det, 1.0)
        su = -(hvv * gu - huv * gv) / det
        sv = -(huu * gv - huv * gu) / det
        length = np.hypot(su, sv)
        scale = np.where(length > 4 * h, 4 * h / np.where(length > 0, length, 1.0), 1.0)
        # (where the model is unusable su is inf or nan: dropped, not warned about)
        su = np.where(ok, su * scale, 0.0)
        sv = np.where(ok, sv * scale, 0.0)
    return _clip(kind, u + su, v + sv)


# screening (measure's screen): patches whose coarse maximum is at least this share of the
# chunk's largest coarse maximum, of any measure, are measured in full
SCREEN_SHARE = 0.25


def measure(patches, reference, grid=8, iterations=16, chunk=20000, starts=4, search_share=None,
            screen=None, screen_levels=None):
    """Sample every patch against `reference` and find each patch's true maxima.

    grid: grid intervals per local direction for the uniform samples (the means are
    taken over these samples);
    starts: pattern searches per patch and measure, from its best grid-local maxima
    (a sample not below its 4 axial grid neighbours, and at least EXTRA_START_FRACTION
    of the patch's best sample), so a second hump is not missed; most patches of real
    meshes have a single hump and cost one search;
    iterations: pattern-search steps (the step h starts at half the grid spacing, so the
    search stays in the start's hump, and halves when no candidate is better);
    search_share: if given, a measure is searched only from grid samples at least this
    share of its largest grid sample (over the chunk); the other patches keep their
    best grid sample, a lower bound far below the maximum that decides the face;
    screen: if given (fewer intervals than grid), every patch is first sampled on that
    coarser grid, and only those whose coarse maximum of some measure is at least
    SCREEN_SHARE of the chunk's largest, or of its level in screen_levels (radial,
    distance, normal: the admissible values, None for one not asked), are sampled on
    `grid` and searched; the others keep their coarse maximum (a lower bound, and the
    means take their coarse samples).
    On a smooth patch the error's largest value is not 4 times its samples' at quarter
    spacing, so such a patch cannot decide the face.
    Works in chunks of patches to bound memory.
    """
    if hasattr(reference, "signed_distance"):
        reference = SurfaceReference(reference)
    P = len(patches)
    parts = []
    for start in range(0, P, chunk):
        sub = patches.subset(slice(start, start + chunk))
        if screen is not None and screen < grid:
            parts.append(_screened_chunk(sub, reference, screen, grid, iterations, starts, search_share,
                                         screen_levels))
        else:
            parts.append(_measure_chunk(sub, reference, grid, iterations, starts, search_share))
    if not parts:
        empty = np.zeros(0)
        return PatchErrors(empty, empty, np.zeros((0, 2)), empty, np.zeros((0, 2)), empty,
                           np.zeros((0, 2)), float("nan"), float("nan"))
    sums = ("sum_r", "sum_d", "count", "count_r")
    cat = {k: np.concatenate([p[k] for p in parts]) for k in parts[0] if k not in sums}
    count = sum(p["count"] for p in parts)
    count_r = sum(p["count_r"] for p in parts)
    return PatchErrors(
        max_abs_radial_percent=cat["radial"], radial_percent_at_max=cat["radial_signed"],
        radial_uv=cat["radial_uv"], max_abs_distance=cat["distance"], distance_uv=cat["distance_uv"],
        max_normal_deg=cat["normal"], normal_uv=cat["normal_uv"],
        mean_abs_radial_percent=float(sum(p["sum_r"] for p in parts) / count_r) if count_r else float("nan"),
        mean_abs_distance=float(sum(p["sum_d"] for p in parts) / count) if count else float("nan"))


def _screened_chunk(patches, reference, screen, grid, iterations, starts, search_share, levels=None):
    """_measure_chunk on the patches that pass the coarse screen (see measure), the
    coarse grid's maxima for the rest."""
    P = len(patches)
    gu, gv = local_grid(patches.kind, screen)
    objs = _objectives(patches, reference, gu, gv)
    keep = np.zeros(P, dtype=bool)
    out = {}
    for which, name in enumerate(("radial", "distance", "normal")):
        vals = np.where(np.isnan(objs[which]), -np.inf, objs[which])
        k = np.argmax(vals, axis=1)
        best = vals[np.arange(P), k]
        finite = np.isfinite(best)
        top = float(best[finite].max()) if finite.any() else 0.0
        if levels is not None and levels[which] is not None:
            # (a patch near the tolerance is measured in full even where the face's
            # worst is far above it: refinement splits every patch over the tolerance)
            top = min(top, float(levels[which]))
        if top > 0:
            keep |= finite & (best >= SCREEN_SHARE * top)
        out[name] = np.where(finite, best, np.nan)
        out[name + "_uv"] = np.column_stack([gu[k], gv[k]])
    k = np.argmax(np.where(np.isnan(objs[0]), -np.inf, objs[0]), axis=1)
    out["radial_signed"] = objs[3][np.arange(P), k]
    rest = ~keep
    finite_d, finite_r = np.isfinite(objs[1][rest]), np.isfinite(objs[0][rest])
    out.update(sum_d=float(objs[1][rest][finite_d].sum()), count=int(finite_d.sum()),
               sum_r=float(objs[0][rest][finite_r].sum()), count_r=int(finite_r.sum()))
    rows = np.flatnonzero(keep)
    if len(rows):
        full = _measure_chunk(patches.subset(rows), reference, grid, iterations, starts, search_share)
        for key in ("sum_d", "count", "sum_r", "count_r"):
            out[key] += full[key]
        for key in ("radial", "distance", "normal", "radial_uv", "distance_uv", "normal_uv",
                    "radial_signed"):
            out[key][rows] = full[key]
    return out


def _measure_chunk(patches, reference, grid, iterations, starts, search_share=None):
    P = len(patches)
    gu, gv = local_grid(patches.kind, grid)
    objs = _objectives(patches, reference, gu, gv)
    finite_d = np.isfinite(objs[1])
    out = {"sum_d": float(objs[1][finite_d].sum()), "count": int(finite_d.sum())}
    finite_r = np.isfinite(objs[0])
    out["sum_r"] = float(objs[0][finite_r].sum())
    out["count_r"] = int(finite_r.sum())
    # every objective, every chosen start: one pattern search over all of them at once
    names = ("radial", "distance", "normal")
    start_patch, start_which, start_k, start_best = [], [], [], []
    grid_best = []        # (value, sample) of each patch's best grid sample, per measure
    for which in range(3):
        vals = np.where(np.isnan(objs[which]), -np.inf, objs[which])
        patch, k = _grid_local_maxima(patches.kind, grid, vals, starts)
        best_k = np.argmax(vals, axis=1)
        grid_best.append((vals[np.arange(P), best_k], best_k))
        if search_share is not None and len(patch):
            top = float(vals[patch, k].max())
            if np.isfinite(top) and top > 0:
                keep = vals[patch, k] >= search_share * top
                patch, k = patch[keep], k[keep]
            elif top == 0.0:
                # zero at every grid sample: a quadratic patch on a plane, zero everywhere
                patch, k = patch[:0], k[:0]
        start_patch.append(patch)
        start_which.append(np.full(len(patch), which))
        start_k.append(k)
        start_best.append(vals[patch, k])
    patch = np.concatenate(start_patch)
    which = np.concatenate(start_which)
    k = np.concatenate(start_k)
    if len(patch):
        u, v, best = _pattern_search(patches.subset(patch), reference, which, gu[k], gv[k],
                                     np.concatenate(start_best), 0.5 / grid, iterations)
    else:             # (nothing to search: a plane's patches)
        u = v = best = np.zeros(0)
    for w, name in enumerate(names):
        sel = np.flatnonzero(which == w)
        # the best start of each patch
        p, b = patch[sel], best[sel]
        order = np.lexsort((-b, p))
        first = order[np.r_[True, p[order][1:] != p[order][:-1]]] if len(order) else order
        b0, k0 = grid_best[w]
        value = np.where(np.isinf(b0), np.nan, b0)        # patches not searched: the grid's
        uv = np.column_stack([gu[k0], gv[k0]])
        value[p[first]] = np.where(np.isinf(b[first]), np.nan, b[first])
        uv[p[first], 0] = u[sel][first]
        uv[p[first], 1] = v[sel][first]
        out[name] = value
        out[name + "_uv"] = uv
    # signed radial value at the radial maximum
    ru = out["radial_uv"]
    out["radial_signed"] = _objectives(patches, reference, ru[:, :1], ru[:, 1:])[3][:, 0]
    return out
