# SPDX-License-Identifier: LGPL-2.1-or-later
"""The benchmark runs on a small case and writes well-formed results (no timed
assertions): bench/compare.py --quick with real FreeCAD, gmsh and the pipeline, each
method in its own process, measured by bench/evaluator.py."""
import json
import os
import subprocess

import pytest

from conftest import ROOT

pytest.importorskip("FreeCAD")

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
METHODS = {"nagata", "facets", "gmsh_tri6", "gmsh_quad9"}
MEASURES = ("elements", "nodes", "max_distance", "mean_distance", "max_normal_deg",
            "max_jump_deg", "seconds", "peak_rss_mb")


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    proc = subprocess.run(["/usr/bin/python3", os.path.join(ROOT, "bench", "compare.py"),
                           "--quick", "--out", str(out)],
                          capture_output=True, text=True, timeout=240, cwd=ROOT)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    with open(out / "compare.json") as fh:
        return out, json.load(fh)


def test_every_method_ran_and_was_measured(quick_run):
    _, doc = quick_run
    assert len(doc["files"]) == 1
    rows = doc["files"][0]["rows"]
    assert {r["method"] for r in rows} == METHODS
    for r in rows:
        assert "error" not in r, r
        for key in MEASURES:
            assert isinstance(r[key], (int, float)) and r[key] >= 0, (key, r)
        assert r["evaluated_elements"] == r["elements"] or r["method"] == "facets"
        assert r["mean_distance"] <= r["max_distance"]
        assert r["samples"] > r["elements"]


def test_evaluator_agrees_with_the_pipelines_own_verification(quick_run):
    _, doc = quick_run
    nag = [r for r in doc["files"][0]["rows"] if r["method"] == "nagata"][0]
    # the same maxima found by a coarser uniform grid: never above, close below
    assert nag["max_distance"] <= nag["pipeline_max_distance"] * 1.001
    assert nag["max_distance"] >= nag["pipeline_max_distance"] * 0.9


def test_flat_facets_stay_within_their_linear_deflection(quick_run):
    _, doc = quick_run
    for r in doc["files"][0]["rows"]:
        if r["method"] == "facets":
            assert r["max_distance"] <= 1.05 * r["params"]["linear_deflection"], r
            assert r["max_normal_deg"] > 0 and r["max_jump_deg"] > 0


def test_results_files_are_written(quick_run):
    out, doc = quick_run
    md = (out / "RESULTS_compare.md").read_text()
    assert "| file | method | setting |" in md and doc["files"][0]["file"] in md
    assert "Machine:" in md
    for name in ("compare_distance.png", "compare_normal.png", "compare_jump.png"):
        with open(out / name, "rb") as fh:
            assert fh.read(8) == PNG_MAGIC
    assert doc["machine"]["cores"] >= 1 and doc["machine"]["numpy"]
    assert doc["summary"][0]["target"] == [r for r in doc["files"][0]["rows"]
                                           if r["method"] == "nagata"][0]["max_distance"]


def test_gmsh_sweep_starts_above_the_projects_error(quick_run):
    # gmsh's point sizes and minimum circle/curve points are lowered (bench/methods.py):
    # its coarsest mesh is coarser than the project's model, so the error is bracketed
    _, doc = quick_run
    rows = doc["files"][0]["rows"]
    target = [r for r in rows if r["method"] == "nagata"][0]["max_distance"]
    for m in ("gmsh_tri6", "gmsh_quad9"):
        assert any(r["max_distance"] > target for r in rows if r["method"] == m), m


def test_every_sweep_records_why_it_ended(quick_run):
    _, doc = quick_run
    sweeps = doc["files"][0]["sweeps"]
    assert set(sweeps) == {"facets", "gmsh_tri6", "gmsh_quad9"}
    for m, rec in sweeps.items():
        assert rec["runs"] == sum(1 for r in doc["files"][0]["rows"] if r["method"] == m)
        assert rec["stopped"].split(",")[0] in ("reached", "bracketed", "coarsest mesh", "coarsest tried",
                                                "element cap", "time budget", "run limit", "failed")
    assert doc["machine"]["limits"]["max_elements"] == 100_000


def _quick(tmp_path, *options):
    proc = subprocess.run(["/usr/bin/python3", os.path.join(ROOT, "bench", "compare.py"),
                           "--quick", "--out", str(tmp_path)] + list(options),
                          capture_output=True, text=True, timeout=240, cwd=ROOT)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    with open(tmp_path / "compare.json") as fh:
        return json.load(fh)


def test_sweeps_stop_at_the_element_cap(tmp_path):
    doc = _quick(tmp_path, "--max-elements", "50")
    f = doc["files"][0]
    for m in ("facets", "gmsh_tri6", "gmsh_quad9"):
        assert f["sweeps"][m]["stopped"] == "element cap", (m, f["sweeps"][m])
        later = [r["elements"] for r in f["rows"] if r["method"] == m][1:]
        assert all(n <= 1.3 * 50 for n in later), (m, later)


def test_sweeps_stop_at_the_time_budget(tmp_path):
    doc = _quick(tmp_path, "--sweep-budget", "0.01")
    f = doc["files"][0]
    for m in ("facets", "gmsh_tri6", "gmsh_quad9"):
        assert f["sweeps"][m]["stopped"] == "time budget", (m, f["sweeps"][m])
        assert sum(1 for r in f["rows"] if r["method"] == m) == 1


def _bench_modules():
    import sys
    bench = os.path.join(ROOT, "bench")
    if bench not in sys.path:
        sys.path.insert(0, bench)
    import evaluator
    import methods
    return evaluator, methods


def test_facet_normal_error_of_the_iges_cone_sits_at_its_apex(tmp_path):
    """The IGES cone's flat facets have a normal error of about 35 deg at every deflection:
    it is located next to the apex (facets there span a wide angle of the revolution),
    and away from the apex the error is several times smaller."""
    import numpy as np
    from NagataWB.cadinput.cad import read_shape
    from conftest import SHARED_CAD
    path = os.path.join(SHARED_CAD, "occt_OCC8842_cone_CATIA.igs")
    if not os.path.exists(path):
        pytest.skip("no " + path)
    E, methods = _bench_modules()
    shape = read_shape(path)
    size = shape.BoundBox.DiagonalLength
    ev = E.Evaluator(shape)
    assert len(ev.apexes) == 1 and abs(ev.apexes[0][2] - 80.0) < 1e-6
    info = methods.run("facets", path, {"linear_deflection": 0.11, "angular_deflection": 0.5},
                       str(tmp_path / "f"), 120)
    assert "error" not in info, info
    with np.load(tmp_path / "f" / "mesh.npz") as npz:
        fig = ev.evaluate(E.facets_mesh({k: npz[k] for k in npz.files}, size))
    assert fig["max_normal_deg"] > 20
    assert fig["max_normal_at"]["apex_distance"] < E.APEX_ZONE * size
    assert fig["max_normal_deg_off_apex"] < 0.5 * fig["max_normal_deg"]


def test_freeform_projection_agrees_with_freecads():
    """The numpy projection on B-spline faces gives FreeCAD's foot points."""
    import numpy as np
    from NagataWB.cadinput.cad import read_shape
    from conftest import SHARED_CAD
    path = os.path.join(SHARED_CAD, "uchannel1_default.step")
    if not os.path.exists(path):
        pytest.skip("no " + path)
    E, _ = _bench_modules()
    face = read_shape(path).Faces[1]
    ref = E._FreeformFace(face)
    if not ref.vectorised:
        pytest.skip("this pipeline's FaceReference has no numpy projection")
    rng = np.random.default_rng(3)
    u0, u1, v0, v1 = face.ParameterRange
    pts = []
    for u, v in zip(rng.uniform(u0, u1, 60), rng.uniform(v0, v1, 60)):
        if face.isPartOfDomain(u, v):
            p, n = face.Surface.value(u, v), face.normalAt(u, v)
            pts.append(tuple(p + n * float(rng.uniform(-0.05, 0.05))))
    x = np.array(pts)[None]
    d1, n1 = ref.distance_normal(x)
    ref.vectorised = False
    d2, n2 = ref.distance_normal(x)
    assert len(pts) > 20
    assert np.max(np.abs(d1 - d2)) < 1e-9
    assert np.min(np.abs(np.sum(n1 * n2, axis=-1))) > 1 - 1e-9


def test_unreached_sweeps_give_bounds():
    """A sweep that ends above the project's error bounds the ratios by its finest run."""
    import sys
    bench = os.path.join(ROOT, "bench")
    if bench not in sys.path:
        sys.path.insert(0, bench)
    import compare
    import results

    def row(method, elements, nodes, dist, seconds):
        normal = 1.0 if method == "nagata" else 4.0
        return {"method": method, "label": "x", "elements": elements, "nodes": nodes,
                "max_distance": dist, "max_normal_deg": normal, "max_jump_deg": normal,
                "seconds": seconds, "peak_rss_mb": 100.0}
    rows = [row("nagata", 100, 80, 0.001, 2.0),
            row("facets", 5000, 2600, 0.01, 0.1), row("facets", 20000, 10100, 0.004, 0.5),
            row("gmsh_tri6", 300, 700, 0.01, 0.1), row("gmsh_tri6", 3000, 6100, 0.0005, 0.8),
            row("gmsh_quad9", 300, 1300, 0.02, 0.1), row("gmsh_quad9", 9000, 36000, 0.002, 3.0)]
    rows[0]["label"] = "default (0.02 %, 0.1 deg)"
    files = [{"file": "t.step", "sample": True, "size": 100.0, "rows": rows}]
    summary = compare.summarise(files)
    t = compare.targets(summary)[0]
    assert "facets_element_ratio" not in t and t["facets_element_ratio_at_least"] == 200.0
    assert t["gmsh_tri6"]["reached"] and 0 < t["gmsh_tri6"]["node_ratio"] < 80 / 700
    assert t["gmsh_tri6"]["normal_ratio"] == 0.25
    q = t["gmsh_quad9"]
    assert not q["reached"] and q["node_ratio_at_most"] == 80 / 36000
    assert q["time_ratio_at_most"] == 2.0 / 3.0
    doc = {"summary": [{k: v for k, v in s.items() if k != "rows_of_file"} for s in summary],
           "targets": [t]}
    text = results.target_lines(doc)
    assert "more than 20000" in text and "QUAD9 <= 0.00 met" in text
    assert "- at least 10x fewer elements than flat facets: met in 1 of 1 comparisons" in text
    assert "maximum normal error at most 1/3 of gmsh's: met in 1 of 2 comparisons (1 undetermined)" in text


def test_patch_totals_keeps_the_earlier_run_it_is_given_in_its_own_output(tmp_path):
    """bench/patch_totals.py --before-json OUT/patch_totals.json (the bench's own way of
    running: the last run is the before) reads that run before it writes over it: the
    before figures in the new file are the old run's, not the new one's (which it read
    when it wrote its first file before reading)."""
    script = os.path.join(ROOT, "bench", "patch_totals.py")
    sample = os.path.join(ROOT, "resources", "samples", "bending_punch.step")
    out = str(tmp_path)
    first = subprocess.run(["/usr/bin/python3", script, "--out", out, sample],
                           capture_output=True, text=True, timeout=240, cwd=ROOT)
    assert first.returncode == 0, first.stderr[-2000:]
    with open(os.path.join(out, "patch_totals.json")) as fh:
        old = json.load(fh)
    other = os.path.join(ROOT, "resources", "samples", "bending_die.step")
    again = subprocess.run(["/usr/bin/python3", script, "--out", out, "--before-json",
                            os.path.join(out, "patch_totals.json"), other],
                           capture_output=True, text=True, timeout=240, cwd=ROOT)
    assert again.returncode == 0, again.stderr[-2000:]
    with open(os.path.join(out, "patch_totals.json")) as fh:
        new = json.load(fh)
    assert [r["file"] for r in old["after"]] == ["bending_punch.step"]
    assert new["before"] == old["after"] and [r["file"] for r in new["after"]] == ["bending_die.step"]
    with open(os.path.join(out, "RESULTS_patches.md")) as fh:
        assert "before: patches" in fh.read()
