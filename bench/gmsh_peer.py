# SPDX-License-Identifier: LGPL-2.1-or-later
"""gmsh 4.8 as a peer: its own second-order surface mesh of a CAD file, sized by
curvature, for the patch benchmark (bench/patch_totals.py) to set beside ours.

    /usr/bin/python3 bench/gmsh_peer.py CAD [--timeout S]     (prints one JSON line)

The file is read by gmsh's OpenCASCADE importer and meshed in 2D at order 2 with
Mesh.MeshSizeFromCurvature 20 (elements per 2 pi of curvature), in a child process:
gmsh 4.8 kills its process on some files (spec/FREECAD-NOTES.md), which is recorded as
a result ("crashed", with the exit status), not a failure of the benchmark.
Result: {"status": "ok"|"crashed"|"timeout"|"error", "elements": N (surface elements),
"seconds": wall time of the child, "message": ...}.
"""
import json
import os
import subprocess
import sys
import time

SYSTEM_PYTHON = "/usr/bin/python3"
CURVATURE = 20          # gmsh's Mesh.MeshSizeFromCurvature: elements per 2 pi radians

_CHILD = r"""
import sys, json
import gmsh
gmsh.initialize(readConfigFiles=False)
gmsh.option.setNumber("General.Terminal", 0)
gmsh.option.setNumber("Mesh.MeshSizeFromCurvature", %d)
gmsh.option.setNumber("Mesh.ElementOrder", 2)
gmsh.merge(sys.argv[1])
gmsh.model.mesh.generate(2)
types, tags, _ = gmsh.model.mesh.getElements(2)
print(json.dumps({"elements": int(sum(len(t) for t in tags))}))
sys.stdout.flush()
""" % CURVATURE


def run(path, timeout=300.0):
    """gmsh's order-2 curvature-sized surface mesh of `path`: see the module doc."""
    t = time.monotonic()
    try:
        proc = subprocess.run([SYSTEM_PYTHON, "-c", _CHILD, path], capture_output=True, text=True,
                              timeout=timeout)
    except subprocess.TimeoutExpired:
        return {"status": "timeout", "elements": None, "seconds": round(time.monotonic() - t, 1),
                "message": "no mesh within %g s" % timeout}
    seconds = round(time.monotonic() - t, 1)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    if proc.returncode == 0 and lines:
        return {"status": "ok", "elements": json.loads(lines[-1])["elements"], "seconds": seconds,
                "message": ""}
    last = (proc.stderr.strip().splitlines() or [""])[-1][:200]
    status = "crashed" if proc.returncode < 0 or not lines else "error"
    return {"status": status, "elements": None, "seconds": seconds,
            "message": "exit status %d: %s" % (proc.returncode, last)}


def main(argv):
    args = argv[1:]
    timeout = 300.0
    if "--timeout" in args:
        k = args.index("--timeout")
        timeout = float(args[k + 1])
        del args[k:k + 2]
    if len(args) != 1 or not os.path.exists(args[0]):
        sys.stderr.write("usage: gmsh_peer.py CAD [--timeout S]\n")
        return 2
    print(json.dumps(run(args[0], timeout)))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
