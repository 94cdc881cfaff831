# SPDX-License-Identifier: LGPL-2.1-or-later
"""Every file of ../shared/cad through `nagata convert` at the defaults, as a user runs
it, checked as an independent evaluator would from the native JSON and the file alone
(tests/modelcheck.py):

- exit 0, or 1 with the faces that miss named; never a refusal or a crash of a readable
  file; a report row for every face of the file, and every face meshed;
- the faces are covered: the patches' total area is the CAD faces' (COVER_RTOL), and no
  face reported ok is off its CAD face's area by more than FACE_AREA_RTOL (a Nagata curve
  between the tilted normals of a smooth CAD edge drifts along the surface, moving area
  from one face to its neighbour: 0.3 % of a torus face of the impeller, 1 % of the plane
  beside it, their sum exact to 6e-6);
- no face, failed or not, has a patch more than FOLD_FREE_DEG off the CAD normal by its
  report (but for the files FOLD_FREE_MISSES names, with why);
- faces reported ok are within the tolerance on a finer re-measure of a sample of their
  patches; faces reported failed have a reason or measured maxima over the tolerance;
- watertight (one curve per shared mesh edge, opposite directions), no NaN;
- stored node normals are the CAD face's (within JOIN_DEG, and the recognition
  tolerance more on faces recognised as a surface they are not stored as: along a CAD edge whose faces
  meet within the smooth angle, 0.05 deg at the defaults, both take the mean normal, and
  real files' tangent edges are tangent to a few hundredths of a degree; a node the file
  puts within its tolerance off a face projects a little elsewhere: 0.032 deg on the
  hammer), patch normals agree with them near the corners of ok faces, and point out of
  the material on closed solids.

Times are not asserted here (bench/patch_totals.py writes them, bench/RESULTS_patches.md);
the subprocess timeout only stops a hang.  These are the slowest tests of `make test`."""
import glob
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT, SHARED_CAD
from fc import FreeCAD, Part  # noqa: F401  (FreeCAD before Part)

import modelcheck

EXTENSIONS = (".step", ".stp", ".igs", ".iges", ".brep", ".brp")
FILES = sorted(os.path.basename(p) for p in glob.glob(os.path.join(SHARED_CAD, "*"))
               if p.lower().endswith(EXTENSIONS))
HANG_S = 900            # a conversion still running after this is hung (defaults: 100 s limit)
COVER_RTOL = 1e-3       # all patches' area against all CAD faces'
FACE_AREA_RTOL = 0.02   # one ok face's patch area against its CAD face (drift, see above)
SAMPLE_PATCHES = 40     # patches per ok face re-measured with the finer search
# faces whose CAD area (OpenCASCADE's, over the p-curves) is not the area their 3D edges
# bound, which the patches follow: T106's two end walls, 109 404 mm2 against 104 085
# (their outer and inner wires measured on the plane); left out of the coverage checks
PCURVE_AREA = {"gmsh_mesh_T106_V3.step": {4, 8}}
JOIN_DEG = 0.05 + 1e-3  # the pipeline's smooth angle at the default tolerance
# a face recognised as an analytic surface it is not stored as (a B-spline plane) takes
# that surface's normals, which recognition lets differ from the file's by up to
# sqrt(1e-6) rad (cadinput/recognize.py): 0.0559 deg at a node of a B-spline plane of
# the fusee
NATIVE = {"plane": "Plane", "cylinder": "Cylinder", "cone": "Cone", "sphere": "Sphere",
          "torus": "Toroid"}
RECOGNISED_DEG = JOIN_DEG + np.degrees(np.sqrt(1e-6))
# issue 24: no patch of any face, failed or not, more than this off the CAD normal (a
# fold or a snag in the contact surface), as each face's report measures it
FOLD_FREE_DEG = 10.0
# files whose patches still stand further off, and why (left out of that check only)
FOLD_FREE_MISSES = {
    # its faces 34 and 35, B-splines 0.02 mm apart along their shared edge, whose nodes
    # find a point of both faces by turns: 9.6 to 12 deg, by the passes the time allows
    "gmsh_917_fusee.stp": "a saw-tooth of edge nodes on and off two gapped faces",
}


def _convert(path, out):
    proc = subprocess.run([sys.executable, os.path.join(ROOT, "nagata"), "convert", path,
                           "-o", out, "--quiet"], capture_output=True, text=True, timeout=HANG_S)
    return proc


def _sample(model, kind, index, rng):
    patches = model.patches(kind, index)
    if len(patches) > SAMPLE_PATCHES:
        patches = patches.subset(np.sort(rng.choice(len(patches), SAMPLE_PATCHES, replace=False)))
    return patches


def _check_ok_faces(model, shape, report, rng, skip_area=()):
    """Ok faces: area, finer re-measure of sampled patches, corner normals."""
    from core.errors import measure
    from core.surfaces import angle_deg
    from NagataWB.cadinput import recognize
    from NagataWB.pipeline import _reference_surface
    from NagataWB.verification.verify import FaceReference
    tol = report["tolerance"]
    limits = [(attr, tol[key]) for _, attr, key in modelcheck.LIMITS if tol.get(key) is not None]
    for f in report["faces"]:
        if f["status"] != "ok":
            continue
        index = f["index"]
        face = shape.Faces[index - 1]
        area = modelcheck.patch_area(model, index) if index not in skip_area else face.Area
        # (a face whose edges the file stores only within a tolerance band that could hold
        # more than the allowed drift has no area to compare with: fusee face 84, 0.66 mm2,
        # edges 0.079 off, OCC's area over its p-curves 6 % above its patches')
        band = max((e.Tolerance for e in face.Edges), default=0.0) * sum(e.Length for e in face.Edges)
        if band <= FACE_AREA_RTOL * face.Area:
            assert abs(area - face.Area) <= FACE_AREA_RTOL * face.Area, (index, f["type"], area, face.Area)
        info = recognize.recognize(face)
        for kind in model.KINDS:
            patches = _sample(model, kind, index, rng)
            if len(patches) == 0:
                continue
            if info.surface is not None:
                ref, search = _reference_surface(info, f["flipped"]), modelcheck.FINE_SEARCH
            else:
                ref = FaceReference(face, flip=f["flipped"])
                search = modelcheck.FINE_SEARCH if ref.vectorised else modelcheck.FREECAD_PATH_SEARCH
            errs = measure(patches, ref, **search)
            for attr, limit in limits:
                vals = getattr(errs, attr)
                if not len(vals) or np.isnan(vals).all():
                    continue              # (no radial error on a plane)
                worst = float(np.nanmax(vals))
                assert worst <= limit * (1 + modelcheck.SLACK), \
                    ("face %d (%s) reported ok: %s %.4g over %.4g" % (index, f["type"], attr, worst, limit))
            # the patch's own normal near its corners on the stored side
            corners = {"tri": ([0.0, 1.0, 1.0], [0.0, 0.0, 1.0], (2 / 3, 1 / 3)),
                       "quad": ([0.0, 1.0, 1.0, 0.0], [0.0, 0.0, 1.0, 1.0], (0.5, 0.5))}[kind]
            u, v = np.array(corners[0]), np.array(corners[1])
            mu, mv = corners[2]
            _, _, _, n = patches.evaluate(0.98 * u + 0.02 * mu, 0.98 * v + 0.02 * mv, derivatives=True)
            ang = angle_deg(n, patches.normals)
            assert np.nanmax(ang) < 30.0, (index, f["type"], float(np.nanmax(ang)))


def _solid(shape):
    """The file's material, if it is one closed valid solid (else None)."""
    if len(shape.Solids) == 1 and shape.Solids[0].isClosed() and shape.Solids[0].isValid():
        return shape.Solids[0]
    return None


@pytest.mark.slow
@pytest.mark.parametrize("name", FILES)
def test_shared_file_converts_and_checks(name, tmp_path):
    from NagataWB.cadinput import cad
    path = os.path.join(SHARED_CAD, name)
    out = str(tmp_path / "out")
    proc = _convert(path, out)
    assert proc.returncode in (0, 1), (proc.returncode, proc.stderr[-2000:])
    stem = os.path.splitext(name)[0]
    with open(os.path.join(out, stem + ".report.json")) as fh:
        report = json.load(fh)
    with open(os.path.join(out, stem + ".nagata.json")) as fh:
        text = fh.read()
    json.loads(text, parse_constant=modelcheck.reject_nan)
    from core.model import loads
    model = loads(text)
    assert np.isfinite(model.nodes).all()

    shape = cad.read_shape(path)
    faces = {f["index"]: f for f in report["faces"]}
    assert sorted(faces) == list(range(1, len(shape.Faces) + 1))
    failed = sorted(i for i, f in faces.items() if f["status"] != "ok")
    assert failed == sorted(report["totals"]["failed_faces"])
    if name not in FOLD_FREE_MISSES:
        tilted = {i: f["measured"]["max_normal_deg"] for i, f in faces.items()
                  if (f["measured"].get("max_normal_deg") or 0.0) > FOLD_FREE_DEG}
        assert tilted == {}, ("patches over %g deg off the CAD normal" % FOLD_FREE_DEG, tilted)
    assert proc.returncode == (1 if failed else 0)
    tolerance = report["tolerance"]
    for i in failed:
        f = faces[i]
        missed = any((f["measured"].get("max_" + k) or 0.0) > t
                     for k, t in tolerance.items() if t is not None)
        # every failed face says why; one that meets the tolerance was not meshed or measured
        assert f.get("reason"), ("face %d failed without a reason" % i, f)
        assert missed or f["reason"].startswith(("not meshed", "not verified")), (i, f)
    # every face of these files has area and a route that meshes it (two faces of the fusee
    # whose p-curves miss their vertex by 7e-6 and 4e-4 were once left out)
    unmeshed = {i: faces[i]["reason"][:300] for i in failed if faces[i]["reason"].startswith("not meshed")}
    assert unmeshed == {}, unmeshed

    skip_area = PCURVE_AREA.get(name, set())
    meshed = [i for i, f in faces.items()
              if not f.get("reason", "").startswith("not meshed") and i not in skip_area]
    area = sum(modelcheck.patch_area(model, i) for i in meshed)
    cad_area = sum(shape.Faces[i - 1].Area for i in meshed)
    assert abs(area - cad_area) <= COVER_RTOL * cad_area, ("patches cover", area, "of", cad_area)
    size = shape.BoundBox.DiagonalLength
    modelcheck.check_watertight(model, size, closed=False)
    flipped = {f["index"] for f in model.faces if f["flipped"]}
    recognised = {i: RECOGNISED_DEG for i, f in faces.items()
                  if f["type"] in NATIVE and f.get("source_type") != NATIVE[f["type"]]}
    modelcheck.check_node_normals(model, shape, flipped, samples=10, limit_deg=JOIN_DEG,
                                  face_limits=recognised)
    rng = np.random.default_rng(0)
    _check_ok_faces(model, shape, report, rng, skip_area)
    solid = _solid(shape)
    if solid is not None and not failed:
        modelcheck.check_outward(model, solid, rng)
    print("%s: exit %d, %d patches, %d of %d faces failed" % (
        name, proc.returncode, report["totals"]["patches"], len(failed), len(faces)))
