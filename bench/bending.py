# SPDX-License-Identifier: LGPL-2.1-or-later
"""The seed's NUMISHEET 2002 unconstrained cylindrical bending and springback (SEED.md
section 5, item 2) run for real in CalculiX with tools written by our converter.

    /usr/bin/python3 bench/bending.py [--quick] --out DIR

Tools: resources/samples/bending_punch.step (nose R1 = 23.5 mm, flank) and
bending_die.step (cavity R2 = 25 mm, shoulder R3 = 4 mm, face; H = 29 mm), quarter models
(x >= 0, 0 <= y <= 20 mm), converted by the pipeline at the normal tolerance that gives n
quads per 90 deg on every cylinder (n = 2, 3, 4: the seed's meshes 1 to 3, and finer ones
for the reference), and written as the `ccx` deck (exact S8R patches) or as flat S4
facets on the same nodes.

Sheet: HSS, 1 mm thick, half span x in [0, 60] (symmetry at x = 0), as a plane-strain
slice: one C3D8I element across the width (y), every node held in y (both faces of the
slice, so eps_yy = 0), the slice in the middle of the tools' width.  E = 222170 MPa,
nu = 0.3, Swift hardening sigma = K (eps0 + eps_p)^n as a *PLASTIC table, von Mises
(ccx 2.20's *PLASTIC is isotropic J2 only: the seed's Hill'48 has no built-in counterpart).
NLGEOM.  Contact: node-to-surface, the sheet's element faces (top against the punch,
bottom against the die) as slaves, linear penalty, Coulomb friction 0.1482 with a stick
slope.  The tools are driven node by node (every node of a tool given the same
translation; rotations free on the S8R, held on the S4 shells), not as ccx rigid bodies
(see job_text).

Step 1 drives the punch down 28.5 mm, the die held.  Step 2 lets the sheet spring back:
it is held in z at its centre, the punch rises and the die moves out and down, so the
contact opens gradually (springback_steps says why not at once); step 3 removes the
contact pairs.  The punch force is the total z reaction of the punch's nodes at every
increment (.dat).  The opening angle is measured on the top surface's profile at the end
of steps 1 and 3 (see opening_angle).

Writes DIR/bending.csv (tool,per90,angle_before_deg,angle_after_deg,max_force_N,seconds,
then measured extras), DIR/bending_force.csv (force against stroke), DIR/bending.png,
DIR/bending.json, DIR/bending.md.
--quick: mesh 3 (4 per 90 deg) as Nagata and flat on a coarse sheet.
"""
import argparse
import csv
import json
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

from _paths import ROOT
from NagataWB.exporters.common import FE_REAL as FE_REAL_
from ccx_tools import ccx_version, id_lines, renamed, run_ccx, tool_text

PUNCH = os.path.join(ROOT, "resources", "samples", "bending_punch.step")
DIE = os.path.join(ROOT, "resources", "samples", "bending_die.step")
R1, R2, R3, H = 23.5, 25.0, 4.0, 29.0      # mm, for the record: the STEP files carry them
STROKE = 28.5                               # mm
RETRACT = 10.0                              # mm, the tools' way out for springback
HALF_SPAN, THICKNESS = 60.0, 1.0           # mm, half of the 120 mm sheet
SLICE_Y = 10.0                              # mm, the slice's centre in y (tools span 0..20)
E_SHEET, NU_SHEET = 222170.0, 0.3           # MPa
SWIFT = (645.24, 0.0102, 0.25177)           # K MPa, eps0, n
FRICTION = 0.1482
SEED = {"angle_before_deg": 20.7, "angle_after_deg": 36.6, "spread_percent": 4.8}
# the seed's Table 4: maximum radial error (mm) and normal error (deg) on R1, R2, R3
SEED_TABLE4 = {2: ((0.07866, 0.08318, 0.01208), (0.73661, 0.73324, 0.68155)),
               3: ((0.01598, 0.01689, 0.00245), (0.22229, 0.22124, 0.20517)),
               4: ((0.00504, 0.00533, 0.00077), (0.09342, 0.09297, 0.08615))}
# sheets: elements along x (uniform), elements through the thickness
SHEETS = {"coarse": {"dx": 1.0, "layers": 3}, "fine": {"dx": 0.5, "layers": 4}}
REFERENCE_PER90 = 16        # the reference tool; REFERENCE_CHECK, finer, shows it converged
REFERENCE_CHECK = 24
# the fine sheet carries the main table; the coarse one repeats the seed's meshes (and the
# flat twins, which ccx may not finish on the fine sheet) and the reference
FULL_RUNS = ([("nagata", n, "fine") for n in (2, 3, 4)]
             + [("reference", REFERENCE_PER90, "fine"), ("reference", REFERENCE_CHECK, "fine")]
             + [("flat", n, "fine") for n in (2, 3, 4)]
             + [("nagata", n, "coarse") for n in (2, 3, 4)] + [("flat", n, "coarse") for n in (2, 3, 4)]
             + [("reference", REFERENCE_PER90, "coarse"), ("reference", REFERENCE_PER90, "fine", "hill_plane_strain")])
QUICK_RUNS = [("nagata", 4), ("flat", 4)]
# set-up variants (option overrides) for runs that test a difference from the seed;
# a run is (tool, per90[, sheet[, variant]])
# hill_plane_strain: von Mises with K scaled so that its plane-strain flow stress along x
# (eps_yy = 0, sigma_zz = 0) is Hill'48's with the seed's F, G, H (x the rolling direction,
# assumed; G + H = 1): sigma_x / sigma_bar = 1 / sqrt(G + F H / (F + H)), 1.3181 against
# von Mises's 1 / sqrt(3/4) = 1.1547
HILL = {"F": 0.25397, "G": 0.39683, "H": 0.60318, "N": 1.68946}
HILL_PLANE_STRAIN = math.sqrt(0.75 / (HILL["G"] + HILL["F"] * HILL["H"] / (HILL["F"] + HILL["H"])))
VARIANTS = {"hill_plane_strain": {"k_scale": HILL_PLANE_STRAIN}}
FLANGE_FIT = 8.0            # mm of the top profile, from the free end, fitted by a line


def swift(eps_p):
    k, e0, n = SWIFT
    return k * (e0 + np.asarray(eps_p, float)) ** n


# ------------------------------------------------------------------ tools
def normal_tolerance(per90):
    """The normal tolerance whose mesh has `per90` quads per 90 deg on a cylinder: halfway
    (geometrically) between the Nagata circle's normal errors of per90 and per90 - 1."""
    from core.rules import circle_normal_deg
    a = math.radians(45.0) / np.array([per90, per90 - 1])
    hi, lo = circle_normal_deg(a)
    return float(math.sqrt(hi * lo))


def convert_tools(per90):
    """{punch, die: (model, report)} at the tolerance of per90 quads per 90 deg."""
    from NagataWB.pipeline import Options, convert
    tol = normal_tolerance(per90)
    out = {}
    for key, path in (("punch", PUNCH), ("die", DIE)):
        r = convert(path, Options(radial_percent=None, normal_deg=tol))
        counts = [f["counts"]["circumferential"] for f in r.report["faces"] if f["type"] == "cylinder"]
        if any(c != per90 for c in counts):
            raise RuntimeError("%s at %.4g deg: %s quads per 90 deg, not %d" % (key, tol, counts, per90))
        out[key] = (r.model, r.report)
    return out


def tool_errors(tools):
    """The converter's measured maxima per cylinder (R1, R2, R3): radial error in mm and
    percent of the radius, normal error in deg; from its report."""
    rows = {}
    for key in ("punch", "die"):
        for f in tools[key][1]["faces"]:
            if f["type"] != "cylinder":
                continue
            r = f["params"]["radius"]
            name = {R1: "R1", R2: "R2", R3: "R3"}[min((R1, R2, R3), key=lambda x: abs(x - r))]
            m = f["measured"]
            rows[name] = {"radial_percent": m["max_radial_percent"], "radial_mm": m["max_radial_percent"] * r / 100.0,
                          "normal_deg": m["max_normal_deg"]}
    return rows


# ------------------------------------------------------------------ the sheet
def sheet_mesh(dx, layers, width=None):
    """Half sheet x in [0, HALF_SPAN], z in [0, THICKNESS], one element across y in
    [SLICE_Y - w/2, SLICE_Y + w/2] (w = dx unless given).  Returns (nodes (N, 3), hexes
    (E, 8) 0-based, grid index (i, j, k) -> node)."""
    w = dx if width is None else width
    nx = int(round(HALF_SPAN / dx))
    x = np.linspace(0.0, HALF_SPAN, nx + 1)
    y = SLICE_Y + np.array([-0.5, 0.5]) * w
    z = np.linspace(0.0, THICKNESS, layers + 1)
    X, Y, Z = np.meshgrid(x, y, z, indexing="ij")
    nodes = np.column_stack([X.ravel(), Y.ravel(), Z.ravel()])
    idx = np.arange(len(nodes)).reshape(nx + 1, 2, layers + 1)
    i, k = np.meshgrid(np.arange(nx), np.arange(layers), indexing="ij")
    # nodes 1-4 on the lower z level counter-clockwise seen from +z (face S1 the bottom,
    # S2 the top): a positive Jacobian
    hexes = np.stack([idx[i, 0, k], idx[i + 1, 0, k], idx[i + 1, 1, k], idx[i, 1, k],
                      idx[i, 0, k + 1], idx[i + 1, 0, k + 1], idx[i + 1, 1, k + 1], idx[i, 1, k + 1]],
                     axis=-1).reshape(-1, 8)
    return nodes, hexes, idx


def plastic_table(points=40):
    eps = np.concatenate([[0.0], np.geomspace(1e-5, 1.0, points - 1)])
    return eps, swift(eps)


# ------------------------------------------------------------------ the job
def _max_ids(text):
    """Highest node and element numbers in a ccx deck."""
    nodes, elements, block = [0], [0], None
    for line in text.splitlines():
        if line.startswith("*"):
            head = line.upper()
            block = "n" if head.startswith("*NODE") and not head.startswith("*NODE PRINT") else (
                "e" if head.startswith("*ELEMENT") else None)
            continue
        if block and line.strip() and not line.startswith("**"):
            (nodes if block == "n" else elements).append(int(line.split(",", 1)[0]))
    return max(nodes), max(elements)


def job_text(punch_file, die_file, sheet, first_node, first_element, opts):
    from NagataWB.exporters.abaqus import FE_REAL
    nodes, hexes, idx = sheet
    ids = first_node + np.arange(len(nodes))
    eids = first_element + np.arange(len(hexes))
    layers = idx.shape[2] - 1
    top_el = eids[(np.arange(len(hexes)) % layers) == layers - 1]
    bottom_el = eids[(np.arange(len(hexes)) % layers) == 0]
    xyz = "".join("%d, %s, %s, %s\n" % (i, FE_REAL % p[0], FE_REAL % p[1], FE_REAL % p[2])
                  for i, p in zip(ids, nodes))
    elements = "".join("%d, %s\n" % (e, ", ".join(str(int(v)) for v in first_node + h))
                       for e, h in zip(eids, hexes))
    eps, sig = plastic_table()
    plastic = "".join("%s, %s\n" % (FE_REAL % s, FE_REAL % e) for e, s in zip(eps, sig * opts["k_scale"]))
    top_nodes = ids[idx[:, 0, -1]]
    centre = ids[idx[0, :, 0]]
    pairs = "SHEET_TOP, PUNCH_TOOL_SURFACE\nSHEET_BOTTOM, DIE_TOOL_SURFACE\n"
    inc = opts["increment"]
    return "".join([
        "*HEADING\nNagata workbench: NUMISHEET 2002 unconstrained cylindrical bending, plane-strain slice\n",
        "*INCLUDE, INPUT=%s\n*INCLUDE, INPUT=%s\n" % (punch_file, die_file),
        "*NODE, NSET=SHEET_NODES\n", xyz,
        "*ELEMENT, TYPE=C3D8I, ELSET=SHEET\n", elements,
        "*NSET, NSET=XSYM\n", id_lines(ids[np.abs(nodes[:, 0]) < 1e-9]),
        "*NSET, NSET=TOP_PROFILE\n", id_lines(top_nodes),
        "*NSET, NSET=CENTRE\n", id_lines(centre),
        "*NSET, NSET=PUNCH_FIRST\n1\n",
        "*ELSET, ELSET=TOP_LAYER\n", id_lines(top_el),
        "*ELSET, ELSET=BOTTOM_LAYER\n", id_lines(bottom_el),
        "*MATERIAL, NAME=HSS\n*ELASTIC\n%s, %s\n*PLASTIC\n%s" % (FE_REAL % E_SHEET, FE_REAL % NU_SHEET, plastic),
        "*SOLID SECTION, ELSET=SHEET, MATERIAL=HSS\n",
        "*SURFACE, NAME=SHEET_TOP, TYPE=ELEMENT\nTOP_LAYER, S2\n",
        "*SURFACE, NAME=SHEET_BOTTOM, TYPE=ELEMENT\nBOTTOM_LAYER, S1\n",
        "*SURFACE INTERACTION, NAME=TOOLS\n",
        "*SURFACE BEHAVIOR, PRESSURE-OVERCLOSURE=LINEAR\n%s, 3.0, 0.0\n" % (FE_REAL % opts["penalty"]),
        # (ccx refuses a zero coefficient: frictionless is no *FRICTION card)
        "*FRICTION\n%s, %s\n" % (FE_REAL % opts["friction"], FE_REAL % opts["stick_slope"])
        if opts["friction"] > 0 else "",
        "*CONTACT PAIR, INTERACTION=TOOLS, TYPE=%s\nSHEET_TOP, PUNCH_TOOL_SURFACE\n" % opts["contact"],
        "*CONTACT PAIR, INTERACTION=TOOLS, TYPE=%s\nSHEET_BOTTOM, DIE_TOOL_SURFACE\n" % opts["contact"],
        # plane strain: every sheet node held in y (both faces of the one-element slice)
        # the tools: every node driven (a rigid translation), not *RIGID BODY: with the
        # rigid bodies' nonlinear MPCs on the expanded shells the residual stayed at the
        # tool nodes (100s of times the mean force) and every increment was cut back.
        # Rotations: with the rotations of the curved S8R shells held too, the punch's total
        # reaction came out 2.75 times the die's (6.10 N against 2.22 N at 1.4 mm; the
        # flat S4 tools balanced, 2.24 N); with them free both were 2.218 N.  Free
        # rotations on the S4 tools stalled the first increment (residual at the die's
        # nodes): the flat tools keep them held
        "*BOUNDARY\nXSYM, 1\nSHEET_NODES, 2\nPUNCH_TOOL_NODES, 1, 2\nDIE_TOOL_NODES, 1, 3\n",
        "PUNCH_TOOL_NODES, 4, 6\nDIE_TOOL_NODES, 4, 6\n" if opts.get("hold_rotations") else "",
        "*STEP, NLGEOM, INC=100000\n*STATIC\n%g, 1.0, 1e-7, %g\n" % (inc, opts["max_increment"]),
        opts.get("controls") or "",
        "*BOUNDARY\nPUNCH_TOOL_NODES, 3, 3, %s\n" % (FE_REAL % -STROKE),
        "*NODE PRINT, NSET=PUNCH_TOOL_NODES, TOTALS=ONLY\nRF\n",
        "*NODE PRINT, NSET=PUNCH_FIRST\nU\n",
        "*NODE PRINT, NSET=TOP_PROFILE\nU\n",
        "*END STEP\n",
        springback_steps(pairs, opts.get("release", "retract"))])


def springback_steps(pairs, release):
    """Steps 2 and 3: the sheet set free of the tools, held in z at its centre only.
    One pair per *MODEL CHANGE card: ccx 2.20 ignored a second line ("card image cannot
    be interpreted")."""
    remove = "".join("*MODEL CHANGE, TYPE=CONTACT PAIR, REMOVE\n%s\n" % p for p in pairs.splitlines())
    prints = "*NODE PRINT, NSET=PUNCH_TOOL_NODES, TOTALS=ONLY\nRF\n*NODE PRINT, NSET=TOP_PROFILE\nU\n"
    if release == "retract":
        # Removing the loaded contact at once ("instant") diverged on the fine sheet (a
        # first correction of 4 mm, then a blow-up, whatever the increment); freezing the
        # sheet, removing the contact and then dropping the supports did the same (ccx did
        # not ramp the released reactions down).  So the tools let go gradually: the punch
        # rises RETRACT mm, the die moves RETRACT mm out (+x; its mirror half -x) and down,
        # away from the sheet everywhere, and the contact opens as the sheet springs back;
        # step 3 removes the open contact pairs
        return "".join([
            "*STEP, NLGEOM, INC=100000\n*STATIC\n0.01, 1.0, 1e-7, 0.05\n",
            "*BOUNDARY, FIXED\nCENTRE, 3, 3\n",
            "*BOUNDARY\nPUNCH_TOOL_NODES, 3, 3, %s\n" % (FE_REAL_ % (RETRACT - STROKE)),
            "DIE_TOOL_NODES, 1, 1, %s\nDIE_TOOL_NODES, 3, 3, %s\n" % (FE_REAL_ % RETRACT, FE_REAL_ % -RETRACT),
            prints, "*END STEP\n",
            "*STEP, NLGEOM, INC=1000\n*STATIC\n0.25, 1.0, 1e-6, 1.0\n", remove, prints, "*END STEP\n"])
    # "instant": the contact removed at once
    return "".join(["*STEP, NLGEOM, INC=1000\n*STATIC\n0.1, 1.0, 1e-6, 0.25\n", remove,
                    "*BOUNDARY, FIXED\nCENTRE, 3, 3\n", prints, "*END STEP\n",
                    "*STEP, NLGEOM, INC=10\n*STATIC\n1.0, 1.0, 1e-6, 1.0\n", prints, "*END STEP\n"])


_HEAD = re.compile(r"^\s*(total force|forces|displacements) \(\S+\) for set (\S+) and time\s+(\S+)", re.M)
_ROW = re.compile(r"^\s*(\d+)\s+(\S+)\s+(\S+)\s+(\S+)\s*$", re.M)
_TOTAL = re.compile(r"^\s*(\S+)\s+(\S+)\s+(\S+)\s*$", re.M)


def read_dat(path):
    """{(kind, set): {time: {node: (3,) array}}} from the .dat file."""
    text = open(path).read()
    heads = list(_HEAD.finditer(text))
    out = {}
    for h, nxt in zip(heads, heads[1:] + [None]):
        body = text[h.end():nxt.start() if nxt else len(text)]
        if h.group(1) == "total force":
            m = _TOTAL.search(body)
            rows = {0: np.array([float(m.group(k)) for k in (1, 2, 3)])}
        else:
            rows = {int(m.group(1)): np.array([float(m.group(k)) for k in (2, 3, 4)]) for m in _ROW.finditer(body)}
        out.setdefault((h.group(1), h.group(2)), {})[float(h.group(3))] = rows
    return out


def opening_angle(points, fit=FLANGE_FIT):
    """Opening angle of the sheet, deg, from its top profile (x, z) of the half model,
    ordered from the centre to the free end: the angle between the two flanges of the
    whole sheet, twice the angle a line fitted to the last `fit` mm of the profile (along
    its length) makes with the vertical, the symmetry plane.  Also returns that half angle
    and the largest distance of the fitted points from the line (straightness)."""
    p = np.asarray(points, float)
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    q = p[s >= s[-1] - fit - 1e-9]
    c = q.mean(axis=0)
    _, _, vt = np.linalg.svd(q - c)
    d = vt[0] * np.sign(vt[0] @ (q[-1] - q[0]))
    half = math.degrees(math.atan2(abs(d[0]), d[1]))   # from +z (the flange rises)
    resid = float(np.abs((q - c) @ np.array([-d[1], d[0]])).max())
    return 2.0 * half, half, resid


def run_case(workdir, name, tools, flat, sheet, opts):
    """Write the two tool decks and the job, run ccx; returns the measured results."""
    os.makedirs(workdir, exist_ok=True)
    opts = dict(opts, hold_rotations=flat)
    punch = renamed(tool_text(tools["punch"][0], flat, opts["tool_thickness"]), "PUNCH")
    n_p, e_p = _max_ids(punch)
    die = renamed(tool_text(tools["die"][0], flat, opts["tool_thickness"], n_p + 1, e_p + 1), "DIE")
    # the tools are driven node by node, not as rigid bodies (see job_text)
    punch, die = (re.sub(r"^\*RIGID BODY.*\n", "", t, flags=re.M) for t in (punch, die))
    n_d, e_d = _max_ids(die)
    files = {}
    for key, text in (("punch", punch), ("die", die)):
        files[key] = "%s.%s.inp" % (name, key)
        with open(os.path.join(workdir, files[key]), "w") as fh:
            fh.write(text)
    # the sheet after the tools from a round number (ccx 2.20 read blocks numbered from
    # 1001 beside a small tool)
    first = 1000 * (max(n_d, e_d) // 1000 + 1) + 1
    with open(os.path.join(workdir, name + ".inp"), "w") as fh:
        fh.write(job_text(files["punch"], files["die"], sheet, first, first, opts))
    dat, stats = run_ccx(workdir, name, timeout=opts.get("timeout"))
    res = read_dat(dat)
    nodes, _, idx = sheet
    disp = res[("displacements", "PUNCH_FIRST")]
    force = res[("total force", "PUNCH_TOOL_NODES")]
    times = sorted(t for t in disp if t <= 1.0 + 1e-9)
    stroke = [-float(next(iter(disp[t].values()))[2]) for t in times]
    f = [float(next(iter(force[t].values()))[2]) for t in times]
    prof = res[("displacements", "TOP_PROFILE")]
    top_ids = first + idx[:, 0, -1]
    x0 = nodes[idx[:, 0, -1]][:, [0, 2]]

    def profile(t):
        u = np.array([prof[t][int(i)] for i in top_ids])
        return x0 + u[:, [0, 2]]

    t_end = max(prof)
    t_load = max(t for t in prof if t <= 1.0 + 1e-9)
    if t_end < 3.0 - 1e-6 or t_load < 1.0 - 1e-6:
        raise RuntimeError("ccx %s ended at time %g" % (name, t_end))
    before, after = profile(t_load), profile(t_end)
    # the punch's force when the tools are out (end of step 2): zero if the contact opened
    released = force[max(t for t in force if t <= 2.0 + 1e-9)][0]
    a0, h0, r0 = opening_angle(before)
    a1, h1, r1 = opening_angle(after)
    return dict(stats, stroke_mm=stroke, force_N=f, angle_before_deg=a0, angle_after_deg=a1,
                flange_before_deg=h0, flange_after_deg=h1, fit_residual_before_mm=r0, fit_residual_after_mm=r1,
                profile_before=before.tolist(), profile_after=after.tolist(), max_force_N=float(max(np.abs(f))),
                release_force_N=[float(v) for v in released])


def flat_errors(tools):
    """Measured maximum radial (mm, % of r) and normal (deg) errors of the flat facets on the
    same nodes, per cylinder: each facet sampled on a 21 x 21 grid against the cylinder its
    corners lie on (distance to the axis, angle between the facet normal and the radius)."""
    rows = {}
    u = np.linspace(0.0, 1.0, 21)
    U, V = [a.ravel() for a in np.meshgrid(u, u, indexing="ij")]
    for key in ("punch", "die"):
        model, report = tools[key]
        quads = model.nodes[model.blocks["quad"]["conn"]]                     # (Q, 4, 3)
        for f in report["faces"]:
            if f["type"] != "cylinder":
                continue
            c, a, r = (np.array(f["params"][k], float) for k in ("center", "axis", "radius"))
            a = a / np.linalg.norm(a)

            def radial(p):
                d = p - c
                return d - (d @ a)[..., None] * a

            on = np.all(np.abs(np.linalg.norm(radial(quads), axis=-1) - r) < 1e-6 * r, axis=1)
            q = quads[on]
            pts = ((1 - U) * (1 - V))[None, :, None] * q[:, None, 0] + (U * (1 - V))[None, :, None] * q[:, None, 1] \
                + (U * V)[None, :, None] * q[:, None, 2] + ((1 - U) * V)[None, :, None] * q[:, None, 3]
            rad = radial(pts)
            dist = np.linalg.norm(rad, axis=-1)
            n = np.cross(q[:, 1] - q[:, 0], q[:, 3] - q[:, 0])
            n /= np.linalg.norm(n, axis=-1, keepdims=True)
            cosang = np.abs(np.einsum("qk,qsk->qs", n, rad / dist[..., None]))
            name = {R1: "R1", R2: "R2", R3: "R3"}[min((R1, R2, R3), key=lambda x: abs(x - float(r)))]
            err = float(np.abs(dist - r).max())
            rows[name] = {"radial_mm": err, "radial_percent": 100.0 * err / float(r),
                          "normal_deg": float(np.degrees(np.arccos(np.clip(cosang, -1, 1))).max())}
    return rows


# ------------------------------------------------------------------ report
COLUMNS = ["tool", "per90", "angle_before_deg", "angle_after_deg", "max_force_N", "seconds",
           "max_radial_error_mm", "max_radial_error_percent", "max_normal_error_deg",
           "flange_before_deg", "flange_after_deg", "increments", "sheet", "variant"]


def write_csv(path, runs):
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(COLUMNS)
        for r in runs:
            e = r["errors"]
            w.writerow([r["tool"], r["per90"], "%.3f" % r["angle_before_deg"], "%.3f" % r["angle_after_deg"],
                        "%.1f" % r["max_force_N"], "%.1f" % r["seconds"],
                        "%.5f" % max(v["radial_mm"] for v in e.values()),
                        "%.5f" % max(v["radial_percent"] for v in e.values()),
                        "%.4f" % max(v["normal_deg"] for v in e.values()),
                        "%.3f" % r["flange_before_deg"], "%.3f" % r["flange_after_deg"], r["increments"], r["sheet"],
                        r.get("variant", "")])


def write_force_csv(path, runs):
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["tool", "per90", "sheet", "variant", "stroke_mm", "force_N"])
        for r in runs:
            for s, f in zip(r["stroke_mm"], r["sheet_force_N"]):
                w.writerow([r["tool"], r["per90"], r["sheet"], r.get("variant", ""), "%.5g" % s, "%.5g" % f])


def label(r):
    return "%s %d/90°%s%s" % (r["tool"], r["per90"], "" if r["sheet"] == "fine" else ", " + r["sheet"] + " sheet",
                              ", " + r["variant"] if r.get("variant") else "")


def plot(doc, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.8))
    # colour: the tool's elements per 90 deg; line: solid fine sheet, dotted coarse sheet,
    # dashed flat facets, dash-dot a set-up variant
    colours = {2: "tab:red", 3: "tab:orange", 4: "tab:green", REFERENCE_PER90: "k", REFERENCE_CHECK: "tab:blue"}
    for r in doc["runs"]:
        style = "-." if r.get("variant") else ("--" if r["tool"] == "flat" else ("-" if r["sheet"] == "fine" else ":"))
        col = "tab:purple" if r.get("variant") else colours.get(r["per90"], "tab:gray")
        lw = 1.0 if r["sheet"] == "fine" or r["tool"] == "flat" else 0.8
        axes[0].plot(r["stroke_mm"], r["sheet_force_N"], style, color=col, lw=lw, label=label(r))
        # the loaded profile faint, the sprung-back one full
        for prof, alpha in ((r["profile_before"], 0.35), (r["profile_after"], 1.0)):
            p = np.asarray(prof)
            axes[1].plot(p[:, 0], p[:, 1], style, color=col, lw=0.8, alpha=alpha,
                         label=label(r) if alpha == 1.0 else None)
    axes[0].set_xlabel("punch stroke [mm]")
    axes[0].set_ylabel("punch force, whole 120 x 30 mm sheet [N]")
    axes[0].grid(True, alpha=0.3)
    axes[0].legend(fontsize=7)
    axes[1].set_aspect("equal")
    axes[1].set_xlabel("x [mm]")
    axes[1].set_ylabel("z [mm]")
    axes[1].set_title("top surface at full stroke (faint) and after springback (half sheet)", fontsize=9)
    axes[1].grid(True, alpha=0.3)
    axes[1].legend(fontsize=6)
    fig.suptitle("NUMISHEET 2002 unconstrained cylindrical bending in CalculiX: Nagata (S8R) and flat (S4) tools",
                 y=0.99)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _main_runs(doc, sheet=None):
    return [r for r in doc["runs"] if r["sheet"] == (sheet or doc["sheet"]) and not r.get("variant")]


def _reference(doc, sheet=None):
    refs = [r for r in _main_runs(doc, sheet) if r["tool"] == "reference"]
    return min(refs, key=lambda r: r["per90"]) if refs else None


def markdown(doc):
    o = doc["options"]
    L = ["NUMISHEET 2002 unconstrained cylindrical bending in CalculiX %s with the converter's tools "
         "(resources/samples/bending_punch.step, bending_die.step): stroke %g mm, Coulomb friction %g (stick "
         "slope %g MPa/mm), node-to-surface contact with a linear penalty of %g MPa/mm%s. Sheet: plane-strain slice "
         "(one C3D8I element across the width, every node held in y), half span x in [0, 60] mm with symmetry at "
         "x = 0 (meshes below); HSS, E = %g MPa, nu = %g, Swift "
         "K = %g MPa, eps0 = %g, n = %g, **von Mises** (ccx 2.20 has no Hill'48 for *PLASTIC), NLGEOM. "
         "Springback: the sheet held in z at its centre, the tools moved %g mm away (punch up, die out and down), "
         "then the contact pairs removed." % (
             doc["ccx"], STROKE, o["friction"], o["stick_slope"], o["penalty"],
             ", ccx's residual test at 2 % from the first iteration (*CONTROLS, FIELD 0.02, 1.0)" if o.get("controls")
             else "", E_SHEET, NU_SHEET, SWIFT[0], SWIFT[1], SWIFT[2],
             RETRACT),
         "",
         "Opening angle: the angle between the two flanges of the whole sheet, twice the angle to the vertical of "
         "a line fitted to the last %g mm of the top surface's profile (the straight, unloaded flange end). "
         "Force: the z reaction of the punch, from the slice to the whole 120 x 30 mm sheet (x 2 x 30 mm / slice "
         "width). Tool errors: the converter's measured maxima over the three cylinders (Nagata), or the flat "
         "facets' sampled maxima (radial: distance to the axis; normal: facet normal against the radius)." % FLANGE_FIT,
         ""]
    for key in [doc["sheet"]] + sorted(k for k in doc["sheets"] if k != doc["sheet"]):
        runs = _main_runs(doc, key)
        failed = [f for f in doc.get("failed", []) if f["sheet"] == key and not f["variant"]]
        if not runs and not failed:
            continue
        s = doc["sheets"][key]
        ref = _reference(doc, key)
        L += ["", "Sheet `%s`: %d x %d C3D8I elements (%g mm along x, %d through the thickness):" % (
                  key, s["elements_x"], s["layers"], s["dx"], s["layers"]), "",
              "| tool | per 90° | tool patches (punch + die) | opening angle before ° | after springback ° "
              "| after, vs reference ° | max force N | max radial error mm (%) | max normal error ° | ccx s "
              "| increments |", "|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in runs:
            e = r["errors"]
            L.append("| %s | %d | %d | %.2f | %.2f | %s | %.0f | %.5f (%.4f) | %.4f | %.0f | %d |" % (
                r["tool"], r["per90"], r["patches"]["punch"] + r["patches"]["die"], r["angle_before_deg"],
                r["angle_after_deg"], "%+.2f" % (r["angle_after_deg"] - ref["angle_after_deg"]) if ref else "-",
                r["max_force_N"], max(v["radial_mm"] for v in e.values()),
                max(v["radial_percent"] for v in e.values()), max(v["normal_deg"] for v in e.values()),
                r["seconds"], r["increments"]))
        for f in failed:
            L.append("| %s | %d | - | ccx failed at %.1f mm of the %g mm stroke: %s |  |  |  |  |  |  |  |" % (
                f["tool"], f["per90"], f.get("stroke_reached_mm", float("nan")), STROKE,
                _failure(f["error"])))
    ref = _reference(doc)
    other = [r for r in doc["runs"] if r.get("variant")]
    if other:
        L += ["", "Set-up variants (what changes the opening angle besides the tool):", "",
              "| tool | per 90° | sheet | variant | before ° | after ° | max force N | ccx s |",
              "|---|---|---|---|---|---|---|---|"]
        for r in other:
            s = doc["sheets"][r["sheet"]]
            L.append("| %s | %d | %s (%g mm, %d layers) | %s | %.2f | %.2f | %.0f | %.0f |" % (
                r["tool"], r["per90"], r["sheet"], s["dx"], s["layers"], r.get("variant") or "-",
                r["angle_before_deg"], r["angle_after_deg"], r["max_force_N"], r["seconds"]))
    L += ["", "Seed (DD3IMP, Hill'48, 10980 hexahedra in a quarter model, GV = exact CAD tool): opening angle "
          "%.1f° before and %.1f° after springback (its Table 5); the tool models differed by less than %.1f %%, "
          "mesh 3 (4 per 90°) gave the exact tool's angle." % (
              SEED["angle_before_deg"], SEED["angle_after_deg"], SEED["spread_percent"])]
    if ref:
        L.append("Here the reference (Nagata, %d per 90°): %.2f° before (%+.1f %% against the seed), %.2f° after "
                 "(%+.1f %%)." % (ref["per90"], ref["angle_before_deg"],
                                  100 * (ref["angle_before_deg"] / SEED["angle_before_deg"] - 1),
                                  ref["angle_after_deg"], 100 * (ref["angle_after_deg"] / SEED["angle_after_deg"] - 1)))
    hill = [r for r in doc["runs"] if r.get("variant") == "hill_plane_strain"]
    if ref and hill:
        L.append("With K scaled by %.4f, so that von Mises's plane-strain flow stress is Hill'48's with the seed's "
                 "coefficients (rolling direction along the sheet's length, assumed), the reference tool's angle after "
                 "springback is %.2f° (%+.1f %% against the seed; before: %.2f°): the yield criterion accounts for most "
                 "of the difference." % (HILL_PLANE_STRAIN, hill[0]["angle_after_deg"],
                                         100 * (hill[0]["angle_after_deg"] / SEED["angle_after_deg"] - 1),
                                         hill[0]["angle_before_deg"]))
    for key in doc["sheets"]:
        for f in [r for r in _main_runs(doc, key) if r["tool"] == "flat"]:
            twin = [r for r in _main_runs(doc, key) if r["tool"] == "nagata" and r["per90"] == f["per90"]]
            if twin:
                t = twin[0]
                L.append("Flat facets on the nodes of the %d-per-90° tool (%s sheet): %+.2f° before and %+.2f° after "
                         "springback against the Nagata tool on the same nodes; springback %.2f° against %.2f°." % (
                             f["per90"], key, f["angle_before_deg"] - t["angle_before_deg"],
                             f["angle_after_deg"] - t["angle_after_deg"],
                             f["angle_after_deg"] - f["angle_before_deg"], t["angle_after_deg"] - t["angle_before_deg"]))
    L += ["", "Beside the seed:", "",
          "| | seed (DD3IMP) | here (CalculiX %s) |" % doc["ccx"], "|---|---|---|",
          "| opening angle before springback ° | %.1f | %s |" % (
              SEED["angle_before_deg"], "%.2f (reference tool)" % ref["angle_before_deg"] if ref else "-"),
          "| opening angle after springback ° | %.1f | %s%s |" % (
              SEED["angle_after_deg"], "%.2f (reference tool)" % ref["angle_after_deg"] if ref else "-",
              "; %.2f with K scaled to Hill'48's plane-strain flow stress" % hill[0]["angle_after_deg"] if hill else ""),
          "| spread of the tool models | < %.1f %% | %s |" % (
              SEED["spread_percent"], "; ".join("%s %.1f %%" % (k.split("_")[1], v) for k, v in _spread(doc).items())),
          "| mesh 3 (4 per 90°) against the exact / reference tool | same angle | %s |" % _mesh3(doc),
          "| model | quarter (width and length symmetry), 3D | half span, plane-strain slice one element wide |",
          "| sheet elements | 10980 8-node hexahedra (formulation not stated in the seed) | C3D8I (incompatible modes), "
          "0.5 mm x 4 layers (fine) or 1 mm x 3 (coarse) |",
          "| yield criterion | Hill'48 (F 0.25397, G 0.39683, H 0.60318, N 1.68946) | von Mises |",
          "| hardening | Swift, same K, eps0, n | Swift as a 40-point *PLASTIC table |",
          "| contact | DD3IMP's (method not stated in the seed), Coulomb 0.1482 | node-to-surface penalty %g MPa/mm, Coulomb "
          "0.1482 with stick slope %g MPa/mm |" % (o["penalty"], o["stick_slope"]),
          "| reference tool | GV: CAD Bezier surfaces up to degree 6 | Nagata, %d per 90° (a finer one, %d, moves "
          "the angle after springback by %s°) |" % (REFERENCE_PER90, REFERENCE_CHECK, _check(doc)),
          "| springback | how the tools let go is not stated | tools retreat 10 mm, then contact removed |"]
    if doc.get("notes"):
        # (hand-written remarks on this run, kept in bending.json)
        L += [""] + ["- " + n for n in doc["notes"]]
    L += ["", "Total %.0f s wall (%s run; the machine is shared, ccx ran niced with one thread, %d at a time)." % (
        doc["seconds"], "quick" if doc["quick"] else "full", doc.get("jobs", 1))]
    return "\n".join(L) + "\n"


def _spread(doc):
    """(max - min) / reference of the Nagata models' angles (main sheet), percent."""
    ref = _reference(doc)
    nag = [r for r in _main_runs(doc) if r["tool"] in ("nagata", "reference")]
    if not ref or len(nag) < 2:
        return {}
    return {k: 100 * (max(r[k] for r in nag) - min(r[k] for r in nag)) / ref[k]
            for k in ("angle_before_deg", "angle_after_deg")}


def _mesh3(doc):
    ref = _reference(doc)
    m3 = [r for r in _main_runs(doc) if r["tool"] == "nagata" and r["per90"] == 4]
    if not ref or not m3:
        return "-"
    return "%+.2f° before, %+.2f° after springback" % (m3[0]["angle_before_deg"] - ref["angle_before_deg"],
                                                        m3[0]["angle_after_deg"] - ref["angle_after_deg"])


def _check(doc):
    ref = _reference(doc)
    c = [r for r in _main_runs(doc) if r["tool"] == "reference" and r["per90"] == REFERENCE_CHECK]
    return "%+.2f" % (c[0]["angle_after_deg"] - ref["angle_after_deg"]) if ref and c else "-"


def _failure(error):
    """The ccx message of a failed run: its *ERROR line, else its exit status."""
    m = re.search(r"\*ERROR:?\s*([^|]*)", error)
    if m:
        return m.group(1).strip()
    m = re.search(r"\(exit (-?\d+)\)", error)
    return "stopped, exit %s" % m.group(1) if m else error[-80:]


def _stroke_reached(sta):
    """The punch stroke (mm) at the last converged increment of step 1, from the .sta file."""
    last = 0.0
    if os.path.exists(sta):
        for line in open(sta):
            f = line.split()
            if len(f) == 7 and f[0] == "1" and not f[2].endswith("U"):
                last = max(last, float(f[5]))
    return last * STROKE


def _ccx_opts(args):
    return {"increment": args.increment, "max_increment": args.max_increment, "penalty": args.penalty,
            "friction": args.friction, "stick_slope": args.stick_slope, "k_scale": args.k_scale,
            "tool_thickness": args.thickness, "timeout": args.timeout, "contact": args.contact, "release": args.release,
            # ccx's relaxed residual (2 % of the mean force, which it accepts itself after 8
            # iterations) from the first iteration, the displacement-correction test off:
            # as in indentation.py; without it the flat mesh-3 tool stopped at 64 to 82 % of
            # the stroke in trials on both sheets (with it, it finishes on the coarse one)
            "controls": None if args.strict else "*CONTROLS, PARAMETERS=FIELD\n0.02, 1.0\n"}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, help="output folder")
    ap.add_argument("--quick", action="store_true", help="mesh 3 (4 per 90 deg), Nagata and flat, coarse sheet")
    ap.add_argument("--sheet", choices=sorted(SHEETS), help="sheet mesh (default: coarse with --quick, else fine)")
    ap.add_argument("--runs", help="comma-separated tool:per90 list, e.g. nagata:4,flat:4 (default: all)")
    ap.add_argument("--keep", help="keep the ccx jobs in this folder (default: a temporary one)")
    ap.add_argument("--penalty", type=float, default=1e3, help="contact stiffness, MPa/mm (default 1e3)")
    ap.add_argument("--stick-slope", type=float, default=1e2, help="friction stick slope, MPa/mm (default 1e2)")
    ap.add_argument("--friction", type=float, default=FRICTION, help="Coulomb coefficient (default 0.1482)")
    ap.add_argument("--contact", default="NODE TO SURFACE", choices=("NODE TO SURFACE", "SURFACE TO SURFACE"))
    ap.add_argument("--release", default="retract", choices=("retract", "instant"),
                    help="how the tools let go for springback (default: retract)")
    ap.add_argument("--strict", action="store_true", help="ccx's default convergence criteria")
    ap.add_argument("--k-scale", type=float, default=1.0, help="scale on the Swift K (a set-up variant)")
    ap.add_argument("--increment", type=float, default=0.001, help="first increment, fraction of the stroke")
    ap.add_argument("--max-increment", type=float, default=0.01, help="largest increment, fraction of the stroke")
    ap.add_argument("--thickness", type=float, default=0.05, help="tool shell thickness, mm (default 0.05)")
    ap.add_argument("--timeout", type=float, default=3600.0, help="seconds for one ccx run")
    ap.add_argument("--jobs", type=int, help="ccx runs at a time, one thread each (default: 2 with --quick, else 1)")
    ap.add_argument("--rewrite", action="store_true", help="rebuild the reports from DIR/bending.json only")
    args = ap.parse_args(argv)
    if args.rewrite:
        with open(os.path.join(args.out, "bending.json")) as fh:
            return _write_reports(json.load(fh), args.out)
    if args.jobs is None:
        args.jobs = 2 if args.quick else 1
    if shutil.which("ccx") is None:
        print("bending: ccx (CalculiX) is not installed", file=sys.stderr)
        return 2
    os.makedirs(args.out, exist_ok=True)
    t_start = time.perf_counter()
    runs = QUICK_RUNS if args.quick else FULL_RUNS
    if args.runs:
        runs = [(t, int(n)) + tuple(rest) for t, n, *rest in (x.split(":") for x in args.runs.split(","))]
    sheet_key = args.sheet or ("coarse" if args.quick else "fine")
    sheets = {k: sheet_mesh(**SHEETS[k]) for k in SHEETS}
    opts = _ccx_opts(args)
    work = args.keep or tempfile.mkdtemp(prefix="bending-")
    doc = {"ccx": ccx_version(), "quick": bool(args.quick), "sheet": sheet_key, "options": opts, "jobs": args.jobs,
           "sheets": {k: dict(SHEETS[k], elements_x=int(round(HALF_SPAN / SHEETS[k]["dx"])), elements=len(m[1]),
                              nodes=len(m[0]), width_mm=float(m[0][:, 1].max() - m[0][:, 1].min()))
                      for k, m in sheets.items()},
           "runs": []}
    tools = {}
    for case in runs:       # the converter in this process, before any thread
        if case[1] not in tools:
            tools[case[1]] = convert_tools(case[1])

    def one(case):
        kind, per90, key, variant = (tuple(case) + (None, None))[:4]
        key = key or sheet_key
        run_opts = dict(opts, **VARIANTS.get(variant, {}))
        name = "%s_%d_%s%s" % (kind, per90, key, "_" + variant if variant else "")
        flat = kind == "flat"
        try:
            r = run_case(work, name, tools[per90], flat, sheets[key], run_opts)
        except (RuntimeError, subprocess.TimeoutExpired) as exc:
            # a run that fails is reported as failed, the others still run
            reached = _stroke_reached(os.path.join(work, name + ".sta"))
            print("%s: FAILED at %.2f mm of the stroke: %s" % (name, reached, exc), flush=True)
            return {"failed": True, "tool": kind, "per90": per90, "sheet": key, "variant": variant or "",
                    "stroke_reached_mm": reached, "error": str(exc)[-400:]}
        # the slice's force to the whole sheet: two halves, 30 mm wide
        w = sheets[key][0][:, 1].max() - sheets[key][0][:, 1].min()
        r["sheet_force_N"] = [-f * 2.0 * 30.0 / w for f in r["force_N"]]
        r["max_force_N"] = float(max(r["sheet_force_N"]))
        r.update(tool=kind, per90=per90, sheet=key, variant=variant or "", normal_tolerance_deg=normal_tolerance(per90),
                 patches={k: int(tools[per90][k][0].patch_count()) for k in ("punch", "die")},
                 errors=flat_errors(tools[per90]) if flat else tool_errors(tools[per90]))
        print("%s: opening angle %.2f deg before, %.2f deg after springback, max force %.0f N, ccx %.0f s, "
              "%d increments" % (name, r["angle_before_deg"], r["angle_after_deg"], r["max_force_N"],
                                 r["seconds"], r["increments"]), flush=True)
        return r

    try:
        from concurrent.futures import ThreadPoolExecutor
        with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
            results = list(pool.map(one, runs))
        doc["runs"] = [r for r in results if not r.get("failed")]
        doc["failed"] = [r for r in results if r.get("failed")]
    finally:
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)
    doc["seconds"] = time.perf_counter() - t_start
    with open(os.path.join(args.out, "bending.json"), "w") as fh:
        json.dump(doc, fh, indent=1)
    print("bending: %.0f s, %s" % (doc["seconds"], os.path.join(args.out, "bending.csv")), flush=True)
    _write_reports(doc, args.out)
    # a flat tool that ccx cannot take to the end of the stroke is a result (reported with the
    # stroke it reached); a Nagata or reference run that fails is an error
    return 1 if any(f["tool"] != "flat" for f in doc.get("failed", [])) else 0


def _write_reports(doc, out):
    write_csv(os.path.join(out, "bending.csv"), doc["runs"])
    write_force_csv(os.path.join(out, "bending_force.csv"), doc["runs"])
    with open(os.path.join(out, "bending.md"), "w") as fh:
        fh.write(markdown(doc))
    plot(doc, os.path.join(out, "bending.png"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
