# SPDX-License-Identifier: LGPL-2.1-or-later
"""The product's main job end to end, through real FreeCAD and gmsh: generated tool
models and the third-party files of ../shared/cad, converted at the defaults (a few at a
looser tolerance to bound the run time) and checked from the native JSON."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT, SHARED_CAD
from fc import FreeCAD, Part  # noqa: F401  (FreeCAD before Part)

from core import model as native
from core.errors import measure
from NagataWB import models, pipeline
from NagataWB.cadinput import recognize
from NagataWB.errors import InputError, MeshError
from NagataWB.verification.verify import edge_gaps

DEFAULT = pipeline.Options()


def _check_model(result, shape, tol=DEFAULT):
    """The checks every converted model must pass, read from its native JSON."""
    text = native.dumps(result.model)
    assert "NaN" not in text and "Infinity" not in text
    m = native.loads(text)
    size = shape.BoundBox.DiagonalLength
    assert np.all(np.isfinite(m.nodes))
    for kind in m.KINDS:
        b = m.blocks[kind]
        assert np.all(np.isfinite(b["c"])) and np.all(np.isfinite(b["normals"]))
        if len(b["normals"]):
            assert np.allclose(np.linalg.norm(b["normals"], axis=2), 1.0, atol=1e-12)
    # watertight: curves of shared edges identical from both sides, no open edge on a solid
    gap, boundary, nonmanifold = edge_gaps(m)
    assert gap <= 1e-9 * size
    if shape.Solids and all(s.isClosed() for s in shape.Shells):
        assert boundary == 0 and nonmanifold == 0
    # orientation: patch normal agrees with its corner normals, corner normals point out
    assert result.report["totals"]["orientation_errors"] == 0
    if shape.Solids:
        solid = shape.Solids[0] if len(shape.Solids) == 1 else shape
        for kind in m.KINDS:
            p = m.patches(kind)
            if not len(p):
                continue
            u, v = (np.array([2 / 3]), np.array([1 / 3])) if kind == "tri" else (np.array([0.5]), np.array([0.5]))
            x, _, _, n = p.evaluate(u, v, derivatives=True)
            step = 1e-4 * size
            sample = np.linspace(0, len(p) - 1, min(len(p), 60)).astype(int)
            for i in sample:
                outside = FreeCAD.Vector(*(x[i, 0] + step * n[i, 0]))
                inside = FreeCAD.Vector(*(x[i, 0] - step * n[i, 0]))
                assert not solid.isInside(outside, 1e-9 * size, True), "normal points into the material"
                assert solid.isInside(inside, 1e-9 * size, True)
    # the report does not lie: an ok face measures within the tolerance, recomputed here
    infos = {i: recognize.recognize(f) for i, f in enumerate(shape.Faces, start=1)}
    for face in m.faces:
        info = infos[face["index"]]
        if face["status"] != "ok" or info.surface is None:
            continue
        for kind in m.KINDS:
            p = m.patches(kind, face["index"])
            if not len(p):
                continue
            e = measure(p, info.surface)
            assert np.nanmax(e.max_normal_deg) <= tol.normal_deg * (1 + 1e-6)
            if info.kind not in ("plane", "cone"):
                assert np.nanmax(e.max_abs_radial_percent) <= tol.radial_percent * (1 + 1e-6)
    return m


GENERATED = ["filleted_box", "chamfered_cylinder", "punch", "die", "cross_punch", "plate_with_holes",
             "sphere_indenter_quarter", "cone_frustum", "torus"]


@pytest.mark.parametrize("name", GENERATED)
def test_generated_tools_meet_the_defaults(name):
    builder, expected = models.SAMPLES[name]
    shape = builder()
    result = pipeline.convert(shape)
    kinds = {}
    for f in result.report["faces"]:
        kinds[f["type"]] = kinds.get(f["type"], 0) + 1
    assert kinds == {k: v for k, v in expected.items() if v}
    assert result.exit_code == 0, [f for f in result.report["faces"] if f["status"] != "ok"]
    _check_model(result, shape)


CAD = {  # file: (expected face kinds, options): every file at the defaults
    "occt_screw.step": ({"plane": 4, "torus": 3, "cone": 2, "cylinder": 1}, DEFAULT),
    "caxif_xr2-ct-214_l-bracket.stp": ({"plane": 8, "cylinder": 8}, DEFAULT),
    "gmsh_cube_filet.stp": ({"cylinder": 17, "sphere": 8}, DEFAULT),
    "gmsh_Kurbelwelle.stp": ({"cylinder": 32, "plane": 14, "cone": 12}, DEFAULT),
    "occt_OCC8842_cone_CATIA.igs": ({"cone": 2, "plane": 1}, DEFAULT),
    "gmsh_t20_data.step": ({"cone": 10, "plane": 7, "sphere": 2, "cylinder": 2}, DEFAULT),
    "uchannel1_default.step": ({"plane": 1, "cylinder": 2, "freeform": 6}, DEFAULT),
}


@pytest.mark.parametrize("name", sorted(CAD))
def test_shared_cad_files(name):
    path = os.path.join(SHARED_CAD, name)
    expected, options = CAD[name]
    result = pipeline.convert(path, options)
    kinds = {}
    for f in result.report["faces"]:
        kinds[f["type"]] = kinds.get(f["type"], 0) + 1
    assert kinds == expected
    assert result.exit_code == 0, [(f["index"], f["measured"]) for f in result.report["faces"] if f["status"] != "ok"]
    from NagataWB.cadinput import cad
    _check_model(result, cad.prepare_shape(cad.read_shape(path))[0], options)


def test_cusp_corners_get_collapsed_elements():
    """gmsh_t20_data.step: a hexagonal prism chamfered by a cone; its 6 lune-shaped cone
    faces have cusp corners (arc and side leave tangentially).  Each cusp is the collapsed
    side of a quad [P, B, C, P], whose side B-C across the lune is straight (the face
    meets the defaults: test_shared_cad_files)."""
    from NagataWB.cadinput import cad
    from NagataWB.meshing import mesher
    path = os.path.join(SHARED_CAD, "gmsh_t20_data.step")
    shape, face_map, _ = cad.prepare_shape(cad.read_shape(path))
    corners = mesher.cusp_corners(shape)
    result = pipeline.convert(shape, pipeline.Options(refine_passes=0))
    q = result.model.blocks["quad"]
    nodes = result.model.nodes
    for fi, _, _, point in corners:
        at = np.flatnonzero(np.linalg.norm(nodes - point, axis=1) < 1e-9)
        assert len(at) == 1
        mine = q["conn"][q["face"] == face_map[fi - 1]]
        touching = mine[(mine == at[0]).any(axis=1)]
        assert len(touching) >= 1
        assert np.all(touching[:, 0] == at[0]) and np.all(touching[:, 3] == at[0])
        c = q["c"][q["face"] == face_map[fi - 1]][(mine == at[0]).any(axis=1)]
        assert np.all(c[:, 1] == 0.0) and np.all(c[:, 3] == 0.0)


def test_generated_cusp_faces_meet_the_defaults():
    """Cusp corners on a generated model (a chamfered hexagon, like gmsh_t20_data.step's)."""
    from NagataWB.meshing import mesher
    shape = models.chamfered_hex_nut()
    corners = mesher.cusp_corners(shape)
    assert len(corners) == 12      # two per hexagon corner
    result = pipeline.convert(shape)
    assert result.exit_code == 0, [f for f in result.report["faces"] if f["status"] != "ok"]
    _check_model(result, shape)


def test_quarter_fillet_gets_the_seed_minimum():
    """A quarter-cylinder fillet of radius 25 at the defaults: 4 elements around (the
    circle table: 3 give 0.060 %, 4 give 0.0188 % < 0.02 %) and 1 along."""
    box = Part.makeBox(100, 60, 50)
    edge = [e for e in box.Edges if abs(e.Length - 60) < 1e-9][0]
    shape = box.makeFillet(25, [edge])
    result = pipeline.convert(shape)
    cyl = [f for f in result.report["faces"] if f["type"] == "cylinder"]
    assert len(cyl) == 1
    assert cyl[0]["counts"] == {"circumferential": 4, "axial": 1}
    assert cyl[0]["patches"] == 4
    assert result.exit_code == 0
    capped = pipeline.convert(shape, pipeline.Options(max_aspect=1.0))
    cyl = [f for f in capped.report["faces"] if f["type"] == "cylinder"][0]
    assert cyl["counts"]["axial"] > 1


def test_step_and_iges_of_one_part_are_recognised_alike(tmp_path):
    shape = models.punch()
    step, iges = str(tmp_path / "p.step"), str(tmp_path / "p.iges")
    shape.exportStep(step)
    shape.exportIges(iges)
    a = pipeline.convert(step)
    b = pipeline.convert(iges)
    ka = sorted(f["type"] for f in a.report["faces"])
    kb = sorted(f["type"] for f in b.report["faces"])
    assert ka == kb
    # the IGES copy's faces are B-spline approximations whose tangent fillet meets the
    # end disc only within 1e-7 rad: it must still meet the defaults
    assert a.exit_code == 0 and b.exit_code == 0, [f for f in b.report["faces"] if f["status"] != "ok"]
    assert b.report["totals"]["orientation_errors"] == 0


def test_flip_turns_every_patch():
    shape = models.punch()
    a = pipeline.convert(shape)
    b = pipeline.convert(shape, pipeline.Options(flip=True))
    assert all(f["flipped"] for f in b.model.faces) and not any(f["flipped"] for f in a.model.faces)
    qa, qb = a.model.blocks["quad"], b.model.blocks["quad"]
    assert len(qa["conn"]) == len(qb["conn"])
    assert np.allclose(qb["normals"][:, 0], -qa["normals"][:, 0])
    assert b.report["totals"]["orientation_errors"] == 0


def test_a_gmsh_crash_costs_faces_a_route_not_the_input(monkeypatch):
    """Every gmsh run aborts: the frustum's grids mesh without gmsh, its discs go on to
    the route without gmsh (or are left out and reported), and the rest is converted.
    (OpenCASCADE's triangulation of a disc leaves an ear whose patch folds at the seam
    node, which no edge swap removes: its rim curve is straightened, and the cone beside
    it then misses the tolerance there, 1.2 deg, instead of the disc folding.)"""
    monkeypatch.setenv("NAGATA_MESH_WORKER_FAULT", "abort")
    result = pipeline.convert(models.cone_frustum(), name="frustum.step")
    faces = result.report["faces"]
    assert result.model.patch_count() > 0
    for f in faces:
        assert f["measured"].get("max_normal_deg") is None or f["measured"]["max_normal_deg"] < 30.0, f
        if f["type"] != "plane":
            assert f["route"] == "grid", f
        elif f["route"] is None:
            assert f["status"] == "failed" and "SIGABRT" in f["reason"], f
        else:
            assert f["route"] == "occ-tri" and any("SIGABRT" in a[1] for a in f["route_attempts"]), f
    assert result.exit_code == (0 if all(f["status"] == "ok" for f in faces) else 1)


def test_cancel_stops_a_running_mesher(monkeypatch, tmp_path):
    """A cancel while gmsh runs (here: hangs) kills the worker and ends the conversion
    with the cancel, long before the mesh time limit."""
    from NagataWB.errors import NagataError
    import tempfile
    monkeypatch.setenv("NAGATA_MESH_WORKER_FAULT", "hang")
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))   # the worker's folder, to find it
    seen = []
    options = pipeline.Options(mesh_timeout=300.0, progress=lambda message, fraction: seen.append(message),
                               cancel=lambda: any("meshing" in m for m in seen))
    with pytest.raises(NagataError) as err:
        pipeline.convert(models.cone_frustum(), options, name="frustum.step")
    assert "cancelled" in str(err.value) and "meshing" in str(err.value)
    assert not isinstance(err.value, MeshError)       # not the time limit
    out = subprocess.run(["pgrep", "-f", str(tmp_path)], capture_output=True, text=True)
    assert out.stdout.strip() == ""


def test_progress_names_every_face_verified_and_never_runs_back():
    seen = []
    # gmsh_t20_data.step takes several refinement passes at the defaults
    result = pipeline.convert(os.path.join(SHARED_CAD, "gmsh_t20_data.step"),
                              pipeline.Options(progress=lambda m, f: seen.append((m, f))))
    n = len(result.report["faces"])
    assert result.report["totals"]["refine_passes"] >= 2
    assert any("verifying face %d of %d (pass 2)" % (n, n) in m for m, _ in seen)
    fractions = [f for _, f in seen]
    assert fractions == sorted(fractions) and 0.0 <= fractions[0] and fractions[-1] == 1.0


def test_time_limit_stops_refinement_and_reports_the_faces_that_miss():
    """gmsh_t20_data.step needs several refinement passes at the defaults: with a time
    limit the first pass already overruns, no second pass starts, the first pass's
    faces that miss are reported failed (exit 1) and the report says why it stopped.
    The first pass is measured whole all the same: every face has its measure."""
    path = os.path.join(SHARED_CAD, "gmsh_t20_data.step")
    result = pipeline.convert(path, pipeline.Options(time_limit=1e-3))
    tot = result.report["totals"]
    assert tot["refine_passes"] == 0
    assert tot["refinement_stopped"].startswith("time limit: pass 2 would end past")
    assert result.exit_code == 1 and tot["faces_failed"] >= 1
    missing = [f for f in result.report["faces"] if f["status"] == "failed"]
    assert missing and all(f["patches"] > 0 for f in missing)
    # (a 1 018-face part still meshing its first pass at the limit came out all failed,
    # unmeasured, while the first pass's verification too stopped at the limit)
    assert all(f["measured"] for f in result.report["faces"])
    assert not any(f.get("reason", "").startswith("not verified") for f in result.report["faces"])
    assert all(f["status"] == "ok" or "time limit" in f["reason"] or f.get("boundary_offset") is not None
               for f in result.report["faces"])
    from NagataWB import report
    assert "Refinement stopped: time limit" in report.to_markdown(result.report)


def test_a_face_a_refinement_pass_cannot_mesh_keeps_the_plan_that_meshed_it(monkeypatch):
    """The second pass's mesher is made to lose one face (as when gmsh hangs on its finer
    mesh and OCC's triangulation folds: occt_Ball.brep's sphere was left out after four
    passes had meshed it); the rest of that run is real. The face goes back to its first
    pass's plan, is meshed again and covered, and refined no further."""
    from NagataWB.meshing import mesher
    real, calls = mesher.mesh_shape, []
    options = pipeline.Options(normal_deg=0.03)

    def losing(shape, face_plans, *args, **kwargs):
        result = real(shape, face_plans, *args, **kwargs)
        calls.append(sorted(result.faces))
        if len(calls) == 2:
            result.failed[1] = "occ: gmsh took more than 30 s (injected)"
            del result.faces[1]
        return result
    monkeypatch.setattr(mesher, "mesh_shape", losing)
    result = pipeline.convert(models.chamfered_hex_nut(), options)
    assert len(calls) >= 3, "no second pass: the test needs a face that misses at first"
    assert 1 in calls[0] and calls[2] == calls[0]
    face = next(f for f in result.report["faces"] if f["index"] == 1)
    assert face["patches"] > 0 and face["route"] is not None and "reason" not in face
    assert face["refinement"] == 1.0
    model = native.loads(native.dumps(result.model))
    assert (model.blocks["tri"]["face"] == 1).any() or (model.blocks["quad"]["face"] == 1).any()


def test_a_refinement_pass_still_meshing_at_the_time_limit_is_stopped(monkeypatch):
    """The second pass's gmsh is made to run past the time limit (the mesher waits it
    out, then asks, as it does every second while gmsh runs): that pass is stopped, the
    first pass's model and report are what is written, and refinement_stopped says so."""
    import time as clock
    from NagataWB.meshing import mesher
    real, calls = mesher.mesh_shape, []

    def slow(shape, face_plans, *args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            clock.sleep(12.5)
            kwargs["poll"]()
        return real(shape, face_plans, *args, **kwargs)
    monkeypatch.setattr(mesher, "mesh_shape", slow)
    result = pipeline.convert(models.chamfered_hex_nut(),
                              pipeline.Options(normal_deg=0.03, time_limit=12.0))
    tot = result.report["totals"]
    assert len(calls) == 2, "no second pass: pass 1 took too long here"
    assert tot["refinement_stopped"].startswith("time limit: pass 2 was still meshing"), tot
    # (the nut's chamfer cones miss at 0.03 deg in pass 1, at their cusp corners)
    assert tot["refine_passes"] == 0 and result.exit_code == 1
    assert all(f["patches"] > 0 and f["measured"] for f in result.report["faces"])


def test_bad_options_are_refused_before_any_work():
    for bad in (dict(radial_percent=0.0), dict(normal_deg=-1.0), dict(distance=float("nan")),
                dict(elements="hex"), dict(radial_percent=None, normal_deg=None), dict(time_limit=0),
                dict(time_limit=float("inf"))):
        with pytest.raises(InputError):
            pipeline.convert(models.cone_frustum(), pipeline.Options(**bad))


def test_cli_writes_json_and_reports(tmp_path):
    step = str(tmp_path / "tool.step")
    models.filleted_box().exportStep(step)
    out = tmp_path / "out"
    cmd = [sys.executable, os.path.join(ROOT, "nagata"), "convert", step, "-o", str(out), "--quiet"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    doc = json.loads((out / "tool.nagata.json").read_text())
    assert doc["format"] == "nagata-patches" and doc["version"] == 1 and doc["source"] == "tool.step"
    rep = json.loads((out / "tool.report.json").read_text())
    assert rep["totals"]["status"] == "ok" and (out / "tool.report.md").exists()
    # the same again without --force: refused, nothing overwritten
    before = (out / "tool.nagata.json").read_bytes()
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert r.returncode == 2 and "exists" in r.stderr
    assert (out / "tool.nagata.json").read_bytes() == before


def test_folded_quads_on_planes_are_split_and_the_new_triangles_measured():
    """The quarter indenter's two quarter-disc planes are grids whose squashed corner cell
    has two sides along the arc, folded (180 deg).  They are cut into triangles at that corner
    (split_quads), and with no refinement pass a whole new measure of each plane finds
    it within the tolerance, as reported.  (Straightening their curves after the last
    pass unfolded them too, but bent the sphere beside them: 4 deg.)"""
    from NagataWB.verification import verify
    result = pipeline.convert(models.sphere_indenter_quarter(), pipeline.Options(refine_passes=0))
    tot = result.report["totals"]
    assert tot["split_quads"] > 0, tot
    planes = [f for f in result.report["faces"] if f["type"] == "plane"]
    assert planes and result.exit_code == 0, result.report["faces"]
    assert tot["straightened_edges"] == 0
    for f in planes:
        ref = pipeline._reference_surface(recognize.recognize(models.sphere_indenter_quarter().Faces[f["index"] - 1]), False)
        _, maxima = verify.measure_face(result.model, f["index"], ref)
        assert maxima["max_normal_deg"] <= DEFAULT.normal_deg, (f, maxima)
