# SPDX-License-Identifier: LGPL-2.1-or-later
"""What the CalculiX benchmarks (indentation.py, bending.py) share: the converter's tools
as ccx model data (the exact `ccx` export or flat facets on the same nodes), a tool deck
renamed so that two tools can sit in one job, and running ccx with its wall and CPU time.
"""
import os
import re
import resource
import subprocess
import time

import numpy as np

import _paths  # noqa: F401  (the repository and FreeCAD on sys.path)


def tool_text(model, flat, thickness, first_node=None, first_element=None):
    """The tool as ccx model data: the `ccx` export (exact S6/S8R), or flat S3/S4 shells on
    the corner nodes laid out as the same cards (sets, TOOL_REF, TOOL_ROT, TOOL_SURFACE)."""
    from NagataWB.exporters import calculix
    if not flat:
        return calculix.to_text(model, thickness=thickness, first_node=first_node, first_element=first_element)
    return flat_ccx_text(model, thickness, first_node, first_element)


def flat_ccx_text(model, thickness, first_node=None, first_element=None):
    # no *NORMAL: ccx takes the facet normals; with OFFSET=0.5 the contact face is the facet
    from NagataWB.exporters.abaqus import FE_REAL, Deck, material_cards, thickness_of
    from NagataWB.exporters.calculix import OFFSET
    deck = Deck(model, False, {"tri": "S3", "quad": "S4"}, first_node, first_element, extra=2)
    ref, rot = deck.extra
    sets, names = deck.face_sets()
    t = thickness_of(deck.points, thickness)
    return "".join([
        deck.nodes(),
        "*NSET, NSET=TOOL_NODES, GENERATE\n%d, %d, 1\n" % (deck.node_ids[0], ref - 1),
        "*NSET, NSET=TOOL_REF\n%d\n*NSET, NSET=TOOL_ROT\n%d\n" % (ref, rot),
        deck.elements(), sets,
        material_cards(model, "TOOL_MATERIAL", None),
        "*SHELL SECTION, ELSET=TOOL, MATERIAL=TOOL_MATERIAL, OFFSET=%g\n%s\n" % (OFFSET, FE_REAL % t),
        "*RIGID BODY, NSET=TOOL_NODES, REF NODE=%d, ROT NODE=%d\n" % (ref, rot),
        "*SURFACE, TYPE=ELEMENT, NAME=TOOL_SURFACE\n",
        "".join("%s, SPOS\n" % n for n in names)])


_NAMES = re.compile(r"\b(TOOL(?:_[A-Z]+)?|FACE_\d+)\b")


def renamed(text, prefix):
    """A tool deck with its set, surface and material names (TOOL, TOOL_*, FACE_<n>)
    prefixed, so that two tools (a punch and a die) can be included in one job."""
    return _NAMES.sub(lambda m: prefix + "_" + m.group(1), text)


def id_lines(ids, per=16):
    ids = np.asarray(ids)
    return "".join(", ".join(str(int(i)) for i in ids[s:s + per]) + "\n" for s in range(0, len(ids), per))


def child_cpu():
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def ccx_version():
    out = subprocess.run(["ccx", "-v"], capture_output=True, text=True).stdout
    m = re.search(r"Version\s+(\S+)", out)
    return m.group(1) if m else "?"


def run_ccx(workdir, name, timeout=None):
    """Run `ccx name` in workdir (one thread, niced: the machine is shared); returns
    (path of the .dat file, {seconds, cpu_seconds, iterations, increments}); raises
    RuntimeError with the log's tail when ccx fails."""
    t0, cpu0 = time.perf_counter(), child_cpu()
    env = dict(os.environ, OMP_NUM_THREADS="1")
    proc = subprocess.run(["nice", "ccx", name], cwd=workdir, capture_output=True, text=True, env=env,
                          timeout=timeout)
    seconds, cpu = time.perf_counter() - t0, child_cpu() - cpu0
    log = proc.stdout + proc.stderr
    with open(os.path.join(workdir, name + ".log"), "w") as fh:
        fh.write(log)
    dat = os.path.join(workdir, name + ".dat")
    if proc.returncode != 0 or "Job finished" not in log or not os.path.exists(dat):
        tail = " | ".join(l.strip() for l in log.strip().splitlines()[-4:])
        raise RuntimeError("ccx %s failed (exit %d): %s" % (name, proc.returncode, tail))
    return dat, {"seconds": seconds, "cpu_seconds": cpu,
                 "iterations": len(re.findall(r"^ iteration \d+", log, re.M)),
                 "increments": len(re.findall(r"^ increment \d+ attempt 1 ", log, re.M))}
