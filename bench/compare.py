# SPDX-License-Identifier: LGPL-2.1-or-later
"""Flat facets, gmsh second-order meshes and Nagata patches, measured side by side.

    /usr/bin/python3 bench/compare.py [--out bench] [--quick] [FILE ...]      (make bench)

Inputs: the sample tools (resources/samples/*.step, or when there are none the generated
tools of NagataWB.models exported to STEP in a temporary folder) and the files of
../shared/cad, or the FILEs given.  Per file: this project at the default tolerances
(and, on the sample tools, over a sweep of tolerances); flat facets (FreeCAD MeshPart /
OpenCASCADE, LinearDeflection refined until the measured maximum distance reaches the
project's); gmsh TRI6 and recombined QUAD9 (Mesh.ElementOrder 2, SecondOrderLinear 0,
uniform Mesh.MeshSizeMax refined the same way).  Every run is a child process
(bench/methods.py: whole-conversion time, ru_maxrss), every mesh is measured by
bench/evaluator.py.  Writes OUT/compare.json, OUT/RESULTS_compare.md (the tables included
in RESULTS.md) and OUT/compare_*.png.  --quick: one generated tool, short sweeps (the test).
"""
import argparse
import glob
import json
import math
import os
import sys
import tempfile
import time

import numpy as np

from _paths import ROOT

import evaluator as ev_mod
import methods

SHARED_CAD = os.path.join(os.path.dirname(ROOT), "shared", "cad")
SAMPLE_TOOLS = ("punch", "die", "cross_punch")
NAGATA_SWEEP = ((0.2, 1.0), (0.05, 0.25), (0.005, 0.025))   # (radial %, normal deg)
LIMITS = {   # the defaults of the command-line options of the same names
    # a sweep does not start a run predicted to have more elements than this ...
    "max_elements": 100_000,
    # ... or on files with free-form faces measured point by point through FreeCAD this
    "max_elements_freeform": 30_000,
    # seconds of wall time (runs and their evaluation) one method's sweep may take on a file
    "sweep_budget": 30.0,
    # seconds one child run (a conversion, a mesh) may take before it is killed
    "run_timeout": 90.0,
}
BRACKET = 3.0   # errors of the two runs around the target further apart: one more run between


def sample_files(tmp):
    found = sorted(glob.glob(os.path.join(ROOT, "resources", "samples", "*.step")))
    if found:
        return found, "resources/samples"
    from NagataWB import models
    out = []
    for name in SAMPLE_TOOLS:
        path = os.path.join(tmp, name + ".step")
        getattr(models, name)().exportStep(path)
        out.append(path)
    return out, "NagataWB.models (exported to STEP)"


def shared_files():
    """The third-party files, those with B-spline faces (measured point by point through
    FreeCAD, the slowest to evaluate) last, so a cut-short run keeps the others."""
    from NagataWB.cadinput.cad import read_shape
    paths = sorted(p for p in glob.glob(os.path.join(SHARED_CAD, "*"))
                   if os.path.splitext(p)[1].lower() in (".step", ".stp", ".igs", ".iges"))

    def spline_faces(p):
        try:
            return sum(1 for f in read_shape(p).Faces
                       if type(f.Surface).__name__ in ("BSplineSurface", "BezierSurface"))
        except Exception:  # unreadable: benchmarked last, where the failure is reported
            return 10**6
    return sorted(paths, key=lambda p: (spline_faces(p), p))


class FileBench:
    def __init__(self, path, work, log, limits):
        from NagataWB.cadinput.cad import read_shape
        self.path, self.work, self.log, self.limits = path, work, log, limits
        self.name = os.path.basename(path)
        self.shape = read_shape(path)
        self.size = self.shape.BoundBox.DiagonalLength
        self.evaluator = ev_mod.Evaluator(self.shape)
        self.rows = []
        self.sweeps = {}
        self.count = 0

    def run(self, method, params, label):
        self.count += 1
        out = os.path.join(self.work, "%s_%03d" % (method, self.count))
        t0 = time.perf_counter()
        info = methods.run("gmsh" if method.startswith("gmsh") else method, self.path, params,
                           out, self.limits["run_timeout"])
        row = {"file": self.name, "method": method, "label": label, "params": params}
        row.update({k: info[k] for k in ("seconds", "peak_rss_mb", "nodes", "elements", "tri",
                                         "quad", "exit_code", "error", "pipeline_max_distance",
                                         "child_wall_seconds")
                    if k in info})
        if "error" not in info:
            t1 = time.perf_counter()
            try:
                row.update(self._measure(method, out))
            except Exception as exc:  # a mesh the evaluator cannot read is a failed run
                row["error"] = "evaluation: %s: %s" % (type(exc).__name__, exc)
            row["eval_seconds"] = time.perf_counter() - t1
        row["wall_seconds"] = time.perf_counter() - t0
        self.log("  %-8s %-26s %s  (%.1f s)" % (method, label, _brief(row), row["wall_seconds"]))
        self.rows.append(row)
        return row

    def _measure(self, method, out):
        if method == "nagata":
            from core.model import read
            mesh = ev_mod.nagata_mesh(read(os.path.join(out, "model.json")))
        else:
            with np.load(os.path.join(out, "mesh.npz")) as npz:
                data = {k: npz[k] for k in npz.files}
            mesh = (ev_mod.facets_mesh(data, self.size) if method == "facets"
                    else ev_mod.gmsh_mesh(data, self.shape))
        figures = self.evaluator.evaluate(mesh)
        figures.pop("per_face")
        figures["evaluated_elements"] = figures.pop("elements")
        return figures

    def max_elements(self):
        freeform = bool(self.evaluator.pointwise_faces)
        return min(self.limits["max_elements"], self.limits["max_elements_freeform"]) \
            if freeform else self.limits["max_elements"]

    def refine(self, method, first, step, target, exponent, density, quick, params_of):
        """Refine one size parameter until the measured maximum distance reaches target:
        the next value is predicted from the error's order (exponent) and the last
        measurement, bounded so the sweep keeps several points on the curve.  When the
        first value already reaches the target, coarser values are tried first so that
        the target is bracketed (the comparison is at equal error, not at a finer mesh).
        No run is started that is predicted (elements ~ value^-density, cost by
        predicted_wall) to exceed max_elements or the method's time budget on this file;
        the reason the sweep ended is recorded in self.sweeps[method]."""
        spent = [0.0]
        budget = self.limits["sweep_budget"]

        def go(value):
            row = self.run(method, params_of(value), "%s=%.4g" % (step, value))
            spent[0] += row["wall_seconds"]
            return row

        def done(reason):
            self.sweeps[method] = {"stopped": reason, "wall_seconds": spent[0], "runs": runs[0]}
            if reason in ("element cap", "time budget"):
                self.log("  %-8s sweep stopped: %s (%.0f s spent)" % (method, reason, spent[0]))

        def tightened(reason):
            """Once the target is bracketed by runs whose errors are more than BRACKET
            apart, one more run at the value interpolated log-log between them to hit the
            target, so the figures at equal error are interpolated over a short span."""
            ok = [r for r in self.rows if r["method"] == method and "error" not in r]
            above = [r for r in ok if r["max_distance"] > target]
            below = [r for r in ok if r["max_distance"] <= target]
            if quick or not above or not below:
                return done(reason)
            a = min(above, key=lambda r: r["max_distance"])
            b = max(below, key=lambda r: r["max_distance"])
            if a["max_distance"] <= BRACKET * max(b["max_distance"], 1e-300) or b["max_distance"] <= 0:
                return done(reason)
            va, vb = a["params"][step], b["params"][step]
            w = (math.log(target) - math.log(a["max_distance"])) / (
                math.log(b["max_distance"]) - math.log(a["max_distance"]))
            v = math.exp(math.log(va) + min(max(w, 0.2), 0.8) * (math.log(vb) - math.log(va)))
            cost = predicted_wall(ok, b["elements"] * min((vb / v) ** density, 1.0))
            if spent[0] + cost > budget:
                return done(reason)
            go(v)
            runs[0] += 1
            return done(reason + ", tightened")

        runs = [1]
        value = first
        row = go(value)
        if "error" not in row and row["max_distance"] <= target:
            for _ in range(1 if quick else 4):
                if spent[0] + row["wall_seconds"] > budget:
                    return done("time budget")
                previous = row
                value *= 2.5
                row = go(value)
                runs[0] += 1
                if "error" in row or row["max_distance"] > target:
                    return tightened("bracketed")
                if row["elements"] == previous["elements"]:
                    return done("coarsest mesh")   # the mesh no longer changes with the size
            return done("coarsest tried")
        previous_err = None
        for _ in range(3 if quick else 9):
            if "error" in row:
                return done("failed")
            err = row["max_distance"]
            if err <= target:
                return tightened("reached")
            ratio = (0.85 * target / err) ** (1.0 / exponent)
            # small steps near the target, unless the last step hardly helped (a mesher
            # whose error stalls over a range of sizes)
            stalled = previous_err is not None and err > 0.8 * previous_err
            nxt = value * min(max(ratio, 0.25), 0.6 if stalled else 0.9)
            previous_err = err
            grow = (value / nxt) ** density
            cap = self.max_elements()
            if row["elements"] * grow > cap:
                if cap < 1.3 * row["elements"]:
                    return done("element cap")   # no worthwhile step left below the cap
                nxt = value * (row["elements"] / cap) ** (1.0 / density)
                grow = cap / row["elements"]
            sweep = [r for r in self.rows if r["method"] == method and "error" not in r]
            if spent[0] + predicted_wall(sweep, row["elements"] * grow) > budget:
                return done("time budget")
            value = nxt
            row = go(value)
            runs[0] += 1
        if "error" not in row and row["max_distance"] <= target:
            return tightened("reached")
        return done("run limit")


# wall seconds per element assumed while a sweep has a single run (whose time is mostly
# fixed costs: start-up, reading, evaluation set-up); about the largest rate measured here
# (recombined QUAD9 at 10^4 to 10^5 elements, run and evaluation)
PRIOR_SECONDS_PER_ELEMENT = 2e-3
COST_MARGIN = 1.25


def predicted_wall(runs, elements):
    """Wall seconds (run and evaluation) of a run with `elements`, from the sweep's runs so
    far: the largest run at or below that size plus the growth rate of the wall time
    between its last two sizes (PRIOR_SECONDS_PER_ELEMENT with one run), with a margin."""
    runs = sorted(runs, key=lambda r: r["elements"])
    base = [r for r in runs if r["elements"] <= elements] or runs[:1]
    last = base[-1]
    rate = min(last["wall_seconds"] / max(last["elements"], 1), PRIOR_SECONDS_PER_ELEMENT)
    i = runs.index(last)
    if i > 0:
        prev = runs[i - 1]
        if last["elements"] > 1.2 * prev["elements"]:
            slope = (last["wall_seconds"] - prev["wall_seconds"]) / (last["elements"] - prev["elements"])
            if slope > 0:
                rate = slope
    return last["wall_seconds"] + COST_MARGIN * rate * max(elements - last["elements"], 0.0)


def _brief(row):
    if "error" in row:
        return "FAILED: " + row["error"]
    return "elements %d nodes %d dmax %.3g nmax %.3g jump %.3g t %.2f s mem %.0f MB" % (
        row["elements"], row["nodes"], row["max_distance"], row["max_normal_deg"],
        row["max_jump_deg"], row["seconds"], row["peak_rss_mb"])


def bench_file(path, work, is_sample, quick, log, limits):
    log("%s" % os.path.basename(path))
    t0 = time.perf_counter()
    fb = FileBench(path, work, log, limits)
    default = fb.run("nagata", {}, "default (0.02 %, 0.1 deg)")
    if is_sample and not quick:
        for radial, normal in NAGATA_SWEEP:
            fb.run("nagata", {"radial_percent": radial, "normal_deg": normal},
                   "%g %%, %g deg" % (radial, normal))
    target = default.get("max_distance") if "error" not in default else None
    goal = max(target or 0.0, 1e-9 * fb.size)
    if target is None:
        # no project result to match: a short sweep to a ten-thousandth of the part
        goal, quick = 1e-4 * fb.size, True
    elif target == 0:
        quick = True   # plane only: every method is exact, short sweeps show it
    # flat facets: the error is about the linear deflection, the facets grow as its
    # inverse (h ~ sqrt(deflection)); gmsh: error ~ size^3, elements ~ size^-2
    fb.refine("facets", 2e-3 * fb.size, "linear_deflection", goal, 1.0, 1.0, quick,
              lambda v: {"linear_deflection": v, "angular_deflection": 0.5})
    for quads, method in ((False, "gmsh_tri6"), (True, "gmsh_quad9")):
        fb.refine(method, 0.08 * fb.size, "size", goal, 3.0, 2.0, quick,
                  lambda v, q=quads: {"size": v, "quads": q})
    return {"file": fb.name, "path": path, "sample": is_sample, "size": fb.size,
            "faces": len(fb.shape.Faces),
            "face_kinds": {k: sum(1 for v in fb.evaluator.kinds.values() if v == k)
                           for k in sorted(set(fb.evaluator.kinds.values()))},
            "pointwise_faces": fb.evaluator.pointwise_faces,
            "cone_apexes": len(fb.evaluator.apexes),
            "target_distance": target, "rows": fb.rows, "sweeps": fb.sweeps,
            "wall_seconds": time.perf_counter() - t0}


# ------------------------------------------------------------------ matching and reporting

INTERPOLATED = ("elements", "nodes", "max_normal_deg", "max_jump_deg", "seconds", "peak_rss_mb")


def matched(rows, method, target):
    """The coarsest run of a method whose maximum distance is at most target, and its
    figures interpolated (log-log against the maximum distance) at exactly target between
    it and the next coarser run (the run's own figures when there is none, or for a
    figure that is zero)."""
    ok = [r for r in rows if r["method"] == method and "error" not in r]
    if not ok or target is None:
        return None, None
    ok.sort(key=lambda r: r["elements"])
    hit = next((r for r in ok if r["max_distance"] <= target), None)
    if hit is None:
        return None, None
    interp = {k: float(hit[k]) for k in INTERPOLATED}
    i = ok.index(hit)
    a = ok[i - 1] if i > 0 else None
    if a is not None and a["max_distance"] > target and hit["max_distance"] > 0:
        w = (math.log(target) - math.log(a["max_distance"])) / (
            math.log(hit["max_distance"]) - math.log(a["max_distance"]))
        for k in INTERPOLATED:
            if a[k] > 0 and hit[k] > 0:
                interp[k] = math.exp(math.log(a[k]) + w * (math.log(hit[k]) - math.log(a[k])))
    return hit, interp


COMPARED = ("facets", "gmsh_tri6", "gmsh_quad9")


def summarise(files):
    out = []
    for f in files:
        nag = next((r for r in f["rows"] if r["method"] == "nagata" and r["label"].startswith("default")), None)
        if nag is None or "error" in nag:
            out.append({"file": f["file"], "nagata_error": nag["error"] if nag else "not run"})
            continue
        # a target of zero (plane-only parts) means round-off: a billionth of the part
        target = max(nag["max_distance"], 1e-9 * f["size"])
        rec = {"file": f["file"], "sample": f["sample"], "target": target, "nagata": nag,
               "rows_of_file": f["rows"]}
        for m in COMPARED:
            hit, interp = matched(f["rows"], m, target)
            rec[m] = {"row": hit, "interpolated": interp,
                      "failed": [r["error"] for r in f["rows"] if r["method"] == m and "error" in r],
                      "best": min((r["max_distance"] for r in f["rows"]
                                   if r["method"] == m and "error" not in r), default=None),
                      "largest": max((r["elements"] for r in f["rows"]
                                      if r["method"] == m and "error" not in r), default=None),
                      "stopped": f.get("sweeps", {}).get(m, {}).get("stopped")}
        out.append(rec)
    return out


def _fmt(x, digits=3):
    if x is None:
        return "-"
    if isinstance(x, int):
        return str(x)
    return "%.*g" % (digits, x)


def tables(files, summary, machine, seconds, sample_source, partial):
    L = []
    L.append("Machine: %s, %s cores, %s GB; Python %s, numpy %s, FreeCAD %s, gmsh %s. "
             "Whole run: %.0f s.%s" % (machine.get("cpu", "?"), machine.get("cores"),
                                      machine.get("memory_gb", "?"), machine["python"],
                                      machine["numpy"], machine.get("freecad", "?"),
                                      machine.get("gmsh", "?"), seconds,
                                      (" Partial run: " + partial) if partial else ""))
    if "load_average_start" in machine:
        L.append("")
        L.append("Load average (1, 5, 15 min) at the start %s, at the end %s." % (
            " / ".join("%.2f" % x for x in machine["load_average_start"]),
            " / ".join("%.2f" % x for x in machine.get("load_average_end", ()))))
    if "limits" in machine:
        lim = machine["limits"]
        L.append("")
        L.append("Sweep limits: no run predicted above %d elements (%d on files with free-form "
                 "faces) or beyond %g s of runs and evaluation per method and file; each run "
                 "killed after %g s." % (lim["max_elements"], lim["max_elements_freeform"],
                                         lim["sweep_budget"], lim["run_timeout"]))
    wall = [f for f in files if "wall_seconds" in f]
    if wall:
        L.append("")
        L.append("Wall time per file (runs and evaluation): " + ", ".join(
            "%s %.0f s" % (f["file"], f["wall_seconds"]) for f in wall) + ".")
    L.append("")
    L.append("Sample tools: %s. Third-party files: ../shared/cad." % sample_source)
    L.append("")
    L.append("### Every run")
    L.append("")
    L.append("Time s is the conversion (or meshing) itself; wall s the whole run with its "
             "process start and the evaluation, what the sweep budget counts.")
    L.append("")
    L.append("| file | method | setting | elements | nodes | max dist | mean dist | max normal ° | max jump ° | time s | wall s | peak MB |")
    L.append("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for f in files:
        for r in f["rows"]:
            if "error" in r:
                L.append("| %s | %s | %s | failed: %s |  |  |  |  |  |  |  |  |" % (
                    f["file"], r["method"], r["label"], r["error"].replace("|", "/")[:160]))
                continue
            L.append("| %s | %s | %s | %d | %d | %s | %s | %s | %s | %.2f | %s | %.0f |" % (
                f["file"], r["method"], r["label"], r["elements"], r["nodes"],
                _fmt(r["max_distance"]), _fmt(r["mean_distance"]), _fmt(r["max_normal_deg"]),
                _fmt(r["max_jump_deg"]), r["seconds"],
                "%.1f" % r["wall_seconds"] if "wall_seconds" in r else "-", r["peak_rss_mb"]))
    L.append("")
    apex_files = [f for f in files if f.get("cone_apexes")]
    if apex_files:
        L.append("### Parts with a cone face ending in its apex")
        L.append("")
        L.append("The maxima over all samples and over the samples farther than %g %% of the "
                 "part's diagonal from every apex (\"away\"), and how far from the nearest apex "
                 "the maximum normal error and the maximum distance lie." % (100 * ev_mod.APEX_ZONE))
        L.append("")
        L.append("| file | method | setting | elements | max normal ° | away | its distance from the apex | "
                 "max jump ° | away | max dist | its distance from the apex |")
        L.append("|---|---|---|---|---|---|---|---|---|---|---|")
        for f in apex_files:
            for r in f["rows"]:
                if "error" in r or "max_normal_deg_off_apex" not in r:
                    continue
                na, da = r.get("max_normal_at") or {}, r.get("max_distance_at") or {}
                L.append("| %s | %s | %s | %d | %s | %s | %s | %s | %s | %s | %s |" % (
                    f["file"], r["method"], r["label"], r["elements"], _fmt(r["max_normal_deg"]),
                    _fmt(r["max_normal_deg_off_apex"]), _fmt(na.get("apex_distance")),
                    _fmt(r["max_jump_deg"]), _fmt(r["max_jump_deg_off_apex"]),
                    _fmt(r["max_distance"]), _fmt(da.get("apex_distance"))))
        L.append("")
    L.append("### At equal maximum distance error (the project's default run)")
    L.append("")
    L.append("Per method the coarsest run whose measured maximum distance is at most the "
             "project's; in brackets its figures interpolated log-log at exactly the "
             "project's error between that run and the next coarser one (the targets use "
             "the interpolated figures).")
    L.append("")
    L.append("| file | target max dist | method | elements | nodes | max normal ° | max jump ° | time s | peak MB |")
    L.append("|---|---|---|---|---|---|---|---|---|")
    for s in summary:
        if "nagata_error" in s:
            L.append("| %s | - | nagata | failed: %s |  |  |  |  |  |" % (s["file"], s["nagata_error"][:160]))
            continue
        n = s["nagata"]
        L.append("| %s | %s | **nagata** | %d | %d | %s | %s | %.2f | %.0f |" % (
            s["file"], _fmt(s["target"]), n["elements"], n["nodes"], _fmt(n["max_normal_deg"]),
            _fmt(n["max_jump_deg"]), n["seconds"], n["peak_rss_mb"]))
        for m in COMPARED:
            r, ip = s[m]["row"], s[m]["interpolated"]
            if r is None:
                why = ("not reached (best %s; largest run %s elements)" % (
                    _fmt(s[m]["best"]), s[m].get("largest"))) if s[m]["best"] is not None else "no run"
                if s[m]["stopped"]:
                    why += "; sweep stopped: " + s[m]["stopped"]
                if s[m]["failed"]:
                    why += "; failed: " + s[m]["failed"][-1].replace("|", "/")[:120]
                L.append("|  |  | %s | %s |  |  |  |  |  |" % (m, why))
                continue
            L.append("|  |  | %s | %d (%.0f) | %d (%.0f) | %s (%s) | %s (%s) | %.2f (%.2f) | %.0f |" % (
                m, r["elements"], ip["elements"], r["nodes"], ip["nodes"], _fmt(r["max_normal_deg"]),
                _fmt(ip["max_normal_deg"]), _fmt(r["max_jump_deg"]), _fmt(ip["max_jump_deg"]),
                r["seconds"], ip["seconds"], r["peak_rss_mb"]))
    return "\n".join(L) + "\n"


def targets(summary):
    """The issue's targets per sample tool: ratios at equal error.  Where a method's sweep
    ended before reaching the project's error, the bounds its finest run gives (it would
    need more elements, nodes and time than that run) are reported instead, marked
    "at_least" / "at_most"; the normal and jump ratios are then undetermined."""
    out = []
    for s in summary:
        if not s.get("sample") or "nagata_error" in s:
            continue
        n = s["nagata"]
        rec = {"file": s["file"]}
        if n["max_distance"] == 0:
            rec["exact"] = True   # plane-only: every method is exact, nothing to compare
            out.append(rec)
            continue
        finest = {m: max((r for r in s["rows_of_file"] if r["method"] == m and "error" not in r),
                         key=lambda r: r["elements"], default=None) for m in COMPARED}
        f = s["facets"]
        if f["interpolated"]:
            rec["facets_element_ratio"] = f["interpolated"]["elements"] / n["elements"]
        elif finest["facets"] is not None:
            rec["facets_element_ratio_at_least"] = finest["facets"]["elements"] / n["elements"]
            rec["facets_finest"] = {"elements": finest["facets"]["elements"],
                                    "max_distance": finest["facets"]["max_distance"]}
        for m in ("gmsh_tri6", "gmsh_quad9"):
            if s[m]["row"] is None:
                r = finest[m]
                if r is not None:
                    rec[m] = {"reached": False, "elements": r["elements"], "nodes": r["nodes"],
                              "max_distance": r["max_distance"],
                              "node_ratio_at_most": n["nodes"] / r["nodes"],
                              "time_ratio_at_most": n["seconds"] / r["seconds"] if r["seconds"] else None}
                continue
            r, ip = s[m]["row"], s[m]["interpolated"]
            rec[m] = {"reached": True, "node_ratio": n["nodes"] / ip["nodes"],
                      "normal_ratio": n["max_normal_deg"] / ip["max_normal_deg"] if ip["max_normal_deg"] else None,
                      "jump_ratio": n["max_jump_deg"] / ip["max_jump_deg"] if ip["max_jump_deg"] else None,
                      "time_ratio": n["seconds"] / ip["seconds"],
                      "elements": r["elements"], "nodes": r["nodes"],
                      # False: even the coarsest run was below the target error
                      "bracketed": any(x["method"] == m and "error" not in x and x["max_distance"] > s["target"]
                                       for x in s["rows_of_file"]),
                      "error_ratio": r["max_distance"] / s["target"]}
        out.append(rec)
    return out


def plots(files, out_dir):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    styles = {"nagata": ("C0", "o"), "facets": ("C3", "s"), "gmsh_tri6": ("C2", "^"),
              "gmsh_quad9": ("C1", "D")}
    paths = []
    good = [f for f in files if any("error" not in r for r in f["rows"])]
    cols = 3
    rows_n = max(1, math.ceil(len(good) / cols))
    for key, label, fname in (("max_distance", "max distance error [model unit]", "compare_distance.png"),
                              ("max_normal_deg", "max normal error [deg]", "compare_normal.png"),
                              ("max_jump_deg", "max normal jump across element edges [deg]", "compare_jump.png")):
        fig, axes = plt.subplots(rows_n, cols, figsize=(5 * cols, 3.8 * rows_n), squeeze=False)
        for ax, f in zip(axes.ravel(), good):
            for m, (c, mk) in styles.items():
                rr = sorted((r for r in f["rows"] if r["method"] == m and "error" not in r
                             and r[key] > 0), key=lambda r: r["elements"])
                if rr:
                    ax.loglog([r["elements"] for r in rr], [r[key] for r in rr], color=c,
                              marker=mk, label=m, linestyle="-" if m != "nagata" else ":")
            if f.get("target_distance") and key == "max_distance":
                ax.axhline(f["target_distance"], color="0.6", lw=0.8)
            ax.set_title(f["file"], fontsize=9)
            ax.set_xlabel("elements")
            ax.grid(True, which="both", alpha=0.3)
        for ax in axes.ravel()[len(good):]:
            ax.axis("off")
        axes[0, 0].set_ylabel(label)
        axes[0, 0].legend(fontsize=8)
        fig.suptitle(label + " against element count (log-log)")
        fig.tight_layout(rect=(0, 0, 1, 0.97))   # room for the title above the panels
        p = os.path.join(out_dir, fname)
        fig.savefig(p, dpi=90)
        plt.close(fig)
        paths.append(p)
    return paths


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("files", nargs="*")
    ap.add_argument("--out", default=os.path.join(ROOT, "bench"))
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--skip-shared", action="store_true", help="only the sample tools")
    ap.add_argument("--rewrite", action="store_true",
                    help="no runs: rewrite the tables, targets and plots from OUT/compare.json")
    ap.add_argument("--max-elements", type=int, default=LIMITS["max_elements"],
                    help="start no run predicted to have more elements (default %(default)s)")
    ap.add_argument("--max-elements-freeform", type=int, default=LIMITS["max_elements_freeform"],
                    help="the same on files with free-form faces (default %(default)s)")
    ap.add_argument("--sweep-budget", type=float, default=LIMITS["sweep_budget"],
                    help="seconds of runs and evaluation one method's sweep may take on one "
                         "file; no run is started that is predicted to exceed it (default %(default)s)")
    ap.add_argument("--run-timeout", type=float, default=LIMITS["run_timeout"],
                    help="seconds before one run is killed and recorded as failed (default %(default)s)")
    ap.add_argument("--merge", nargs="+", default=(), metavar="JSON",
                    help="with --rewrite: add the files of other compare.json runs (same machine), "
                         "replacing files of the same name")
    args = ap.parse_args(argv)
    if args.rewrite:
        with open(os.path.join(args.out, "compare.json")) as fh:
            old = json.load(fh)
        files, seconds = old["files"], old["seconds"]
        for path in args.merge:
            with open(path) as fh:
                extra = json.load(fh)
            names = {f["file"] for f in extra["files"]}
            files = [f for f in files if f["file"] not in names] + extra["files"]
            seconds += extra["seconds"]
        write_outputs(args.out, files, old["machine"], seconds, old["sample_source"],
                      old.get("partial") if not args.merge else None)
        return 0
    os.makedirs(args.out, exist_ok=True)
    limits = {k: getattr(args, k) for k in LIMITS}
    t0 = time.perf_counter()

    def log(msg):
        print(msg, flush=True)

    with tempfile.TemporaryDirectory(prefix="nagata-bench-") as tmp:
        if args.files:
            todo = [(p, False) for p in args.files]
            source = "given on the command line"
        else:
            samples, source = sample_files(tmp)
            if args.quick:
                samples = samples[:1]
            todo = [(p, True) for p in samples]
            if not (args.quick or args.skip_shared):
                todo += [(p, False) for p in shared_files()]
        machine = ev_mod.machine_info()
        machine["load_average_start"] = os.getloadavg()
        machine["limits"] = limits
        files = []
        for path, is_sample in todo:
            work = os.path.join(tmp, "work_%d" % len(files))
            try:
                files.append(bench_file(path, work, is_sample, args.quick, log, limits))
            except Exception as exc:  # an unreadable file is reported, the run goes on
                log("  FAILED: %s: %s" % (type(exc).__name__, exc))
                files.append({"file": os.path.basename(path), "path": path, "sample": is_sample,
                              "rows": [], "error": "%s: %s" % (type(exc).__name__, exc)})
            machine["load_average_end"] = os.getloadavg()
            # tables after every file, so a run cut short keeps what it measured; the
            # plots (seconds of matplotlib each) once at the end
            last = len(files) == len(todo)
            write_outputs(args.out, files, machine, time.perf_counter() - t0, source,
                          partial=None if last else "%d of %d files finished" % (len(files), len(todo)),
                          with_plots=last)
    return 0


def write_outputs(out, files, machine, seconds, source, partial, with_plots=True):
    summary = summarise([f for f in files if f["rows"]])
    tg = targets(summary)
    doc = {"machine": machine, "seconds": seconds, "sample_source": source, "partial": partial,
           "files": [{k: v for k, v in f.items() if k != "path"} for f in files],
           "summary": [{k: v for k, v in s.items() if k != "rows_of_file"} for s in summary],
           "targets": tg}
    with open(os.path.join(out, "compare.json"), "w") as fh:
        json.dump(doc, fh, indent=1, default=float)
    with open(os.path.join(out, "RESULTS_compare.md"), "w") as fh:
        fh.write(tables([f for f in files if f["rows"]], summary, machine, seconds, source, partial))
        for f in files:
            if "error" in f:
                fh.write("\n%s: not benchmarked: %s\n" % (f["file"], f["error"]))
    if with_plots:
        plots([f for f in files if f["rows"]], out)


if __name__ == "__main__":
    sys.exit(main())
