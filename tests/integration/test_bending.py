# SPDX-License-Identifier: LGPL-2.1-or-later
"""The NUMISHEET 2002 cylindrical bending in CalculiX, run for real: bench/bending.py
--quick converts the sample bending punch and die with the pipeline (4 quads per 90 deg),
exports them as the `ccx` deck and as flat facets, bends a coarse plane-strain sheet
28.5 mm deep in ccx 2.20, removes the contact and lets it spring back."""
import csv
import math
import os
import shutil
import subprocess

import pytest

from conftest import ROOT

pytest.importorskip("FreeCAD")
if shutil.which("ccx") is None:
    pytest.skip("ccx (CalculiX) is not installed: make deps", allow_module_level=True)

COLUMNS = "tool,per90,angle_before_deg,angle_after_deg,max_force_N,seconds"


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("bending")
    proc = subprocess.run(["/usr/bin/python3", os.path.join(ROOT, "bench", "bending.py"), "--quick", "--out", str(out)],
                          capture_output=True, text=True, timeout=1800, cwd=ROOT)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    with open(out / "bending.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    return out, rows


def test_csv_complete(quick_run):
    out, rows = quick_run
    with open(out / "bending.csv") as fh:
        assert fh.readline().strip().startswith(COLUMNS)
    assert sorted((r["tool"], r["per90"]) for r in rows) == [("flat", "4"), ("nagata", "4")]
    for r in rows:
        for key in COLUMNS.split(",")[2:]:
            assert math.isfinite(float(r[key])), (key, r)
        assert float(r["max_force_N"]) > 0 and float(r["seconds"]) > 0
    for name in ("bending_force.csv", "bending.png", "bending.md", "bending.json"):
        assert (out / name).stat().st_size > 0


def test_springback_opens_the_sheet(quick_run):
    for r in quick_run[1]:
        before, after = float(r["angle_before_deg"]), float(r["angle_after_deg"])
        # bent 28.5 mm deep the flanges stand near the vertical; springback opens them
        assert 0.0 < before < after < 90.0, r


def test_force_against_stroke_reaches_the_full_stroke(quick_run):
    out, _ = quick_run
    with open(out / "bending_force.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    for tool in ("nagata", "flat"):
        stroke = [float(r["stroke_mm"]) for r in rows if r["tool"] == tool]
        assert len(stroke) > 10
        assert stroke == sorted(stroke) and stroke[-1] == pytest.approx(28.5, rel=1e-6)


def test_opening_angle_of_a_known_profile():
    import sys
    sys.path.insert(0, os.path.join(ROOT, "bench"))
    import bending
    import numpy as np
    # an arc from the centre, then a straight flange 30 deg from the vertical
    t = np.linspace(0.0, math.radians(60.0), 30)
    arc = np.column_stack([10 * np.sin(t), 10 * (1 - np.cos(t))])
    d = np.array([math.sin(math.radians(30.0)), math.cos(math.radians(30.0))])
    flange = arc[-1] + np.linspace(0.5, 20.0, 40)[:, None] * d
    angle, half, resid = bending.opening_angle(np.vstack([arc, flange]))
    assert half == pytest.approx(30.0, abs=1e-9) and angle == pytest.approx(60.0, abs=1e-9)
    assert resid < 1e-9
