# SPDX-License-Identifier: LGPL-2.1-or-later
"""Crashes below Python: reading and preparing a shape run in a child process (cad.load)
with fallback routes, and `nagata convert` converts each input in a worker process, so
that a step that kills its process (no Python handler runs then) costs that step a
fallback, or that input a one-line report with exit 3, never the whole run.

gmsh_mesh_T106_V3.step is the real case: OpenCASCADE segfaulted in Face.validate() of a
face rebuilt on its neighbour's edges while sewing, and the converter ended in under a
second with exit 1 and no message.  The forced crashes use the test hooks
NAGATA_PREP_WORKER_FAULT (cadinput/prep_worker.py) and NAGATA_CONVERT_FAULT (cli.py),
honoured under pytest only."""
import json
import os
import shutil

import pytest

from conftest import SHARED_CAD

# the converter run and its output lines as the fault tests have them
from test_faults import LOOSE, _lines, nagata  # noqa: E402

T106 = os.path.join(SHARED_CAD, "gmsh_mesh_T106_V3.step")
SEWFACES = os.path.join(SHARED_CAD, "gmsh_sewfaces.step")
HAMMER = os.path.join(SHARED_CAD, "occt_hammer.iges")


@pytest.fixture(scope="module")
def samples(tmp_path_factory):
    from NagataWB import models
    d = tmp_path_factory.mktemp("samples")
    out = {}
    for name, build in (("cone", models.cone_frustum), ("box", models.filleted_box)):
        out[name] = str(d / (name + ".step"))
        build().exportStep(out[name])
    out["cone2"] = str(d / "cone2.step")
    shutil.copy(out["cone"], out["cone2"])
    return out


def _same_faces(prepared, face_map, original, size):
    """Face k of the prepared shape is face face_map[k] of the original: the same area and
    centre of mass (sewing may move a boundary within its tolerance: 1e-3 here), and no
    other face of the original is nearer."""
    assert sorted(face_map) == list(range(1, len(original.Faces) + 1))
    for k, face in enumerate(prepared.Faces):
        cost = [(g.CenterOfMass - face.CenterOfMass).Length / size
                + abs(g.Area - face.Area) / g.Area for g in original.Faces]
        assert cost[face_map[k] - 1] <= 1e-3, (k, face_map[k], cost[face_map[k] - 1])
        assert cost.index(min(cost)) == face_map[k] - 1, (k, face_map[k], cost)


# ---------------------------------------------------------------- the real file

def test_t106_read_and_prepare_no_longer_dies():
    """The file that killed the converter: prepared in the child, all 8 faces mapped back,
    the route recorded.  The faces of the extruded blade profiles and the two B-spline
    end walls sew into one closed shell (a solid) once the rebuilt face that crashed
    OpenCASCADE is refused before its validate()."""
    from NagataWB.cadinput import cad
    shape, face_map, info = cad.load(T106)
    original = cad.read_shape(T106)
    assert len(shape.Faces) == 8 and info["n_faces"] == 8
    assert info["route"] in cad.ROUTES and "route_attempts" in info
    _same_faces(shape, face_map, original, info["size"])
    print("T106:", info["route"], info["route_attempts"], "closed", info["closed"],
          "free edges", info["n_free_edges"])
    assert info["route"] == "sewn" and info["closed"] and info["n_solids"] == 1


def test_t106_gets_past_preparation_through_the_command(tmp_path):
    """Through `nagata convert`: the conversion reaches the stage after preparation
    (recognising the faces), where the test hook stops it, so the report of that stop
    shows the run got there (meshing T106 at the defaults is the mesher's business and
    takes minutes)."""
    out = str(tmp_path / "out")
    proc = nagata([T106, "-o", out, "--quiet"], env={"NAGATA_CONVERT_FAULT": "segv@recognising"})
    err = _lines(proc.stderr)
    assert proc.returncode == 3, proc.stderr
    assert len(err) == 1 and T106 in err[0] and "while recognising 8 faces" in err[0], err
    assert "crashed (signal 11, SIGSEGV)" in err[0], err
    assert not os.path.exists(out)       # nothing written, not even the folder it made


@pytest.mark.parametrize("path", [SEWFACES, HAMMER, T106])
@pytest.mark.parametrize("route", ["sewn", "occ-sewn", "unsewn", "faces"])
def test_every_route_maps_faces_back(path, route):
    """Loose faces (sewfaces: 22 faces in two open shells; hammer: 45 trimmed B-spline
    faces and no shell at all; T106): every route keeps every face and maps it to the
    file's face number; the sewing routes sew them into shells."""
    from NagataWB.cadinput import cad
    original = cad.read_shape(path)
    shape, face_map, info = cad.prepare_shape(original, route=route)
    assert info["route"] == route and len(shape.Faces) == len(original.Faces)
    _same_faces(shape, face_map, original, info["size"])
    if route in ("sewn", "occ-sewn"):
        assert info["sewn"] and info["n_shells"] >= 1
        assert info["n_free_faces"] == 0, info
    if route == "faces":
        assert face_map == list(range(1, len(original.Faces) + 1))
        assert info["n_free_faces"] == len(original.Faces) and not info["flipped_faces"]


def test_hammer_is_sewn_into_one_shell():
    from NagataWB.cadinput import cad
    shape, face_map, info = cad.load(HAMMER)
    assert info["route"] == "sewn" and info["route_attempts"] == []
    assert info["n_shells"] == 1 and info["n_free_faces"] == 0 and info["n_faces"] == 45


# ---------------------------------------------------------------- forced crashes, API

def test_crash_in_sewing_falls_back_to_the_next_route(monkeypatch):
    from NagataWB.cadinput import cad
    monkeypatch.setenv("NAGATA_PREP_WORKER_FAULT", "segv@sewn")
    shape, face_map, info = cad.load(SEWFACES)
    assert info["route"] == "occ-sewn"
    [attempt] = info["route_attempts"]
    assert attempt["route"] == "sewn" and attempt["outcome"].startswith("crashed (signal 11, SIGSEGV)")
    _same_faces(shape, face_map, cad.read_shape(SEWFACES), info["size"])


def test_crash_in_every_route_but_the_last_converts_face_by_face(monkeypatch, samples):
    from NagataWB import models, pipeline
    monkeypatch.setenv("NAGATA_PREP_WORKER_FAULT", "segv@sewn,occ-sewn,unsewn")
    result = pipeline.convert(samples["box"], pipeline.Options(radial_percent=0.5, normal_deg=2.0))
    prep = result.report["totals"]["preparation"]
    assert prep["route"] == "faces"
    assert [a["route"] for a in prep["route_attempts"]] == ["sewn", "occ-sewn", "unsewn"]
    n_faces = len(models.filleted_box().Faces)
    assert result.report["totals"]["faces"] == n_faces and result.model.patch_count() > 0
    assert sorted(f["index"] for f in result.model.faces) == list(range(1, n_faces + 1))


def test_crash_in_every_route_is_an_internal_error(monkeypatch):
    from NagataWB.cadinput import cad
    from NagataWB.errors import InternalError
    monkeypatch.setenv("NAGATA_PREP_WORKER_FAULT", "segv")
    with pytest.raises(InternalError) as err:
        cad.load(SEWFACES)
    text = str(err.value)
    assert err.value.exit_code == 3 and "\n" not in text
    assert text.startswith(SEWFACES + ": shape preparation failed on every route")
    for route in cad.ROUTES:
        assert route + " crashed (signal 11, SIGSEGV)" in text


def test_spawned_worker_and_shape_sources(monkeypatch):
    """Under FreeCAD's GUI the child is a new /usr/bin/python3 (no fork of a threaded
    process); a Part.Shape or a list of faces goes to it as BREP, in face order."""
    from NagataWB import childproc, models
    from NagataWB.cadinput import cad
    monkeypatch.setattr(childproc, "can_fork", lambda: False)
    box = models.filleted_box()
    for source in (box, list(box.Faces)):
        shape, face_map, info = cad.load(source)
        _same_faces(shape, face_map, box, info["size"])
        assert info["route"] == "sewn" and info["n_solids"] == 1
    monkeypatch.setenv("NAGATA_PREP_WORKER_FAULT", "segv@sewn")
    shape, face_map, info = cad.load(box, name="box")
    assert info["route"] == "occ-sewn"
    assert "prep_worker.py" in info["route_attempts"][0]["outcome"]   # where it died


def test_bad_shape_is_still_an_input_error():
    from NagataWB.cadinput import cad
    from NagataWB.errors import InputError
    _, Part = cad.import_freecad()
    with pytest.raises(InputError, match="without faces"):
        cad.load(Part.makeLine((0, 0, 0), (1, 0, 0)))


def test_exit_codes_of_the_error_classes():
    from NagataWB import errors
    from NagataWB.exporters import output
    for cls in (errors.InputError, errors.CapExceeded, output.OutputError, output.OutputExists):
        assert cls("x").exit_code == 2, cls
    for cls in (errors.InternalError, errors.MeshError):
        assert cls("x").exit_code == 3, cls


# ---------------------------------------------------------------- forced crashes, command

def test_prep_crash_fallback_is_in_the_report(samples, tmp_path):
    out = str(tmp_path / "out")
    proc = nagata([samples["cone"], "-o", out, "--quiet", *LOOSE],
                  env={"NAGATA_PREP_WORKER_FAULT": "segv@sewn"})
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
    prep = json.load(open(os.path.join(out, "cone.report.json")))["totals"]["preparation"]
    assert prep["route"] == "occ-sewn" and prep["route_attempts"][0]["route"] == "sewn"


@pytest.mark.parametrize("fault, words", [
    ("segv", "shape preparation failed on every route"),
    ("segv@reading", "FreeCAD crashed (signal 11, SIGSEGV) while reading it")])
def test_prep_crash_without_a_route_is_exit_3(fault, words, samples, tmp_path):
    out = str(tmp_path / "out")
    proc = nagata([samples["cone"], "-o", out, "--quiet", *LOOSE],
                  env={"NAGATA_PREP_WORKER_FAULT": fault})
    err = _lines(proc.stderr)
    assert proc.returncode == 3, proc.stderr
    assert len(err) == 1 and samples["cone"] in err[0] and words in err[0], err
    assert not os.path.exists(out)       # nothing written, not even the folder it made


@pytest.mark.parametrize("stage", ["meshing", "verifying", "writing"])
def test_converter_crash_in_a_batch(stage, samples, tmp_path):
    """The worker converting box.step segfaults at a stage: one line names the input and
    the stage, exit 3, and the inputs before and after it are written."""
    out = str(tmp_path / "out")
    proc = nagata([samples["cone"], samples["box"], samples["cone2"], "-o", out, "--quiet",
                   "--formats", "json,vtu", *LOOSE],
                  env={"NAGATA_CONVERT_FAULT": "segv@%s@box.step" % stage})
    err = _lines(proc.stderr)
    assert proc.returncode == 3, proc.stderr
    box_lines = [ln for ln in err if "box.step" in ln and not ln.startswith("nagata:")]
    assert len(box_lines) == 1, err
    assert samples["box"] + ": the converter crashed (signal 11, SIGSEGV) while " + stage \
        in box_lines[0], err
    assert err[-1] == "nagata: 1 of 3 inputs failed: " + samples["box"], err
    names = sorted(os.listdir(out))
    assert names == sorted(stem + ext for stem in ("cone", "cone2")
                           for ext in (".nagata.json", ".vtu", ".report.json", ".report.md")), names
    # the crash came as the first output was to be written: none of box's is there
    words = "outputs already complete are kept" if stage == "writing" else "nothing written"
    assert words in box_lines[0], box_lines


def test_converter_crash_with_jobs(samples, tmp_path):
    out = str(tmp_path / "out")
    proc = nagata([samples["cone"], samples["box"], "-o", out, "--quiet", "--jobs", "2", *LOOSE],
                  env={"NAGATA_CONVERT_FAULT": "segv@meshing@cone.step"})
    err = _lines(proc.stderr)
    assert proc.returncode == 3, proc.stderr
    assert any("cone.step: the converter crashed" in ln and "while meshing" in ln for ln in err), err
    assert sorted(os.listdir(out)) == ["box.nagata.json", "box.report.json", "box.report.md"]
