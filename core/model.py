# SPDX-License-Identifier: LGPL-2.1-or-later
"""The contact-surface model: shared nodes, Nagata patches per CAD face, and its native JSON.

The native JSON ("nagata-patches", version 1) is documented in docs/native-json.md.
Patch nodes are counter-clockwise seen from the side the normals point to; "normals" are
the unit corner normals (sharp edges keep one per face), "c" the edge vectors in SEED.md
edge order (triangle 12, 23, 13; quad 12, 23, 43, 14), so that every patch is exactly the
SEED.md formula evaluated from its nodes and c.
"""
import json
import math

import numpy as np

from .nagata import QuadPatches, TriPatches

FORMAT = "nagata-patches"
VERSION = 1


class ModelError(ValueError):
    """A native file or model that breaks the format."""


class ContactModel:
    """nodes (N, 3); per kind ("tri", "quad"): connectivity (P, k) int, normals (P, k, 3),
    c (P, k, 3), face (P,) 1-based CAD face index; faces: list of dicts (index, type,
    params, flipped, measured, status, ...); plus source, length_unit, tolerance."""

    KINDS = ("tri", "quad")

    def __init__(self, nodes, source="", length_unit="mm", tolerance=None, faces=None):
        self.nodes = np.asarray(nodes, dtype=float).reshape(-1, 3)
        self.source = source
        self.length_unit = length_unit
        self.tolerance = dict(tolerance or {"radial_percent": None, "normal_deg": None, "distance": None})
        self.faces = list(faces or [])
        self.blocks = {}
        for kind in self.KINDS:
            k = 3 if kind == "tri" else 4
            self.blocks[kind] = {"conn": np.zeros((0, k), dtype=np.int64),
                                 "normals": np.zeros((0, k, 3)),
                                 "c": np.zeros((0, k, 3)),
                                 "face": np.zeros(0, dtype=np.int64)}
        self.extra = {}

    def add_patches(self, kind, conn, normals, c, face):
        b = self.blocks[kind]
        conn = np.asarray(conn, dtype=np.int64).reshape(-1, b["conn"].shape[1])
        face = np.broadcast_to(np.asarray(face, dtype=np.int64), (len(conn),))
        b["conn"] = np.concatenate([b["conn"], conn])
        b["normals"] = np.concatenate([b["normals"], np.asarray(normals, float).reshape(len(conn), -1, 3)])
        b["c"] = np.concatenate([b["c"], np.asarray(c, float).reshape(len(conn), -1, 3)])
        b["face"] = np.concatenate([b["face"], face])

    def patches(self, kind, face=None):
        """The patch set of one kind (optionally of one CAD face) as TriPatches/QuadPatches."""
        b = self.blocks[kind]
        sel = slice(None) if face is None else (b["face"] == face)
        cls = TriPatches if kind == "tri" else QuadPatches
        return cls(self.nodes[b["conn"][sel]], b["c"][sel], b["normals"][sel])

    def patch_count(self):
        return sum(len(b["conn"]) for b in self.blocks.values())

    def face(self, index):
        for f in self.faces:
            if f["index"] == index:
                return f
        raise KeyError(index)

    # ------------------------------------------------------------ native JSON
    def to_dict(self):
        # patches grouped by face, triangles before quads within a face: stable and readable
        face = np.concatenate([np.asarray(self.blocks[k]["face"], np.int64) for k in self.KINDS])
        kind = np.concatenate([np.full(len(self.blocks[k]["conn"]), j) for j, k in enumerate(self.KINDS)])
        row = np.concatenate([np.arange(len(self.blocks[k]["conn"])) for k in self.KINDS])
        order = np.lexsort((row, kind, face))
        # (whole arrays to lists at once: row by row took seconds on 277 697 patches)
        lists = [{key: self.blocks[k][key].tolist() for key in ("conn", "normals", "c")}
                 for k in self.KINDS]
        patches = [{"face": f, "nodes": lists[k]["conn"][i], "normals": lists[k]["normals"][i],
                    "c": lists[k]["c"][i]}
                   for f, k, i in zip(face[order].tolist(), kind[order].tolist(), row[order].tolist())]
        doc = {"format": FORMAT, "version": VERSION, "source": self.source,
               "length_unit": self.length_unit, "tolerance": self.tolerance,
               "nodes": self.nodes.tolist(), "faces": self.faces, "patches": patches}
        doc.update(self.extra)
        return doc

    @classmethod
    def from_dict(cls, doc, name="<json>"):
        """The model of a parsed native document; ModelError (naming `name`, the file, and
        the offending field) for anything that breaks the format."""
        if not isinstance(doc, dict) or doc.get("format") != FORMAT:
            raise ModelError("%s: not a %s file" % (name, FORMAT))
        if doc.get("version") != VERSION:
            raise ModelError("%s: unsupported %s version %r" % (name, FORMAT, doc.get("version")))
        for key in ("nodes", "patches"):
            if key not in doc:
                raise ModelError("%s: malformed %s file (no %r)" % (name, FORMAT, key))
        nodes = _as_floats(_check_rows(doc["nodes"], 3, name, "nodes"), 3, name)
        faces = doc.get("faces") or []
        if not isinstance(faces, list) or not all(isinstance(f, dict) for f in faces):
            raise ModelError("%s: malformed %s file ('faces' must be a list of objects)" % (name, FORMAT))
        tolerance = doc.get("tolerance")
        if tolerance is not None and not isinstance(tolerance, dict):
            raise ModelError("%s: malformed %s file ('tolerance' must be an object)" % (name, FORMAT))
        for key in ("source", "length_unit"):
            if key in doc and not isinstance(doc[key], str):
                raise ModelError("%s: malformed %s file (%r must be a string)" % (name, FORMAT, key))
        model = cls(nodes, doc.get("source", ""), doc.get("length_unit", "mm"), tolerance, faces)
        if not isinstance(doc["patches"], list):
            raise ModelError("%s: malformed %s file ('patches' must be a list)" % (name, FORMAT))
        groups = {"tri": [], "quad": []}
        for i, p in enumerate(doc["patches"]):
            where = "patch %d" % i
            if not isinstance(p, dict) or not all(k in p for k in ("face", "nodes", "normals", "c")):
                raise ModelError("%s: %s needs 'face', 'nodes', 'normals' and 'c'" % (name, where))
            conn = p["nodes"]
            if not isinstance(conn, list) or len(conn) not in (3, 4):
                raise ModelError("%s: %s must have 3 or 4 nodes" % (name, where))
            if not all(_is_int(k) for k in conn):
                raise ModelError("%s: %s node indices must be integers" % (name, where))
            if not all(0 <= k < len(nodes) for k in conn):
                raise ModelError("%s: %s node index out of range (0..%d)" % (name, where, len(nodes) - 1))
            if not _is_int(p["face"]):
                raise ModelError("%s: %s face must be an integer" % (name, where))
            normals = _check_rows(p["normals"], 3, name, where + " normals")
            c = _check_rows(p["c"], 3, name, where + " c")
            if len(normals) != len(conn) or len(c) != len(conn):
                raise ModelError("%s: %s needs one normal and one c per node (%d)" % (name, where, len(conn)))
            groups["tri" if len(conn) == 3 else "quad"].append((conn, normals, c, p["face"]))
        try:
            for kind, ps in groups.items():
                if ps:
                    model.add_patches(kind, [q[0] for q in ps], [q[1] for q in ps], [q[2] for q in ps],
                                      [q[3] for q in ps])
        except (OverflowError, ValueError, TypeError) as exc:
            raise ModelError("%s: malformed %s file (%s)" % (name, FORMAT, exc)) from exc
        model.extra = {k: v for k, v in doc.items() if k not in
                       ("format", "version", "source", "length_unit", "tolerance", "nodes", "faces", "patches")}
        return model


def _is_int(value):
    return isinstance(value, int) and not isinstance(value, bool)


def _check_rows(value, width, name, what):
    """`value` if it is a list of `width`-number lists (null allowed: it is how NaN is written)."""
    if not isinstance(value, list) or not all(isinstance(r, list) and len(r) == width for r in value):
        raise ModelError("%s: malformed %s file (%s must be a list of %d-number lists)"
                         % (name, FORMAT, what, width))
    if not all(v is None or (type(v) in (int, float)) for r in value for v in r):
        raise ModelError("%s: malformed %s file (%s must hold numbers)" % (name, FORMAT, what))
    return value


def _as_floats(rows, width, name="<json>"):
    """Checked rows as a float array, null as NaN."""
    try:
        return np.array(rows, dtype=float).reshape(-1, width)
    except OverflowError as exc:
        raise ModelError("%s: malformed %s file (%s)" % (name, FORMAT, exc)) from exc


def _json_default(obj):
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return float(obj)
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    raise TypeError("not JSON serialisable: %r" % type(obj))


def _clean(obj):
    """NaN and inf are not JSON: write them as null."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    return obj


def dumps(model):
    """Native JSON text; deterministic (same model, same bytes)."""
    doc = model.to_dict()
    # the nodes and patches, nearly all of the text, are cleaned only if numpy finds a
    # value that is not finite (cleaning them value by value after a JSON round trip made
    # this take 23.4 s for the 277 697 patches of pyocc_11752.stp, 7.0 s now)
    finite = np.isfinite(model.nodes).all() and all(
        np.isfinite(b[k]).all() for b in model.blocks.values() for k in ("normals", "c"))
    keys = list(doc)
    heavy = {k: doc.pop(k) for k in ("nodes", "patches")} if finite else {}
    doc = _clean(json.loads(json.dumps(doc, default=_json_default)))
    doc = {k: heavy[k] if k in heavy else doc[k] for k in keys}       # (the same key order)
    return json.dumps(doc, indent=None, separators=(",", ":"), allow_nan=False,
                      default=_json_default) + "\n"


def loads(text, name="<json>"):
    """Model from native JSON text; ModelError naming `name` for anything malformed."""
    if isinstance(text, (bytes, bytearray)):
        try:
            text = text.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise ModelError("%s: not UTF-8 text (%s)" % (name, exc)) from exc
    try:
        doc = json.loads(text)
    except (ValueError, RecursionError) as exc:
        raise ModelError("%s: not JSON (%s)" % (name, exc)) from exc
    return ContactModel.from_dict(doc, name)


def read(path):
    """Model from a native JSON file; ModelError naming the file if it cannot be read or is malformed."""
    try:
        with open(path, "rb") as fh:
            data = fh.read()
    except OSError as exc:
        raise ModelError("%s: cannot read (%s)" % (path, exc.strerror or exc)) from exc
    return loads(data, str(path))


def write(model, path):
    """Write the native JSON of `model` to `path` (the bytes of dumps)."""
    with open(path, "w", encoding="utf-8", newline="\n") as fh:
        fh.write(dumps(model))
