# SPDX-License-Identifier: LGPL-2.1-or-later
"""How the cost of a conversion grows with the patch count.

    /usr/bin/python3 bench/scaling.py [--out bench] [--file STEP] [--max-patches N]

The tolerance on one sample tool (default resources/samples/crosscup_punch.step) is
tightened step by step (radial tolerance / f and normal tolerance / f^0.75 per step, f
fitted to the last two runs so that the patches about triple; once the goal is within
two such steps, one step aiming just past it) until the model has at least --max-patches patches (default 10^5).
Each conversion runs in its own process (bench/methods.py): whole-conversion time, the
pipeline's stage times, peak resident memory (ru_maxrss of the child and of its gmsh
worker).  Writes OUT/scaling.json, OUT/RESULTS_scaling.md and OUT/scaling.png with the
log-log slopes fitted over the runs of 10^3 patches and more.
"""
import argparse
import json
import math
import os
import sys
import tempfile
import time

import numpy as np

from _paths import ROOT

import methods

DEFAULT_FILE = os.path.join(ROOT, "resources", "samples", "crosscup_punch.step")
LAST_STEP_MARGIN = 1.2   # the last run aims at this many times --max-patches


def sweep(path, max_patches, start=(0.2, 1.0), log=print, timeout=900):
    rows = []
    radial, normal = start
    with tempfile.TemporaryDirectory(prefix="nagata-scaling-") as tmp:
        for step in range(12):
            params = {"radial_percent": radial, "normal_deg": normal, "max_patches": 5_000_000}
            info = methods.run("nagata", path, params, os.path.join(tmp, "run%02d" % step), timeout)
            if "error" in info:
                log("  radial %.3g %% normal %.3g deg: FAILED %s" % (radial, normal, info["error"]))
                rows.append({"radial_percent": radial, "normal_deg": normal, "error": info["error"]})
                break
            row = {"radial_percent": radial, "normal_deg": normal, "patches": info["elements"],
                   "nodes": info["nodes"], "seconds": info["seconds"], "peak_rss_mb": info["peak_rss_mb"],
                   "peak_rss_self_mb": info["peak_rss_kb"] / 1024.0,
                   "peak_rss_gmsh_mb": info["peak_rss_children_kb"] / 1024.0,
                   "timings": info["timings"], "exit_code": info["exit_code"]}
            rows.append(row)
            log("  radial %.3g %% normal %.3g deg: %d patches, %.1f s, %.0f MB" % (
                radial, normal, row["patches"], row["seconds"], row["peak_rss_mb"]))
            if row["patches"] >= max_patches:
                break
            ok = [r for r in rows if "error" not in r]
            factor = 10.0
            if len(ok) >= 2 and ok[-1]["patches"] > ok[-2]["patches"]:
                # patches ~ tolerance^-b: a factor that about triples them, or for the last
                # step one that lands just past max_patches (the largest run is the dearest)
                b = math.log(ok[-1]["patches"] / ok[-2]["patches"]) / math.log(ok[-2]["radial_percent"] / ok[-1]["radial_percent"])
                last = ok[-1]["patches"]
                grow = 3.5
                if last * grow * grow >= max_patches:
                    # this step or the next would be the last: go straight past the goal
                    grow = LAST_STEP_MARGIN * max_patches / last
                factor = min(max(grow ** (1.0 / b), 1.2), 1000.0)
            radial /= factor
            normal /= factor ** 0.75
    return rows


def slope(rows, key, lowest=1000):
    pts = [(r["patches"], r[key]) for r in rows if "error" not in r and r["patches"] >= lowest and r[key] > 0]
    if len(pts) < 2:
        return None
    x, y = np.log([p[0] for p in pts]), np.log([p[1] for p in pts])
    return float(np.polyfit(x, y, 1)[0])


def plot(rows, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    ok = [r for r in rows if "error" not in r]
    p = [r["patches"] for r in ok]
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    axes[0].loglog(p, [r["seconds"] for r in ok], "o-", label="whole conversion")
    for stage, mk in (("mesh", "s"), ("verify", "^"), ("patches", "v"), ("size", "x")):
        axes[0].loglog(p, [max(r["timings"].get(stage, 0.0), 1e-3) for r in ok], mk + ":", label=stage)
    axes[0].set_ylabel("seconds")
    axes[1].loglog(p, [r["peak_rss_self_mb"] for r in ok], "o-", label="converter process")
    axes[1].loglog(p, [r["peak_rss_gmsh_mb"] for r in ok], "s:", label="gmsh worker")
    axes[1].set_ylabel("peak resident memory [MB]")
    for ax in axes:
        ax.set_xlabel("patches")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("Conversion cost against patch count (log-log)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def markdown(doc):
    L = ["File: %s. Slopes of log(cost) against log(patches), runs of 10^3 patches and more: "
         "time %s, peak memory %s." % (doc["file"], _f(doc["slope_seconds"]), _f(doc["slope_memory"])), "",
         "| radial tol % | normal tol ° | patches | nodes | time s | read | recognise | size | mesh | patches | verify | peak MB (converter / gmsh) |",
         "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in doc["rows"]:
        if "error" in r:
            L.append("| %.3g | %.3g | failed: %s |  |  |  |  |  |  |  |  |  |" % (r["radial_percent"], r["normal_deg"], r["error"][:150]))
            continue
        t = r["timings"]
        L.append("| %.3g | %.3g | %d | %d | %.1f | %s | %.0f / %.0f |" % (
            r["radial_percent"], r["normal_deg"], r["patches"], r["nodes"], r["seconds"],
            " | ".join("%.2f" % t.get(k, 0.0) for k in ("read", "recognise", "size", "mesh", "patches", "verify")),
            r["peak_rss_self_mb"], r["peak_rss_gmsh_mb"]))
    return "\n".join(L) + "\n"


def _f(x):
    return "-" if x is None else "%.2f" % x


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join(ROOT, "bench"))
    ap.add_argument("--file", default=DEFAULT_FILE)
    ap.add_argument("--max-patches", type=int, default=100_000)
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    print(os.path.basename(args.file), flush=True)
    rows = sweep(args.file, args.max_patches, log=lambda m: print(m, flush=True))
    doc = {"file": os.path.basename(args.file), "rows": rows, "slope_seconds": slope(rows, "seconds"),
           "slope_memory": slope(rows, "peak_rss_mb"), "seconds": time.perf_counter() - t0}
    with open(os.path.join(args.out, "scaling.json"), "w") as fh:
        json.dump(doc, fh, indent=1)
    with open(os.path.join(args.out, "RESULTS_scaling.md"), "w") as fh:
        fh.write(markdown(doc))
    plot(rows, os.path.join(args.out, "scaling.png"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
