# SPDX-License-Identifier: LGPL-2.1-or-later
"""The three ways to make a contact surface from a CAD file, each run in its own process.

    /usr/bin/python3 bench/methods.py METHOD CAD_FILE PARAMS_JSON OUT_DIR

METHOD   nagata  (this project: NagataWB.pipeline.convert; params: Options fields)
         facets  (OpenCASCADE via FreeCAD: MeshPart.meshFromShape; params:
                  linear_deflection, angular_deflection in radians)
         gmsh    (second order, mid-edge nodes on the CAD surface; params: size,
                  quads (bool: recombined QUAD9, else TRI6), optional
                  min_circle_points, min_curve_points (GMSH_COARSEST by default))

The timed part is the whole conversion, file reading included.  The child writes
OUT_DIR/mesh.npz (or model.json for nagata) and OUT_DIR/run.json with the time, the peak
resident memory of the child itself and of its own children (ru_maxrss, kB) and the
counts.  `run(method, path, params, out_dir, timeout)` starts the child from the
benchmark and returns run.json as a dict (an "error" key when the child failed).
"""
import json
import os
import resource
import signal
import subprocess
import sys
import time

from _paths import ROOT

PYTHON = "/usr/bin/python3"
# gmsh's own lower bounds on a mesh, lowered so that Mesh.MeshSizeMax alone sets the
# coarsest mesh and a sweep can start coarser than the project's model: the points a
# STEP/IGES import creates carry mesh sizes of their own (Mesh.MeshSizeFromPoints 0
# ignores them), and Mesh.MinimumCirclePoints / MinimumCurvePoints (defaults 7 and 3)
# would keep at least two elements on every quarter circle.  Mesh.MeshSizeFromCurvature
# stays 0 (gmsh's default: it aborts on gmsh_Kurbelwelle.stp, FREECAD-NOTES.md).
GMSH_COARSEST = {"min_circle_points": 3, "min_curve_points": 2}


def _peak_kb():
    """Peak resident memory (kB) of this process and of its waited-for children.

    Linux carries a parent's ru_maxrss into a child across fork and exec, so this
    process's own ru_maxrss would include the benchmark's; its own peak is read as VmHWM
    (per address space, reset by exec).  Its children (the pipeline's gmsh worker) are
    read with RUSAGE_CHILDREN: their value is at most max(their own peak, this process's
    size when they were started), so max(own, children) is the peak of the conversion."""
    own = None
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmHWM:"):
                own = int(line.split()[1])
    if own is None:
        own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    kids = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    return own, kids


def _nagata(path, params, out_dir):
    from NagataWB.pipeline import Options, convert
    from core.model import write
    t0 = time.perf_counter()
    result = convert(path, Options(**params))
    seconds = time.perf_counter() - t0
    write(result.model, os.path.join(out_dir, "model.json"))
    m = result.model
    return {"seconds": seconds, "elements": m.patch_count(), "nodes": len(m.nodes),
            "tri": len(m.blocks["tri"]["conn"]), "quad": len(m.blocks["quad"]["conn"]),
            "exit_code": result.exit_code, "timings": result.timings,
            "pipeline_max_distance": result.report.get("totals", {}).get("max_distance")
            if isinstance(result.report, dict) else None}


def _facets(path, params, out_dir):
    import numpy as np
    from NagataWB.cadinput.cad import import_freecad
    import_freecad()
    import MeshPart
    lin, ang = float(params["linear_deflection"]), float(params["angular_deflection"])
    t0 = time.perf_counter()
    from NagataWB.cadinput.cad import read_shape
    shape = read_shape(path)
    mesh = MeshPart.meshFromShape(Shape=shape, LinearDeflection=lin, AngularDeflection=ang,
                                  Relative=False)
    seconds = time.perf_counter() - t0
    counts = {"elements": int(mesh.CountFacets), "nodes": int(mesh.CountPoints)}
    # the shape now carries its triangulation: per-face meshes with the same parameters
    # give the same triangles, labelled with their CAD face
    pts, tris, face = [], [], []
    base = 0
    for i, f in enumerate(shape.Faces, start=1):
        fm = MeshPart.meshFromShape(Shape=f, LinearDeflection=lin, AngularDeflection=ang,
                                    Relative=False)
        p, t = fm.Topology
        if not t:
            continue
        pts.append(np.array([(q.x, q.y, q.z) for q in p], dtype=float))
        tris.append(np.array(t, dtype=np.int64) + base)
        face.append(np.full(len(t), i, dtype=np.int64))
        base += len(p)
    np.savez(os.path.join(out_dir, "mesh.npz"), nodes=np.vstack(pts), tri3=np.vstack(tris),
             tri3_face=np.concatenate(face))
    counts["seconds"] = seconds
    counts["face_elements"] = int(sum(len(t) for t in tris))
    return counts


def _gmsh(path, params, out_dir):
    import numpy as np
    import gmsh
    size, quads = float(params["size"]), bool(params.get("quads"))
    t0 = time.perf_counter()
    gmsh.initialize(["gmsh", "-nopopup"])
    gmsh.option.setNumber("General.Terminal", 0)
    gmsh.option.setNumber("General.NumThreads", 1)
    gmsh.model.add("bench")
    gmsh.model.occ.importShapes(path)
    gmsh.model.occ.synchronize()
    gmsh.option.setNumber("Mesh.MeshSizeMax", size)
    gmsh.option.setNumber("Mesh.MeshSizeMin", 0.0)
    gmsh.option.setNumber("Mesh.MeshSizeFromPoints", 0)
    gmsh.option.setNumber("Mesh.MinimumCirclePoints",
                          int(params.get("min_circle_points", GMSH_COARSEST["min_circle_points"])))
    gmsh.option.setNumber("Mesh.MinimumCurvePoints",
                          int(params.get("min_curve_points", GMSH_COARSEST["min_curve_points"])))
    gmsh.option.setNumber("Mesh.Algorithm", 6)
    if quads:
        gmsh.option.setNumber("Mesh.RecombineAll", 1)
        gmsh.option.setNumber("Mesh.RecombinationAlgorithm", 1)
    gmsh.option.setNumber("Mesh.ElementOrder", 2)
    gmsh.option.setNumber("Mesh.SecondOrderLinear", 0)
    gmsh.option.setNumber("Mesh.SecondOrderIncomplete", 0)
    gmsh.model.mesh.generate(2)
    gmsh.model.mesh.setOrder(2)
    tags, coords, _ = gmsh.model.mesh.getNodes()
    seconds = time.perf_counter() - t0
    index = np.full(int(tags.max()) + 1, -1, dtype=np.int64)
    index[tags.astype(np.int64)] = np.arange(len(tags))
    out = {"nodes": coords.reshape(-1, 3)}
    blocks = {9: ("tri6", 6), 10: ("quad9", 9)}
    conn = {"tri6": [], "quad9": []}
    face = {"tri6": [], "quad9": []}
    surfaces = []
    for dim, tag in gmsh.model.getEntities(2):
        mass = gmsh.model.occ.getMass(dim, tag)
        com = gmsh.model.occ.getCenterOfMass(dim, tag)
        surfaces.append([tag, mass, *com])
        types, _, enodes = gmsh.model.mesh.getElements(dim, tag)
        for etype, nodes in zip(types, enodes):
            if int(etype) not in blocks:
                raise RuntimeError("gmsh made element type %d on surface %d" % (etype, tag))
            name, k = blocks[int(etype)]
            c = index[np.asarray(nodes, dtype=np.int64).reshape(-1, k)]
            conn[name].append(c)
            face[name].append(np.full(len(c), tag, dtype=np.int64))
    gmsh.finalize()
    used = np.zeros(len(out["nodes"]), dtype=bool)
    for name, k in blocks.values():
        if conn[name]:
            out[name] = np.vstack(conn[name])
            out[name + "_gmsh_surface"] = np.concatenate(face[name])
            used[out[name].ravel()] = True
    out["surfaces"] = np.array(surfaces, dtype=float)
    np.savez(os.path.join(out_dir, "mesh.npz"), **out)
    n6 = len(out.get("tri6", ())), len(out.get("quad9", ()))
    return {"seconds": seconds, "elements": int(sum(n6)), "tri": int(n6[0]), "quad": int(n6[1]),
            "nodes": int(used.sum())}


METHODS = {"nagata": _nagata, "facets": _facets, "gmsh": _gmsh}


def child_main(argv):
    method, path, params_json, out_dir = argv
    params = json.loads(params_json)
    try:
        info = METHODS[method](path, params, out_dir)
    except Exception as exc:  # the parent records the failure with its message
        info = {"error": "%s: %s" % (type(exc).__name__, str(exc).splitlines()[0][:300] if str(exc) else "")}
    own, kids = _peak_kb()
    info.update(method=method, params=params, peak_rss_kb=own, peak_rss_children_kb=kids,
                peak_rss_mb=max(own, kids) / 1024.0)
    with open(os.path.join(out_dir, "run.json"), "w") as fh:
        json.dump(info, fh)
    sys.stdout.flush()
    os._exit(0)


def run(method, path, params, out_dir, timeout=900):
    """Run one method on one file in a child process; the child's run.json as a dict."""
    os.makedirs(out_dir, exist_ok=True)
    env = dict(os.environ)
    env["PYTHONPATH"] = ROOT
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        env[var] = "1"
    log_path = os.path.join(out_dir, "child.log")
    wall0 = time.perf_counter()
    with open(log_path, "w") as log:
        proc = subprocess.Popen([PYTHON, os.path.abspath(__file__), method, path,
                                 json.dumps(params), out_dir], stdout=log, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, env=env, cwd=out_dir,
                                start_new_session=True)
        try:
            rc = proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
            return {"method": method, "params": params, "error": "timed out after %g s" % timeout}
    wall = time.perf_counter() - wall0
    info_path = os.path.join(out_dir, "run.json")
    if rc != 0 or not os.path.exists(info_path):
        why = ("killed by signal %s" % signal.Signals(-rc).name) if rc < 0 else "exit status %d" % rc
        with open(log_path, errors="replace") as fh:
            tail = [ln.strip() for ln in fh.read().splitlines() if ln.strip()][-1:]
        return {"method": method, "params": params,
                "error": "child %s%s" % (why, (": " + tail[0][:200]) if tail else "")}
    with open(info_path) as fh:
        info = json.load(fh)
    info["child_wall_seconds"] = wall
    return info


if __name__ == "__main__":
    child_main(sys.argv[1:])
