# SPDX-License-Identifier: LGPL-2.1-or-later
"""Reading and preparing a shape in a process of its own (see cad.load).

    /usr/bin/python3 prep_worker.py WORKDIR

WORKDIR/request.json: {"source": path, "brep": bool (the source is a BREP that the
caller wrote of its shape), "sew_tolerance": float or null, "route": one of cad.ROUTES}.
Writes WORKDIR/stage ("reading", then "preparing": how far it got if it dies), then
either WORKDIR/prepared.brep and WORKDIR/result.json ({"face_map", "info"}), or
WORKDIR/error.json ({"final": bool, "type", "message"}): final for what no route can
change (an unreadable file, an InputError of the checks), else the route failed.

OpenCASCADE may kill this process (a segmentation fault inside a sewing or fixing step):
the caller sees the signal and tries the next route.

Test hook: under pytest (PYTEST_CURRENT_TEST set), NAGATA_PREP_WORKER_FAULT = segv or
segv@WHERE (WHERE: reading, or a route name; a comma list of them) makes the worker kill
itself with SIGSEGV there (segv alone: in every route).
"""
import json
import os
import signal
import sys


def _stage(workdir, name):
    with open(os.path.join(workdir, "stage"), "w") as fh:
        fh.write(name)


def _fault(where):
    spec = os.environ.get("NAGATA_PREP_WORKER_FAULT", "") \
        if os.environ.get("PYTEST_CURRENT_TEST") else ""
    if not spec:
        return
    kind, _, places = spec.partition("@")
    if kind == "segv" and ((not places and where != "reading") or where in places.split(",")):
        os.kill(os.getpid(), signal.SIGSEGV)


def _write_json(path, data):
    tmp = path + ".tmp"
    with open(tmp, "w") as fh:
        json.dump(data, fh)
    os.replace(tmp, path)   # the caller never reads half a file


def main(workdir):
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    if root not in sys.path:
        sys.path.insert(0, root)
    from NagataWB import childproc
    from NagataWB.cadinput import cad
    from NagataWB.errors import InputError
    with open(os.path.join(workdir, "request.json")) as fh:
        req = json.load(fh)
    _, Part = cad.import_freecad()
    childproc.unhandle_crashes()
    err_path = os.path.join(workdir, "error.json")

    _stage(workdir, "reading")
    _fault("reading")
    try:
        if req["brep"]:
            shape = Part.Shape()
            shape.read(req["source"])
        else:
            shape = cad.read_shape(req["source"])
        shape, tol = cad.check_for_prepare(shape, req["sew_tolerance"])
    except InputError as exc:
        _write_json(err_path, {"final": True, "type": type(exc).__name__, "message": str(exc)})
        return
    _stage(workdir, "preparing")
    _fault(req["route"])
    try:
        result, face_map, info = cad.prepare_checked(shape, tol, req["route"])
        result.exportBrep(os.path.join(workdir, "prepared.brep"))
    except Exception as exc:   # this route failed: the caller tries the next one
        _write_json(err_path, {"final": False, "type": type(exc).__name__,
                               "message": cad._clean_occ_message(exc)})
        return
    _write_json(os.path.join(workdir, "result.json"), {"face_map": face_map, "info": info})


if __name__ == "__main__":
    main(sys.argv[1])
