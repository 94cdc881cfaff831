# SPDX-License-Identifier: LGPL-2.1-or-later
"""The spherical indentation in CalculiX, run for real: bench/indentation.py --quick
converts the indenter sample with the pipeline, exports it as the `ccx` deck (and as flat
facets), runs ccx 2.20 on a block and reads the force from its .dat file."""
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

E, NU, R = 70000.0, 0.3, 5.0


def hertz_quarter(d):
    return 0.25 * 4.0 / 3.0 * E / (1.0 - NU ** 2) * math.sqrt(R) * d ** 1.5


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("indentation")
    proc = subprocess.run(["/usr/bin/python3", os.path.join(ROOT, "bench", "indentation.py"),
                           "--quick", "--out", str(out)],
                          capture_output=True, text=True, timeout=1800, cwd=ROOT)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    with open(out / "indentation.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    return out, rows


def _series(rows, model):
    pts = sorted((float(r["depth_mm"]), float(r["force_N"])) for r in rows if r["model"] == model)
    assert pts, "no %s rows" % model
    return pts


def test_csv_columns_and_both_models(quick_run):
    out, rows = quick_run
    with open(out / "indentation.csv") as fh:
        assert fh.readline().strip() == "tool,model,elements,depth_mm,force_N"
    assert {r["model"] for r in rows} == {"nagata", "flat"}
    for r in rows:
        assert int(r["elements"]) > 0
    for name in ("indentation.md", "indentation.png"):
        assert (out / name).stat().st_size > 0


def test_nagata_force_within_ten_percent_of_hertz(quick_run):
    _, rows = quick_run
    d, f = _series(rows, "nagata")[-1]
    assert d == pytest.approx(0.04, rel=1e-6)
    assert abs(f / hertz_quarter(d) - 1.0) < 0.10, (d, f, hertz_quarter(d))


@pytest.mark.parametrize("model", ["nagata", "flat"])
def test_force_increases_with_depth(quick_run, model):
    pts = _series(quick_run[1], model)
    assert len(pts) >= 3
    depths = [p[0] for p in pts]
    forces = [p[1] for p in pts]
    assert all(b > a for a, b in zip(depths, depths[1:]))
    assert forces[0] > 0
    assert all(b > a for a, b in zip(forces, forces[1:])), pts


def test_layer_factor_tends_to_hertz_and_grows_with_contact_over_thickness():
    import sys
    sys.path.insert(0, os.path.join(ROOT, "bench"))
    import indentation
    assert indentation.layer_factor(0.04, 1e6) == pytest.approx(1.0, abs=1e-6)
    # first order: 1 - 2 alpha / pi chi, alpha = -0.347 (3 - 2 nu) / (1 - nu)
    chi = 1e-4
    slope = 2 * 0.347 * (3 - 2 * NU) / (1 - NU) / math.pi
    assert indentation.layer_factor(chi ** 2 / R, 1.0) == pytest.approx(1 + slope * chi, rel=1e-7)
    seed = [indentation.layer_factor(d, 3.045) for d in (0.008, 0.02, 0.04)]
    assert seed == sorted(seed) and 1.05 < seed[0] and seed[-1] < 1.15
