# SPDX-License-Identifier: LGPL-2.1-or-later
"""The bad-input corpus (make_bad_inputs.py) through the three front ends: the `nagata`
command (exit code, one line on stderr naming the input and the cause, nothing left
behind), the Python API (the same message as an exception) and the document object
(an error state after recompute, the document kept whole)."""
import json
import math
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor

import pytest

from conftest import ROOT

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import make_bad_inputs  # noqa: E402

NAGATA = os.path.join(ROOT, "nagata")
PY = "/usr/bin/python3"


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    return make_bad_inputs.generate(str(tmp_path_factory.mktemp("corpus")))


def _run_cli(entry, out):
    proc = subprocess.run([PY, NAGATA, "convert", entry.path, "-o", out, "--quiet", *entry.args],
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, timeout=300)
    return proc


@pytest.fixture(scope="module")
def cli_runs(corpus, tmp_path_factory):
    """Every entry converted by the command, two at a time: {name: (proc, out folder)}."""
    base = tmp_path_factory.mktemp("cli")

    def one(entry):
        out = os.path.join(str(base), entry.name)
        return entry.name, (_run_cli(entry, out), out)

    with ThreadPoolExecutor(max_workers=2) as pool:
        return dict(pool.map(one, corpus.values()))


def _files_under(folder):
    found = []
    for dirpath, dirnames, filenames in os.walk(folder):
        found += [os.path.relpath(os.path.join(dirpath, f), folder) for f in filenames]
        found += [os.path.relpath(os.path.join(dirpath, d), folder) + "/" for d in dirnames]
    return sorted(found)


def _lines(text):
    return [ln for ln in text.splitlines() if ln.strip()]


def test_corpus_names_are_the_documented_ones(corpus):
    assert tuple(corpus) == make_bad_inputs.NAMES
    doc = open(os.path.join(ROOT, "docs", "reliability.md")).read()
    for name in corpus:
        assert "`%s`" % name in doc, name


@pytest.mark.parametrize("name", make_bad_inputs.NAMES)
def test_cli(name, corpus, cli_runs):
    entry = corpus[name]
    proc, out = cli_runs[name]
    err = _lines(proc.stderr)
    assert "Traceback" not in proc.stderr and "internal error" not in proc.stderr, proc.stderr
    if entry.expect == "error":
        assert proc.returncode == 2, (proc.returncode, proc.stderr)
        assert err, "no message on stderr"
        message = err[-1].lower()
        for word in entry.words:
            assert word.lower() in message, (word, err[-1])
        if not name.startswith("option_"):
            assert len(err) == 1, err
            assert os.path.basename(entry.path).lower() in message, err[-1]
        # nothing written, not even a hidden temporary, nor the output folder the run
        # would have made (option errors stop before it is made)
        assert not os.path.exists(out), _files_under(out)
        return
    allowed = {"converted": (0,), "missed": (1,)}.get(entry.expect, (0, 1))
    assert proc.returncode in allowed, (proc.returncode, proc.stderr)
    stem = os.path.splitext(os.path.basename(entry.path))[0]
    assert _files_under(out) == sorted([stem + ".nagata.json", stem + ".report.json", stem + ".report.md"])
    report = json.load(open(os.path.join(out, stem + ".report.json")))
    model = json.load(open(os.path.join(out, stem + ".nagata.json")))
    assert report["totals"]["patches"] > 0 and model
    if entry.expect == "missed":
        # the rest converted, the faces that cannot be named with their reason
        assert report["totals"]["failed_faces"] == list(entry.failed), report["totals"]["failed_faces"]
        reasons = " ".join(f.get("reason", "") for f in report["faces"] if f["index"] in entry.failed)
        for word in entry.words:
            assert word in reasons, (word, reasons)
    inner = [f["index"] for f in report["faces"] if f["status"] == "inner"]
    assert inner == list(entry.inner), inner
    if inner:
        # the outer surface is closed without its inner walls
        assert report["totals"]["boundary_edges"] == 0, report["totals"]["boundary_edges"]
        assert report["totals"]["nonmanifold_edges"] == 0, report["totals"]["nonmanifold_edges"]
    for f in report["faces"]:
        if f["status"] == "inner":
            assert f["patches"] == 0 and all(w in f["reason"] for w in entry.words), f
        else:
            assert f["patches"] > 0 or f["status"] == "failed", f
    if proc.returncode == 1:
        assert len(err) == 1 and entry.path in err[0] and "tolerance missed" in err[0], err
        assert report["totals"]["status"] == "failed" and report["totals"]["failed_faces"]
    else:
        assert err == [], err
        assert report["totals"]["status"] == "ok"


def test_option_errors_print_one_line(corpus, cli_runs):
    """The issue asks for one line per error; option errors included."""
    many = {name: _lines(cli_runs[name][0].stderr) for name in corpus if name.startswith("option_")}
    assert {n: v for n, v in many.items() if len(v) != 1} == {}


def _api_error(entry):
    from NagataWB.errors import NagataError
    from NagataWB.pipeline import Options, convert
    try:
        result = convert(entry.path, Options(**entry.options))
    except NagataError as exc:
        return exc
    raise AssertionError("%s: converted (exit %d), an error was expected" % (entry.name, result.exit_code))


@pytest.mark.parametrize("name", [n for n in make_bad_inputs.NAMES if n != "option_unknown_format"
                                  and make_bad_inputs.EXPECT[n] == "error"])
def test_api_raises_the_same_message(name, corpus, cli_runs):
    entry = corpus[name]
    exc = _api_error(entry)
    assert exc.exit_code == 2
    if name == "over_cap":
        from NagataWB.errors import CapExceeded
        assert isinstance(exc, CapExceeded)
    text = str(exc)
    assert "\n" not in text
    for word in entry.words:
        if not word.endswith((".step", ".brep", ".igs")) and word != "max-patches":
            assert word.lower() in text.lower(), (word, text)
    if not name.startswith("option_"):
        # the command prints the exception's text as it is
        assert _lines(cli_runs[name][0].stderr) == [text]


def test_api_unknown_format(tmp_path):
    from NagataWB.exporters import export
    from NagataWB import models
    from NagataWB.errors import InputError
    from NagataWB.pipeline import Options, convert
    model = convert(models.cone_frustum(), Options(radial_percent=0.5, normal_deg=2.0)).model
    with pytest.raises(InputError, match="stl"):
        export.export(model, "stl", str(tmp_path / "x.stl"))
    assert os.listdir(tmp_path) == []


# ---------------------------------------------------------------- document object

GUI_CASES = [n for n in make_bad_inputs.NAMES
             if make_bad_inputs.EXPECT[n] == "error" and n in make_bad_inputs.SHAPE_ENTRIES]


def _gui_settings(name, entry):
    """ContactSurface property values for an option entry (the GUI's 0 means 'not used',
    so a zero tolerance is no error there; a negative or NaN one is)."""
    props = {"RadialPercent": 0.5, "NormalDeg": 2.0}
    o = entry.options
    if "radial_percent" in o:
        props["RadialPercent"] = o["radial_percent"]
    if "normal_deg" in o:
        props["NormalDeg"] = o["normal_deg"]
    if "distance" in o:
        props["Distance"] = o["distance"]
    if "max_patches" in o:
        props["MaxPatches"] = o["max_patches"]
        props["RadialPercent"], props["NormalDeg"] = 0.02, 0.1
    if "time_limit" in o:
        props["TimeLimit"] = o["time_limit"]
    return props


def test_document_object_error_states(corpus, tmp_path):
    import FreeCAD
    import NagataWB.objects.feature as nf
    doc = FreeCAD.newDocument("NagataReliability")
    try:
        objects = {}
        for name in GUI_CASES:
            entry = corpus[name]
            props = _gui_settings(name, entry)
            if name in ("option_radial_zero", "option_normal_zero", "option_unknown_format",
                        "option_unknown_policy", "option_distance_inf"):
                # not errors in the document object: 0 = not used, the policy is an
                # enumeration, a length property stores inf as the largest double
                continue
            src = doc.addObject("Part::Feature", "Src_" + name)
            src.Shape = entry.shape
            obj = nf.makeContactSurface(doc, [src], radial_percent=0.5, normal_deg=2.0)
            for k, v in props.items():
                setattr(obj, k, v)
            objects[name] = obj
        # an unknown element policy cannot even be set: the property refuses it
        with pytest.raises(Exception):
            objects["over_cap"].ElementPolicy = "hex"
        doc.recompute()      # must not raise out
        for name, obj in objects.items():
            entry = corpus[name]
            assert "Invalid" in obj.State, (name, obj.State, obj.Status)
            assert obj.Status.startswith(nf.STATUS_ERROR), (name, obj.Status)
            assert "\n" not in obj.Status
            for word in entry.words:
                if not word.endswith((".step", ".brep", ".igs")) and word != "max-patches":
                    # (the property's name for an option's: time-limit is TimeLimit)
                    status = obj.Status.lower()
                    assert word.lower() in status or word.lower().replace("-", "") in status, \
                        (name, word, obj.Status)
            assert obj.PatchCount == 0 and nf.contact_model(obj) is None
        # the document is whole: it saves, reopens and still holds every object
        path = str(tmp_path / "bad.FCStd")
        doc.saveAs(path)
        names = sorted(o.Name for o in doc.Objects)
        fixed_name = objects["zero_area_face"].Name
        FreeCAD.closeDocument(doc.Name)
        doc = FreeCAD.openDocument(path)
        assert sorted(o.Name for o in doc.Objects) == names
        # and a fixed source still converts in it
        obj = doc.getObject(fixed_name)
        good = doc.addObject("Part::Feature", "Good")
        import Part
        good.Shape = Part.makeCylinder(5.0, 10.0)
        obj.Source = [(good, ("",))]
        doc.recompute()
        assert "Invalid" not in obj.State and obj.PatchCount > 0, obj.Status
    finally:
        FreeCAD.closeDocument(doc.Name)


def test_document_object_of_touching_solids_is_ok(corpus):
    """Two solids that share a face: the object converts, its inner wall is no miss."""
    import FreeCAD
    import NagataWB.objects.feature as nf
    doc = FreeCAD.newDocument("NagataInnerWall")
    try:
        src = doc.addObject("Part::Feature", "Bodies")
        src.Shape = corpus["nonmanifold_shell"].shape
        obj = nf.makeContactSurface(doc, [src], radial_percent=0.5, normal_deg=2.0)
        doc.recompute()
        assert obj.Status == nf.STATUS_OK and obj.FacesMissed == 0, obj.Status
        assert obj.FaceCount == len(src.Shape.Faces) and obj.PatchCount > 0
    finally:
        FreeCAD.closeDocument(doc.Name)


def test_nan_options_rejected_in_api():
    from NagataWB.errors import InputError
    from NagataWB.pipeline import Options, check_options
    for field in ("radial_percent", "normal_deg", "distance"):
        with pytest.raises(InputError, match=field.replace("_", "-")):
            check_options(Options(**{field: math.nan}))
