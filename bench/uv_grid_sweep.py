# SPDX-License-Identifier: LGPL-2.1-or-later
"""The fewest patches of any uniform (u, v) grid of a free-form face that meets the
tolerance, beside what the converter gives the same face (issue 24: a face whose
curvature varies too fast for lean 3 should pass at no more than 1.5 times that).

    /usr/bin/python3 bench/uv_grid_sweep.py --out DIR [--quick]

For generated B-spline sheets (NagataWB.models.bspline_sheet, 40 to 100 mm, with bumps):
every n x m grid of the face's parameter box (n, m from GRID_COUNTS) gets Nagata quads
with the CAD face's exact normals at its nodes, measured against the CAD face itself
(verify.FaceReference, core.errors.measure at the verification's search); the grid of
fewest patches whose maxima meet the default tolerance is the yardstick.  The same face
is then converted by the pipeline at the defaults.  Writes DIR/uv_grid_sweep.json and
DIR/uv_grid_sweep.md.
"""
import argparse
import json
import os
import sys
import time

import numpy as np

from _paths import ROOT  # noqa: F401  (puts the checkout on sys.path)

GRID_COUNTS = (4, 6, 8, 12, 16, 24, 32, 48, 64)
SHEETS = {
    "sheet 100 x 60, bump 0.12": dict(length=100.0, width=60.0, bump=0.12),
    "sheet 40 x 40, bump 0.08": dict(length=40.0, width=40.0, bump=0.08),
    "sheet 60 x 60, random bumps 0.05": dict(length=60.0, width=60.0, bump=0.05, seed=7),
}
QUICK = ("sheet 40 x 40, bump 0.08",)


def grid_patches(face, n, m):
    """Nagata quads on an n x m uniform grid of the face's parameter box, exact normals."""
    from core.nagata import QuadPatches
    u0, u1, v0, v1 = face.ParameterRange
    U, V = np.meshgrid(np.linspace(u0, u1, n + 1), np.linspace(v0, v1, m + 1), indexing="ij")
    pts = np.array([tuple(face.valueAt(u, v)) for u, v in zip(U.ravel(), V.ravel())]).reshape(n + 1, m + 1, 3)
    nrm = np.array([tuple(face.normalAt(u, v)) for u, v in zip(U.ravel(), V.ravel())]).reshape(n + 1, m + 1, 3)
    corners = [(0, 0), (1, 0), (1, 1), (0, 1)]
    nodes = np.stack([pts[i:n + i, j:m + j] for i, j in corners], axis=2).reshape(-1, 4, 3)
    normals = np.stack([nrm[i:n + i, j:m + j] for i, j in corners], axis=2).reshape(-1, 4, 3)
    return QuadPatches.from_normals(nodes, normals)


def grid_errors(face, reference, n, m):
    from core.errors import measure
    from NagataWB.verification import verify
    errs = measure(grid_patches(face, n, m), reference, **verify.VECTOR_SEARCH)
    return float(np.nanmax(errs.max_normal_deg)), float(np.nanmax(errs.max_abs_radial_percent))


def sweep(face, normal_deg=0.1, radial_percent=0.02):
    """[(n, m, patches, max normal deg, max radial %)] of every grid, and the passing one
    of fewest patches (or None)."""
    from NagataWB.verification import verify
    reference = verify.FaceReference(face)
    rows = []
    for n in GRID_COUNTS:
        for m in GRID_COUNTS:
            normal, radial = grid_errors(face, reference, n, m)
            rows.append({"n": n, "m": m, "patches": n * m, "max_normal_deg": normal,
                         "max_radial_percent": radial,
                         "passes": normal <= normal_deg and radial <= radial_percent})
    passing = [r for r in rows if r["passes"]]
    return rows, (min(passing, key=lambda r: r["patches"]) if passing else None)


def converted(face, name):
    from NagataWB import pipeline
    t = time.perf_counter()
    r = pipeline.convert(face, pipeline.Options(), name=name)
    f = r.report["faces"][0]
    return {"patches": f["patches"], "status": f["status"], "seconds": round(time.perf_counter() - t, 1),
            "max_normal_deg": f["measured"].get("max_normal_deg"),
            "max_radial_percent": f["measured"].get("max_radial_percent")}


def markdown(doc):
    L = ["# Uniform (u, v) grids against the converter on free-form faces", "",
         "Per generated B-spline sheet: the fewest patches of any uniform n x m grid of its "
         "parameter box (n, m in %s) whose Nagata quads, exact normals at the nodes, meet 0.1 deg "
         "and 0.02 %% against the CAD face; and what `pipeline.convert` gives the face at the "
         "defaults. `bench/uv_grid_sweep.py`." % (list(GRID_COUNTS),), "",
         "| face | best grid | its patches | its normal deg | converter patches | status | normal deg | ratio | time s |",
         "|---|---|---|---|---|---|---|---|---|"]
    for name, d in doc["faces"].items():
        b, c = d["best"], d["converted"]
        ratio = (c["patches"] / b["patches"]) if b else None
        L.append("| %s | %s | %s | %s | %d | %s | %.4g | %s | %.1f |" % (
            name, "%d x %d" % (b["n"], b["m"]) if b else "none passes",
            b["patches"] if b else "-", "%.4g" % b["max_normal_deg"] if b else "-",
            c["patches"], c["status"], c["max_normal_deg"] or 0.0,
            "%.2f" % ratio if ratio else "-", c["seconds"]))
    L += ["", "Issue 24 asks for at most 1.5 times the best grid.", ""]
    return "\n".join(L)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--quick", action="store_true", help="one sheet only")
    args = ap.parse_args(argv)
    from NagataWB import models
    os.makedirs(args.out, exist_ok=True)
    doc = {"grid_counts": list(GRID_COUNTS), "faces": {}}
    for name, kw in SHEETS.items():
        if args.quick and name not in QUICK:
            continue
        face = models.bspline_sheet(**kw)
        t = time.perf_counter()
        rows, best = sweep(face)
        doc["faces"][name] = {"model": kw, "grids": rows, "best": best,
                              "sweep_seconds": round(time.perf_counter() - t, 1),
                              "converted": converted(face, name)}
        print(name, best, doc["faces"][name]["converted"], flush=True)
    with open(os.path.join(args.out, "uv_grid_sweep.json"), "w") as fh:
        json.dump(doc, fh, indent=1)
    with open(os.path.join(args.out, "uv_grid_sweep.md"), "w") as fh:
        fh.write(markdown(doc))
    return 0


if __name__ == "__main__":
    sys.exit(main())
