# SPDX-License-Identifier: LGPL-2.1-or-later
"""Face recognition on real files of shared/cad, on generated models with known
parameters, on hand-built IGES-like surfaces (revolution, extrusion, offset, B-spline,
Bezier) and across STEP/IGES exports of the same part."""
import math
import os

import numpy as np
import pytest

from conftest import SHARED_CAD
from fc import Part, Vector

from core import surfaces as S
from NagataWB.cadinput import cad
from NagataWB import models
from NagataWB.cadinput.recognize import KINDS, classify_shape, recognize, summary

PI = math.pi
REL = 1e-9


def counts(infos):
    return {k: v for k, v in summary(infos).items() if v and k != "total"}


def close(a, b, rel=REL):
    return abs(a - b) <= rel * max(1.0, abs(b))


def sample_uv(face, n=7):
    u0, u1, v0, v1 = face.ParameterRange
    for i in range(n):
        for j in range(n):
            u = u0 + (i + 0.5) / n * (u1 - u0)
            v = v0 + (j + 0.5) / n * (v1 - v0)
            if face.isPartOfDomain(u, v):
                yield u, v


def assert_oriented(face, info, max_deg):
    """surface.normal(p) == face.normalAt(u, v) on points of the face."""
    pts, nrm = [], []
    for u, v in sample_uv(face):
        try:
            n = face.normalAt(u, v)
        except Exception:
            continue
        p = face.valueAt(u, v)
        pts.append((p.x, p.y, p.z))
        nrm.append((n.x, n.y, n.z))
    assert pts, f"no sample inside face {info.index}"
    ang = S.angle_deg(np.array(nrm), info.surface.normal(np.array(pts)))
    assert ang.max() <= max_deg, (info.index, info.kind, ang.max())


# ---------------------------------------------------------------- shared CAD files

MANIFEST = {
    "occt_screw.step": {"plane": 4, "torus": 3, "cone": 2, "cylinder": 1},
    "caxif_xr2-ct-214_l-bracket.stp": {"plane": 8, "cylinder": 8},
    "gmsh_cube_filet.stp": {"cylinder": 17, "sphere": 8},
    "gmsh_Kurbelwelle.stp": {"cylinder": 32, "plane": 14, "cone": 12},
    # two SurfaceOfRevolution halves of a cone (inclined line about z) and a plane
    "occt_OCC8842_cone_CATIA.igs": {"cone": 2, "plane": 1},
    # 21 B-splines; by measured deviation (<1e-12 of the size) all are canonical
    "gmsh_t20_data.step": {"plane": 7, "cylinder": 2, "cone": 10, "sphere": 2},
    # 9 B-splines: the flange, two wall faces within 1e-6 of a cylinder of radius
    # 1250..1380 mm; the bends and the other walls are not canonical (see below)
    "uchannel1_default.step": {"plane": 1, "cylinder": 2, "freeform": 6},
}


@pytest.fixture(scope="module")
def shared():
    out = {}
    for name in MANIFEST:
        path = os.path.join(SHARED_CAD, name)
        if os.path.exists(path):
            shape = cad.read_shape(path)
            out[name] = (shape, classify_shape(shape))
    if not out:
        pytest.skip("shared/cad not present")
    return out


@pytest.mark.parametrize("name", sorted(MANIFEST))
def test_shared_file_face_kinds(shared, name):
    if name not in shared:
        pytest.skip(f"{name} not in shared/cad")
    shape, infos = shared[name]
    assert counts(infos) == MANIFEST[name]
    assert [i.index for i in infos] == list(range(1, len(shape.Faces) + 1))
    for face, info in zip(shape.Faces, infos):
        if info.surface is None:
            continue
        assert info.deviation <= 1e-6 * face.BoundBox.DiagonalLength
        assert_oriented(face, info, 0.06 if info.fitted else 1e-6)


def test_iges_cone_of_revolution(shared):
    if "occt_OCC8842_cone_CATIA.igs" not in shared:
        pytest.skip("file missing")
    _, infos = shared["occt_OCC8842_cone_CATIA.igs"]
    cones = [i for i in infos if i.kind == "cone"]
    for c in cones:
        assert c.source_type == "SurfaceOfRevolution" and c.fitted
        # generator from (0, 0, 80) to radius 60 at z = -70: semi-angle atan(60 / 150)
        assert close(abs(c.extents["semi_angle"]), math.atan(60 / 150), 1e-9)
        assert c.extents["radius_min"] < 1e-9 and close(c.extents["radius_max"], 60.0, 1e-9)
        assert close(c.extents["angle"], PI, 1e-9)
        assert np.allclose(np.abs(c.params["axis"]), [0, 0, 1], atol=1e-12)
        assert c.deviation < 1e-9


def test_t20_bsplines_are_canonical_by_deviation(shared):
    if "gmsh_t20_data.step" not in shared:
        pytest.skip("file missing")
    _, infos = shared["gmsh_t20_data.step"]
    assert all(i.source_type == "BSplineSurface" for i in infos)
    for i in infos:
        assert i.fitted and i.deviation < 1e-11 and i.normal_deviation_deg < 1e-9
    spheres = [i for i in infos if i.kind == "sphere"]
    assert all(close(i.params["radius"], 29.0, 1e-9) for i in spheres)


def test_uchannel_bends_are_not_cylinders(shared):
    """The 5 mm bends follow slightly curved walls: the best canonical fit misses by far
    more than the tolerance, so they stay free-form; the walls that are cylinders within
    1e-6 of the face size are measured so."""
    if "uchannel1_default.step" not in shared:
        pytest.skip("file missing")
    _, infos = shared["uchannel1_default.step"]
    for i in infos:
        if i.kind == "freeform":
            assert i.closest is not None and i.closest["relative"] > 1e-5
            assert i.extents["k1_max"] > 0 and i.extents["u_length"] > 0
        elif i.kind == "cylinder":
            assert i.params["radius"] > 1000 and i.deviation < 1e-4
    bends = [i for i in infos if i.kind == "freeform" and abs(i.extents["k1_max"] - 0.2) < 1e-3]
    assert len(bends) == 4   # curvature 1/5 mm: the four bend faces


# ---------------------------------------------------------------- generated models

@pytest.mark.parametrize("name", sorted(models.SAMPLES))
def test_models_face_kinds_and_orientation(name):
    build, expected = models.SAMPLES[name]
    shape = build()
    infos = classify_shape(shape)
    assert counts(infos) == expected
    for face, info in zip(shape.Faces, infos):
        assert not info.fitted and info.deviation < 1e-9
        assert_oriented(face, info, 1e-7)


def test_filleted_box_parameters():
    L, W, H, r = 40.0, 30.0, 20.0, 4.0
    infos = classify_shape(models.filleted_box(L, W, H, r))
    lengths = []
    for i in infos:
        if i.kind == "cylinder":
            assert close(i.params["radius"], r) and close(i.extents["angle"], PI / 2)
            assert i.surface.sense == 1.0          # convex fillet: normal away from axis
            lengths.append(round(i.extents["length"], 9))
        elif i.kind == "sphere":
            assert close(i.params["radius"], r) and close(i.extents["solid_angle"], PI / 2)
            assert close(i.extents["angle"], PI / 2)
            assert close(i.extents["lat_max"] - i.extents["lat_min"], PI / 2)
        elif i.kind == "plane":
            assert sorted(round(s, 9) for s in i.extents["size"]) in (
                [W - 2 * r, L - 2 * r], [H - 2 * r, L - 2 * r], [H - 2 * r, W - 2 * r])
    assert sorted(lengths) == sorted([L - 2 * r] * 4 + [W - 2 * r] * 4 + [H - 2 * r] * 4)


def test_chamfered_cylinder_cones():
    R, h, c = 10.0, 20.0, 2.0
    infos = classify_shape(models.chamfered_cylinder(R, h, c))
    for i in (i for i in infos if i.kind == "cone"):
        e = i.extents
        assert close(abs(e["semi_angle"]), PI / 4)
        assert close(e["radius_min"], R - c) and close(e["radius_max"], R)
        assert close(e["slant_length"], c * math.sqrt(2)) and close(e["angle"], 2 * PI)
        assert i.params["semi_angle"] == e["semi_angle"]
    cyl = next(i for i in infos if i.kind == "cylinder")
    assert close(cyl.extents["length"], h - 2 * c) and close(cyl.extents["angle"], 2 * PI)


def elliptic(info):
    mid = 0.5 * (info.extents["poloidal_v0"] + info.extents["poloidal_v1"])
    return math.cos(mid) > 0


def test_punch_and_die_tori():
    R, rn, H = 20.0, 5.0, 40.0
    infos = classify_shape(models.punch(R, rn, H))
    tor = next(i for i in infos if i.kind == "torus")
    assert close(tor.params["major_radius"], R - rn) and close(tor.params["minor_radius"], rn)
    assert close(tor.extents["toroidal_angle"], 2 * PI)
    assert close(tor.extents["poloidal_v1"] - tor.extents["poloidal_v0"], PI / 2)
    assert elliptic(tor) and tor.surface.sense == 1.0
    cyl = next(i for i in infos if i.kind == "cylinder")
    assert close(cyl.extents["length"], H - rn) and cyl.surface.sense == 1.0

    hole, entry = 22.0, 6.0
    infos = classify_shape(models.die(hole, entry, 50.0, 30.0))
    tor = next(i for i in infos if i.kind == "torus")
    assert close(tor.params["major_radius"], hole + entry) and close(tor.params["minor_radius"], entry)
    assert not elliptic(tor)          # a die entry lies on the inner (hyperbolic) side
    assert close(tor.extents["poloidal_v1"] - tor.extents["poloidal_v0"], PI / 2)
    senses = {round(i.params["radius"], 9): i.surface.sense for i in infos if i.kind == "cylinder"}
    assert senses == {hole: -1.0, 50.0: 1.0}   # hole normals point at the axis


def test_cross_punch_corner_tori():
    corner, edge = 4.0, 3.0
    infos = classify_shape(models.cross_punch(60.0, 20.0, 30.0, corner, edge))
    tori = [i for i in infos if i.kind == "torus"]
    convex = [t for t in tori if close(t.params["major_radius"], corner - edge)]
    concave = [t for t in tori if close(t.params["major_radius"], corner + edge)]
    assert len(convex) == 8 and len(concave) == 4
    assert all(elliptic(t) for t in convex) and not any(elliptic(t) for t in concave)
    assert all(close(t.extents["toroidal_angle"], PI / 2) for t in tori)
    radii = sorted(round(i.params["radius"], 9) for i in infos if i.kind == "cylinder")
    assert radii == [edge] * 12 + [corner] * 12


def test_holes_indenter_frustum_torus():
    infos = classify_shape(models.plate_with_holes(holes=((20.0, 25.0, 6.0), (55.0, 20.0, 4.0))))
    for i in (i for i in infos if i.kind == "cylinder"):
        assert i.surface.sense == -1.0 and close(i.extents["angle"], 2 * PI)
        assert close(i.extents["length"], 10.0)
    assert sorted(round(i.params["radius"], 9) for i in infos if i.kind == "cylinder") == [4.0, 6.0]

    infos = classify_shape(models.sphere_indenter_quarter(10.0, 20.0))
    sph = next(i for i in infos if i.kind == "sphere")
    assert close(sph.params["radius"], 10.0) and close(sph.extents["angle"], PI / 2)
    assert close(sph.extents["solid_angle"], PI / 2)      # a quarter of a hemisphere
    assert close(sph.extents["lat_min"], -PI / 2) and abs(sph.extents["lat_max"]) < 1e-9
    cyl = next(i for i in infos if i.kind == "cylinder")
    assert close(cyl.extents["angle"], PI / 2) and close(cyl.extents["length"], 20.0)

    r1, r2, h = 20.0, 10.0, 15.0
    cone = next(i for i in classify_shape(models.cone_frustum(r1, r2, h)) if i.kind == "cone")
    assert close(abs(cone.params["semi_angle"]), math.atan((r1 - r2) / h))
    assert close(cone.extents["radius_min"], r2) and close(cone.extents["radius_max"], r1)
    assert close(cone.extents["slant_length"], math.hypot(r1 - r2, h))

    tor = recognize(models.torus(20.0, 5.0).Faces[0])
    assert tor.kind == "torus" and close(tor.extents["toroidal_angle"], 2 * PI)
    assert close(tor.extents["poloidal_v0"], -PI) and close(tor.extents["poloidal_v1"], PI)
    assert tor.u_periodic and tor.v_periodic and close(tor.u_period, 2 * PI)


# ---------------------------------------------------------------- non-native surfaces

def test_extrusions_offsets_and_splines():
    circle = Part.Circle(Vector(1, 2, 3), Vector(0, 0, 1), 5)
    full = recognize(Part.SurfaceOfExtrusion(circle, Vector(0, 0, 1)).toShape(0, 2 * PI, 0, 7))
    assert full.kind == "cylinder" and full.fitted
    assert close(full.params["radius"], 5.0) and close(full.extents["angle"], 2 * PI)
    assert close(full.extents["length"], 7.0)
    part = recognize(Part.SurfaceOfExtrusion(circle, Vector(0, 0, 1)).toShape(0.25, 0.25 + 1.5 * PI, 0, 7))
    assert part.kind == "cylinder" and close(part.extents["angle"], 1.5 * PI)

    line = Part.LineSegment(Vector(0, 0, 0), Vector(3, 1, 0))
    flat = recognize(Part.SurfaceOfExtrusion(line, Vector(0, 1, 2)).toShape(0, 1, 0, 2))
    assert flat.kind == "plane"
    assert abs(np.dot(flat.params["normal"], [3, 1, 0])) < 1e-12

    cyl = Part.Cylinder()
    cyl.Radius = 4.0
    off = recognize(Part.OffsetSurface(cyl, 1.5).toShape(0, PI, 0, 5))
    assert off.kind == "cylinder" and close(off.params["radius"], 5.5) and close(off.extents["angle"], PI)

    # exact rational quarter cylinder written as a B-spline
    w = math.sqrt(0.5)
    poles = [[Vector(4, 0, z), Vector(4, 4, z), Vector(0, 4, z)] for z in (0.0, 5.0)]
    poles = [list(row) for row in zip(*poles)]          # 3 (u) x 2 (v)
    weights = [[1.0, 1.0], [w, w], [1.0, 1.0]]
    bs = Part.BSplineSurface()
    bs.buildFromPolesMultsKnots(poles, [3, 3], [2, 2], [0, 1], [0, 1], False, False, 2, 1, weights)
    q = recognize(bs.toShape())
    assert q.kind == "cylinder" and q.source_type == "BSplineSurface"
    assert close(q.params["radius"], 4.0, 1e-12) and close(q.extents["angle"], PI / 2, 1e-12)
    assert_oriented(bs.toShape(), q, 1e-8)

    flat_bezier = recognize(Part.BezierSurface().toShape())
    assert flat_bezier.kind == "plane" and flat_bezier.source_type == "BezierSurface"


def test_tolerance_decides_approximations():
    """A non-rational interpolation of a quarter cylinder: within 1e-3 a cylinder, at
    1e-6 not (its measured deviation is about 2e-6 of the radius)."""
    pts = [[Vector(4 * math.cos(t), 4 * math.sin(t), z) for z in np.linspace(0, 5, 4)]
           for t in np.linspace(0, PI / 2, 9)]
    surf = Part.BSplineSurface()
    surf.interpolate(pts)
    face = surf.toShape()
    loose, strict = recognize(face, 1e-3), recognize(face, 1e-6)
    assert loose.kind == "cylinder" and abs(loose.params["radius"] - 4.0) < 1e-3
    assert strict.kind == "freeform" and 1e-6 < strict.closest["relative"] < 1e-3
    assert close(strict.extents["k1_max"], 0.25, 1e-2)

    bumps = [[Vector(i, j, 0.3 * math.sin(i) * math.cos(j)) for j in range(4)] for i in range(4)]
    surf = Part.BSplineSurface()
    surf.interpolate(bumps)
    bumpy = recognize(surf.toShape(), 1e-3)
    assert bumpy.kind == "freeform" and bumpy.surface is None and bumpy.params == {}
    assert bumpy.extents["k1_max"] >= bumpy.extents["k2_max"] > 0
    assert 2.5 < bumpy.extents["u_length"] < 3.5


# ---------------------------------------------------------------- STEP vs IGES

def _by_centre(shape, infos):
    return {tuple(np.round([f.CenterOfMass.x, f.CenterOfMass.y, f.CenterOfMass.z], 4)): i
            for f, i in zip(shape.Faces, infos)}


KEYS = {"plane": ["size"], "cylinder": ["radius", "angle", "length"],
        "cone": ["radius_min", "radius_max", "angle", "slant_length"],
        "sphere": ["radius", "solid_angle"],
        "torus": ["major_radius", "minor_radius", "toroidal_angle"]}


@pytest.mark.parametrize("name", ["filleted_box", "punch", "die", "chamfered_cylinder",
                                  "sphere_indenter_quarter", "torus"])
def test_step_and_iges_recognised_alike(tmp_path, name):
    shape = models.SAMPLES[name][0]()
    step, iges = str(tmp_path / f"{name}.step"), str(tmp_path / f"{name}.igs")
    shape.exportStep(step)
    shape.exportIges(iges)
    from_step, _, _ = cad.prepare_shape(cad.read_shape(step))
    from_iges, _, info = cad.prepare_shape(cad.read_shape(iges))
    a = _by_centre(from_step, classify_shape(from_step))
    b = _by_centre(from_iges, classify_shape(from_iges))
    assert sorted(a) == sorted(b)
    for key, sa in a.items():
        sb = b[key]
        assert sa.kind == sb.kind, (key, sa.kind, sb.kind, sb.source_type)
        for k in KEYS[sa.kind]:
            va, vb = np.ravel(sa.extents[k]), np.ravel(sb.extents[k])
            assert np.allclose(sorted(va), sorted(vb), rtol=1e-6, atol=1e-6), (k, va, vb)
        if sa.kind == "cone":
            assert close(abs(sa.extents["semi_angle"]), abs(sb.extents["semi_angle"]), 1e-7)
        if sa.kind == "torus":
            span = lambda i: i.extents["poloidal_v1"] - i.extents["poloidal_v0"]
            assert close(span(sa), span(sb), 1e-6) and elliptic(sa) == elliptic(sb)
        # both sides oriented outward: the senses agree
        assert sa.surface.sense == sb.surface.sense or sa.kind == "plane"
        if sa.kind == "plane":
            assert np.dot(sa.params["normal"], sb.params["normal"]) > 1 - 1e-9
    # IGES brings the curved faces as surfaces of revolution: recognised by fitting
    assert any(i.fitted and i.source_type == "SurfaceOfRevolution" for i in b.values())
    assert info["sewn"] and info["closed"] and info["n_solids"] == 1


def test_classify_summary_and_json():
    import json
    infos = classify_shape(models.punch())
    s = summary(infos)
    assert set(KINDS) <= set(s) and s["total"] == 4 and s["torus"] == 1
    text = json.dumps([i.to_dict() for i in infos])
    back = json.loads(text)
    assert [d["kind"] for d in back] == [i.kind for i in infos]
    assert all(d["sense"] in (1.0, -1.0) for d in back)


@pytest.mark.parametrize("seed", [0, 1, 2, 3, 4, 5])
def test_random_solids_valid_and_canonical(seed):
    shape, recipe = models.random_solid(seed, describe=True)
    assert shape.isValid() and shape.Solids
    infos = classify_shape(shape)
    assert summary(infos)["freeform"] == 0, recipe
    again = models.random_solid(seed)
    assert len(again.Faces) == len(shape.Faces) and close(again.Volume, shape.Volume, 1e-12)


def test_cone_opened_to_a_plane_is_a_plane():
    """A native cone 2e-8 rad short of a 90 deg semi-angle (flat annuli of the housing
    top, gmsh_Top.brep) is a plane with the face's own normal: as a cone its sense and
    normals were ill-conditioned (180 deg normal errors on a face with no radial error)."""
    from NagataWB.pipeline import Options, convert
    cone = Part.Cone()
    cone.SemiAngle = math.pi / 2 - 2e-8
    cone.Radius = 40.0
    face = cone.toShape(0.0, math.pi, 0.0, 5.0)
    info = recognize(face)
    assert info.kind == "plane" and info.source_type == "Cone"
    u0, u1, v0, v1 = face.ParameterRange
    n = face.normalAt(0.5 * (u0 + u1), 0.5 * (v0 + v1))
    assert np.dot(info.params["normal"], tuple(n)) > 0.999999
    result = convert(face, Options())
    assert result.exit_code == 0, result.report["faces"]
    assert result.report["totals"]["max_normal_deg"] < 1e-6
