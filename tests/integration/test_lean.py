# SPDX-License-Identifier: LGPL-2.1-or-later
"""Real parts right and lean (issue 24): curved faces of any outline laid out by their
rule's metric, fitted surfaces checked over the face.  Real FreeCAD and gmsh on
generated models; lean from ../shared/tools/leanref.py (the CAD's own curvature counts)."""
import json
import os
import sys

import pytest

from conftest import ROOT, SHARED_CAD

pytest.importorskip("FreeCAD")

from NagataWB import models, pipeline  # noqa: E402
from core import model as core_model  # noqa: E402

sys.path.insert(0, os.path.join(ROOT, "bench"))
import lean  # noqa: E402


def _native(result, tmp_path):
    path = tmp_path / "out.nagata.json"
    path.write_text(core_model.dumps(result.model))
    with open(path) as fh:
        return json.load(fh)


def test_a_half_cylinder_bead_of_six_edges_takes_its_rule_not_its_boundary_spacing(tmp_path):
    """The bead's cylinder (six edges: no four-sided grid) was filled isotropically at
    its circumferential spacing along its whole 20 mm (964 triangles where its rule is
    8 x 1), and the plate's grids took that count across; laid out in its own (u, v)
    scaled by the rule it takes a few elements a quad of the rule, the part is lean and
    within the tolerance."""
    shape = models.half_cylinder_boss()
    step = tmp_path / "boss.step"
    shape.exportStep(str(step))
    result = pipeline.convert(str(step), pipeline.Options())
    assert result.exit_code == 0, result.report["totals"]
    cyl = [f for f in result.report["faces"] if f["type"] == "cylinder"]
    assert len(cyl) == 1 and cyl[0]["status"] == "ok", cyl
    rule = cyl[0]["counts"]["circumferential"] * cyl[0]["counts"]["axial"]
    assert cyl[0]["patches"] <= 4 * rule, cyl[0]
    assert cyl[0]["layout"] == "rule metric", cyl[0]
    assert cyl[0]["measured"]["max_normal_deg"] <= 0.1
    value, per_face = lean.lean(_native(result, tmp_path), lean.curvature_counts(str(step)))
    assert value <= 3.0, (value, per_face)
    assert result.report["totals"]["patches"] <= 120, result.report["totals"]


def test_a_cylinder_with_holes_is_laid_out_at_aspect_one_and_refined_where_it_misses():
    """Beside a hole the rule's anisotropy stretches elements across the hole's spacing
    (slivers beside a sharp edge missed by 1.4 deg): such a face is laid out at aspect
    one in its (u, v), and refined only where its patches miss.  Filled isotropically
    and refined whole it took 1 384 triangles (669 now)."""
    result = pipeline.convert(models.cylinder_with_hole(), pipeline.Options(), name="drilled")
    assert result.exit_code == 0, result.report["totals"]
    side = max((f for f in result.report["faces"] if f["type"] == "cylinder"),
               key=lambda f: f["patches"])
    assert side["layout"] == "rule metric, aspect one", side
    assert side["refinement"] == 1.0        # (local: the rule's steps are kept)
    assert side["patches"] <= 1000, side
    assert all(f["status"] == "ok" for f in result.report["faces"])


def test_a_fillet_chain_of_cylinders_and_tori_is_lean_and_within_the_tolerance(tmp_path):
    """Rounded corners and a top fillet all round: grids of the rule's counts, lean by
    the CAD's own curvature counts, every patch within the tolerance."""
    step = tmp_path / "chain.step"
    models.fillet_chain().exportStep(str(step))
    result = pipeline.convert(str(step), pipeline.Options())
    assert result.exit_code == 0, result.report["totals"]
    kinds = {f["type"] for f in result.report["faces"]}
    assert {"cylinder", "torus", "plane"} <= kinds, kinds
    native = _native(result, tmp_path)
    assert lean.worst_normal_deg(native) <= 0.1
    value, per_face = lean.lean(native, lean.curvature_counts(str(step)))
    assert value <= 3.0, (value, per_face)


def test_a_trimmed_bspline_face_with_a_curved_outline_has_no_fold_and_says_why_it_misses(tmp_path):
    """A free-form face trimmed to a circle: no patch folds (none is more than 10 deg off
    the CAD normal), and where it misses the tolerance the report says why.  (Its lean
    is 17.5 here, leanref's count 2.4: free-form sizing is not lean yet, issue 24.)"""
    step = tmp_path / "trimmed.step"
    models.trimmed_bspline().exportStep(str(step))
    result = pipeline.convert(str(step), pipeline.Options())
    assert result.exit_code in (0, 1)
    face = result.report["faces"][0]
    assert face["type"] == "freeform" and face["patches"] > 0
    assert face["measured"]["max_normal_deg"] < 10.0, face["measured"]
    if face["status"] != "ok":
        assert face.get("reason"), face


def test_a_fitted_surface_is_checked_over_the_face_and_its_deviation_reported():
    """A cylinder stored as a B-spline is recognised by fitting; the fit is checked over
    a grid of the face (borders included) before it is trusted, and the report gives
    its deviation."""
    result = pipeline.convert(models.nurbs_cylinder(), pipeline.Options(), name="nurbs")
    assert result.exit_code == 0
    cyl = [f for f in result.report["faces"] if f["type"] == "cylinder"]
    assert len(cyl) == 1
    fit = cyl[0]["fit_deviation"]
    assert fit is not None and fit["distance"] < 1e-9 and fit["normal_deg"] < 1e-9, fit
    assert "refused" not in fit
    # the CAD face is an exact rational cylinder: the circle law's errors
    assert 0.05 < cyl[0]["measured"]["max_normal_deg"] <= 0.1, cyl[0]["measured"]
    assert cyl[0]["measured"]["max_radial_percent"] <= 0.02


def test_a_fit_off_the_face_by_more_than_a_tenth_of_the_tolerance_is_refused():
    """The fit's own deviation is measured over a grid of the face, borders included;
    one over FIT_SHARE of an admissible error makes the face free-form, said why.  A
    B-spline cylinder's fit is exact to about 1e-13 deg: accepted at the defaults,
    refused at a normal tolerance of 1e-14 deg."""
    from NagataWB.cadinput import recognize
    face = [f for f in models.nurbs_cylinder().Faces
            if recognize.recognize(f).kind == "cylinder"][0]
    info = recognize.recognize(face)
    assert info.fitted
    kept, check = pipeline._checked_fit(face, info, pipeline.Options())
    assert kept is info and "refused" not in check
    assert 0.0 <= check["normal_deg"] < 1e-6 and check["distance"] < 1e-9
    strict = pipeline.Options(normal_deg=check["normal_deg"] / pipeline.FIT_SHARE / 2.0 or 1e-300)
    demoted, check = pipeline._checked_fit(face, info, strict)
    assert demoted.kind == "freeform" and demoted.surface is None and not demoted.fitted
    assert "refused" in check and check["refused"] in demoted.notes


def test_a_free_form_trough_is_laid_out_by_its_curvature_in_each_direction(monkeypatch):
    """A B-spline trough (80 x 20 mm, curved across, nearly straight along; no canonical
    fit, no sweep) sized by its larger curvature everywhere is filled with triangles as
    short along it as across it.  Four-sided, it is a grid whose lines follow its
    curvature in each direction (sizing.tensor_steps); meshed freely, it is laid out in
    (su u, sv v) by its curvature and the curvature's change in each direction
    (sizing.freeform_metric).  All three layouts are run and meet the tolerance; the
    metric needs under half the isotropic map's patches, the grid no more than the
    metric."""
    from NagataWB.conversion import planning
    from NagataWB.meshing import sizing
    face = models.tapered_trough()

    def run():
        result = pipeline.convert(face, pipeline.Options(), name="trough")
        assert result.exit_code == 0, result.report["totals"]
        rec = result.report["faces"][0]
        assert rec["measured"]["max_normal_deg"] <= 0.1 and rec["measured"]["max_radial_percent"] <= 0.02
        return rec

    grid = run()
    assert grid["type"] == "freeform" and grid["layout"] == "free-form grid", grid
    monkeypatch.setattr(planning, "TENSOR_SHARE", 0.0)            # never the grid
    metric = run()
    assert metric["layout"] == "curvature metric", metric
    monkeypatch.setattr(sizing, "FREEFORM_METRIC_GAIN", 0.0)     # nor the metric
    isotropic = run()
    assert isotropic["layout"] is None
    assert metric["patches"] < 0.5 * isotropic["patches"], (metric["patches"], isotropic["patches"])
    assert grid["patches"] <= metric["patches"], (grid["patches"], metric["patches"])


def test_a_bspline_sheet_with_bumps_is_a_graded_grid_within_one_and_a_half_uniform_grids():
    """models.bspline_sheet (100 x 60 mm, a hump and a dip): four sides, so a grid of the
    transfinite map of its sides, each line spaced by the smallest step the face asks
    along it.  It meets the tolerance in its first pass, with quads only, and with at
    most 1.5 times the patches of the leanest uniform (u, v) grid of the face that meets
    it (issue 24's yardstick for such faces; bench/uv_grid_sweep.py sweeps more grids).
    Meshed freely it took 9 880 triangles in 72 s and still missed."""
    import uv_grid_sweep
    from NagataWB.verification import verify
    face = models.bspline_sheet().Faces[0]
    result = pipeline.convert(face, pipeline.Options(), name="sheet")
    assert result.exit_code == 0, result.report["faces"]
    rec = result.report["faces"][0]
    assert rec["layout"] == "free-form grid" and rec["mesh"] == "structured", rec
    assert rec["refinement"] == 1.0 and rec["triangles"] == 0, rec
    assert rec["measured"]["max_normal_deg"] <= 0.1 and rec["measured"]["max_radial_percent"] <= 0.02
    reference = verify.FaceReference(face)
    passing = []
    for n, m in ((48, 48), (48, 64), (64, 48), (64, 64)):
        normal, radial = uv_grid_sweep.grid_errors(face, reference, n, m)
        if normal <= 0.1 and radial <= 0.02:
            passing.append(n * m)
    assert passing, "no uniform grid of these passes"
    assert rec["patches"] <= 1.5 * min(passing), (rec["patches"], passing)


def test_a_cylinder_grid_beside_a_graded_plane_keeps_even_sides(tmp_path):
    """An edge a graded plane asks to be finer keeps even nodes where it is a grid's side:
    its grid's side across has even ones, and graded on one side only the grid's quads
    were skewed to 140 deg corners (gmsh_part.step's cylinder 13: 11 quads missed by 5.3
    deg and were refined to 342; the part took 4 375 patches)."""
    result = pipeline.convert(os.path.join(SHARED_CAD, "gmsh_part.step"), pipeline.Options())
    assert result.exit_code == 0, result.report["totals"]["failed_faces"]
    grids = [f for f in result.report["faces"] if f["type"] == "cylinder" and f["mesh"] == "structured"]
    assert grids
    for f in grids:
        assert f["max_angle_deg"] <= 120.0 and f["refinement"] == 1.0, f
    assert result.report["totals"]["patches"] <= 3000, result.report["totals"]


def test_a_spindle_torus_thread_root_is_meshed_by_its_length_not_its_metric(tmp_path):
    """A torus face whose toroidal circles are 1.2 to 10 wide (occt_screw.step's thread
    root) is not laid out in its rule's metric, whose one toroidal scale fitted no part of
    it: 1 457 long triangles at aspect one; meshed by its rule's length in 3D it passes
    with far fewer."""
    result = pipeline.convert(os.path.join(SHARED_CAD, "occt_screw.step"), pipeline.Options())
    assert result.exit_code == 0, result.report["totals"]["failed_faces"]
    tori = [f for f in result.report["faces"] if f["type"] == "torus" and f["mesh"] == "unstructured"]
    assert tori
    for f in tori:
        assert not (f.get("layout") or "").startswith("rule metric"), f
        assert f["patches"] <= 1000, f
    assert result.report["totals"]["patches"] <= 2000, result.report["totals"]
