# SPDX-License-Identifier: LGPL-2.1-or-later
"""The seed's spherical indentation (SEED.md section 5, item 1) run for real in CalculiX.

    /usr/bin/python3 bench/indentation.py [--quick] --out DIR

A rigid sphere of radius 5 mm (resources/samples/indenter.step, the octant face, tip on
the origin) converted by the pipeline, pressed 0.04 mm into an aluminium cylinder block
(radius 3 mm, height 3.045 mm; E = 70 GPa, nu = 0.3 assumed, linear elastic),
frictionless, quarter model (symmetry planes x = 0 and y = 0, the bottom face held in z
only).  Each tool is run twice on the same nodes: the exact Nagata patches (the `ccx`
export, S6 shells) and flat facets (S3 shells on the corner nodes).  Force against depth
is compared with Hertz, F = 4/3 E/(1 - nu^2) sqrt(R) d^1.5, a quarter of it here.

The converter sizes by tolerance, not by element count; on this octant face its meshes
come in steps (6, 15, 28, 45, 66, 91, 120, 153 ... triangles).  The seed's five meshes
(2, 8, 12, 24, 30 elements, l/r = 1, 0.518, 0.384, 0.262, 0.248) covered a smaller part of
the sphere, so they are matched here by their l/r, the quantity the sphere study sizes by:
TOOLS maps each seed mesh to the normal tolerance whose mesh has the nearest largest edge
l/r.  The block is a structured hexahedral mesh (C3D8I; numpy, O-grid: a square core under the contact,
a graded ring out to the cylinder, layers graded in depth), node-to-surface contact with
the block's top nodes as slaves, linear pressure-overclosure penalty.  The force is the
total z reaction of the block's bottom nodes; the depth the tool reference node's z
displacement, both from the .dat file, at every increment.

Hertz is a half-space solution; the seed's block (3 mm radius, 3.045 mm high, a/h = 0.15)
is measurably stiffer (layer_factor: a layer that thick on a frictionless base takes 12 %
more force at 0.04 mm), so the full run also presses mesh 5 into a large block (30 mm by
30 mm, same mesh under the contact) that stands in for the half-space, and measures every
tool's error also against the finest Nagata tool on the seed's block (REFERENCE), the way
the seed compared its tool models with a reference model.

--quick runs mesh 5 on the large block only, as Nagata and as flat facets (what
tests/integration/test_indentation.py runs; about 3 minutes on a loaded 2-core machine).
Writes DIR/indentation.csv (tool,model,elements,depth_mm,force_N; quarter-model force),
DIR/indentation.md, DIR/indentation.png, DIR/indentation.json (meshes, times, iterations).
"""
import argparse
import csv
import json
import math
import os
import re
import shutil
import sys
import tempfile
import time

import numpy as np

from _paths import ROOT
from ccx_tools import ccx_version, flat_ccx_text, id_lines, run_ccx, tool_text  # noqa: F401 (flat_ccx_text: kept importable from here)

INDENTER = os.path.join(ROOT, "resources", "samples", "indenter.step")
RADIUS = 5.0            # mm, the indenter sphere
DEPTH = 0.04            # mm, final indentation depth
BLOCK_RADIUS = 3.0      # mm
BLOCK_HEIGHT = 3.045    # mm
E_BLOCK = 70000.0       # MPa, aluminium (assumed: the seed gives no value)
NU_BLOCK = 0.3
# seed mesh: (seed elements, seed l/r, normal tolerance in degrees of the nearest mesh by l/r)
TOOLS = {
    "mesh1": (2, 1.0, 8.0),
    "mesh2": (8, 0.518, 0.8),
    "mesh3": (12, 0.384, 0.3),
    "mesh4": (24, 0.262, 0.1),
    "mesh5": (30, 0.248, 0.08),
}
# the blocks: the seed's, and a large one standing in for Hertz's half-space
BLOCKS = {"seed": {"radius": BLOCK_RADIUS, "height": BLOCK_HEIGHT, "ratio": 1.4},
          "large": {"radius": 30.0, "height": 30.0, "ratio": 1.7}}
BOTH = ("nagata", "flat")
# (tool, block, models); a tool named "<seed mesh>/<block>" is that mesh on another block
FULL_RUNS = [(name, "seed", BOTH) for name in ("mesh1", "mesh2", "mesh3", "mesh4", "mesh5")] + [
    ("mesh5/large", "large", BOTH)]
# the FE reference on the seed's block: the finest Nagata tool (a 378-element tool at
# 0.02 deg stopped at 0.023 mm in ccx, "too many cutbacks", bench/NOTES.md)
REFERENCE = ("mesh5", "nagata")
QUICK_RUNS = [("mesh5/large", "large", BOTH)]
INCREMENTS = 5          # equal depth increments up to DEPTH (ccx may cut them back)
# the block's elements: incompatible modes (ccx's C3D8I) take the bending under the contact
# that full-integration C3D8 locks against (C3D8: 3.5 % over Hertz on the large block,
# C3D8I: 2.0 %; a finer core, 0.033 mm, changed the seed block's force by 0.04 %)
BLOCK_ELEMENT = "C3D8I"
CONTACT_RADIUS = math.sqrt(RADIUS * DEPTH)   # Hertz a at the final depth, 0.447 mm


def hertz_quarter(depth):
    """Hertz force of a rigid sphere on an elastic half-space, a quarter of it [N]."""
    e_star = E_BLOCK / (1.0 - NU_BLOCK ** 2)
    return 0.25 * 4.0 / 3.0 * e_star * math.sqrt(RADIUS) * np.asarray(depth, float) ** 1.5


def layer_factor(depth, height, nu=NU_BLOCK):
    """Force of a rigid sphere on an elastic layer of thickness `height` resting on a
    frictionless rigid base, over Hertz's: the series of Dimitriadis et al. (2002, Biophys.
    J. 82, eq. 13, "not bonded"), in chi = sqrt(R d) / height, valid for chi up to about
    one.  The layer is laterally unbounded; the seed's block, with its free side at 3 mm,
    is a little softer.  1.124 for the seed's block at 0.04 mm."""
    chi = np.sqrt(RADIUS * np.asarray(depth, float)) / height
    a = -0.347 * (3.0 - 2.0 * nu) / (1.0 - nu)
    b = 0.056 * (5.0 - 2.0 * nu) / (1.0 - nu)
    pi = math.pi
    return (1.0 - 2.0 * a / pi * chi + 4.0 * a * a / pi ** 2 * chi ** 2
            - 8.0 / pi ** 3 * (a ** 3 + 4.0 * pi ** 2 * b / 15.0) * chi ** 3
            + 16.0 * a / pi ** 4 * (a ** 3 + 3.0 * pi ** 2 * b / 5.0) * chi ** 4)


# ------------------------------------------------------------------ the block mesh
def _graded(first, length, ratio):
    """Cumulative positions 0..1 of steps growing geometrically from `first` to fill `length`."""
    steps = [first]
    while sum(steps) < length:
        steps.append(steps[-1] * ratio)
    s = np.concatenate([[0.0], np.cumsum(steps)])
    return s / s[-1]


def block_mesh(radius=BLOCK_RADIUS, height=BLOCK_HEIGHT, core=0.6, divisions=12, ratio=1.4):
    """Quarter cylinder x, y >= 0, top face z = 0, bottom z = -height, as C3D8.

    O-grid: a `divisions`^2 square core of side `core` (element size core/divisions under
    the contact), a ring of 2*divisions by m quads joining the core's outer edges to the
    arc r = radius with radial steps growing by `ratio`; the layers grow by the same
    ratio from the same size at the top.  Returns (nodes (N, 3), hexes (E, 8) 0-based)."""
    h = core / divisions
    g = np.linspace(0.0, core, divisions + 1)
    X, Y = np.meshgrid(g, g, indexing="ij")
    core_xy = np.column_stack([X.ravel(), Y.ravel()])
    cid = np.arange((divisions + 1) ** 2).reshape(divisions + 1, divisions + 1)
    # the core's outer path (c, 0) -> (c, c) -> (0, c) and the arc it is joined to
    path = np.concatenate([np.column_stack([np.full(divisions + 1, core), g]),
                           np.column_stack([g[::-1][1:], np.full(divisions, core)])])
    path_id = np.concatenate([cid[divisions, :], cid[::-1, divisions][1:]])
    theta = np.linspace(0.0, 0.5 * np.pi, 2 * divisions + 1)
    arc = radius * np.column_stack([np.cos(theta), np.sin(theta)])
    s = _graded(h, radius - core, ratio)[1:]
    ring = path[:, None, :] * (1.0 - s[None, :, None]) + arc[:, None, :] * s[None, :, None]
    xy = np.concatenate([core_xy, ring.reshape(-1, 2)])
    rid = np.empty((2 * divisions + 1, len(s) + 1), dtype=np.int64)
    rid[:, 0] = path_id
    rid[:, 1:] = len(core_xy) + np.arange(ring.shape[0] * ring.shape[1]).reshape(ring.shape[:2])
    quads = np.concatenate([
        np.stack([cid[:-1, :-1], cid[1:, :-1], cid[1:, 1:], cid[:-1, 1:]], -1).reshape(-1, 4),
        np.stack([rid[:-1, :-1], rid[:-1, 1:], rid[1:, 1:], rid[1:, :-1]], -1).reshape(-1, 4)])
    z = -height * _graded(h, height, ratio)
    n2 = len(xy)
    nodes = np.concatenate([np.column_stack([xy, np.full(n2, zz)]) for zz in z])
    layer = np.arange(len(z) - 1)[:, None, None] * n2
    hexes = np.concatenate([quads[None] + layer + n2, quads[None] + layer], axis=2).reshape(-1, 8)
    # C3D8 wants a positive Jacobian: reverse both faces of any element that is mirrored
    x = nodes[hexes]
    vol = np.einsum("ij,ij->i", np.cross(x[:, 1] - x[:, 0], x[:, 3] - x[:, 0]), x[:, 4] - x[:, 0])
    hexes[vol < 0] = hexes[vol < 0][:, [0, 3, 2, 1, 4, 7, 6, 5]]
    return nodes, hexes


# ------------------------------------------------------------------ tools
def convert_tool(normal_deg):
    """The pipeline's indenter model at a normal-error tolerance (radial tolerance off)."""
    from NagataWB.pipeline import Options, convert
    return convert(INDENTER, Options(radial_percent=None, normal_deg=normal_deg)).model


def tool_figures(model):
    """Element count, largest edge l/r, and at the tip (the node nearest the origin) the
    longest edge of its elements (l/r) and their number."""
    conn = model.blocks["tri"]["conn"]
    quads = model.blocks["quad"]["conn"]
    edges = []
    for c in (conn, quads):
        if len(c):
            p = model.nodes[c]
            edges.append(np.linalg.norm(p - np.roll(p, -1, axis=1), axis=-1))
    longest = max(float(e.max()) for e in edges)
    tip = int(np.argmin(np.linalg.norm(model.nodes, axis=1)))
    at_tip = [e[np.any(c == tip, axis=1)] for e, c in zip(edges, [x for x in (conn, quads) if len(x)])]
    tip_edge = max(float(e.max()) for e in at_tip if e.size)
    return {"elements": int(model.patch_count()), "l_over_r": longest / RADIUS,
            "tip_l_over_r": tip_edge / RADIUS, "tip_elements": int(sum(len(e) for e in at_tip))}


# ------------------------------------------------------------------ the job
def job_text(tool_file, nodes, hexes, first_node, first_element, penalty):
    """The ccx job around the tool deck (read by *INCLUDE) and the block."""
    from NagataWB.exporters.abaqus import FE_REAL
    ids = first_node + np.arange(len(nodes))
    tol = 1e-9
    near = np.hypot(nodes[:, 0], nodes[:, 1]) < 2.0 * CONTACT_RADIUS
    # slave: the top faces (S2, nodes 5-8 on the upper z level) of the elements under the
    # contact, so every slave node's spring has its own area
    upper = np.all(np.abs(nodes[hexes[:, 4:], 2]) < tol, axis=1) & np.all(near[hexes], axis=1)
    xyz = "".join("%d, %s, %s, %s\n" % (i, FE_REAL % p[0], FE_REAL % p[1], FE_REAL % p[2])
                  for i, p in zip(ids, nodes))
    elements = "".join("%d, %s\n" % (first_element + k, ", ".join(str(int(v)) for v in first_node + h))
                       for k, h in enumerate(hexes))
    return "".join([
        "*HEADING\nNagata workbench: spherical indentation, quarter model\n",
        "*INCLUDE, INPUT=%s\n" % tool_file,
        "*NODE, NSET=BLOCK_NODES\n", xyz,
        "*ELEMENT, TYPE=%s, ELSET=BLOCK\n" % BLOCK_ELEMENT, elements,
        "*NSET, NSET=XSYM\n", id_lines(ids[np.abs(nodes[:, 0]) < tol]),
        "*NSET, NSET=YSYM\n", id_lines(ids[np.abs(nodes[:, 1]) < tol]),
        "*NSET, NSET=BOTTOM\n", id_lines(ids[np.abs(nodes[:, 2] - nodes[:, 2].min()) < tol]),
        "*ELSET, ELSET=CONTACT_ELEMENTS\n", id_lines(first_element + np.nonzero(upper)[0]),
        "*MATERIAL, NAME=ALUMINIUM\n*ELASTIC\n%s, %s\n" % (FE_REAL % E_BLOCK, FE_REAL % NU_BLOCK),
        "*SOLID SECTION, ELSET=BLOCK, MATERIAL=ALUMINIUM\n",
        "*SURFACE, NAME=BLOCK_TOP, TYPE=ELEMENT\nCONTACT_ELEMENTS, S2\n",
        "*SURFACE INTERACTION, NAME=FRICTIONLESS\n",
        "*SURFACE BEHAVIOR, PRESSURE-OVERCLOSURE=LINEAR\n%s, 3.0, 0.0\n" % (FE_REAL % penalty),
        "*CONTACT PAIR, INTERACTION=FRICTIONLESS, TYPE=NODE TO SURFACE\nBLOCK_TOP, TOOL_SURFACE\n",
        "*BOUNDARY\nXSYM, 1\nYSYM, 2\nBOTTOM, 3\nTOOL_ROT, 1, 3\nTOOL_REF, 1, 2\n",
        "*STEP, INC=100\n*STATIC\n%g, 1.0, 1e-4, %g\n" % (1.0 / INCREMENTS, 1.0 / INCREMENTS),
        # the residuals stall near 1 % of the mean force (node-to-surface on the curved
        # master); ccx accepts 2 % after 8 iterations anyway: accept it at once.  Slave
        # nodes sliding (frictionless) across patch edges keep the displacement correction
        # above ccx's 1 % at residuals of 0.1 %: the force is judged by the residual only
        "*CONTROLS, PARAMETERS=FIELD\n0.02, 1.0\n",
        "*BOUNDARY\nTOOL_REF, 3, 3, %s\n" % (FE_REAL % -DEPTH),
        "*NODE PRINT, NSET=BOTTOM, TOTALS=ONLY\nRF\n",
        "*NODE PRINT, NSET=TOOL_REF\nU\n",
        "*END STEP\n"])


_BLOCK = re.compile(r"^\s*(total force|displacements) \(\S+\) for set (\S+) and time\s+(\S+)", re.M)
_FLOAT = r"[-+]?\d\.\d+E[-+]\d+"


def read_dat(path):
    """{time: (depth_mm, force_N)} from the .dat file: TOOL_REF's -u_z and the block
    bottom's total z reaction (the contact force; the x, y reactions vanish by symmetry)."""
    text = open(path).read()
    force, depth = {}, {}
    for m in _BLOCK.finditer(text):
        t = float(m.group(3))
        rest = text[m.end():m.end() + 400]
        if m.group(1) == "total force" and m.group(2) == "BOTTOM":
            vals = re.search(r"\n\s*(" + _FLOAT + r")\s+(" + _FLOAT + r")\s+(" + _FLOAT + ")", rest)
            force[t] = float(vals.group(3))
        elif m.group(1) == "displacements" and m.group(2) == "TOOL_REF":
            vals = re.search(r"\n\s*\d+\s+(" + _FLOAT + r")\s+(" + _FLOAT + r")\s+(" + _FLOAT + ")", rest)
            depth[t] = -float(vals.group(3))
    return {t: (depth[t], force[t]) for t in sorted(force) if t in depth}


def run_case(workdir, name, model, flat, block, penalty, thickness):
    """Write the tool deck and the job, run ccx, return (rows [(depth, force)], seconds, log)."""
    os.makedirs(workdir, exist_ok=True)
    tool_file = name + ".tool.inp"
    with open(os.path.join(workdir, tool_file), "w") as fh:
        fh.write(tool_text(model, flat, thickness))
    # block nodes and elements after the tool's, from a round number (ccx 2.20 read
    # blocks numbered from 1001 beside a small tool; 100001 segfaulted)
    first = 1001 if len(model.nodes) * 4 < 1000 else 10 ** int(math.ceil(math.log10(len(model.nodes) * 4))) + 1
    with open(os.path.join(workdir, name + ".inp"), "w") as fh:
        fh.write(job_text(tool_file, block[0], block[1], first, first, penalty))
    dat, stats = run_ccx(workdir, name)
    rows = read_dat(dat)
    return [v for _, v in sorted(rows.items())], {k: stats[k] for k in ("seconds", "cpu_seconds", "iterations")}


# ------------------------------------------------------------------ report
def _error(force, depth, reference=None):
    ref = float(hertz_quarter(depth)) if reference is None else reference
    return 100.0 * (force / ref - 1.0)


def _reference(doc):
    return doc["tools"].get(REFERENCE[0], {}).get("runs", {}).get(REFERENCE[1])


def write_csv(path, rows):
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["tool", "model", "elements", "depth_mm", "force_N"])
        for r in rows:
            w.writerow([r["tool"], r["model"], r["elements"], "%.6g" % r["depth_mm"], "%.6g" % r["force_N"]])


def markdown(doc):
    seed_block = BLOCKS["seed"]
    L = ["Spherical indentation in CalculiX %s: rigid sphere R = %g mm pressed %g mm into an aluminium "
         "cylinder block (E = %g MPa, nu = %g: assumed values), frictionless, quarter model, node-to-surface "
         "contact with a linear penalty of %g MPa/mm, tool shells %g mm thick." % (
             doc["ccx"], RADIUS, DEPTH, E_BLOCK, NU_BLOCK, doc["penalty_MPa_per_mm"], doc["tool_thickness_mm"]),
         "Hertz (quarter model) at %g mm: %.2f N." % (DEPTH, float(hertz_quarter(DEPTH))), ""]
    for key, b in doc["blocks"].items():
        L.append("- block `%s`: radius %g mm, height %g mm, %d %s elements, %d nodes, %.3f mm under the contact"
                 % (key, b["radius"], b["height"], b["elements"], b.get("element", "C3D8"), b["nodes"], b["h"]))
    ref = _reference(doc)
    seed_rows = [(n, t) for n, t in doc["tools"].items() if t["block"] == "seed"]
    if seed_rows:
        L += ["", "Seed block (radius %g mm, height %g mm), force at %g mm; errors against Hertz and against the "
              "reference (the finest Nagata tool, %s, on the same block):" % (
                  seed_block["radius"], seed_block["height"], DEPTH, REFERENCE[0]), "",
              "| tool | seed mesh: elements, l/r | normal tol ° | elements | max l/r | tip edge l/r "
              "| Nagata F N | vs Hertz % | vs layer % | vs reference % | flat F N | vs Hertz % | vs layer % "
              "| vs reference % | ccx s (Nagata, flat) |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for name, t in seed_rows:
            cells = []
            for model in ("nagata", "flat"):
                r = t["runs"].get(model)
                if r is None:
                    cells += ["-"] * 4
                    continue
                f, d = r["force_N"][-1], r["depth_mm"][-1]
                layer = float(hertz_quarter(d) * layer_factor(d, seed_block["height"]))
                cells += ["%.2f" % f, "%+.1f" % _error(f, d), "%+.1f" % _error(f, d, layer),
                          "%+.2f" % _error(f, d, ref["force_N"][-1]) if ref else "-"]
            secs = ", ".join("%.0f" % t["runs"][m]["seconds"] if m in t["runs"] else "-" for m in ("nagata", "flat"))
            seed = "%d, %.3f" % (t["seed_elements"], t["seed_l_over_r"]) if t["seed_elements"] else "-"
            L.append("| %s | %s | %g | %d | %.3f | %.3f | %s | %s |" % (
                name, seed, t["normal_deg"], t["elements"], t["l_over_r"], t["tip_l_over_r"],
                " | ".join(cells), secs))
    other = [(n, t) for n, t in doc["tools"].items() if t["block"] != "seed"]
    if other:
        L += ["", "Large block (half-space check of the set-up against Hertz):", "",
              "| tool | block | elements | model | F at %g mm N | vs Hertz %% | ccx s |" % DEPTH, "|---|---|---|---|---|---|---|"]
        for name, t in other:
            for model, r in t["runs"].items():
                L.append("| %s | %s | %d | %s | %.2f | %+.1f | %.0f |" % (
                    name, t["block"], t["elements"], model, r["force_N"][-1],
                    _error(r["force_N"][-1], r["depth_mm"][-1]), r["seconds"]))
    L += ["", "vs layer: against Hertz times layer_factor, the force on a laterally unbounded layer of the "
          "block's height on a frictionless base (Dimitriadis et al. 2002; %.3f for the seed block at %g mm): "
          "the part of the departure from Hertz that is the block's thickness, not the tool." % (
              float(layer_factor(DEPTH, seed_block["height"])), DEPTH)]
    L += ["", "Force against depth (N, quarter model; error against Hertz in brackets):", ""]
    for name, t in doc["tools"].items():
        for model, r in t["runs"].items():
            L.append("- %s %s (%s block): " % (name, model, t["block"]) + ", ".join(
                "%.3g mm %.2f (%+.1f %%)" % (d, f, _error(f, d)) for d, f in zip(r["depth_mm"], r["force_N"])))
    L += ["", "Total %.0f s wall (%s run; the machine is shared, ccx ran under nice)." % (
        doc["seconds"], "quick" if doc["quick"] else "full")]
    return "\n".join(L) + "\n"


def plot(doc, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.6))
    d = np.linspace(0.0, DEPTH, 100)
    axes[0].plot(d, hertz_quarter(d), "k-", lw=1.5, label="Hertz (quarter)")
    axes[0].plot(d, hertz_quarter(d) * layer_factor(d, BLOCKS["seed"]["height"]), "k:", lw=1.2,
                 label="Hertz x layer factor (seed block's height)")
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for k, (name, t) in enumerate(doc["tools"].items()):
        for model, style in (("nagata", "o-"), ("flat", "s--")):
            r = t["runs"].get(model)
            if r is not None:
                axes[0].plot(r["depth_mm"], r["force_N"], style, color=colours[k % len(colours)], ms=3, lw=1,
                             label="%s %s (%d el., %s block)" % (name, model, t["elements"], t["block"]))
    axes[0].set_xlabel("depth [mm]")
    axes[0].set_ylabel("force, quarter model [N]")
    axes[0].grid(True, alpha=0.3)
    axes[0].legend(fontsize=6)
    ref = _reference(doc)
    for model, style in (("nagata", "o-"), ("flat", "s--")):
        pts = sorted((t["elements"], r["force_N"][-1], r["depth_mm"][-1]) for n, t in doc["tools"].items()
                     if t["block"] == "seed" for m, r in t["runs"].items() if m == model)
        if pts:
            x = [p[0] for p in pts]
            axes[1].semilogx(x, [_error(p[1], p[2]) for p in pts], style, label="%s against Hertz" % model)
            if ref:
                axes[1].semilogx(x, [_error(p[1], p[2], ref["force_N"][-1]) for p in pts], style, alpha=0.5,
                                 label="%s against the reference tool" % model)
    axes[1].axhline(0.0, color="k", lw=0.8)
    axes[1].set_xlabel("tool elements (octant)")
    axes[1].set_ylabel("force error at %g mm [%%] (seed block)" % DEPTH)
    axes[1].grid(True, which="both", alpha=0.3)
    if axes[1].get_legend_handles_labels()[0]:
        axes[1].legend(fontsize=7)
    else:   # the quick run has no seed-block tools
        axes[1].text(0.5, 0.5, "seed block not run (--quick)", ha="center", transform=axes[1].transAxes)
    fig.suptitle("Spherical indentation in CalculiX: Nagata (S6) and flat (S3) tools, R = 5 mm, d = 0.04 mm", y=0.99)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, help="output folder")
    ap.add_argument("--quick", action="store_true", help="mesh5 on the large block only, Nagata and flat")
    ap.add_argument("--keep", help="keep the ccx jobs in this folder (default: a temporary one)")
    ap.add_argument("--penalty", type=float, default=1e7, help="contact stiffness, MPa/mm (default 1e7)")
    ap.add_argument("--thickness", type=float, default=0.05, help="rigid shell thickness, mm (default 0.05)")
    ap.add_argument("--rewrite", action="store_true",
                    help="rebuild indentation.md and .png from DIR/indentation.json, running nothing")
    args = ap.parse_args(argv)
    if args.rewrite:
        with open(os.path.join(args.out, "indentation.json")) as fh:
            doc = json.load(fh)
        return _write_reports(doc, args.out)
    if shutil.which("ccx") is None:
        print("indentation: ccx (CalculiX) is not installed", file=sys.stderr)
        return 2
    os.makedirs(args.out, exist_ok=True)
    t_start = time.perf_counter()
    runs = QUICK_RUNS if args.quick else FULL_RUNS
    blocks = {key: block_mesh(**BLOCKS[key]) for key in sorted({r[1] for r in runs})}
    work = args.keep or tempfile.mkdtemp(prefix="indentation-")
    doc = {"ccx": ccx_version(), "quick": bool(args.quick), "penalty_MPa_per_mm": args.penalty,
           "tool_thickness_mm": args.thickness, "tools": {},
           "blocks": {k: dict(BLOCKS[k], nodes=len(b[0]), elements=len(b[1]), h=0.6 / 12, element=BLOCK_ELEMENT)
                      for k, b in blocks.items()}}
    rows, models = [], {}
    try:
        for name, block_key, models_run in runs:
            seed_elements, seed_lr, normal = TOOLS[name.split("/")[0]]
            if normal not in models:
                models[normal] = convert_tool(normal)
            model = models[normal]
            t = dict(tool_figures(model), seed_elements=seed_elements, seed_l_over_r=seed_lr,
                     normal_deg=normal, block=block_key, runs={})
            doc["tools"][name] = t
            for kind in models_run:
                result, stats = run_case(work, "%s_%s" % (name.replace("/", "_"), kind), model, kind == "flat",
                                         blocks[block_key], args.penalty, args.thickness)
                t["runs"][kind] = {"depth_mm": [r[0] for r in result], "force_N": [r[1] for r in result], **stats}
                print("%s %s (%s block): %d elements, F(%.3g mm) = %.2f N (Hertz %.2f N), %.0f s (cpu %.0f s), "
                      "%d iterations" % (name, kind, block_key, t["elements"], result[-1][0], result[-1][1],
                                         float(hertz_quarter(result[-1][0])), stats["seconds"],
                                         stats["cpu_seconds"], stats["iterations"]), flush=True)
                rows += [{"tool": name, "model": kind, "elements": t["elements"], "depth_mm": d, "force_N": f}
                         for d, f in result]
    finally:
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)
    doc["seconds"] = time.perf_counter() - t_start
    write_csv(os.path.join(args.out, "indentation.csv"), rows)
    with open(os.path.join(args.out, "indentation.json"), "w") as fh:
        json.dump(doc, fh, indent=1)
    print("indentation: %.0f s, %s" % (doc["seconds"], os.path.join(args.out, "indentation.csv")), flush=True)
    return _write_reports(doc, args.out)


def _write_reports(doc, out):
    with open(os.path.join(out, "indentation.md"), "w") as fh:
        fh.write(markdown(doc))
    plot(doc, os.path.join(out, "indentation.png"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
