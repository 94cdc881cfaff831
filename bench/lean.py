# SPDX-License-Identifier: LGPL-2.1-or-later
"""Leanness of a conversion: its patches over the fewest that each face's curvature and
its own outline allow, the yardstick of issue 24.

    lean = patches / sum over faces of max(curvature count, boundary nodes / 2, 1)

The curvature count of a face comes from the CAD alone (../shared/tools/leanref.py: the
integral over the trimmed face of dA / (h1 h2), h_i = min(c / |k_i|, D)); the boundary
nodes are those of the face's own patches in the native JSON (nodes on mesh edges that
one patch of the face uses).  Faces without patches (failed, inner) count nothing.

    /usr/bin/python3 bench/lean.py CAD NATIVE_JSON      (prints the figures as JSON)
"""
import json
import os
import subprocess
import sys
from collections import Counter

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
LEANREF = os.path.join(os.path.dirname(ROOT), "shared", "tools", "leanref.py")
SYSTEM_PYTHON = "/usr/bin/python3"


def curvature_counts(cad_path, cache_dir=None, timeout=600):
    """{face index: curvature count} of leanref.py, cached by file name in cache_dir."""
    cache = None
    if cache_dir:
        os.makedirs(cache_dir, exist_ok=True)
        cache = os.path.join(cache_dir, os.path.basename(cad_path) + ".leanref.json")
        if os.path.exists(cache) and os.path.getmtime(cache) >= os.path.getmtime(cad_path):
            with open(cache) as fh:
                return {int(k): v for k, v in json.load(fh)["ref"].items()}
    out = cache or os.path.join("/tmp", "leanref-%d.json" % os.getpid())
    subprocess.run([SYSTEM_PYTHON, LEANREF, cad_path, out], check=True, capture_output=True,
                   timeout=timeout)
    with open(out) as fh:
        ref = {int(k): v for k, v in json.load(fh)["ref"].items()}
    if cache is None:
        os.remove(out)
    return ref


def face_figures(native):
    """{face: (patches, boundary nodes)} of a native JSON document (a dict)."""
    patches = Counter()
    edges = {}
    for p in native["patches"]:
        fi = p["face"]
        patches[fi] += 1
        n = p["nodes"]
        ring = list(dict.fromkeys(n)) if len(n) == 4 and n[0] == n[3] else n   # collapsed quads
        c = edges.setdefault(fi, Counter())
        for a, b in zip(ring, ring[1:] + ring[:1]):
            if a != b:
                c[(min(a, b), max(a, b))] += 1
    out = {}
    for fi, count in patches.items():
        boundary = {v for e, k in edges[fi].items() if k == 1 for v in e}
        out[fi] = (count, len(boundary))
    return out


def lean(native, counts):
    """(lean of the file, {face: lean}) from a native JSON document and curvature counts."""
    figures = face_figures(native)
    total_patches = total_ref = 0.0
    per_face = {}
    for fi, (n, boundary) in figures.items():
        ref = max(counts.get(fi, 1.0), boundary / 2.0, 1.0)
        per_face[fi] = n / ref
        total_patches += n
        total_ref += ref
    return (total_patches / total_ref if total_ref else None), per_face


def worst_normal_deg(native):
    """The largest measured normal error of any face, failed or not."""
    vals = [f.get("measured", {}).get("max_normal_deg") for f in native["faces"]]
    vals = [v for v in vals if v is not None]
    return max(vals) if vals else None


def main(argv):
    cad, path = argv[1], argv[2]
    with open(path) as fh:
        native = json.load(fh)
    value, per_face = lean(native, curvature_counts(cad))
    worst = sorted(per_face.items(), key=lambda kv: -kv[1])[:5]
    print(json.dumps({"lean": value, "worst_faces": worst, "worst_normal_deg": worst_normal_deg(native)}))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
