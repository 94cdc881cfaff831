# SPDX-License-Identifier: LGPL-2.1-or-later
"""core.errors.measure finds the true maxima: analytic circle values and dense sampling."""
import numpy as np
import pytest

from core.errors import SurfaceReference, local_grid, measure
from core.nagata import QuadPatches, TriPatches
from core.surfaces import Cone, Cylinder, Plane, Sphere, Torus

# SEED.md section 4, circle table: n per 90 deg -> (max radial fraction, max normal deg)
CIRCLE = {2: (3.13587e-3, 0.703471), 3: (6.01003e-4, 0.202455), 4: (1.88219e-4, 0.0845533),
          5: (7.67332e-5, 0.0430904), 10: (4.76611e-6, 0.00535308)}


def grid_mesh(point_normal, a_range, b_range, na, nb, kind):
    """Structured mesh of a parametric surface: quads, or each quad split into 4 triangles
    around its centre node (the seed's triangle meshes).  Nodes counter-clockwise."""
    a = np.linspace(*a_range, na + 1)
    b = np.linspace(*b_range, nb + 1)
    A, B = np.meshgrid(a, b, indexing="ij")
    X, N = point_normal(A, B)
    i, j = (m.ravel() for m in np.meshgrid(np.arange(na), np.arange(nb), indexing="ij"))
    corners = [(i, j), (i + 1, j), (i + 1, j + 1), (i, j + 1)]
    qx = np.stack([X[p, q] for p, q in corners], axis=1)
    qn = np.stack([N[p, q] for p, q in corners], axis=1)
    if kind == "quad":
        return QuadPatches.from_normals(qx, qn)
    cx, cn = point_normal((a[i] + a[i + 1]) / 2, (b[j] + b[j + 1]) / 2)
    tx, tn = [], []
    for k in range(4):
        l = (k + 1) % 4
        tx.append(np.stack([qx[:, k], qx[:, l], cx], axis=1))
        tn.append(np.stack([qn[:, k], qn[:, l], cn], axis=1))
    return TriPatches.from_normals(np.concatenate(tx), np.concatenate(tn))


def cylinder_pn(r=1.0):
    def f(t, z):
        e = np.stack([np.cos(t), np.sin(t), 0 * t], axis=-1)
        return r * e + np.stack([0 * t, 0 * t, z], axis=-1), e
    return Cylinder([0, 0, 0], [0, 0, 1], r), f


def sphere_pn(r=1.0):
    def f(phi, th):        # (azimuth, polar): d/dphi x d/dtheta points inwards, so swap
        e = np.stack([np.sin(th) * np.cos(phi), np.sin(th) * np.sin(phi), np.cos(th)], axis=-1)
        return r * e, e
    return Sphere([0, 0, 0], r), lambda a, b: f(b, a)


def torus_pn(R, r):
    def f(t, p):           # toroidal t, poloidal p
        e = np.stack([np.cos(t), np.sin(t), 0 * t], axis=-1)
        n = np.cos(p)[..., None] * e + np.sin(p)[..., None] * np.array([0, 0, 1.0])
        return R * e + r * n, n
    return Torus([0, 0, 0], [0, 0, 1], R, r), f


def cone_pn(R, semi):
    def f(t, z):
        e = np.stack([np.cos(t), np.sin(t), 0 * t], axis=-1)
        rho = R + z * np.tan(semi)
        n = np.cos(semi) * e - np.sin(semi) * np.array([0, 0, 1.0])
        return rho[..., None] * e + z[..., None] * np.array([0, 0, 1.0]), n
    return Cone([0, 0, 0], [0, 0, 1], R, semi), f


def dense(patches, surface, n):
    """Brute force: every patch sampled on an (n+1) x (n+1) grid (triangle: half of it),
    a slab of samples at a time; per-patch maxima of |radial|, normal error, |distance|."""
    u, v = local_grid(patches.kind, n)
    best = np.full((3, len(patches)), -np.inf)
    step = max(1, 200000 // max(len(patches), 1))
    for start in range(0, u.size, step):
        x, nrm = patches.position_normal(u[start:start + step], v[start:start + step])
        d, radial, normal = surface.deviation(x, nrm)
        for row, vals in enumerate((np.abs(radial), normal, np.abs(d))):
            best[row] = np.fmax(best[row], np.nanmax(vals, axis=1))
    return best[0], best[1], best[2]


@pytest.mark.parametrize("kind", ["quad", "tri"])
@pytest.mark.parametrize("n", sorted(CIRCLE))
def test_cylinder_matches_the_circle_values(kind, n):
    surface, f = cylinder_pn(2.5)
    p = grid_mesh(f, (0, np.pi / 2), (0, 2.83), n, 1 if kind == "quad" else 3, kind)
    res = measure(p, surface)
    alpha = np.pi / 4 / n
    exact = (1 - np.cos(alpha)) ** 2 / (2 * np.cos(alpha)) * 100
    np.testing.assert_allclose(res.max_abs_radial_percent.max(), exact, rtol=1e-8)
    np.testing.assert_allclose(res.max_abs_radial_percent.max(), CIRCLE[n][0] * 100, rtol=2e-5)
    np.testing.assert_allclose(res.max_abs_distance.max(), exact / 100 * 2.5, rtol=1e-8)
    assert np.all(res.radial_percent_at_max > 0)       # the Nagata circle lies outside
    if kind == "quad":   # triangles have a larger normal error (seed section 4)
        np.testing.assert_allclose(res.max_normal_deg.max(), CIRCLE[n][1], rtol=2e-5)
        # at t = 0.2113 or 0.7887 of the circumferential direction
        u = res.normal_uv[np.argmax(res.max_normal_deg), 0]
        assert min(abs(u - 0.2113), abs(u - 0.7887)) < 1e-2
    else:
        assert res.max_normal_deg.max() > CIRCLE[n][1]


CASES = {
    "sphere": (sphere_pn(1.0), (0.2, 1.4), (0.1, 1.4), 3, 3),
    "torus_outer": (torus_pn(2.0, 1.0), (0, np.pi / 2), (0, np.pi / 2), 3, 2),          # elliptic
    "torus_inner": (torus_pn(3.0, 1.0), (0, np.pi / 2), (np.pi / 2, np.pi), 3, 2),      # hyperbolic
    "cone": (cone_pn(1.0, np.radians(26.57)), (0, np.pi / 2), (0, 1.0), 3, 2),
}


def perturbed(p, rng):
    """The same mesh with nodes moved off the surface and normals tilted."""
    nodes = p.nodes + 0.01 * rng.normal(size=p.nodes.shape)
    normals = p.normals + 0.05 * rng.normal(size=p.normals.shape)
    normals /= np.linalg.norm(normals, axis=-1, keepdims=True)
    return type(p).from_normals(nodes, normals)


@pytest.mark.parametrize("kind", ["quad", "tri"])
@pytest.mark.parametrize("case", sorted(CASES))
def test_maxima_against_dense_sampling(case, kind):
    (surface, f), ar, br, na, nb = CASES[case]
    p = grid_mesh(f, ar, br, na, nb, kind)
    rng = np.random.default_rng(7)
    for patches in (p, perturbed(p, rng)):
        res = measure(patches, surface)
        # dense sampling of the worst patches and of two others
        pick = np.unique(np.concatenate([[0, len(patches) // 2], [np.argmax(v) for v in (
            res.max_abs_radial_percent, res.max_normal_deg, res.max_abs_distance)]]))
        sub = patches.subset(pick)
        radial, normal, dist = dense(sub, surface, 300)
        res = measure(sub, surface)
        # never below the dense maxima (beyond rounding), per patch
        assert np.all(res.max_abs_radial_percent >= radial * (1 - 1e-6) - 1e-12)
        assert np.all(res.max_normal_deg >= normal * (1 - 1e-6) - 1e-12)
        assert np.all(res.max_abs_distance >= dist * (1 - 1e-6) - 1e-15)
        # and the values are real: re-evaluated at the reported locations
        for values, uv, which in ((res.max_abs_radial_percent, res.radial_uv, 0),
                                  (res.max_normal_deg, res.normal_uv, 1),
                                  (res.max_abs_distance, res.distance_uv, 2)):
            x, nrm = sub.position_normal(uv[:, :1], uv[:, 1:])
            got = (np.abs(surface.radial_error_percent(x)), surface.normal_error_deg(x, nrm),
                   np.abs(surface.signed_distance(x)))[which][:, 0]
            np.testing.assert_allclose(got, values, rtol=1e-10, atol=1e-15)   # SIMD vs scalar ulps
            assert np.all((uv >= 0) & (uv <= 1))
            if sub.kind == "tri":
                assert np.all(uv[:, 1] <= uv[:, 0])


@pytest.mark.parametrize("kind", ["quad", "tri"])
def test_worst_patch_against_2001_squared_samples(kind):
    (surface, f), ar, br, na, nb = CASES["torus_inner"]
    p = perturbed(grid_mesh(f, ar, br, na, nb, kind), np.random.default_rng(8))
    res = measure(p, surface)
    i = int(np.argmax(res.max_abs_radial_percent))
    radial, normal, dist = dense(p.subset(slice(i, i + 1)), surface, 2000)
    for values, ref in ((res.max_abs_radial_percent, radial), (res.max_normal_deg, normal),
                        (res.max_abs_distance, dist)):
        assert values[i] >= ref[0] * (1 - 1e-7)
        assert values[i] <= ref[0] * (1 + 1e-4)   # a 2001^2 grid is close to the true value


def test_mean_and_summary():
    surface, f = cylinder_pn(1.0)
    p = grid_mesh(f, (0, np.pi / 2), (0, 1), 4, 2, "quad")
    res = measure(p, surface, grid=8)
    u, v = local_grid("quad", 8)
    x = p.evaluate(u, v)
    np.testing.assert_allclose(res.mean_abs_radial_percent, np.abs(surface.radial_error_percent(x)).mean(),
                               rtol=1e-12)
    np.testing.assert_allclose(res.mean_abs_distance, np.abs(surface.signed_distance(x)).mean(), rtol=1e-12)
    s = res.summary(p)
    assert s["patches"] == 8
    assert s["max_abs_radial_percent"] == res.max_abs_radial_percent.max()
    w = s["where_max_normal_deg"]
    xyz = p.subset(slice(w["patch"], w["patch"] + 1)).evaluate(np.array(w["uv"][:1]), np.array(w["uv"][1:]))
    np.testing.assert_allclose(w["xyz"], xyz[0, 0])


def test_chunks_give_the_same_result():
    (surface, f), ar, br, na, nb = CASES["sphere"]
    p = grid_mesh(f, ar, br, 6, 6, "tri")
    a = measure(p, surface)
    b = measure(p, surface, chunk=7)
    np.testing.assert_array_equal(a.max_normal_deg, b.max_normal_deg)
    np.testing.assert_allclose(a.mean_abs_distance, b.mean_abs_distance, rtol=1e-13)


def test_plane_and_degenerate_sets():
    plane = Plane([0, 0, 0], [0, 0, 1])
    nodes = np.array([[[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0.0]]])
    p = QuadPatches.from_normals(nodes, np.broadcast_to([0, 0, 1.0], nodes.shape))
    res = measure(p, plane)
    assert np.isnan(res.max_abs_radial_percent[0])          # no radius on a plane
    assert np.isnan(res.mean_abs_radial_percent)
    assert res.max_abs_distance[0] == 0 and res.max_normal_deg[0] < 1e-12
    s = res.summary(p)
    assert s["max_abs_radial_percent"] is None and s["max_distance"] == 0
    empty = measure(QuadPatches(np.zeros((0, 4, 3)), np.zeros((0, 4, 3))), plane)
    assert len(empty.max_normal_deg) == 0
    # a collapsed quad (a pole): the singular corner is skipped, the rest measured
    sphere = Sphere([0, 0, 0], 1.0)
    th = np.radians(30)
    corner = [np.sin(th), 0, np.cos(th)], [0, np.sin(th), np.cos(th)]
    nodes = np.array([[[0, 0, 1.0], corner[0], corner[1], [0, 0, 1.0]]])
    q = QuadPatches.from_normals(nodes, nodes)
    r = measure(q, SurfaceReference(sphere))
    assert np.isfinite(r.max_normal_deg[0]) and np.isfinite(r.max_abs_radial_percent[0])


class DeviationOnly:
    """A reference like the FreeCAD layer's: only deviation(x, n), NaN where it fails."""

    def __init__(self, surface):
        self.surface = surface
        self.calls = 0

    def deviation(self, x, n):
        self.calls += 1
        d, radial, normal = self.surface.deviation(x, n)
        bad = x[..., 2] > 0.999          # pretend the projection fails near the pole
        return np.where(bad, np.nan, d), np.where(bad, np.nan, radial), np.where(bad, np.nan, normal)


def test_duck_typed_reference_with_failures():
    (surface, f), ar, br, na, nb = CASES["sphere"]
    p = grid_mesh(f, (0.01, 1.4), br, 3, 3, "quad")
    ref = DeviationOnly(surface)
    res = measure(p, ref)
    plain = measure(p, surface)
    assert ref.calls > 1
    assert np.isfinite(res.mean_abs_distance) and np.isfinite(res.mean_abs_radial_percent)
    # patches away from the failing cap are measured exactly as with the surface itself
    far = p.nodes[:, :, 2].max(axis=1) < 0.99
    assert far.sum() >= 3
    np.testing.assert_array_equal(res.max_normal_deg[far], plain.max_normal_deg[far])
    assert np.all(np.isfinite(res.max_normal_deg))


@pytest.mark.parametrize("kind", ["quad", "tri"])
def test_search_share_keeps_the_maxima(kind):
    """search_share searches only patches near the largest grid sample: the maxima are
    the full search's, every other patch keeps a lower bound of its own maximum."""
    # a torus's error varies round the tube: many patches far below the largest
    surf, pn = torus_pn(3.0, 1.0)
    patches = grid_mesh(pn, (0.0, 1.0), (0.0, 2 * np.pi), 3, 15, kind)
    full = measure(patches, SurfaceReference(surf))
    part = measure(patches, SurfaceReference(surf), search_share=0.5)
    skipped = []
    for attr in ("max_abs_radial_percent", "max_normal_deg", "max_abs_distance"):
        f, p = getattr(full, attr), getattr(part, attr)
        assert np.nanmax(p) == pytest.approx(np.nanmax(f), rel=1e-9)
        assert np.all(p <= f * (1 + 1e-9))
        skipped.append(np.any(p < f * (1 - 1e-6)))
    assert any(skipped)          # some patches were not searched


@pytest.mark.parametrize("kind", ["quad", "tri"])
def test_screen_keeps_the_maxima_and_the_patches_near_the_levels(kind):
    """screen samples every patch on a coarse grid first: the maxima are the full
    measure's; patches screened out keep their coarse samples' maxima (lower bounds);
    and with levels, every patch whose coarse maximum reaches SCREEN_SHARE of its level
    is measured in full, however far above it the worst patch is."""
    from core import errors
    # a torus's patches, coarse round the tube on one half and ten times finer on the
    # other: errors far apart
    surf, pn = torus_pn(3.0, 1.0)
    a = grid_mesh(pn, (0.0, 1.0), (0.0, np.pi), 3, 6, kind)
    b = grid_mesh(pn, (0.0, 1.0), (np.pi, 2 * np.pi), 3, 60, kind)
    patches = type(a).from_normals(np.concatenate([a.nodes, b.nodes]), np.concatenate([a.normals, b.normals]))
    ref = SurfaceReference(surf)
    full = measure(patches, ref)
    screened = measure(patches, ref, screen=4)
    gu, gv = local_grid(kind, 4)
    raw = errors._objectives(patches, ref, gu, gv)
    coarse = [np.nanmax(raw[k], axis=1) for k in range(3)]      # radial, distance, normal
    attrs = ("max_abs_radial_percent", "max_abs_distance", "max_normal_deg")

    def reached(levels):
        # patches whose coarse maximum of some measure reaches SCREEN_SHARE of its level
        out = np.zeros(len(patches), dtype=bool)
        for c, level in zip(coarse, levels):
            top = np.nanmax(c) if level is None else min(np.nanmax(c), level)
            out |= c >= errors.SCREEN_SHARE * top * (1 - 1e-12)
        return out

    kept = reached((None, None, None))
    assert kept.any() and (~kept).any()
    for c, attr in zip(coarse, attrs):
        f, p = getattr(full, attr), getattr(screened, attr)
        assert np.nanmax(p) == pytest.approx(np.nanmax(f), rel=1e-9)
        np.testing.assert_allclose(p[~kept], c[~kept], rtol=1e-9)
        np.testing.assert_allclose(p[kept], f[kept], rtol=1e-9)
        assert np.all(p <= f * (1 + 1e-9))
    # a normal level far below the worst: every patch that reaches a quarter of it is
    # measured in full
    level = 0.5 * float(np.nanmin(coarse[2][kept]))
    near = measure(patches, ref, screen=4, screen_levels=(None, None, level))
    more = reached((None, None, level))
    assert more.sum() > kept.sum()
    np.testing.assert_allclose(near.max_normal_deg[more], full.max_normal_deg[more], rtol=1e-9)


def test_newton_step_where_the_model_is_unusable_warns_nothing():
    """A stencil with infinite or undefined values (a surface that is singular there, as
    pyocc_surf114.igs's nearly collapsed B-spline rows) gives no step and no
    RuntimeWarning on standard error (one printed under --quiet)."""
    import warnings
    from core.errors import _newton_point
    f = np.array([[1.0, 2.0, 1.0, 2.0, 3.0, 2.0, 1.0, 2.0, 1.0],
                  [1.0, 2.0, 1.0, 2.0, 3.0, 2.0, 1.0, np.inf, 1.0],
                  [1.0, 2.0, 1.0, 2.0, np.nan, 2.0, 1.0, 2.0, 1.0]])
    u, v, h = np.full(3, 0.5), np.full(3, 0.25), np.full(3, 0.01)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        nu, nv = _newton_point("quad", u, v, h, f, np.ones(3, bool))
    assert np.isfinite(nu).all() and np.isfinite(nv).all()
    assert nu[1] == 0.5 and nv[1] == 0.25           # no step where the model is unusable


def test_flat_patches_on_their_plane_are_zero_without_a_search():
    """A plane's patches are zero at every grid sample: with a search share no pattern
    search is started (a quadratic zero there is zero everywhere) and every maximum is 0."""
    def flat(a, b):
        x = np.stack([a, b, np.zeros_like(a)], axis=-1)
        return x, np.broadcast_to([0.0, 0.0, 1.0], x.shape).copy()
    for kind in ("quad", "tri"):
        patches = grid_mesh(flat, (0.0, 10.0), (0.0, 5.0), 4, 3, kind)
        errs = measure(patches, Plane([0.0, 0.0, 0.0], [0.0, 0.0, 1.0]), search_share=0.5)
        assert len(errs.max_normal_deg) == len(patches)
        assert np.all(errs.max_normal_deg == 0.0) and np.all(errs.max_abs_distance == 0.0)
