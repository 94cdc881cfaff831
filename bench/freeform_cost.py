# SPDX-License-Identifier: LGPL-2.1-or-later
"""Cost and accuracy of free-form verification (NagataWB.verification.verify.measure_face).

    /usr/bin/python3 bench/freeform_cost.py [--quick]   -> bench/freeform_cost.json

Models, each face a structured triangle mesh over its parameter box with exact nodes and
normals (the verification measures whatever patches it is given; the mesher plays no
part): the generated 5 x 5-point B-spline sheet (NagataWB.models.bspline_sheet) at about
1 200 and 10 000 patches, and the 9 B-spline faces of uchannel1_default.step at about
150 patches each.  Each is measured twice on the same patches:
  before: FaceReference and the search of verify.py at BASELINE (git show), i.e. the
          default core.errors.measure search, projection from the 40 x 40 start grid;
  after:  the working tree's measure_face.
Figures: CPU seconds (process time, the machine is shared), per-patch microseconds, and
per tolerance measure the ratio after/before of the face maximum and the smallest and
largest ratio over the patches.
"""
import argparse
import json
import os
import subprocess
import sys
import time
import types

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)
for lib in ("/usr/lib/freecad-python3/lib", "/usr/lib/freecad/lib"):
    if os.path.isdir(lib) and lib not in sys.path:
        sys.path.append(lib)

BASELINE = "6aaacf8"            # verify.py before the warm-started projection
SHARED_CAD = os.path.join(os.path.dirname(ROOT), "shared", "cad")
MEASURES = (("radial", "max_abs_radial_percent"), ("distance", "max_abs_distance"), ("normal", "max_normal_deg"))


def baseline_verify():
    src = subprocess.run(["git", "-C", ROOT, "show", BASELINE + ":NagataWB/verification/verify.py"],
                         check=True, capture_output=True, text=True).stdout
    mod = types.ModuleType("verify_baseline")
    exec(compile(src, "verify_baseline.py", "exec"), mod.__dict__)
    return mod


def grid_model(faces, n):
    """ContactModel with an n x n structured triangle mesh (2 n^2 patches) per face over
    its parameter box, nodes on the face, exact face normals (orientation applied)."""
    from core.model import ContactModel
    from core.nagata import TriPatches
    all_nodes, blocks = [], []
    offset = 0
    for fi, face in enumerate(faces, start=1):
        u0, u1, v0, v1 = face.ParameterRange
        us, vs = np.linspace(u0, u1, n + 1), np.linspace(v0, v1, n + 1)
        nodes = np.array([[tuple(face.valueAt(a, b)) for b in vs] for a in us]).reshape(-1, 3)
        normals = np.array([[tuple(face.normalAt(a, b)) for b in vs] for a in us]).reshape(-1, 3)
        i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
        a = (i * (n + 1) + j).ravel()
        b, c, d = a + (n + 1), a + (n + 1) + 1, a + 1
        tri = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
        if face.Orientation == "Reversed":
            tri = tri[:, ::-1]
        patches = TriPatches.from_normals(nodes[tri], normals[tri])
        all_nodes.append(nodes)
        blocks.append((tri + offset, normals[tri], patches.c, fi))
        offset += len(nodes)
    model = ContactModel(np.concatenate(all_nodes))
    for conn, nrm, c, fi in blocks:
        model.add_patches("tri", conn, nrm, c, fi)
    return model


def compare(name, faces, model, old_verify, new_verify):
    row = {"model": name, "faces": len(faces), "patches": int(model.patch_count())}
    per = {}
    for label, mod in (("before", old_verify), ("after", new_verify)):
        t = time.process_time()
        w = time.perf_counter()
        per[label] = [mod.measure_face(model, fi, mod.FaceReference(f), freeform=True)[0]["tri"]
                      for fi, f in enumerate(faces, start=1)]
        row[label + "_cpu_s"] = round(time.process_time() - t, 3)
        row[label + "_wall_s"] = round(time.perf_counter() - w, 3)
        row[label + "_us_per_patch"] = round(1e6 * row[label + "_cpu_s"] / row["patches"], 1)
    for key, attr in MEASURES:
        b = np.concatenate([getattr(e, attr) for e in per["before"]])
        a = np.concatenate([getattr(e, attr) for e in per["after"]])
        ok = np.isfinite(a) & np.isfinite(b) & (b > 0)
        # patches whose error is at rounding level (a flat part) or far below the face's
        # worst are listed apart: their ratios say nothing of the search
        big = ok & (b >= 0.1 * np.max(b[ok]))
        row[key] = {"before_max": float(np.max(b[ok])), "after_max": float(np.max(a[ok])),
                    "face_max_ratio": round(float(np.max(a[ok]) / np.max(b[ok])), 6),
                    "patch_ratio_min": round(float(np.min(a[ok] / b[ok])), 5),
                    "patch_ratio_max": round(float(np.max(a[ok] / b[ok])), 5),
                    "patch_ratio_min_above_tenth_of_max": round(float(np.min(a[big] / b[big])), 5),
                    "patch_ratio_max_above_tenth_of_max": round(float(np.max(a[big] / b[big])), 5)}
    row["speedup_cpu"] = round(row["before_cpu_s"] / row["after_cpu_s"], 2)
    print(json.dumps(row), flush=True)
    return row


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="the small sheet only")
    ap.add_argument("-o", default=os.path.join(HERE, "freeform_cost.json"))
    args = ap.parse_args(argv)
    from NagataWB import models
    from NagataWB.cadinput.cad import import_freecad
    from NagataWB.verification import verify
    _, Part = import_freecad()
    old = baseline_verify()
    sheet = models.bspline_sheet().Faces
    cases = [("bspline_sheet 1 152 patches", sheet, 24)]
    if not args.quick:
        cases.append(("bspline_sheet 10 082 patches", sheet, 71))
        path = os.path.join(SHARED_CAD, "uchannel1_default.step")
        if os.path.exists(path):
            faces = [f for f in Part.read(path).Faces if type(f.Surface).__name__ == "BSplineSurface"]
            cases.append(("uchannel1_default.step, 9 B-spline faces", faces, 9))
    rows = [compare(name, faces, grid_model(faces, n), old, verify) for name, faces, n in cases]
    out = {"baseline": BASELINE, "command": "/usr/bin/python3 bench/freeform_cost.py", "rows": rows,
           "note": "CPU process time on a shared 2-core machine"}
    if not args.quick:
        with open(args.o, "w") as fh:
            json.dump(out, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
