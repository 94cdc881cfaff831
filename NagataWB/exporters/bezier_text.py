# SPDX-License-Identifier: LGPL-2.1-or-later
"""Plain-text degree-2 Bezier control nets ("nagata-bezier", version 1), for FE codes that
read Bezier patches, and its reader.  Layout (docs/formats.md has the full description):

    NAGATA-BEZIER 1
    UNIT mm
    SOURCE <text, may be empty>
    FACES <F>
    FACE <index> <type>            F lines
    PATCHES <P>
    Q <patch> <face>               a quad: 9 poles, u (= xi) fastest, then 4 corner normals
    x y z   (P00 P10 P20 P01 P11 P21 P02 P12 P22)
    nx ny nz (nodes 1..4)
    T <patch> <face>               a triangle: 6 poles (b1 b2 b3 b12 b23 b13), 3 normals
    END

Numbers are written with 17 significant digits, so reading gives back the same doubles.
"""
import numpy as np

from core import convert
from core.model import ContactModel

from NagataWB.exporters.common import PatchOrder, format_mixed

MAGIC = "NAGATA-BEZIER"
VERSION = 1
POLES = {"quad": 9, "tri": 6}
CORNERS = {"quad": 4, "tri": 3}
TAG = {"quad": "Q", "tri": "T"}


class BezierFormatError(ValueError):
    """A file that breaks the nagata-bezier layout."""


def quad_poles(model):
    """(Q, 9, 3) poles in file order (u fastest)."""
    net = convert.quad_to_bezier_net(model.patches("quad"))   # net[:, i(u), j(v)]
    return net.transpose(0, 2, 1, 3).reshape(-1, 9, 3)


def tri_poles(model):
    return convert.tri_to_bezier6(model.patches("tri"))


def to_text(model):
    order = PatchOrder(model)
    poles = {"quad": quad_poles(model), "tri": tri_poles(model)}
    source = " ".join(str(model.source or "").split())
    out = ["%s %d\nUNIT %s\nSOURCE %s\n" % (MAGIC, VERSION, model.length_unit, source)]
    faces = sorted({int(f) for f in order.face} | {int(f["index"]) for f in model.faces if "index" in f})
    types = {int(f["index"]): "_".join(str(f.get("type") or "unknown").split()) or "unknown"
             for f in model.faces if "index" in f}
    out.append("FACES %d\n" % len(faces))
    out.append("".join("FACE %d %s\n" % (f, types.get(f, "unknown")) for f in faces))
    out.append("PATCHES %d\n" % len(order))
    for start, stop, kind, f in order.runs():
        local = order.local[start:stop]
        n = len(local)
        k, m = CORNERS[kind], POLES[kind]
        record = "%s %%d %%d\n" % TAG[kind] + "%.17g %.17g %.17g\n" * (m + k)
        data = np.concatenate([poles[kind][local], model.blocks[kind]["normals"][local]], axis=1)
        out.append(format_mixed(record, [np.arange(start, stop) + 1, np.full(n, f), data.reshape(n, -1)]))
    out.append("END\n")
    return "".join(out)


def loads(text, name="<bezier>"):
    """Parse nagata-bezier text into a ContactModel (nodes merged where corner poles are
    bit-identical; c from the edge poles: c = xi + xj - 2 b_ij)."""
    lines = text.splitlines()
    def fail(i, why):
        raise BezierFormatError("%s:%d: %s" % (name, i + 1, why))
    if not lines or lines[0].split()[:1] != [MAGIC]:
        fail(0, "not a %s file" % MAGIC)
    try:
        version = int(lines[0].split()[1])
    except (IndexError, ValueError):
        fail(0, "missing version")
    if version != VERSION:
        fail(0, "unsupported version %d" % version)
    pos = 1
    def keyword(word):
        nonlocal pos
        if pos >= len(lines) or lines[pos].split(" ", 1)[0] != word:
            fail(pos, "expected %s" % word)
        rest = lines[pos].split(" ", 1)[1] if " " in lines[pos] else ""
        pos += 1
        return rest
    unit = keyword("UNIT").strip() or "mm"
    source = keyword("SOURCE").strip()
    try:
        nfaces = int(keyword("FACES"))
    except ValueError:
        fail(pos - 1, "bad face count")
    faces = []
    for _ in range(nfaces):
        parts = keyword("FACE").split()
        try:
            faces.append({"index": int(parts[0]), "type": parts[1] if len(parts) > 1 else "unknown"})
        except (IndexError, ValueError):
            fail(pos - 1, "bad FACE line")
    try:
        npatch = int(keyword("PATCHES"))
    except ValueError:
        fail(pos - 1, "bad patch count")
    heads = {"quad": [], "tri": []}
    numeric = {"quad": [], "tri": []}
    for _ in range(npatch):
        if pos >= len(lines):
            fail(pos, "file ends before %d patches" % npatch)
        parts = lines[pos].split()
        kind = {"Q": "quad", "T": "tri"}.get(parts[0] if parts else "")
        if kind is None or len(parts) != 3:
            fail(pos, "expected 'Q <patch> <face>' or 'T <patch> <face>'")
        try:
            heads[kind].append((int(parts[1]), int(parts[2])))
        except ValueError:
            fail(pos, "bad patch header")
        m = POLES[kind] + CORNERS[kind]
        block = lines[pos + 1:pos + 1 + m]
        if len(block) != m:
            fail(pos, "patch %s is cut short" % parts[1])
        numeric[kind].append(block)
        pos += 1 + m
    if pos >= len(lines) or lines[pos].strip() != "END":
        fail(pos, "expected END after %d patches" % npatch)
    data = {}
    for kind in ("quad", "tri"):
        m = POLES[kind] + CORNERS[kind]
        flat = " ".join(" ".join(b) for b in numeric[kind]).split()
        try:
            values = np.array(flat, dtype=float)
        except ValueError as exc:
            raise BezierFormatError("%s: bad number in a %s patch (%s)" % (name, kind, exc)) from None
        if values.size != len(numeric[kind]) * m * 3:
            raise BezierFormatError("%s: a %s patch line does not have 3 numbers" % (name, kind))
        data[kind] = values.reshape(-1, m, 3)
    # merge corner points that are the same doubles
    # quad corners in file order (u fastest) are poles P00, P20, P22, P02
    corners = np.concatenate([data["tri"][:, :3].reshape(-1, 3), data["quad"][:, [0, 2, 8, 6]].reshape(-1, 3)])
    nodes, inverse = np.unique(corners, axis=0, return_inverse=True)
    inverse = inverse.ravel()
    model = ContactModel(nodes, source=source, length_unit=unit, faces=faces)
    nt = len(data["tri"])
    t_conn = inverse[:3 * nt].reshape(-1, 3)
    q_conn = inverse[3 * nt:].reshape(-1, 4)
    if nt:
        tri = convert.bezier6_to_tri(data["tri"][:, :6])
        model.add_patches("tri", t_conn, data["tri"][:, 6:], tri.c, [h[1] for h in heads["tri"]])
    if len(data["quad"]):
        net = data["quad"][:, :9].reshape(-1, 3, 3, 3).transpose(0, 2, 1, 3)
        try:
            quad = convert.bezier_net_to_quad(net)
        except ValueError as exc:
            raise BezierFormatError("%s: %s" % (name, exc)) from None
        model.add_patches("quad", q_conn, data["quad"][:, 9:], quad.c, [h[1] for h in heads["quad"]])
    return model


def read(path):
    with open(path, "r", encoding="utf-8") as fh:
        return loads(fh.read(), str(path))
