# SPDX-License-Identifier: LGPL-2.1-or-later
"""The sample tools (NagataWB/objects/samples.py, resources/samples) and the demo script."""
import math
import os
import subprocess

import pytest

from fc import FreeCAD, Part
from NagataWB.objects import samples

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SAMPLES = os.path.join(ROOT, "resources", "samples")

# The face types each working surface is made of, from its construction.
EXPECTED_TYPES = {
    "indenter": {"Sphere": 1},
    "bending_punch": {"Cylinder": 1, "Plane": 1},
    "bending_die": {"Cylinder": 2, "Plane": 1},
    "crosscup_punch": {"Cylinder": 7, "Plane": 5, "Toroid": 3},
    "crosscup_die": {"Cylinder": 7, "Plane": 5, "Toroid": 3},
    "crosscup_holder": {"Plane": 1},
}
# Which way the contact side faces: the sheet lies below punch and holder, above the die.
SHEET_SIDE_Z = {"indenter": -1, "bending_punch": -1, "bending_die": 1,
                "crosscup_punch": -1, "crosscup_die": 1, "crosscup_holder": -1}


@pytest.fixture(scope="module")
def built():
    tools = {}
    for case in samples.BUILDERS:
        tools.update(samples.build(case))
    return tools


def test_every_tool_is_a_valid_shell_of_forming_tool_faces(built):
    assert sorted(built) == sorted(EXPECTED_TYPES)
    for name, shell in built.items():
        assert shell.ShapeType == "Shell" and shell.isValid(), name
        assert samples.face_types(shell) == EXPECTED_TYPES[name], name
        assert set(samples.face_types(shell)) <= set(samples.TOOL_SURFACE_TYPES)


def _sample_normals(face, n=5):
    u0, u1, v0, v1 = face.ParameterRange
    for i in range(n):
        for j in range(n):
            u = u0 + (u1 - u0) * (i + 0.5) / n
            v = v0 + (v1 - v0) * (j + 0.5) / n
            if face.isPartOfDomain(u, v):
                yield face.normalAt(u, v)


def test_normals_point_to_the_sheet(built):
    for name, shell in built.items():
        side = SHEET_SIDE_Z[name]
        normals = [nv for f in shell.Faces for nv in _sample_normals(f)]
        assert normals, name
        # never away from the sheet; some faces (walls) are vertical
        assert min(side * nv.z for nv in normals) > -1e-9, name
        assert max(side * nv.z for nv in normals) > 0.98, name


def test_published_dimensions_are_in_the_surfaces(built):
    assert built["indenter"].Faces[0].Surface.Radius == pytest.approx(5.0)
    punch = [f.Surface.Radius for f in built["bending_punch"].Faces if hasattr(f.Surface, "Radius")]
    die = sorted(f.Surface.Radius for f in built["bending_die"].Faces if hasattr(f.Surface, "Radius"))
    assert punch == pytest.approx([23.5]) and die == pytest.approx([4.0, 25.0])
    assert built["bending_die"].optimalBoundingBox().ZMin == pytest.approx(-29.0)
    d = samples.DEFAULTS["crosscup"]
    tori = sorted((round(f.Surface.MajorRadius, 6), round(f.Surface.MinorRadius, 6))
                  for f in built["crosscup_punch"].Faces if type(f.Surface).__name__ == "Toroid")
    rc, ri, rp = d["punch_corner_radius"], d["punch_inner_radius"], d["punch_nose_radius"]
    assert tori == sorted([(rc - rp, rp), (rc - rp, rp), (ri + rp, rp)])
    # the punch stands on the 0.8 mm sheet and reaches over the 60 mm travel
    bb = built["crosscup_punch"].optimalBoundingBox()
    assert bb.ZMin == pytest.approx(0.8) and bb.ZMax - bb.ZMin > 60


def _close(a, b, tol=1e-4):
    return all(math.isclose(x, y, abs_tol=tol) for x, y in zip(a, b))


def test_committed_step_files_match_the_builder(built):
    for name, shell in built.items():
        path = os.path.join(SAMPLES, name + ".step")
        assert os.path.isfile(path), "%s missing: run /usr/bin/python3 -m NagataWB.objects.samples" % path
        now, committed = samples.describe(shell), samples.describe(Part.read(path))
        hint = "%s is out of date: run /usr/bin/python3 -m NagataWB.objects.samples --out resources/samples" % path
        assert committed["faces"] == now["faces"] and committed["types"] == now["types"], hint
        assert _close(committed["bbox"], now["bbox"]), hint
        assert math.isclose(committed["area"], now["area"], rel_tol=1e-6), hint


def test_only_builder_outputs_are_committed():
    names = sorted(os.listdir(SAMPLES))
    expected = sorted([t + ".step" for t in EXPECTED_TYPES] +
                      [c + ".FCStd" for c in samples.TOOLS] + ["README.md"])
    assert names == expected


def test_documents_are_parametric():
    doc = FreeCAD.openDocument(os.path.join(SAMPLES, "crosscup.FCStd"))
    try:
        assert sorted(o.Name for o in doc.Objects) == sorted(samples.TOOLS["crosscup"])
        punch = doc.getObject("crosscup_punch")
        assert isinstance(punch.Proxy, samples.SampleTool)
        area = punch.Shape.Area
        punch.punch_nose_radius = 6.0
        doc.recompute()
        assert punch.Shape.isValid() and not math.isclose(punch.Shape.Area, area, rel_tol=1e-6)
        assert samples.describe(punch.Shape) == samples.describe(
            samples.build("crosscup", punch_nose_radius=6.0)["crosscup_punch"])
    finally:
        FreeCAD.closeDocument(doc.Name)


def test_inconsistent_dimensions_are_refused():
    with pytest.raises(ValueError, match="corner radius 5 must exceed the nose radius 8"):
        samples.build("crosscup", punch_corner_radius=5.0)
    with pytest.raises(ValueError, match="die depth H=40"):
        samples.build("bending", die_depth=40.0)
    with pytest.raises(ValueError, match="unknown parameter"):
        samples.build("indenter", diameter=10.0)
    with pytest.raises(ValueError, match="unknown sample case"):
        samples.build("deep_drawing")


def test_demo_converts_one_sample_into_every_format(tmp_path):
    out = tmp_path / "demo"
    env = dict(os.environ, DEMO_OUT=str(out), DEMO_JOBS="1")
    step = os.path.join("resources", "samples", "bending_punch.step")
    for attempt in range(2):  # a second run over existing outputs must succeed too
        run = subprocess.run([os.path.join(ROOT, "scripts", "demo"), step], cwd=ROOT, env=env,
                             capture_output=True, text=True, timeout=80)
        assert run.returncode == 0, (attempt, run.stdout, run.stderr)
    rows = [line for line in run.stdout.splitlines() if line.startswith("| bending_punch.step |")]
    assert len(rows) == 1 and rows[0].rstrip().endswith("| ok |"), run.stdout
    written = sorted(p.name for p in out.iterdir())
    from NagataWB.exporters import export
    assert len(export.FORMATS) == 11
    for suffix in [f.extensions[0] for f in export.FORMATS.values()] + [".report.md", ".report.json"]:
        assert "bending_punch" + suffix in written, (suffix, written)
