# SPDX-License-Identifier: LGPL-2.1-or-later
"""Reading STEP/IGES/BREP (real FreeCAD), bad inputs, sewing, orientation and face maps."""
import os
import shutil

import pytest

from conftest import SHARED_CAD
from fc import FreeCAD, Part, Vector

from NagataWB.cadinput import cad
from NagataWB import models
from NagataWB.errors import InputError

FACE_COUNTS = {"occt_screw.step": 10, "caxif_xr2-ct-214_l-bracket.stp": 16,
               "gmsh_cube_filet.stp": 25, "gmsh_Kurbelwelle.stp": 58,
               "uchannel1_default.step": 9, "occt_OCC8842_cone_CATIA.igs": 3,
               "gmsh_t20_data.step": 21}


def shared(name):
    path = os.path.join(SHARED_CAD, name)
    if not os.path.exists(path):
        pytest.skip(f"{name} not in shared/cad")
    return path


@pytest.mark.parametrize("name", sorted(FACE_COUNTS))
def test_read_shared_files_keeps_face_numbering(name):
    path = shared(name)
    shape = cad.read_shape(path)
    plain = Part.read(path)
    assert len(shape.Faces) == FACE_COUNTS[name] == len(plain.Faces)
    for a, b in zip(shape.Faces, plain.Faces):
        assert abs(a.Area - b.Area) <= 1e-12 * max(a.Area, 1.0)
        assert (a.CenterOfMass - b.CenterOfMass).Length <= 1e-9


@pytest.mark.parametrize("ext", [".STEP", ".Stp", ".step", ".IGS", ".iges", ".BRep", ".brp"])
def test_extensions_case_insensitive(tmp_path, ext):
    shape = models.cone_frustum()
    path = str(tmp_path / ("part" + ext))
    low = ext.lower()
    if low in (".step", ".stp"):
        shape.exportStep(path)
    elif low in (".iges", ".igs"):
        shape.exportIges(path)
    else:
        shape.exportBrep(path)
    got = cad.read_shape(path)
    assert len(got.Faces) == 3


def one_line_error(path, *words):
    with pytest.raises(InputError) as info:
        cad.read_shape(path)
    msg = str(info.value)
    assert "\n" not in msg and str(path) in msg, msg
    for w in words:
        assert w in msg, msg
    return msg


def test_bad_inputs_name_file_and_cause(tmp_path):
    one_line_error(tmp_path / "missing.step", "no such file")
    one_line_error(tmp_path, "directory")
    empty = tmp_path / "empty.stp"
    empty.write_bytes(b"")
    one_line_error(empty, "empty file")
    unknown = tmp_path / "part.stl"
    unknown.write_text("solid x\nendsolid x\n")
    one_line_error(unknown, "unknown extension", ".stl")
    noext = tmp_path / "part"
    noext.write_text("x")
    one_line_error(noext, "unknown extension")
    garbage = tmp_path / "garbage.step"
    garbage.write_text("this is not ISO-10303-21\n")
    one_line_error(garbage, "not a readable STEP file")
    for name, fmt in (("garbage.igs", "IGES"), ("garbage.brep", "BREP")):
        p = tmp_path / name
        p.write_text("hello world\n" * 3)
        one_line_error(p, fmt)
    wire = tmp_path / "wire.brep"
    Part.makeLine(Vector(0, 0, 0), Vector(1, 0, 0)).exportBrep(str(wire))
    one_line_error(wire, "no faces", "1 edges")


def test_unreadable_file(tmp_path):
    path = tmp_path / "locked.step"
    models.cone_frustum().exportStep(str(path))
    os.chmod(path, 0)
    try:
        if os.access(path, os.R_OK):
            pytest.skip("running as a user who can read any file (root)")
        one_line_error(path, "cannot be read")
    finally:
        os.chmod(path, 0o644)


def test_truncated_step_is_an_input_error(tmp_path):
    good = tmp_path / "good.step"
    models.punch().exportStep(str(good))
    data = good.read_bytes()
    bad = tmp_path / "truncated.step"
    bad.write_bytes(data[: len(data) // 3])
    with pytest.raises(InputError) as info:
        cad.read_shape(bad)
    assert str(bad) in str(info.value)


def outward(solid, face):
    """Point just off the face along its normal is outside the solid, just inside is in."""
    u0, u1, v0, v1 = face.ParameterRange
    u, v = face.Surface.parameter(face.CenterOfMass)
    if not face.isPartOfDomain(u, v):
        u, v = 0.5 * (u0 + u1), 0.5 * (v0 + v1)
    p, n = face.valueAt(u, v), face.normalAt(u, v)
    eps = 1e-4 * solid.BoundBox.DiagonalLength
    return (not solid.isInside(p + n * eps, 1e-9, True)) and solid.isInside(p - n * eps, 1e-9, True)


def test_prepare_step_solid_is_left_alone():
    shape = models.filleted_box()
    out, face_map, info = cad.prepare_shape(shape)
    assert not info["sewn"] and info["closed"] and info["consistent"]
    assert face_map == list(range(1, len(shape.Faces) + 1))
    assert info["flipped_faces"] == [] and out.ShapeType == "Solid"


def test_prepare_sews_iges_into_outward_solid(tmp_path):
    shape = models.cross_punch()
    path = str(tmp_path / "cross.igs")
    shape.exportIges(path)
    loose = cad.read_shape(path)
    assert loose.ShapeType == "Compound" and not loose.Shells
    out, face_map, info = cad.prepare_shape(loose)
    assert info["sewn"] and info["closed"] and info["consistent"] and info["n_solids"] == 1
    assert info["n_free_edges"] == 0
    assert sorted(face_map) == list(range(1, len(loose.Faces) + 1))
    assert abs(out.Volume - shape.Volume) < 1e-6 * shape.Volume
    for k, face in enumerate(out.Faces):
        orig = loose.Faces[face_map[k] - 1]
        assert abs(face.Area - orig.Area) < 1e-9 * orig.Area
        assert outward(out, face)


def test_prepare_reorients_reversed_loose_faces():
    box = models.filleted_box()
    faces = [f.copy() for f in box.Faces]
    reversed_numbers = [2, 5, 11, 20]
    for i in reversed_numbers:
        faces[i - 1].reverse()
    out, face_map, info = cad.prepare_shape(faces)
    assert info["closed"] and info["consistent"] and out.ShapeType == "Solid"
    assert info["flipped_faces"] == reversed_numbers
    assert all(outward(out, f) for f in out.Faces)


def test_prepare_open_shell_keeps_majority_side():
    """An open punch surface (top face removed) as loose faces, one reversed: the shell
    gets one consistent side, the one most of the area had."""
    punch = models.punch()
    keep = [f.copy() for f in punch.Faces if f.Surface.__class__.__name__ != "Plane"
            or f.CenterOfMass.z < 1.0]          # bottom plane, torus, cylinder
    small = min(range(len(keep)), key=lambda i: keep[i].Area)
    keep[small].reverse()
    before = [f.normalAt(*f.Surface.parameter(f.CenterOfMass)) for f in keep]
    out, face_map, info = cad.prepare_shape(keep)
    assert info["sewn"] and not info["closed"] and info["consistent"]
    assert info["n_shells"] == 1 and info["n_free_faces"] == 0
    assert info["flipped_faces"] == [small + 1]
    for k, face in enumerate(out.Faces):
        i = face_map[k] - 1
        n = face.normalAt(*face.Surface.parameter(keep[i].CenterOfMass))
        assert (n.dot(before[i]) > 0) == (i != small)


def test_sewing_tolerance_closes_small_gaps():
    box = Part.makeBox(10, 20, 30)
    shifts = [Vector(2e-5, 0, 0), Vector(0, -3e-5, 0), Vector(0, 0, 1e-5),
              Vector(-1e-5, 1e-5, 0), Vector(0, 0, 0), Vector(1e-5, 0, -2e-5)]
    faces = []
    for f, s in zip(box.Faces, shifts):
        g = f.copy()
        g.translate(s)
        faces.append(g)
    _, _, info = cad.prepare_shape(faces)            # default: 1e-5 of 37.4 mm
    assert info["sewn"] and info["closed"] and info["sew_tolerance"] > 1e-4
    _, _, tight = cad.prepare_shape(faces, sew_tolerance=1e-9)
    assert not tight["closed"]
    with pytest.raises(InputError):
        cad.prepare_shape(faces, sew_tolerance=-1.0)


def test_shared_shapes_prepare():
    cone = cad.read_shape(shared("occt_OCC8842_cone_CATIA.igs"))
    out, face_map, info = cad.prepare_shape(cone)
    assert info["sewn"] and info["closed"] and out.ShapeType == "Solid"
    assert all(outward(out, f) for f in out.Faces)
    shell = cad.read_shape(shared("gmsh_cube_filet.stp"))
    out, face_map, info = cad.prepare_shape(shell)
    assert not info["sewn"] and info["consistent"] and not info["closed"]
    assert face_map == list(range(1, 26))


def test_shape_from_faces():
    punch = models.punch()
    picked = [punch.Faces[2], punch.Faces[0]]
    comp = cad.shape_from_faces(picked)
    assert [round(f.Area, 9) for f in comp.Faces] == [round(f.Area, 9) for f in picked]
    with pytest.raises(InputError, match="no faces"):
        cad.shape_from_faces([])
    with pytest.raises(InputError, match="item 2 is a Edge"):
        cad.shape_from_faces([punch.Faces[0], punch.Edges[0]])
    with pytest.raises(InputError, match="without faces"):
        cad.prepare_shape(Part.makeLine(Vector(0, 0, 0), Vector(1, 0, 0)))


def test_import_freecad_returns_modules():
    fc, part = cad.import_freecad()
    assert fc is FreeCAD and part is Part


def test_a_solid_and_the_cavity_it_fills_keep_their_own_faces():
    """A ring and a block with a ring-shaped cavity of the same geometry (two solids,
    face for face the same surfaces, opposite normals, not shared: gmsh_ring.brep is
    such a file).  Preparation keeps every face the input's own, so none is reported
    turned and each points as the file has it; matched by signature four faces took
    their twins' numbers and their patches pointed into the material."""
    ring = Part.makeCylinder(20, 10).cut(Part.makeCylinder(12, 10))
    block = Part.makeBox(60, 60, 30, Vector(-30, -30, -10)).cut(ring)
    shape = Part.Compound([ring.copy(), block])     # (a copy: the cut shares its faces)
    faces = shape.Faces
    twins = [(i, j) for i, f in enumerate(faces) for j, g in enumerate(faces)
             if i < j and abs(f.Area - g.Area) < 1e-9 and f.CenterOfMass.isEqual(g.CenterOfMass, 1e-9)]
    assert len(twins) == len(ring.Faces)
    result, face_map, info = cad.prepare_shape(shape)
    assert info["flipped_faces"] == [] and info["n_solids"] == 2
    for k, face in enumerate(result.Faces):
        old = faces[face_map[k] - 1]
        assert face.isSame(old)
        assert cad._normal_agrees(old, face), k
    # rebuilt faces (copies: no identity) fall back to signatures, and twins are told
    # apart by their normals
    copies = [f.copy() for f in faces]
    assert cad._match_faces(copies[::-1], faces, 100.0) == list(range(len(faces), 0, -1))


def test_faces_are_matched_back_one_to_one_after_shuffling():
    """_match_faces maps rebuilt faces back to the input's numbers: the 123 faces of the
    impeller (116 congruent small planes among them) shuffled, and the 12 faces of two
    boxes where six pairs coincide (each pair's cheapest candidates are the same two old
    faces), come back as the permutation, one to one."""
    import random
    shape = cad.read_shape(os.path.join(SHARED_CAD, "gmsh_1385_Laufrad_1000.stp"))
    faces = shape.Faces
    order = list(range(len(faces)))
    random.Random(1).shuffle(order)
    got = cad._match_faces([faces[i] for i in order], faces, shape.BoundBox.DiagonalLength)
    assert got == [i + 1 for i in order]
    twice = Part.makeBox(1, 2, 3).Faces + Part.makeBox(1, 2, 3).Faces
    got = cad._match_faces(twice[::-1], twice, 4.0)
    assert sorted(got) == list(range(1, 13))
    assert all((g - 1) % 6 == (11 - k) % 6 for k, g in enumerate(got))


def test_face_evaluation_in_closed_form_is_occ_s():
    """faceeval.values and .normals give face.valueAt and face.normalAt: in closed form
    on planes and cylinders (either side, either orientation, a rotated frame), point by
    point on the rest."""
    import numpy as np
    from NagataWB.cadinput import faceeval
    rng = np.random.default_rng(3)
    tube = Part.makeCylinder(4, 10, Vector(1, 2, 3), Vector(1, 1, 2)).cut(
        Part.makeCylinder(2, 10, Vector(1, 2, 3), Vector(1, 1, 2)))
    faces = tube.Faces + [f.reversed() for f in tube.Faces] + models.sphere(5.0).Faces \
        + models.bspline_sheet().Faces
    kinds = set()
    for face in faces:
        kinds.add((type(face.Surface).__name__, face.Orientation))
        u0, u1, v0, v1 = face.ParameterRange
        uv = np.column_stack([rng.uniform(u0, u1, 30), rng.uniform(v0, v1, 30)])
        want = np.array([tuple(face.valueAt(*p)) for p in uv])
        assert np.abs(faceeval.values(face, uv) - want).max() <= 1e-12 * face.BoundBox.DiagonalLength
        want = np.array([tuple(face.normalAt(*p)) for p in uv])
        assert np.abs(faceeval.normals(face, uv) - want).max() <= 1e-12
    assert {("Cylinder", "Forward"), ("Cylinder", "Reversed"), ("Plane", "Forward"),
            ("Plane", "Reversed"), ("Sphere", "Forward")} <= kinds
