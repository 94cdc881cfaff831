# SPDX-License-Identifier: LGPL-2.1-or-later
"""bench/RESULTS.md from the JSON the benchmark scripts wrote.

    /usr/bin/python3 bench/results.py [--out bench]

Reads OUT/compare.json, OUT/scaling.json and OUT/seed_reproduction.json (any missing one
is reported as not run) and the tables the scripts wrote (RESULTS_*.md, bending.md);
states per sample tool which of the issue's targets are met, with the numbers.
"""
import argparse
import json
import os
import sys

from _paths import ROOT


def _load(out, name):
    path = os.path.join(out, name)
    if not os.path.exists(path):
        return None
    with open(path) as fh:
        return json.load(fh)


def _read(out, name):
    path = os.path.join(out, name)
    return open(path).read() if os.path.exists(path) else "(not run)\n"


def _yes(ok):
    return "**met**" if ok else "**not met**"


LIMITS = {"nodes": ("node_ratio", 0.6), "normal": ("normal_ratio", 1 / 3.0),
          "jump": ("jump_ratio", 1 / 3.0), "time": ("time_ratio", 2.0)}


def target_lines(doc):
    L = ["Ratios are Nagata / other method at equal maximum distance error (interpolated "
         "log-log between the two runs that bracket the project's error); \"coarsest\" marks "
         "a gmsh sweep whose coarsest mesh was already below the project's error (compared at "
         "a smaller error than the project's). Where a sweep ended (element cap or time "
         "budget) before reaching the project's error, its finest run bounds the ratio "
         "(\">=\" / \"<=\": the method would need more elements, nodes and time than that run); "
         "a bound on the wrong side of the target, and the normal and jump ratios of such a "
         "sweep, are \"undetermined\".", "",
         "| sample tool | Nagata elements / nodes | flat facets: elements at equal error (ratio, target >= 10) | "
         "gmsh meshes compared (elements) | nodes ratio (target <= 0.6) | max normal error ratio (<= 1/3) | "
         "max jump ratio (<= 1/3) | time ratio (<= 2) |", "|---|---|---|---|---|---|---|---|"]
    tally = {k: [0, 0, 0] for k in ("facets", "nodes", "normal", "jump", "time")}  # met, total, undetermined
    summary = {s["file"]: s for s in doc["summary"]}
    for t in doc["targets"]:
        s = summary[t["file"]]
        n = s["nagata"]
        if t.get("exact"):
            L.append("| %s | %d / %d | plane only: every method is exact (zero error), nothing to compare |  |  |  |  |  |"
                     % (t["file"], n["elements"], n["nodes"]))
            continue
        cells = ["%s" % t["file"], "%d / %d" % (n["elements"], n["nodes"])]
        tally["facets"][1] += 1
        if "facets_element_ratio" in t:
            ok = t["facets_element_ratio"] >= 10
            tally["facets"][0] += ok
            cells.append("%.0f (%.1fx) %s" % (s["facets"]["interpolated"]["elements"], t["facets_element_ratio"], _yes(ok)))
        elif "facets_element_ratio_at_least" in t:
            v, fin = t["facets_element_ratio_at_least"], t["facets_finest"]
            ok = v >= 10
            tally["facets"][0] += ok
            tally["facets"][2] += not ok
            cells.append("more than %d (>= %.0fx; finest run %s) %s" % (
                fin["elements"], v, "%.3g" % fin["max_distance"], _yes(True) if ok else "**undetermined**"))
        else:
            tally["facets"][2] += 1
            cells.append("no run")
        per = {"nodes": [], "normal": [], "jump": [], "time": []}
        meshes = []
        for m in ("gmsh_tri6", "gmsh_quad9"):
            g = t.get(m)
            name = m[5:].upper()
            if g is None:
                for k in per:
                    tally[k][1] += 1
                    tally[k][2] += 1
                    per[k].append("%s: no run" % name)
                continue
            if not g.get("reached", True):
                meshes.append("%s not reached: finest %d (%.3g)" % (name, g["elements"], g["max_distance"]))
                for k in per:
                    tally[k][1] += 1
                    v = g.get(LIMITS[k][0] + "_at_most")
                    ok = v is not None and v <= LIMITS[k][1]
                    tally[k][0] += ok
                    tally[k][2] += not ok
                    per[k].append("%s %s %s" % (name, "-" if v is None else "<= %.2f" % v,
                                                "met" if ok else "undetermined"))
                continue
            for k, (key, lim) in LIMITS.items():
                v = g[key]
                ok = v is not None and v <= lim
                tally[k][0] += ok
                tally[k][1] += 1
                per[k].append("%s %s %s" % (name, "-" if v is None else "%.2f" % v,
                                            "met" if ok else "NOT met"))
            meshes.append("%s %d%s" % (name, g["elements"], "" if g.get("bracketed", True)
                                       else " (coarsest, %.2gx the error)" % g["error_ratio"]))
        cells.append("; ".join(meshes))
        cells += ["; ".join(per[k]) for k in ("nodes", "normal", "jump", "time")]
        L.append("| " + " | ".join(cells) + " |")
    L.append("")
    names = {"facets": "at least 10x fewer elements than flat facets",
             "nodes": "at most 0.6x the nodes of gmsh's second-order mesh",
             "normal": "maximum normal error at most 1/3 of gmsh's",
             "jump": "maximum normal jump across element edges at most 1/3 of gmsh's",
             "time": "whole-conversion time at most 2x gmsh's"}
    L.append("Tally over the sample tools (each gmsh comparison counts TRI6 and QUAD9 separately):")
    L.append("")
    for k, text in names.items():
        met, total, unknown = tally[k]
        L.append("- %s: met in %d of %d comparisons%s" % (
            text, met, total, (" (%d undetermined)" % unknown) if unknown else ""))
    return "\n".join(L) + "\n"


def seed_lines(doc):
    if doc is None:
        return "(seed reproduction not run)\n"
    L = []
    frac = []
    for r in doc["table4"]:
        for k, radius in ((1, 23.5), (2, 25.0), (3, 4.0)):
            frac.append((r["per_90"], k, r["seed_er_R%d" % k] / r["er_R%d" % k],
                         r["seed_en_R%d" % k] / r["en_R%d" % k]))
    lo = min(f[2] for f in frac)
    hi = max(f[2] for f in frac)
    nlo = min(f[3] for f in frac)
    nhi = max(f[3] for f in frac)
    L.append("Table 4: the seed's radial errors are %.2f to %.2f times ours, its normal errors "
             "%.2f to %.2f times ours." % (lo, hi, nlo, nhi))
    pm = [m for m in doc["sphere"]["project_meshes"] if m["predicted_radial_percent"] is not None]
    if pm:
        rr = [m["measured_radial_percent"] / m["predicted_radial_percent"] for m in pm]
        nr = [m["measured_normal_deg"] / m["predicted_normal_deg"] for m in pm]
        L.append("Sphere indenter: over %d pipeline meshes (%d to %d elements) the measured maximum "
                 "radial error is %.3f to %.3f times the study's prediction, the normal error %.2f "
                 "to %.2f times." % (len(pm), min(m["elements"] for m in pm), max(m["elements"] for m in pm),
                                     min(rr), max(rr), min(nr), max(nr)))
    for count, seed in (("94", (0.3857, 9.306)), ("210", (0.0748, 3.653))):
        r = doc["crosscup"]["nearest"][count]
        L.append("Cross cup, seed mesh of %s elements (%.4f mm, %.3f°): nearest project model %d "
                 "elements, %.4g mm, %.4g°." % (count, seed[0], seed[1], r["elements"],
                                                r["max_distance"], r["max_normal_deg"]))
    return "\n".join("- " + x for x in L) + "\n"


HEADER = """# Benchmark: flat facets, gmsh second-order meshes and Nagata patches

Generated by `make bench` (bench/compare.py, bench/scaling.py, bench/seed_reproduction.py,
bench/results.py); method and definitions in docs/benchmarks.md.  Every figure below was
measured in the run these files come from; nothing is copied from elsewhere except the
seed's own numbers, which are labelled as such.
"""


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join(ROOT, "bench"))
    ap.add_argument("--notes", default=os.path.join(ROOT, "bench", "NOTES.md"),
                    help="hand-written discussion of this run, included verbatim")
    args = ap.parse_args(argv)
    cmp_doc = _load(args.out, "compare.json")
    seed_doc = _load(args.out, "seed_reproduction.json")
    parts = [HEADER]
    if os.path.exists(args.notes):
        parts.append(open(args.notes).read())
    parts.append("## 1. Side by side at equal maximum distance error\n")
    if cmp_doc is None:
        parts.append("(compare not run)\n")
    else:
        if cmp_doc.get("partial"):
            parts.append("**Partial run: %s.**\n" % cmp_doc["partial"])
        parts.append("### Targets on the sample tools\n")
        parts.append(target_lines(cmp_doc))
        parts.append("\nPlots: compare_distance.png, compare_normal.png, compare_jump.png (log-log "
                     "against element count, one panel per file).\n")
        parts.append(_read(args.out, "RESULTS_compare.md"))
    parts.append("\n## 2. Scaling\n\nPlot: scaling.png.\n\n")
    parts.append(_read(args.out, "RESULTS_scaling.md"))
    parts.append("\n## 3. Reproduction of the seed (SEED.md section 5)\n\nPlot: seed_sphere.png.\n\n")
    parts.append(seed_lines(seed_doc))
    parts.append("\n")
    parts.append(_read(args.out, "RESULTS_seed.md"))
    if os.path.exists(os.path.join(args.out, "RESULTS_patches.md")):
        # (bench/patch_totals.py: the defaults on every file, before and after the
        # per-face mesher and graded planes)
        parts.append("\n## 4. Patches at the defaults, before and after\n")
        parts.append(_read(args.out, "RESULTS_patches.md").split("\n", 1)[1])
    if os.path.exists(os.path.join(args.out, "bending.md")):
        # (bench/bending.py: the seed's springback result in CalculiX with our tools)
        parts.append("\n## 5. NUMISHEET 2002 cylindrical bending and springback in CalculiX\n\n"
                     "Plot: bending.png; data: bending.csv, bending_force.csv, bending.json.\n\n")
        parts.append(_read(args.out, "bending.md"))
    if os.path.exists(os.path.join(args.out, "uv_grid_sweep.md")):
        # (bench/uv_grid_sweep.py: free-form faces against their best uniform (u, v) grid)
        parts.append("\n## 6. Free-form faces against their best uniform (u, v) grid\n")
        parts.append(_read(args.out, "uv_grid_sweep.md").split("\n", 1)[1])
    with open(os.path.join(args.out, "RESULTS.md"), "w") as fh:
        fh.write("\n".join(p.rstrip("\n") + "\n" for p in parts))
    return 0


if __name__ == "__main__":
    sys.exit(main())
