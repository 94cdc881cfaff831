# SPDX-License-Identifier: LGPL-2.1-or-later
"""The seed's tool-model numbers (SEED.md section 5) recomputed with this project.

    /usr/bin/python3 bench/seed_reproduction.py [--out bench]

1. Table 4, NUMISHEET 2002 bending: quarter cylinders R1 = 23.5, R2 = 25, R3 = 4 mm at
   2, 3, 4 elements per 90 deg (structured quads, exact node normals, core.errors).
   Also the project's own conversion of the bending sample tools at the defaults.
2. Sphere indenter, r = 5000 um (resources/samples/indenter.step, one octant face):
   the pipeline over a sweep of tolerances; per mesh the element count, the largest
   element edge l/r, the maximum errors measured by bench/evaluator.py and the ones
   predicted by the project's sphere study (core.study.sphere_rows, triangles,
   interpolated log-log at the mesh's l/r), as the seed's figure 30 does; and the study's
   prediction at the seed's five l/r values.
3. Cross-shaped cup (crosscup_punch, _die, _holder): the pipeline at the normal-error
   tolerance whose total element count over the three tools comes nearest 94 and 210,
   measured maxima against Table 8.
Writes OUT/seed_reproduction.json, OUT/RESULTS_seed.md, OUT/seed_sphere.png.
"""
import argparse
import json
import math
import os
import sys
import time

import numpy as np

from _paths import ROOT

SAMPLES = os.path.join(ROOT, "resources", "samples")
TABLE4 = {  # mesh: (e_r R1, R2, R3 [mm], e_n R1, R2, R3 [deg])
    2: (0.07866, 0.08318, 0.01208, 0.73661, 0.73324, 0.68155),
    3: (0.01598, 0.01689, 0.00245, 0.22229, 0.22124, 0.20517),
    4: (0.00504, 0.00533, 0.00077, 0.09342, 0.09297, 0.08615)}
RADII = (23.5, 25.0, 4.0)
SEED_SPHERE = ((2, 1.0), (8, 0.518), (12, 0.384), (24, 0.262), (30, 0.248))
SPHERE_R = 5.0   # mm (5000 um)
TABLE8 = {94: (0.3857, 9.306), 210: (0.0748, 3.653)}
# normal tolerances of the cross-cup runs: the element counts around the seed's 94 and 210
CROSSCUP_NORMAL_TOLERANCES = (20.0, 12.0, 3.0, 2.0, 1.0)


def table4():
    from core import elementary
    rows = []
    for n, seed in TABLE4.items():
        row = {"per_90": n}
        for k, r in enumerate(RADII):
            e = elementary.cylinder_mesh(n, 1, radius=r, length=20.0).measure()
            row["er_R%d" % (k + 1)] = float(e.max_abs_distance.max())
            row["en_R%d" % (k + 1)] = float(e.max_normal_deg.max())
            row["seed_er_R%d" % (k + 1)] = seed[k]
            row["seed_en_R%d" % (k + 1)] = seed[3 + k]
        rows.append(row)
    return rows


def _convert_and_measure(path, options):
    from NagataWB.cadinput.cad import read_shape
    from NagataWB.pipeline import convert
    import evaluator as E
    t0 = time.perf_counter()
    res = convert(path, options)
    seconds = time.perf_counter() - t0
    shape = read_shape(path)
    fig = E.Evaluator(shape).evaluate(E.nagata_mesh(res.model))
    fig.pop("per_face")
    fig.update(seconds=seconds, nodes=len(res.model.nodes), model=res.model)
    return fig


def bending_defaults():
    from NagataWB.pipeline import Options
    out = []
    for name in ("bending_punch.step", "bending_die.step"):
        f = _convert_and_measure(os.path.join(SAMPLES, name), Options())
        m = f.pop("model")
        faces = {int(x): int(np.sum(m.blocks["quad"]["face"] == x) + np.sum(m.blocks["tri"]["face"] == x))
                 for x in np.unique(np.concatenate([m.blocks["quad"]["face"], m.blocks["tri"]["face"]]))}
        f["patches_per_face"] = faces
        out.append(dict(file=name, **f))
    return out


def _max_edge(model):
    longest = 0.0
    for kind in model.KINDS:
        conn = model.blocks[kind]["conn"]
        if len(conn):
            p = model.nodes[conn]
            longest = max(longest, float(np.linalg.norm(p - np.roll(p, -1, axis=1), axis=-1).max()))
    return longest


def _interp_loglog(x, xs, ys):
    order = np.argsort(xs)
    return float(np.exp(np.interp(math.log(x), np.log(np.asarray(xs)[order]), np.log(np.asarray(ys)[order]))))


def sphere():
    from core import study
    from NagataWB.pipeline import Options
    curve = [r for r in study.sphere_rows() if r["element"] == "tri"]
    lr = [r["l_over_r"] for r in curve]
    rad = [r["max_abs_radial_percent"] for r in curve]
    nor = [r["max_normal_deg"] for r in curve]
    seed_rows = [{"elements": n, "l_over_r": l, "predicted_radial_percent": _interp_loglog(l, lr, rad),
                  "predicted_normal_deg": _interp_loglog(l, lr, nor)} for n, l in SEED_SPHERE]
    meshes, seen = [], set()
    for normal in (8.0, 4.0, 2.0, 1.2, 0.8, 0.5, 0.3):
        f = _convert_and_measure(os.path.join(SAMPLES, "indenter.step"),
                                 Options(radial_percent=None, normal_deg=normal))
        m = f.pop("model")
        if f["elements"] in seen:
            continue
        seen.add(f["elements"])
        l = _max_edge(m) / SPHERE_R
        meshes.append({"normal_tolerance_deg": normal, "elements": f["elements"], "l_over_r": l,
                       "measured_radial_percent": f["max_distance"] / SPHERE_R * 100.0,
                       "measured_normal_deg": f["max_normal_deg"],
                       "predicted_radial_percent": _interp_loglog(l, lr, rad) if l <= 1.001 * max(lr) else None,
                       "predicted_normal_deg": _interp_loglog(l, lr, nor) if l <= 1.001 * max(lr) else None})
    return {"study_curve": {"l_over_r": lr, "radial_percent": rad, "normal_deg": nor},
            "seed_meshes": seed_rows, "project_meshes": meshes}


def crosscup():
    from NagataWB.pipeline import Options
    tools = ("crosscup_punch.step", "crosscup_die.step", "crosscup_holder.step")
    runs = []
    for normal in CROSSCUP_NORMAL_TOLERANCES:
        total = {"normal_tolerance_deg": normal, "elements": 0, "nodes": 0, "max_distance": 0.0,
                 "max_normal_deg": 0.0, "per_tool": {}}
        for t in tools:
            f = _convert_and_measure(os.path.join(SAMPLES, t), Options(radial_percent=None, normal_deg=normal))
            f.pop("model")
            total["per_tool"][t] = {k: f[k] for k in ("elements", "max_distance", "max_normal_deg", "max_jump_deg")}
            total["elements"] += f["elements"]
            total["nodes"] += f["nodes"]
            total["max_distance"] = max(total["max_distance"], f["max_distance"])
            total["max_normal_deg"] = max(total["max_normal_deg"], f["max_normal_deg"])
        runs.append(total)
    nearest = {}
    for count in TABLE8:
        best = min(runs, key=lambda r: abs(math.log(r["elements"] / count)))
        nearest[count] = best
    return {"runs": runs, "nearest": nearest}


def plot_sphere(data, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    pm = [m for m in data["project_meshes"] if m["predicted_radial_percent"] is not None]
    for ax, meas, pred, lab in ((axes[0], "measured_radial_percent", "predicted_radial_percent", "max |radial error| [%]"),
                                (axes[1], "measured_normal_deg", "predicted_normal_deg", "max normal error [deg]")):
        x = [m[pred] for m in pm]
        y = [m[meas] for m in pm]
        ax.loglog(x, y, "o", label="indenter.step through the pipeline")
        lo, hi = min(x + y), max(x + y)
        ax.loglog([lo, hi], [lo, hi], "k:", lw=0.8, label="measured = predicted")
        ax.set_xlabel("predicted by the sphere study (at the mesh's l/r)")
        ax.set_ylabel("measured: " + lab)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("Sphere indenter r = 5000 um: predicted against measured maxima (seed figure 30)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def markdown(doc):
    L = ["### Table 4: NUMISHEET 2002 quarter cylinders", "",
         "| per 90° | e_r R1 mm (seed) | e_r R2 mm (seed) | e_r R3 mm (seed) | e_n R1 ° (seed) | e_n R2 ° (seed) | e_n R3 ° (seed) |",
         "|---|---|---|---|---|---|---|"]
    for r in doc["table4"]:
        L.append("| %d | %s | %s | %s | %s | %s | %s |" % tuple(
            [r["per_90"]] + ["%.5f (%.5f)" % (r["%s_R%d" % (q, k)], r["seed_%s_R%d" % (q, k)])
                             for q in ("er", "en") for k in (1, 2, 3)]))
    L += ["", "Bending sample tools converted at the defaults (0.02 %, 0.1°):", ""]
    for b in doc["bending_defaults"]:
        L.append("- %s: %d patches (per face %s), max distance %.3g mm, max normal error %.3g°, %.1f s"
                 % (b["file"], b["elements"], b["patches_per_face"], b["max_distance"], b["max_normal_deg"], b["seconds"]))
    s = doc["sphere"]
    L += ["", "### Sphere indenter (r = 5000 µm): predicted against measured (seed figure 30)", "",
          "The sphere study's prediction at the seed's five meshes:", "",
          "| seed mesh elements | l/r | predicted max radial error % | predicted max normal error ° |",
          "|---|---|---|---|"]
    for r in s["seed_meshes"]:
        L.append("| %d | %.3f | %.4g | %.4g |" % (r["elements"], r["l_over_r"], r["predicted_radial_percent"], r["predicted_normal_deg"]))
    L += ["", "The project's own indenter meshes (pipeline on indenter.step, normal tolerance swept, radial tolerance off):", "",
          "| normal tol ° | elements | max l/r | measured radial % | predicted radial % | measured normal ° | predicted normal ° |",
          "|---|---|---|---|---|---|---|"]
    for m in s["project_meshes"]:
        L.append("| %g | %d | %.3f | %.4g | %s | %.4g | %s |" % (
            m["normal_tolerance_deg"], m["elements"], m["l_over_r"], m["measured_radial_percent"],
            "-" if m["predicted_radial_percent"] is None else "%.4g" % m["predicted_radial_percent"],
            m["measured_normal_deg"],
            "-" if m["predicted_normal_deg"] is None else "%.4g" % m["predicted_normal_deg"]))
    c = doc["crosscup"]
    L += ["", "### Cross-shaped cup (Table 8): punch + die + blank holder", "",
          "| normal tol ° | elements (3 tools) | nodes | max distance mm | max normal ° |", "|---|---|---|---|---|"]
    for r in c["runs"]:
        L.append("| %g | %d | %d | %.4g | %.4g |" % (r["normal_tolerance_deg"], r["elements"], r["nodes"],
                                                    r["max_distance"], r["max_normal_deg"]))
    L += ["", "| seed mesh | seed max e_r mm | seed max e_n ° | nearest project run: elements | max distance mm | max normal ° |",
          "|---|---|---|---|---|---|"]
    for count, (er, en) in TABLE8.items():
        r = c["nearest"][count]
        L.append("| %d elements | %.4f | %.3f | %d (tol %g°) | %.4g | %.4g |" % (
            count, er, en, r["elements"], r["normal_tolerance_deg"], r["max_distance"], r["max_normal_deg"]))
    return "\n".join(L) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join(ROOT, "bench"))
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    doc = {"table4": table4()}
    print("table 4 done", flush=True)
    doc["bending_defaults"] = bending_defaults()
    doc["sphere"] = sphere()
    print("sphere done", flush=True)
    doc["crosscup"] = crosscup()
    doc["seconds"] = time.perf_counter() - t0
    with open(os.path.join(args.out, "seed_reproduction.json"), "w") as fh:
        json.dump(doc, fh, indent=1, default=float)
    with open(os.path.join(args.out, "RESULTS_seed.md"), "w") as fh:
        fh.write(markdown(doc))
    plot_sphere(doc["sphere"], os.path.join(args.out, "seed_sphere.png"))
    print("seed reproduction: %.0f s" % doc["seconds"], flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
