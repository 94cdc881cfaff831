# SPDX-License-Identifier: LGPL-2.1-or-later
"""Patches at the default tolerances on every sample tool and every file of ../shared/cad,
with the element quality, for this checkout and (optionally) an earlier revision.

    /usr/bin/python3 bench/patch_totals.py --out bench [--before REV | --before-json F] [FILE...]

Each file is converted by the `nagata` command of the checkout (the earlier revision REV
in a temporary git worktree), one at a time, with a time limit; the figures come from the
report JSON each run writes.  Writes OUT/patch_totals.json and OUT/RESULTS_patches.md.
--before-json takes the 'after' list of an earlier run's patch_totals.json (made on the
earlier revision) as the before figures.
"""
import argparse
import glob
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
SHARED_CAD = os.path.join(os.path.dirname(ROOT), "shared", "cad")
# leanref's curvature counts depend on the CAD alone: computed once per file
LEAN_CACHE = os.path.join(tempfile.gettempdir(), "nagata-leanref")
sys.path.insert(0, HERE)
import gmsh_peer  # noqa: E402
import lean  # noqa: E402


def inputs():
    files = sorted(glob.glob(os.path.join(ROOT, "resources", "samples", "*.step")))
    files += sorted(p for p in glob.glob(os.path.join(SHARED_CAD, "*"))
                    if not p.endswith(".md"))
    return files


def convert(nagata, path, timeout):
    """One conversion: {exit, seconds, patches, quads, triangles, faces, faces_failed,
    min_angle_deg, plane_min_angle_deg, max_radial_percent, max_normal_deg, message}."""
    out = tempfile.mkdtemp(prefix="nagata-totals-")
    t = time.monotonic()
    try:
        proc = subprocess.run([nagata, "convert", path, "-o", out, "--quiet", "--force"],
                              capture_output=True, text=True, timeout=timeout)
        rc = proc.returncode
        message = (proc.stderr.strip().splitlines() or [""])[-1][:200]
    except subprocess.TimeoutExpired:
        rc, message = None, "stopped after %d s" % timeout
    seconds = time.monotonic() - t
    stem = os.path.splitext(os.path.basename(path))[0]
    rec = {"file": os.path.basename(path), "exit": rc, "seconds": round(seconds, 1), "message": message}
    report = os.path.join(out, stem + ".report.json")
    if os.path.exists(report):
        with open(report) as fh:
            r = json.load(fh)
        tot = r["totals"]
        faces = r["faces"]
        angles = [f["min_angle_deg"] for f in faces if f.get("min_angle_deg") is not None]
        plane = [f["min_angle_deg"] for f in faces if f.get("min_angle_deg") is not None
                 and f["type"] == "plane"]
        native = os.path.join(out, stem + ".nagata.json")
        if os.path.exists(native):
            # lean from the CAD's own curvature counts (issue 24's yardstick) and the
            # worst normal error of any face, failed or not
            with open(native) as fh:
                doc = json.load(fh)
            try:
                rec["lean"] = lean.lean(doc, lean.curvature_counts(path, LEAN_CACHE))[0]
            except Exception as exc:       # (leanref itself failing on a file)
                rec["lean_error"] = str(exc)[:200]
            rec["worst_normal_deg"] = lean.worst_normal_deg(doc)
        rec.update(patches=tot["patches"], quads=tot.get("quad"), triangles=tot.get("tri"),
                   faces=tot["faces"], faces_failed=tot["faces_failed"],
                   max_radial_percent=tot.get("max_radial_percent"),
                   max_normal_deg=tot.get("max_normal_deg"),
                   min_angle_deg=min(angles) if angles else None,
                   plane_min_angle_deg=min(plane) if plane else None)
    shutil.rmtree(out, ignore_errors=True)
    return rec


def worktree(rev):
    path = tempfile.mkdtemp(prefix="nagata-before-")
    subprocess.run(["git", "-C", ROOT, "worktree", "add", "--detach", path, rev], check=True,
                   capture_output=True)
    return path


def _fmt(v):
    if v is None:
        return "-"
    if isinstance(v, float):
        return "%.4g" % v
    return str(v)


# (column, key, from the before run too)
COLUMNS = [("exit", "exit", True), ("time s", "seconds", True), ("patches", "patches", True),
           ("lean", "lean", True), ("failed faces", "faces_failed", True),
           ("worst normal deg", "worst_normal_deg", True), ("quads", "quads", False),
           ("triangles", "triangles", False), ("min angle deg", "min_angle_deg", False)]


def markdown(after, before, rev, peers=None):
    lines = ["# Patches at the default tolerances (0.02 %, 0.1 deg)", "",
             "Every sample tool and every file of ../shared/cad, converted one at a time by "
             "`nagata convert` with a %s time limit; `bench/patch_totals.py`.  *lean*: patches over "
             "the sum over faces of max(curvature count, boundary nodes / 2, 1), the curvature "
             "count from the CAD alone (../shared/tools/leanref.py; bench/lean.py); *worst normal*: "
             "the largest measured normal error of any face, failed or not." % "300 s", ""]
    cols = [(name, key) for name, key, _ in COLUMNS]
    head = ["file"]
    if before:
        head += ["before: " + name for name, _, both in COLUMNS if both]
    head += [name for name, _ in cols]
    if peers:
        head += ["gmsh 4.8 order 2: elements", "gmsh s"]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    by_file = {b["file"]: b for b in before or ()}
    tot_a = tot_b = 0
    for a in after:
        row = [a["file"]]
        if before:
            b = by_file.get(a["file"], {})
            row += [_fmt(b.get(key)) for _, key, both in COLUMNS if both]
            tot_b += b.get("patches") or 0
        row += [_fmt(a.get(key)) for _, key in cols]
        if peers:
            g = peers.get(a["file"], {})
            row += [_fmt(g.get("elements")) if g.get("status") == "ok" else g.get("status", "-"),
                    _fmt(g.get("seconds"))]
        tot_a += a.get("patches") or 0
        lines.append("| " + " | ".join(row) + " |")
    lines += ["", "Total patches: %d%s (files that did not finish count 0)."
              % (tot_a, (", before (%s): %d" % (rev, tot_b)) if before else "")]
    if before:
        both = [(by_file[a["file"]]["patches"], a["patches"]) for a in after
                if a.get("patches") and by_file.get(a["file"], {}).get("patches")]
        lines.append("Over the %d files that finished both times: %d patches before, %d after."
                     % (len(both), sum(b for b, _ in both), sum(x for _, x in both)))
    lines.append("")
    lines += ["Exit codes: 0 every face meets the tolerance, 1 some face misses it or was left "
              "out (the report says which), 2 bad input or option, 3 internal failure; "
              "'-' a run stopped at the time limit.", ""]
    if peers:
        lines += ["gmsh 4.8 (Debian's python3-gmsh): the file read by its OpenCASCADE importer, "
                  "meshed in 2D at order 2 with Mesh.MeshSizeFromCurvature %d, in a child process "
                  "(bench/gmsh_peer.py); 'crashed' where gmsh ended its process." % gmsh_peer.CURVATURE, ""]
    return "\n".join(lines)


def _head():
    return subprocess.run(["git", "-C", ROOT, "rev-parse", "--short", "HEAD"], capture_output=True,
                          text=True).stdout.strip()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--before", help="git revision to measure too (in a temporary worktree)")
    ap.add_argument("--before-json", help="patch_totals.json of a run on the earlier revision")
    ap.add_argument("--nagata", default=os.path.join(ROOT, "nagata"),
                    help="the converter to measure (default: this checkout's)")
    ap.add_argument("--timeout", type=float, default=300.0)
    ap.add_argument("--gmsh-peer", action="store_true",
                    help="also mesh each file with gmsh 4.8 at order 2 (bench/gmsh_peer.py); "
                         "without it, the --before-json run's gmsh figures are shown, if any")
    ap.add_argument("files", nargs="*")
    args = ap.parse_args(argv)
    files = args.files or inputs()
    os.makedirs(args.out, exist_ok=True)
    before = None
    saved_peers = None
    if args.before_json:
        # (read first: it may be the OUT/patch_totals.json written over below)
        with open(args.before_json) as fh:
            saved = json.load(fh)
        before, args.before = saved["after"], args.before or saved.get("rev")
        # (gmsh's meshes do not depend on our revision: an earlier run's serve)
        saved_peers = saved.get("gmsh_peer")
    after = []
    for f in files:
        after.append(convert(args.nagata, f, args.timeout))
        print("after ", after[-1], flush=True)
        _write(args.out, after, before, args.before, saved_peers)       # (what is measured so far)
    if not args.before_json and args.before:
        tree = worktree(args.before)
        try:
            before = []
            for f in files:
                before.append(convert(os.path.join(tree, "nagata"), f, args.timeout))
                print("before", before[-1], flush=True)
        finally:
            subprocess.run(["git", "-C", ROOT, "worktree", "remove", "--force", tree], capture_output=True)
    peers = saved_peers
    if args.gmsh_peer:
        peers = {}
        for f in files:
            peers[os.path.basename(f)] = gmsh_peer.run(f, args.timeout)
            print("gmsh  ", os.path.basename(f), peers[os.path.basename(f)], flush=True)
    _write(args.out, after, before, args.before, peers)
    return 0


def _write(out, after, before, rev, peers=None):
    with open(os.path.join(out, "patch_totals.json"), "w") as fh:
        json.dump({"rev": _head(), "after": after, "before": before, "before_rev": rev,
                   "gmsh_peer": peers}, fh, indent=1)
    with open(os.path.join(out, "RESULTS_patches.md"), "w") as fh:
        fh.write(markdown(after, before, rev, peers))


if __name__ == "__main__":
    sys.exit(main())
