# SPDX-License-Identifier: LGPL-2.1-or-later
"""The CalculiX deck (format ccx) run by the real ccx 2.20 (Debian calculix-ccx, brought by
scripts/install-deps) and read by FreeCAD FEM's inp importer.

- jobs that only *INCLUDE a generated tool's .ccx.inp, fix TOOL_ROT and drive TOOL_REF,
  with numbers from 1 and from 1001: ccx ends with exit 0, every tool node moves as one
  rigid body (read back from the .dat), the reaction at TOOL_REF is printed;
- a flat tool pressed into a C3D8 block: the contact face (TOOL_SURFACE, SPOS, OFFSET=0.5)
  lies on the patches, and the rigid body carries the same force as the same tool whose
  every node is driven directly;
- FreeCAD FEM's importer reads every element of the deck (one face per patch)."""
import os
import re
import shutil
import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT
from fc import FreeCAD, Part  # noqa: F401  (FreeCAD before Part)

from core.model import ContactModel
from core.nagata import QuadPatches
from NagataWB import models, pipeline
from NagataWB.exporters import common, export

CCX = shutil.which("ccx")
# generated tools, converted at a loose tolerance (few patches, fast ccx runs): the die
# (planes, cylinders, torus) was not used while the deck was developed; the quarter sphere
# indenter has triangles (S6) and quads (S8R)
TOOLS = {"die": lambda: models.die(),
         "sphere": lambda: models.sphere_indenter_quarter(radius=5.0, shank_length=3.0)}
LOOSE = pipeline.Options(radial_percent=1.0, normal_deg=2.0)


@pytest.fixture(scope="module")
def tools():
    return {name: pipeline.convert(build(), LOOSE, name=name).model for name, build in TOOLS.items()}


def run_ccx(folder, job, text):
    """Write folder/job.inp and run ccx on it; returns (exit code, stdout, .dat text)."""
    assert CCX, "ccx not found: scripts/install-deps installs calculix-ccx"
    (folder / (job + ".inp")).write_text(text)
    p = subprocess.run([CCX, job], cwd=folder, capture_output=True, text=True, timeout=300)
    dat = folder / (job + ".dat")
    return p.returncode, p.stdout, dat.read_text() if dat.exists() else ""


def dat_blocks(dat):
    """{(what, set): {node: (x, y, z)}} of the last time in a .dat file."""
    out = {}
    parts = re.split(r"^ (displacements|forces|total force) \(\w+,\w+,\w+\) for set (\S+) and time\s+\S+\s*$", dat, flags=re.M)
    for what, nset, body in zip(parts[1::3], parts[2::3], parts[3::3]):
        rows = {}
        for line in body.splitlines():
            f = line.split()
            if what == "total force" and len(f) == 3:
                rows[0] = tuple(float(x) for x in f)
            elif len(f) == 4 and f[0].isdigit():
                rows[int(f[0])] = tuple(float(x) for x in f[1:])
        out[(what, nset)] = rows
    return out


def deck_numbers(text):
    ref = int(re.search(r"^\*NSET, NSET=TOOL_REF\n(\d+)$", text, re.M).group(1))
    rot = int(re.search(r"^\*NSET, NSET=TOOL_ROT\n(\d+)$", text, re.M).group(1))
    nodes = {int(m.group(1)): np.array(m.group(2).replace(",", " ").split(), float)
             for m in re.finditer(r"^(\d+), (\S+, \S+, \S+)$", text, re.M)}
    return ref, rot, nodes


@pytest.mark.parametrize("first", [None, 1001], ids=["from1", "from1001"])
@pytest.mark.parametrize("name", sorted(TOOLS))
def test_included_deck_runs_a_static_step_as_one_rigid_body(tools, name, first, tmp_path):
    model = tools[name]
    if name == "sphere":   # collapsed quads [P, B, C, P] at the disc centres: a node of their own
        c = model.blocks["quad"]["conn"]
        assert (c[:, 0] == c[:, 3]).any()
    deck = export.export(model, "ccx", tmp_path / "tool.ccx.inp", first_node=first, first_element=first)
    text = open(deck).read()
    ref, rot, nodes = deck_numbers(text)
    # the job: the tool included, TOOL_REF moved by (0, 0, w), TOOL_ROT turned by theta about z
    w, theta = 0.1, 0.01
    rc, out, dat = run_ccx(tmp_path, "job", f"""*INCLUDE, INPUT=tool.ccx.inp
*BOUNDARY
TOOL_REF, 1, 2
TOOL_ROT, 1, 2
*STEP
*STATIC
*BOUNDARY
TOOL_REF, 3, 3, {w}
TOOL_ROT, 3, 3, {theta}
*NODE PRINT, NSET=TOOL_NODES
U
*NODE PRINT, NSET=TOOL_REF
RF
*END STEP
""")
    assert rc == 0 and "Job finished" in out, out[-2000:]
    assert "*ERROR" not in out
    sta = (tmp_path / "job.sta").read_text()
    assert re.search(r"^\s+1\s+1\s+1\s+1\s+", sta, re.M), sta      # step 1, increment 1 converged
    blocks = dat_blocks(dat)
    u = blocks[("displacements", "TOOL_NODES")]
    first = first or 1
    assert sorted(u) == list(range(first, ref))
    # small rotation: u = theta e_z x (x - x_ref) + (0, 0, w), for every node, mid-edge ones too
    x = np.array([nodes[n] for n in sorted(u)])
    rel = x - nodes[ref]
    want = np.column_stack([-theta * rel[:, 1], theta * rel[:, 0], np.full(len(x), w)])
    got = np.array([u[n] for n in sorted(u)])
    # ccx prints a shell node's displacement from its expansion into solids, whose nodes
    # stand up to the thickness t off it (measured: up to theta * t / 2 off at sharp-edge
    # nodes, where ccx ties the expansions of the faces by a knot): hence theta * t
    t = float(re.search(r"^\*SHELL SECTION, .*OFFSET=0.5\n(\S+)$", text, re.M).group(1))
    np.testing.assert_allclose(got, want, rtol=0, atol=theta * t + 1e-9)
    np.testing.assert_allclose(got[:, 2], w, rtol=0, atol=1e-5 * w)
    rf = blocks[("forces", "TOOL_REF")]
    assert list(rf) == [ref]
    assert np.abs(rf[ref]).max() < 1e-6     # nothing resists the rigid motion
    assert rot == ref + 1


# ------------------------------------------------------------------ contact
def flat_tool(n=2, length=4.0, side=1.0):
    """A flat square tool z = 0 of n x n quads, contact side +z (side -1: -z)."""
    x = np.linspace(-length / 2, length / 2, n + 1)
    X, Y = np.meshgrid(x, x, indexing="ij")
    nodes = np.stack([X, Y, 0 * X], -1).reshape(-1, 3)
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    conn = np.stack([idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]], -1).reshape(-1, 4)
    normals = np.tile([0.0, 0.0, side], (len(nodes), 1))
    if side < 0:   # element normals (right hand) on the contact side
        conn = conn[:, ::-1]
    p = QuadPatches.from_normals(nodes[conn], normals[conn])
    m = ContactModel(nodes, source="flat tool", faces=[
        {"index": 1, "type": "plane", "params": {}, "measured": {}, "status": "ok"}])
    m.add_patches("quad", conn, p.normals, p.c, 1)
    return m


def block_cards(first, gap, size=2.0, height=1.0, n=2, shift=(0.3, 0.21), nz=None):
    """A C3D8 block [-a/2, a/2]^2 x [gap, gap + height], shifted in x, y so that no node of
    its bottom lies on an element edge of the tool (slave nodes on master edges made the
    Newton iterations stall), nodes and elements numbered from first."""
    x = np.linspace(-size / 2, size / 2, n + 1)
    nz = nz or n
    z = np.linspace(gap, gap + height, nz + 1)
    X, Y, Z = np.meshgrid(x + shift[0], x + shift[1], z, indexing="ij")
    idx = np.arange((n + 1) ** 2 * (nz + 1)).reshape(n + 1, n + 1, nz + 1) + first
    lines = ["*NODE"] + ["%d, %s" % (i, ", ".join(common.FE_REAL % v for v in p))
                         for i, p in zip(idx.ravel(), np.stack([X, Y, Z], -1).reshape(-1, 3))]
    lines.append("*ELEMENT, TYPE=C3D8, ELSET=BLOCK")
    e = first
    for i in range(n):
        for j in range(n):
            for k in range(nz):
                c = [idx[i, j, k], idx[i + 1, j, k], idx[i + 1, j + 1, k], idx[i, j + 1, k],
                     idx[i, j, k + 1], idx[i + 1, j, k + 1], idx[i + 1, j + 1, k + 1], idx[i, j + 1, k + 1]]
                lines.append("%d, %s" % (e, ", ".join(map(str, c))))
                e += 1
    lines.append("*NSET, NSET=BLOCK_TOP\n" + "\n".join(map(str, idx[:, :, -1].ravel())))
    lines.append("*NSET, NSET=BLOCK_BOTTOM\n" + "\n".join(map(str, idx[:, :, 0].ravel())))
    return "\n".join(lines) + "\n"


def press(folder, deck_text, depth, gap, driven="TOOL_REF"):
    """Press the flat tool up by depth into the block (E = 1000, nu = 0, node-to-surface,
    linear penalty 1e4 per length); returns [(depth, force)] over 4 fixed increments."""
    (folder / "tool.ccx.inp").write_text(deck_text)
    extra = ""
    if driven != "TOOL_REF":
        extra = driven
        driven = "DRIVEN"
    rc, out, dat = run_ccx(folder, "press", "*INCLUDE, INPUT=tool.ccx.inp\n" + block_cards(1001, gap) + extra + f"""*MATERIAL, NAME=SOFT
*ELASTIC
1000.0, 0.0
*SOLID SECTION, ELSET=BLOCK, MATERIAL=SOFT
*SURFACE, NAME=BLOCK_SURF, TYPE=NODE
BLOCK_BOTTOM
*SURFACE INTERACTION, NAME=HARD
*SURFACE BEHAVIOR, PRESSURE-OVERCLOSURE=LINEAR
1e4, 0., 1e-3
*CONTACT PAIR, INTERACTION=HARD, TYPE=NODE TO SURFACE
BLOCK_SURF, TOOL_SURFACE
*BOUNDARY
BLOCK_TOP, 1, 3
{driven}, 1, 2
TOOL_ROT, 1, 3
*STEP
*STATIC, DIRECT
0.25, 1
*BOUNDARY
{driven}, 3, 3, {depth}
*NODE PRINT, NSET=BLOCK_TOP, TOTALS=ONLY
RF
*END STEP
""")
    assert rc == 0 and "*ERROR" not in out, out[-2000:]
    times = re.findall(r"total force \(fx,fy,fz\) for set BLOCK_TOP and time\s+(\S+)\s+(\S+)\s+(\S+)\s+(\S+)", dat)
    return [(float(t) * depth, -float(fz)) for t, _, _, fz in times]


def test_contact_face_is_on_the_patches_and_the_rigid_body_carries_it(tmp_path):
    model, gap, t = flat_tool(), 0.1, 0.05
    deck = open(export.export(model, "ccx", tmp_path / "flat.ccx.inp", thickness=t)).read()
    curve = press(tmp_path, deck, 0.2, gap)
    (d1, f1), (d2, f2) = curve[-2:]
    assert f1 > 0 and f2 > f1
    # linear once in contact: the line through the last two points meets zero force where
    # contact starts, at depth = gap if the contact face lies on the nodes (OFFSET=0.5
    # and SPOS; the face would be t/2 = 0.025 off without the offset, SNEG gives no force)
    onset = d1 - f1 * (d2 - d1) / (f2 - f1)
    assert abs(onset - gap) < 0.02 * t, onset
    # the same tool with every node driven directly (no rigid body): the same force
    _, _, nodes = deck_numbers(deck)
    ref = int(re.search(r"REF NODE=(\d+)", deck).group(1))
    direct = re.sub(r"^\*RIGID BODY.*\n", "", deck, flags=re.M)
    driven = "*NSET, NSET=DRIVEN\n" + "\n".join(str(n) for n in sorted(nodes) if n < ref) + "\n"
    curve_direct = press(tmp_path, direct, 0.2, gap, driven=driven)
    np.testing.assert_allclose([f for _, f in curve], [f for _, f in curve_direct], rtol=1e-3, atol=1e-9)


def press_down(folder, deck_text, depth=0.05):
    """The README's job: a tool pressed down by depth onto an aluminium block 20 x 20 x 10
    (E = 70000, nu = 0.3, 2 x 2 x 1 C3D8, bottom fixed) whose top is z = 0; returns (exit
    code, ccx output, z force on the block's bottom)."""
    (folder / "tool.ccx.inp").write_text(deck_text)
    rc, out, dat = run_ccx(folder, "down", "*INCLUDE, INPUT=tool.ccx.inp\n"
                           + block_cards(100001, -10.0, size=20.0, height=10.0, nz=1) + f"""*MATERIAL, NAME=ALUMINIUM
*ELASTIC
70000., 0.3
*SOLID SECTION, ELSET=BLOCK, MATERIAL=ALUMINIUM
*SURFACE, NAME=BLOCK_SURFACE, TYPE=NODE
BLOCK_TOP
*SURFACE INTERACTION, NAME=FRICTIONLESS
*SURFACE BEHAVIOR, PRESSURE-OVERCLOSURE=LINEAR
1.e5, 0., 1.e-3
*CONTACT PAIR, INTERACTION=FRICTIONLESS, TYPE=NODE TO SURFACE
BLOCK_SURFACE, TOOL_SURFACE
*BOUNDARY
BLOCK_BOTTOM, 1, 3
TOOL_REF, 1, 2
TOOL_ROT, 1, 3
*STEP
*STATIC
0.25, 1.
*BOUNDARY
TOOL_REF, 3, 3, {-depth}
*NODE PRINT, NSET=BLOCK_BOTTOM, TOTALS=ONLY
RF
*END STEP
""")
    forces = re.findall(r"total force \(fx,fy,fz\) for set BLOCK_BOTTOM and time\s+(\S+)\s+\S+\s+\S+\s+(\S+)", dat)
    return rc, out, float(forces[-1][1]) if forces and float(forces[-1][0]) == 1.0 else None


def test_generated_punch_pressed_into_a_block_converges(tmp_path):
    # the punch's flat nose (a disc of radius 15 at z = 0, contact side -z) covers the
    # block's top; its sharp top rim gives nodes whose elements' normals differ (with a
    # normal per element there, ccx's knots stalled the Newton iterations: exit 201)
    punch = pipeline.convert(models.punch(), LOOSE, name="punch").model
    deck = open(export.export(punch, "ccx", tmp_path / "punch.ccx.inp")).read()
    rc, out, force = press_down(tmp_path, deck)
    assert rc == 0 and "*ERROR" not in out and force is not None, out[-2000:]
    # 0.05 mm into 10 mm of aluminium over 400 mm2: E A d / h = 140 kN, more with the
    # bottom held (measured 149.5 kN)
    assert 1.3e5 < force < 1.7e5
    # the same punch with every node driven directly, no rigid body: the same force
    _, _, nodes = deck_numbers(deck)
    ref = int(re.search(r"REF NODE=(\d+)", deck).group(1))
    direct = re.sub(r"^\*RIGID BODY.*\n", "", deck, flags=re.M).replace(
        "*NSET, NSET=TOOL_REF\n", "*NSET, NSET=TOOL_REF\n" + "\n".join(str(n) for n in sorted(nodes) if n < ref) + "\n")
    rc, out, force_direct = press_down(tmp_path, direct)
    assert rc == 0 and force_direct is not None, out[-2000:]
    assert force == pytest.approx(force_direct, rel=1e-3)


# ------------------------------------------------------------------ FreeCAD FEM
def test_freecad_fem_importer_reads_every_element(tools, tmp_path):
    sys.path.append("/usr/share/freecad/Mod/Fem")
    import Fem  # noqa: F401
    import feminout.importInpMesh as importInpMesh
    for name, model in tools.items():
        path = export.export(model, "ccx", tmp_path / (name + ".ccx.inp"), first_node=1001, first_element=501)
        mesh = importInpMesh.read(str(path))
        tri, quad = len(model.blocks["tri"]["conn"]), len(model.blocks["quad"]["conn"])
        assert (mesh.FaceCount, mesh.TriangleCount, mesh.QuadrangleCount) == (tri + quad, tri, quad)
        order = common.PatchOrder(model)
        qm = common.QuadraticMesh(model)
        nodes = mesh.Nodes
        for kind in ("tri", "quad"):
            for local, pos in enumerate(order.position[kind]):
                # each element on the nodes of its patch (a collapsed quad's repeated
                # corner is a node of its own in the ccx deck, at the same point)
                got = np.array([nodes[i] for i in mesh.getElementNodes(int(501 + pos))])
                np.testing.assert_allclose(got, qm.points[qm.conn[kind][local]], rtol=1e-13, atol=1e-99)
        ref, rot, deck_nodes = deck_numbers(open(path).read())
        assert sorted(nodes) == sorted(deck_nodes) == list(range(1001, rot + 1))


# ------------------------------------------------------------------ command line
def test_cli_first_numbers(tmp_path):
    env = dict(os.environ, PYTHONPATH=ROOT)
    bad = subprocess.run([sys.executable, os.path.join(ROOT, "nagata"), "convert", "x.step", "-o", str(tmp_path),
                          "--first-node", "0"], capture_output=True, text=True, env=env)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "--first-node" in bad.stderr, bad.stderr
    assert not os.listdir(tmp_path)
    step = tmp_path / "die.brep"
    models.die().exportBrep(str(step))
    out = tmp_path / "out"
    p = subprocess.run([sys.executable, os.path.join(ROOT, "nagata"), "convert", str(step), "-o", str(out),
                        "--radial", "1", "--normal", "2", "--formats", "ccx,inp,k", "--quiet",
                        "--first-node", "5001", "--first-element", "7001"], capture_output=True, text=True, env=env)
    assert p.returncode == 0, p.stderr
    ccx = (out / "die.ccx.inp").read_text()
    assert re.search(r"^\*NODE\n5001, ", ccx, re.M) and re.search(r"^\*ELEMENT, TYPE=\w+\n7001, ", ccx, re.M)
    inp = (out / "die.inp").read_text()
    assert re.search(r"^\*NODE\n5001, ", inp, re.M) and re.search(r"^\*ELEMENT, TYPE=\w+\n7001, ", inp, re.M)
    k = (out / "die.k").read_text()
    assert re.search(r"^    5001 ", k, re.M) and re.search(r"^    7001 ", k, re.M)
