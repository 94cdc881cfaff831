# SPDX-License-Identifier: LGPL-2.1-or-later
"""Every export format written and read back by a real reader (gmsh, meshio, FreeCAD, a
column-exact keyword parser, the workbench's own Bezier reader), checked numerically
against the Nagata patches of models built here from core."""
import os
import re
import sys

import numpy as np
import pytest

from core import convert
from core.model import ContactModel, loads
from core.nagata import QuadPatches, TriPatches, tangent_edge_c
from NagataWB.exporters import export, output
from NagataWB.exporters import bezier_text, common

RNG = np.random.default_rng(20261213)


# ------------------------------------------------------------------ test models
def _cylinder_grid(n, m, r=1.0, h=2.83):
    th = np.linspace(0, np.pi / 2, n + 1)
    z = np.linspace(0, h, m + 1)
    T, Z = np.meshgrid(th, z, indexing="ij")
    nodes = np.stack([r * np.cos(T), r * np.sin(T), Z], axis=-1).reshape(-1, 3)
    idx = np.arange((n + 1) * (m + 1)).reshape(n + 1, m + 1)
    conn = np.stack([idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]], axis=-1).reshape(-1, 4)
    normals = nodes.copy()
    normals[:, 2] = 0
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    return nodes, conn, normals, th, idx


def cylinder_model(n=4, m=2, face=7):
    """Quarter cylinder r = 1, h = 2.83 (the seed's), quads, analytic normals."""
    nodes, conn, normals, _, _ = _cylinder_grid(n, m)
    p = QuadPatches.from_normals(nodes[conn], normals[conn])
    model = ContactModel(nodes, source="quarter cylinder", faces=[
        {"index": face, "type": "cylinder", "params": {"radius": 1.0},
         "measured": {"max_radial_percent": 0.0188, "max_normal_deg": 0.0846, "max_distance": None},
         "status": "ok"}])
    model.add_patches("quad", conn, p.normals, p.c, face)
    return model


def sphere_model(n=3, face=2):
    """Sphere octant r = 1 from the octant triangle, triangles, analytic normals."""
    index, pts = {}, []
    for i in range(n + 1):
        for j in range(n + 1 - i):
            index[(i, j)] = len(pts)
            pts.append([i, j, n - i - j])
    pts = np.array(pts, float)
    pts /= np.linalg.norm(pts, axis=1, keepdims=True)
    tris = []
    for i in range(n):
        for j in range(n - i):
            tris.append((index[(i + 1, j)], index[(i, j + 1)], index[(i, j)]))
            if i + j + 1 < n:
                tris.append((index[(i + 1, j)], index[(i + 1, j + 1)], index[(i, j + 1)]))
    conn = np.array(tris)
    p = TriPatches.from_normals(pts[conn], pts[conn])
    model = ContactModel(pts, source="sphere octant", faces=[
        {"index": face, "type": "sphere", "params": {"radius": 1.0}, "measured": {}, "status": "ok"}])
    model.add_patches("tri", conn, p.normals, p.c, face)
    return model


def mixed_model(n=4, m=2):
    """Quarter cylinder (face 3, quads) and its bottom cap (face 1, triangles) meeting at a
    sharp edge: rim nodes carry a radial normal in face 3 and (0, 0, -1) in face 1; the rim
    edges use the tangent-based curve on both sides, so the two faces share them."""
    nodes, conn, normals, th, idx = _cylinder_grid(n, m)
    qp = QuadPatches.from_normals(nodes[conn], normals[conn])
    qc = qp.c.copy()
    t = np.stack([-np.sin(th), np.cos(th), np.zeros_like(th)], axis=1)
    qc[np.arange(n) * m, 0] = tangent_edge_c(nodes[idx[:-1, 0]], nodes[idx[1:, 0]], t[:-1], t[1:])
    centre = len(nodes)
    nodes = np.vstack([nodes, [[0.0, 0.0, 0.0]]])
    tconn = np.stack([np.full(n, centre), idx[1:, 0], idx[:-1, 0]], axis=1)
    tn = np.tile([0.0, 0.0, -1.0], (n, 3, 1))
    tc = TriPatches.from_normals(nodes[tconn], tn).c.copy()
    tc[:, 1] = tangent_edge_c(nodes[idx[1:, 0]], nodes[idx[:-1, 0]], -t[1:], -t[:-1])
    model = ContactModel(nodes, source="cylinder with cap", faces=[
        {"index": 1, "type": "plane", "params": {},
         "measured": {"max_radial_percent": None, "max_normal_deg": 0.5, "max_distance": 1e-3}, "status": "ok"},
        {"index": 3, "type": "cylinder", "params": {"radius": 1.0},
         "measured": {"max_radial_percent": 0.0188, "max_normal_deg": 0.0846, "max_distance": 2e-4},
         "status": "ok"}])
    model.add_patches("quad", conn, qp.normals, qc, 3)
    model.add_patches("tri", tconn, tn, tc, 1)
    return model


MODELS = {"cylinder": cylinder_model, "sphere": sphere_model, "mixed": mixed_model}


@pytest.fixture(params=sorted(MODELS))
def model(request):
    return MODELS[request.param]()


# ------------------------------------------------------------------ references
def size(model):
    return float(np.linalg.norm(np.ptp(model.nodes, axis=0)))


def random_uv(kind, k):
    u, v = RNG.random(k), RNG.random(k)
    if kind == "tri":   # 0 <= zeta <= eta <= 1
        u, v = np.maximum(u, v), np.minimum(u, v)
    return u, v


def patch_list(model):
    """[(kind, local index, face)] in patch order (native-JSON order)."""
    order = common.PatchOrder(model)
    names = {0: "tri", 1: "quad"}
    return [(names[int(k)], int(i), int(f)) for k, i, f in zip(order.kind, order.local, order.face)]


def shape_quadratic(kind, u, v):
    """Independent TRI6 / QUAD8 shape functions (FE node order: corners, then mid-edges
    12, 23, 3(4)1) at Nagata local coordinates: quad (xi, eta) in [0, 1]^2, triangle
    (eta, zeta) with barycentrics (1 - eta, eta - zeta, zeta)."""
    if kind == "tri":
        l1, l2, l3 = 1 - u, u - v, v
        return np.stack([l1 * (2 * l1 - 1), l2 * (2 * l2 - 1), l3 * (2 * l3 - 1),
                         4 * l1 * l2, 4 * l2 * l3, 4 * l3 * l1], axis=-1)
    r, s = 2 * u - 1, 2 * v - 1
    corners = [(-1, -1), (1, -1), (1, 1), (-1, 1)]
    n = [0.25 * (1 + r * a) * (1 + s * b) * (r * a + s * b - 1) for a, b in corners]
    n += [0.5 * (1 - r * r) * (1 - s), 0.5 * (1 + r) * (1 - s * s),
          0.5 * (1 - r * r) * (1 + s), 0.5 * (1 - r) * (1 - s * s)]
    return np.stack(n, axis=-1)


def check_quadratic_elements(model, elements, points, tol=1e-12):
    """elements: [(kind, node ids into points)] in patch order; each element evaluated by
    its shape functions must be the Nagata patch at random points."""
    scale = size(model)
    worst = 0.0
    for (kind, i, _), (ekind, ids) in zip(patch_list(model), elements):
        assert ekind == kind
        u, v = random_uv(kind, 7)
        x_fe = shape_quadratic(kind, u, v) @ points[np.asarray(ids)]
        x_ng = model.patches(kind).evaluate(u, v)[i]
        worst = max(worst, float(np.abs(x_fe - x_ng).max()))
    assert worst <= tol * scale, "element off its patch by %.3g (size %.3g)" % (worst, scale)
    return worst


# ------------------------------------------------------------------ registry and API
def test_registry_names_every_format():
    assert {"json", "msh", "vtu", "inp", "inp-exact", "k", "k-flat", "bez", "step", "iges"} <= set(export.FORMATS)
    exts = [e for f in export.FORMATS.values() for e in f.extensions]
    assert len(exts) == len(set(exts))
    for f in export.FORMATS.values():
        assert f.description and all(e.startswith(".") for e in f.extensions)


def test_unknown_format_and_empty_model(tmp_path):
    with pytest.raises(export.InputError, match="unknown"):
        export.export(cylinder_model(), "stl", tmp_path / "x.stl")
    with pytest.raises(export.InputError, match="no patches"):
        export.export(ContactModel(np.zeros((0, 3))), "json", tmp_path / "x.json")
    assert not list(tmp_path.iterdir())


def test_write_all_checks_every_target_first(tmp_path):
    m = cylinder_model()
    (tmp_path / "tool.vtu").write_text("keep")
    with pytest.raises(output.OutputExists, match="tool.vtu"):
        export.write_all(m, tmp_path, "tool", ["json", "vtu", "inp"])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tool.vtu"]
    assert (tmp_path / "tool.vtu").read_text() == "keep"
    paths = export.write_all(m, tmp_path, "tool", ["json", "vtu", "inp"], force=True)
    assert [os.path.basename(p) for p in paths] == ["tool.nagata.json", "tool.vtu", "tool.inp"]
    assert (tmp_path / "tool.vtu").read_text() != "keep"


# ------------------------------------------------------------------ native JSON
def test_json_round_trip(model, tmp_path):
    path = export.export(model, "json", tmp_path / "m.json")
    back = loads(open(path).read())
    np.testing.assert_array_equal(back.nodes, model.nodes)
    for kind in ("tri", "quad"):
        for key in ("conn", "normals", "c", "face"):
            np.testing.assert_array_equal(back.blocks[kind][key], model.blocks[kind][key])
    assert back.faces == model.faces


# ------------------------------------------------------------------ Gmsh MSH 4.1
def _gmsh_running(gmsh):
    try:
        return bool(gmsh.option.getString("General.Version"))
    except Exception:
        return False


def _read_msh(path):
    import gmsh
    owner = not _gmsh_running(gmsh)   # another test may hold a session: do not end it
    if owner:
        gmsh.initialize([], False)
    gmsh.model.add("read_back")
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.merge(str(path))
        tags, coord, _ = gmsh.model.mesh.getNodes()
        coords = dict(zip(tags.tolist(), coord.reshape(-1, 3)))
        groups = {}
        for dim, tag in gmsh.model.getPhysicalGroups():
            ents = gmsh.model.getEntitiesForPhysicalGroup(dim, tag)
            groups[gmsh.model.getPhysicalName(dim, tag)] = (tag, [int(e) for e in ents])
        elements = {}
        for _, ent in gmsh.model.getEntities(2):
            types, etags, enodes = gmsh.model.mesh.getElements(2, ent)
            for t, et, en in zip(types, etags, enodes):
                k = {9: 6, 16: 8}[int(t)]
                for tag, nodes in zip(et.tolist(), en.reshape(-1, k).tolist()):
                    elements[tag] = (int(t), int(ent), nodes)
        # gmsh's own Lagrange bases for TRI6 / QUAD8 at reference points
        bases = {}
        for t, pts in ((9, np.array([0.2, 0.3, 0.0, 0.6, 0.1, 0.0])), (16, np.array([-0.5, 0.2, 0.0, 0.7, -0.9, 0.0]))):
            _, bf, _ = gmsh.model.mesh.getBasisFunctions(t, pts.tolist(), "Lagrange")
            bases[t] = (pts.reshape(-1, 3)[:, :2], np.asarray(bf).reshape(2, -1))
    finally:
        if owner:
            gmsh.finalize()
        else:
            gmsh.model.remove()
    return coords, groups, elements, bases


def test_msh_read_back_by_gmsh(model, tmp_path):
    path = export.export(model, "msh", tmp_path / "m.msh")
    assert open(path).readline().strip() == "$MeshFormat"
    assert open(path).readlines()[1].split()[0] == "4.1"
    coords, groups, elements, bases = _read_msh(path)
    mesh = common.QuadraticMesh(model)
    # node coordinates: exactly the model nodes and the exact mid-edge nodes
    for tag, xyz in coords.items():
        np.testing.assert_allclose(xyz, mesh.points[tag - 1], rtol=0, atol=1e-15 * size(model))
    # one physical group per CAD face, named face_<n>, on the entity of that face
    faces = sorted({f for _, _, f in patch_list(model)})
    assert sorted(groups) == ["face_%d" % f for f in sorted(faces, key=lambda f: "face_%d" % f)]
    for f in faces:
        assert groups["face_%d" % f] == (f, [f])
    # element types, counts, connectivity; patch p is element p + 1
    plist = patch_list(model)
    assert sorted(elements) == list(range(1, len(plist) + 1))
    for p, (kind, i, f) in enumerate(plist):
        etype, ent, nodes = elements[p + 1]
        assert etype == {"tri": 9, "quad": 16}[kind] and ent == f
        assert nodes == (mesh.conn[kind][i] + 1).tolist()
    # gmsh's own shape functions reproduce every Nagata patch
    scale = size(model)
    for p, (kind, i, f) in enumerate(plist):
        etype, _, nodes = elements[p + 1]
        ref, bf = bases[etype]
        x_gmsh = bf @ np.array([coords[n] for n in nodes])
        if kind == "quad":
            u, v = (ref[:, 0] + 1) / 2, (ref[:, 1] + 1) / 2
        else:   # gmsh triangle (r, s): barycentrics (1 - r - s, r, s)
            u, v = ref[:, 0] + ref[:, 1], ref[:, 1]
        x_ng = model.patches(kind).evaluate(u, v)[i]
        assert np.abs(x_gmsh - x_ng).max() <= 1e-12 * scale


def test_msh_numbers_from_first_node_and_element(tmp_path):
    model = cylinder_model()
    path = export.export(model, "msh", tmp_path / "m.msh", first_node=501, first_element=9001)
    coords, _, elements, _ = _read_msh(path)
    mesh = common.QuadraticMesh(model)
    assert sorted(coords) == list(range(501, 501 + len(mesh.points)))
    plist = patch_list(model)
    assert sorted(elements) == list(range(9001, 9001 + len(plist)))
    for p, (kind, i, _) in enumerate(plist):
        assert elements[9001 + p][2] == (mesh.conn[kind][i] + 501).tolist()


def test_msh_mid_nodes_shared_only_where_they_coincide():
    m = mixed_model()
    mesh = common.QuadraticMesh(m)
    edges = {}
    for kind in ("tri", "quad"):
        conn = mesh.conn[kind]
        k = conn.shape[1] // 2
        for e in range(len(conn)):
            for j, (a, b) in enumerate(common.MID_EDGES[kind]):
                key = tuple(sorted((conn[e, a], conn[e, b])))
                edges.setdefault(key, set()).add(conn[e, k + j])
    # every edge, the sharp rim (tangent curve on both sides) included, has one mid node
    assert all(len(v) == 1 for v in edges.values())
    # a crease whose sides were built from different normals keeps two mid nodes
    # (the cap's own normals give a straight rim, the cylinder's an arc)
    bad = mixed_model()
    tb = bad.blocks["tri"]
    tb["c"] = TriPatches.from_normals(bad.nodes[tb["conn"]], tb["normals"]).c
    mesh = common.QuadraticMesh(bad)
    rim_quads = mesh.conn["quad"][np.arange(4) * 2, 4]
    rim_tris = mesh.conn["tri"][:, 4]
    assert not set(rim_quads) & set(rim_tris)
    assert len(mesh.points) == len(bad.nodes) + len(edges) + 4


def test_msh_leaves_a_running_gmsh_session_alone(tmp_path):
    import gmsh
    owner = not _gmsh_running(gmsh)
    if owner:
        gmsh.initialize([], False)
    previous = gmsh.option.getNumber("Mesh.MshFileVersion")
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add("users_model")
        gmsh.option.setNumber("Mesh.MshFileVersion", 2.2)
        export.export(cylinder_model(), "msh", tmp_path / "m.msh")
        assert gmsh.model.getCurrent() == "users_model"
        assert gmsh.option.getNumber("Mesh.MshFileVersion") == 2.2
        assert gmsh.option.getString("General.Version")   # still initialised
        gmsh.model.remove()
    finally:
        gmsh.option.setNumber("Mesh.MshFileVersion", previous)
        if owner:
            gmsh.finalize()
    assert open(tmp_path / "m.msh").readlines()[1].split()[0] == "4.1"


def test_msh_binary_read_back_by_gmsh(tmp_path):
    m = mixed_model()
    path = export.export(m, "msh", tmp_path / "b.msh", binary=True)
    assert open(path, "rb").read().splitlines()[1].split() == [b"4.1", b"1", b"8"]
    coords, groups, elements, _ = _read_msh(path)
    mesh = common.QuadraticMesh(m)
    for tag, xyz in coords.items():
        np.testing.assert_array_equal(xyz, mesh.points[tag - 1])   # binary: the same doubles
    assert sorted(groups) == ["face_1", "face_3"] and len(elements) == m.patch_count()


# ------------------------------------------------------------------ VTU
def test_vtu_read_back_by_meshio(model, tmp_path):
    import meshio
    path = export.export(model, "vtu", tmp_path / "m.vtu")
    mesh = meshio.read(path)
    plist = patch_list(model)
    elements = []
    for block in mesh.cells:
        kind = {"triangle6": "tri", "quad8": "quad"}[block.type]
        elements += [(kind, ids) for ids in block.data]
    # meshio groups consecutive cells of one type; patch order is by face, tri before quad
    assert len(elements) == len(plist)
    face = np.concatenate(mesh.cell_data["face"])
    patch = np.concatenate(mesh.cell_data["patch"])
    np.testing.assert_array_equal(patch, np.arange(len(plist)) + 1)
    np.testing.assert_array_equal(face, [f for _, _, f in plist])
    check_quadratic_elements(model, elements, mesh.points)
    # point normals: the model's corner normals at corners, unit everywhere
    normals = mesh.point_data["Normals"]
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-14)
    for (kind, i, _), (_, ids) in zip(plist, elements):
        k = common.CORNERS[kind]
        np.testing.assert_allclose(normals[ids[:k]], model.blocks[kind]["normals"][i], atol=1e-15)
        # a mid-edge normal is the patch normal there (averaged where shared: close to it)
        u, v = common.MID_UV[kind]
        n_mid = model.patches(kind).evaluate(u, v, derivatives=True)[3][i]
        assert np.all(np.einsum("ij,ij->i", normals[ids[k:]], n_mid) > np.cos(np.radians(5)))
    # error fields from the faces' measured maxima
    by_face = {f["index"]: f["measured"] for f in model.faces}
    for name in ("max_radial_percent", "max_normal_deg", "max_distance"):
        values = [by_face[f].get(name) for _, _, f in plist]
        if all(v is None for v in values):
            assert "face_" + name not in mesh.cell_data
        else:
            got = np.concatenate(mesh.cell_data["face_" + name])
            want = np.array([np.nan if v is None else v for v in values])
            np.testing.assert_array_equal(got, want)


def test_vtu_splits_points_at_sharp_edges_and_takes_patch_fields(tmp_path):
    import meshio
    m = mixed_model()
    p = m.patch_count()
    m.extra["patch_max_radial_percent"] = list(RNG.random(p))
    m.extra["patch_max_normal_deg"] = [None] + list(RNG.random(p - 1))
    mesh = meshio.read(export.export(m, "vtu", tmp_path / "m.vtu"))
    # the 5 rim nodes appear twice (radial and -z normals), every other node once
    corners = {tuple(x) for kind in ("tri", "quad") for x in m.nodes[m.blocks[kind]["conn"].ravel()]}
    rim = np.nonzero(np.isclose(m.nodes[:, 2], 0) & np.isclose(np.linalg.norm(m.nodes, axis=1), 1))[0]
    assert len(rim) == 5
    for r in rim:
        at = np.nonzero(np.all(mesh.points == m.nodes[r], axis=1))[0]
        assert len(at) == 2
        n = mesh.point_data["Normals"][at]
        assert sorted(np.round(n[:, 2], 12)) == [-1.0, 0.0]
    n_corner_points = sum(np.any(np.all(mesh.points == np.array(c), axis=1)) for c in corners)
    assert n_corner_points == len(corners)
    np.testing.assert_array_equal(np.concatenate(mesh.cell_data["patch_max_radial_percent"]),
                                  m.extra["patch_max_radial_percent"])
    got = np.concatenate(mesh.cell_data["patch_max_normal_deg"])
    assert np.isnan(got[0]) and np.array_equal(got[1:], m.extra["patch_max_normal_deg"][1:])
    # no per-patch distance: the face maxima fill in
    assert "face_max_distance" in mesh.cell_data and "face_max_radial_percent" not in mesh.cell_data


def test_vtu_refuses_a_patch_array_of_the_wrong_length(tmp_path):
    m = mixed_model()
    m.extra["patch_max_distance"] = [0.1, 0.2]
    with pytest.raises(export.InputError, match="patch_max_distance.*2 values for 12 patches"):
        export.export(m, "vtu", tmp_path / "m.vtu")
    assert not list(tmp_path.iterdir())


# ------------------------------------------------------------------ Abaqus
def parse_inp(text):
    """Keyword blocks [(keyword, {param: value}, [data lines])] of an Abaqus input file."""
    blocks = []
    for line in text.splitlines():
        if line.startswith("**") or not line.strip():
            continue
        if line.startswith("*"):
            head = [s.strip() for s in line[1:].split(",")]
            params = {}
            for p in head[1:]:
                k, _, v = p.partition("=")
                params[k.strip().upper()] = v.strip()
            blocks.append((head[0].upper(), params, []))
        else:
            blocks[-1][2].append([s.strip() for s in line.split(",")])
    return blocks


def _meshio_with_rigid_types(meshio):
    # meshio's Abaqus table lacks R3D4 (it has R3D3): add it, the reader itself is unchanged
    from meshio.abaqus import _abaqus
    _abaqus.abaqus_to_meshio_type.setdefault("R3D4", "quad")
    return meshio


def _meshio_with_ccx_types(meshio):
    # nor S6, the 6-node shell of CalculiX (the reader itself is unchanged)
    from meshio.abaqus import _abaqus
    _abaqus.abaqus_to_meshio_type.setdefault("S6", "triangle6")
    return meshio


def assert_fe_reals(got, want):
    """Numbers of an FE deck: 14 significant digits (common.FE_REAL), below 1e-99 zero."""
    want = np.where(np.abs(want) < 1e-99, 0.0, want)
    np.testing.assert_allclose(got, want, rtol=6e-14, atol=0)


def assert_fields_fit(text, width=20):
    """Every comma-separated field of every keyword data line within width characters
    (ccx cuts numbers there, Abaqus allows no more)."""
    keyword = None
    for line in text.splitlines():
        assert len(line) <= 256
        if line.startswith("*"):
            keyword = keyword if line.startswith("**") else line.split(",")[0].upper()
            continue
        if keyword == "*HEADING":   # free text
            continue
        for f in line.split(","):
            assert len(f.strip()) <= width, line


DECKS = {"inp": (False, {"tri": "R3D3", "quad": "R3D4"}),
         "inp-exact": (True, {"tri": "STRI65", "quad": "S8R"}),
         "ccx": (True, {"tri": "S6", "quad": "S8R"})}


@pytest.mark.parametrize("first", [(None, None), (1001, 501)], ids=["from1", "offset"])
@pytest.mark.parametrize("fmt", sorted(DECKS))
def test_abaqus_blocks_nodes_normals(model, fmt, first, tmp_path):
    import meshio
    _meshio_with_ccx_types(_meshio_with_rigid_types(meshio))
    exact, types = DECKS[fmt]
    ccx = fmt == "ccx"
    n0, e0 = (first[0] or 1), (first[1] or 1)
    path = export.export(model, fmt, tmp_path / ("m" + export.FORMATS[fmt].extensions[0]),
                         first_node=first[0], first_element=first[1])
    text = open(path).read()
    assert_fields_fit(text)
    blocks = parse_inp(text)
    keywords = [b[0] for b in blocks]
    # the CalculiX deck is for *INCLUDE: model data only
    assert ("HEADING" in keywords) != ccx and "STEP" not in keywords and "BOUNDARY" not in keywords
    plist = patch_list(model)
    points = common.QuadraticMesh(model).points if exact else model.nodes
    conn = common.QuadraticMesh(model).conn if exact else {k: model.blocks[k]["conn"] for k in ("tri", "quad")}
    # nodes: the points, then the reference node (and the rotation node of ccx)
    extra = 2 if ccx else 1
    node_blocks = [b for b in blocks if b[0] == "NODE"]
    assert len(node_blocks) == 1 and node_blocks[0][1] == {}
    nodes = np.array([[float(x) for x in row[1:]] for row in node_blocks[0][2]])
    assert_fe_reals(nodes[:-extra], points)
    assert [int(r[0]) for r in node_blocks[0][2]] == list(range(n0, n0 + len(points) + extra))
    ref, rot = n0 + len(points), n0 + len(points) + 1
    nsets = [b for b in blocks if b[0] == "NSET"]
    want_sets = [({"NSET": "TOOL_REF"}, [[str(ref)]])]
    if ccx:   # every element node in TOOL_NODES, the rigid body's node set
        want_sets = ([({"NSET": "TOOL_NODES", "GENERATE": ""}, [[str(n0), str(ref - 1), "1"]])] + want_sets
                     + [({"NSET": "TOOL_ROT"}, [[str(rot)]])])
    assert [(b[1], b[2]) for b in nsets] == want_sets
    for row in nodes[len(points):]:
        assert_fe_reals(row, 0.5 * (points.min(axis=0) + points.max(axis=0)))
    # elements: ids in patch order, one block per element type
    elem = {}
    for kw, params, rows in blocks:
        if kw == "ELEMENT":
            kind = {v: k for k, v in types.items()}[params["TYPE"]]
            for r in rows:
                elem[int(r[0])] = (kind, [int(x) for x in r[1:]])
    assert sorted(elem) == list(range(e0, e0 + len(plist)))
    for p, (kind, i, _) in enumerate(plist):
        assert elem[e0 + p] == (kind, (conn[kind][i] + n0).tolist())
    # element sets per face, the TOOL set, rigid body, surface
    sets = {b[1]["ELSET"]: b for b in blocks if b[0] == "ELSET"}
    faces = sorted({f for _, _, f in plist})
    for f in faces:
        kw, params, rows = sets["FACE_%d" % f]
        assert "GENERATE" in params
        a, b, step = (int(x) for x in rows[0])
        assert [plist[e - e0][2] for e in range(a, b + 1, step)] == [f] * sum(1 for q in plist if q[2] == f)
    assert [x for row in sets["TOOL"][2] for x in row] == ["FACE_%d" % f for f in faces]
    rigid = [b for b in blocks if b[0] == "RIGID BODY"]
    want = {"REF NODE": str(ref), "ROT NODE": str(rot), "NSET": "TOOL_NODES"} if ccx else {"REF NODE": str(ref), "ELSET": "TOOL"}
    assert len(rigid) == 1 and rigid[0][1] == want
    surf = [b for b in blocks if b[0] == "SURFACE"]
    assert surf[0][1] == {"TYPE": "ELEMENT", "NAME": "TOOL_SURFACE"}
    assert surf[0][2] == [["FACE_%d" % f, "SPOS"] for f in faces]
    if exact:
        assert keywords.index("SHELL SECTION") < keywords.index("RIGID BODY")
        assert sets and [b for b in blocks if b[0] == "MATERIAL"]
        section = [b for b in blocks if b[0] == "SHELL SECTION"][0]
        assert float(section[2][0][0]) == pytest.approx(1e-3 * np.linalg.norm(np.ptp(points, axis=0)), rel=1e-13)
    # normals: every element node has one; corners carry the model's corner normal,
    # mid-edge nodes the patch's own normal there; ccx: one normal per node, the mean
    normal_blocks = [b for b in blocks if b[0] == "NORMAL"]
    assert len(normal_blocks) == 1 and normal_blocks[0][1] == ({} if ccx else {"TYPE": "ELEMENT"})
    normals = {(int(r[0]), int(r[1])): np.array([float(x) for x in r[2:]]) for r in normal_blocks[0][2]}
    assert len(normals) == sum(len(elem[e][1]) for e in elem)
    want = {}
    for p, (kind, i, _) in enumerate(plist):
        ids = elem[e0 + p][1]
        k = common.CORNERS[kind]
        for n, v in zip(ids[:k], model.blocks[kind]["normals"][i]):
            want[(e0 + p, n)] = v
        if exact:
            u, v = common.MID_UV[kind]
            n_mid = model.patches(kind).evaluate(u, v, derivatives=True)[3][i]
            for n, v in zip(ids[k:], n_mid):
                want[(e0 + p, n)] = v
    if ccx:
        total = {}
        for (e, n), v in want.items():
            total[n] = total.get(n, 0) + v
        want = {(e, n): total[n] / np.linalg.norm(total[n]) for (e, n) in want}
    keys = sorted(want)
    assert sorted(normals) == keys
    np.testing.assert_allclose([normals[q] for q in keys], [want[q] for q in keys], rtol=0, atol=1e-13)
    # meshio reads the mesh part independently (it keeps no element ids: its blocks are
    # the *ELEMENT blocks in file order, whose id columns the parser above read; its
    # points are in file order, numbered from n0)
    mesh = meshio.read(path, file_format="abaqus")
    assert_fe_reals(mesh.points[:len(points)], points)
    element_blocks = [rows for kw, _, rows in blocks if kw == "ELEMENT"]
    assert len(mesh.cells) == len(element_blocks)
    name = {"triangle": "tri", "quad": "quad", "triangle6": "tri", "quad8": "quad"}
    by_id = {}
    for block, rows in zip(mesh.cells, element_blocks):
        assert len(block.data) == len(rows)
        for ids, r in zip(block.data, rows):
            by_id[int(r[0])] = (name[block.type], ids)
    read = [by_id[e0 + p] for p in range(len(plist))]
    for (kind, i, _), (rkind, ids) in zip(plist, read):
        assert rkind == kind
        assert_fe_reals(mesh.points[ids], points[conn[kind][i]])
    if exact:
        check_quadratic_elements(model, read, mesh.points)


@pytest.mark.parametrize("fmt", list(export.NUMBERED))
@pytest.mark.parametrize("bad", [0, -3, 2.5, "7", True])
def test_first_numbers_must_be_positive_integers(fmt, bad, tmp_path):
    for key in ("first_node", "first_element"):
        target = tmp_path / ("m" + export.FORMATS[fmt].extensions[0])
        with pytest.raises(export.InputError, match="must be a positive integer"):
            export.export(cylinder_model(), fmt, target, **{key: bad})
        assert not target.exists()


def test_numbers_too_large_for_the_deck_are_refused(tmp_path):
    target = tmp_path / "m.ccx.inp"
    with pytest.raises(export.InputError, match="exceed"):
        export.export(cylinder_model(), "ccx", target, first_node=2 ** 31 - 5)
    with pytest.raises(export.InputError, match="exceed"):
        export.export(cylinder_model(), "k", tmp_path / "m.k", first_element=99999999)
    assert not target.exists()


# ------------------------------------------------------------------ LS-DYNA
def parse_k(text):
    """Column-exact reader of the fixed-format cards the writer uses."""
    lines = text.splitlines()
    assert lines[0] == "*KEYWORD" and lines[-1] == "*END"
    blocks, cur = [], None
    for line in lines:
        if line.startswith("$"):
            continue
        if line.startswith("*"):
            cur = (line[1:].strip(), [])
            blocks.append(cur)
        else:
            cur[1].append(line)
    return blocks


def _fields(line, width, count):
    return [line[i * width:(i + 1) * width] for i in range(count)]


@pytest.mark.parametrize("fmt", ["k", "k-flat"])
def test_lsdyna_columns_and_geometry(model, fmt, tmp_path):
    exact = fmt == "k"
    path = export.export(model, fmt, tmp_path / ("m" + export.FORMATS[fmt].extensions[0]))
    blocks = parse_k(open(path).read())
    names = [b[0] for b in blocks]
    assert names[0] == "KEYWORD" and names[-1] == "END"
    for required in ("NODE", "SECTION_SHELL", "MAT_RIGID", "PART", "ELEMENT_SHELL"):
        assert required in names
    mesh = common.QuadraticMesh(model)
    points = mesh.points if exact else model.nodes
    conn = mesh.conn if exact else {k: model.blocks[k]["conn"] for k in ("tri", "quad")}
    # *NODE: I8, 3E16.0, 2F8.0 exactly
    rows = dict(blocks)["NODE"]
    assert all(len(r) == 72 for r in rows)
    nid = [int(r[:8]) for r in rows]
    xyz = np.array([[float(f) for f in _fields(r[8:56], 16, 3)] for r in rows])
    tcrc = [(float(r[56:64]), float(r[64:72])) for r in rows]
    assert nid == list(range(1, len(points) + 1)) and set(tcrc) == {(0.0, 0.0)}
    assert np.abs(xyz - points).max() <= 1e-13 * size(model)
    # sections, material, parts in 10-column fields
    sections = {}
    for name, rows in blocks:
        if name == "SECTION_SHELL":
            sid, elform = (int(f) for f in _fields(rows[0], 10, 2))
            sections[sid] = elform
            assert float(rows[1][:10]) > 0
    plist = patch_list(model)
    kinds = {k for k, _, _ in plist}
    want = {"tri": 24, "quad": 23} if exact else {"tri": 2, "quad": 2}
    assert set(sections.values()) == {want[k] for k in kinds}
    mat = dict(blocks)["MAT_RIGID"]
    assert int(mat[0][:10]) == 1 and len(mat) == 3
    parts = {}
    for name, rows in blocks:
        if name == "PART":
            pid, sid, mid = (int(f) for f in _fields(rows[1], 10, 3))
            parts[pid] = (rows[0], sid, mid)
            assert mid == 1
    # *ELEMENT_SHELL: 10 I8 fields EID PID N1..N8
    rows = dict(blocks)["ELEMENT_SHELL"]
    assert len(rows) == len(plist)
    elements = []
    for p, (r, (kind, i, f)) in enumerate(zip(rows, plist)):
        width = {("tri", True): 9, ("quad", True): 10, ("tri", False): 6, ("quad", False): 6}[(kind, exact)]
        assert len(r) == 8 * width
        vals = [int(x) for x in _fields(r, 8, width)]
        assert vals[0] == p + 1
        title, sid, _ = parts[vals[1]]
        assert title == "face_%d_%s" % (f, kind) and sections[sid] == want[kind]
        n = vals[2:]
        if kind == "tri":
            assert n[3] == n[2]     # N4 = N3
            n = n[:3] + n[4:]
        assert n == (conn[kind][i] + 1).tolist()
        elements.append((kind, np.array(n) - 1))
    if exact:
        check_quadratic_elements(model, elements, xyz, tol=1e-13)
    if len(parts) > 1:
        merged = [tuple(int(x) for x in _fields(r, 10, 2)) for r in dict(blocks)["CONSTRAINED_RIGID_BODIES"]]
        assert merged == [(1, pid) for pid in sorted(parts)[1:]]


def test_lsdyna_fixed_width_keeps_digits():
    from NagataWB.exporters.lsdyna import fixed_width
    for scale in (1e-3, 1.0, 7.5, 99.99, 1234.5, 9.9999e6):
        x = RNG.uniform(-scale, scale, 200)
        x[0] = -scale
        fmt = fixed_width(x)
        texts = [fmt % v for v in x]
        assert all(len(t) == 16 for t in texts)
        assert np.abs(np.array([float(t) for t in texts]) - x).max() <= 1e-13 * max(scale, 1.0) * 10


# ------------------------------------------------------------------ Bezier text
def test_bezier_text_round_trip(model, tmp_path):
    path = export.export(model, "bez", tmp_path / "m.bez")
    text = open(path).read()
    assert text.startswith("NAGATA-BEZIER 1\n") and text.endswith("END\n")
    back = bezier_text.read(path)
    assert back.patch_count() == model.patch_count()
    assert back.length_unit == model.length_unit and back.source == model.source
    for kind in ("tri", "quad"):
        a, b = model.patches(kind), back.patches(kind)
        np.testing.assert_array_equal(back.blocks[kind]["face"], model.blocks[kind]["face"])
        np.testing.assert_array_equal(b.nodes, a.nodes)
        np.testing.assert_array_equal(back.blocks[kind]["normals"], model.blocks[kind]["normals"])
        np.testing.assert_allclose(b.c, a.c, rtol=0, atol=1e-15 * size(model))
        u, v = random_uv(kind, 11)
        if len(a):
            np.testing.assert_allclose(b.evaluate(u, v), a.evaluate(u, v), rtol=0, atol=1e-15 * size(model))
    # nodes merge back to the original node set (unused nodes aside)
    used = np.unique(np.concatenate([model.blocks[k]["conn"].ravel() for k in ("tri", "quad")]))
    assert len(back.nodes) == len(used)


def test_bezier_text_poles_are_the_bezier_patches(tmp_path):
    """Read the poles with a reader written from the documented layout only, evaluate
    them as Bernstein patches and compare with the Nagata patches."""
    m = mixed_model()
    lines = open(export.export(m, "bez", tmp_path / "m.bez")).read().splitlines()
    pos = lines.index("PATCHES %d" % m.patch_count()) + 1
    for kind, i, f in patch_list(m):
        tag, number, face = lines[pos].split()
        assert tag == {"quad": "Q", "tri": "T"}[kind] and int(face) == f
        npole = 9 if kind == "quad" else 6
        poles = np.array([[float(x) for x in lines[pos + 1 + r].split()] for r in range(npole)])
        u, v = random_uv(kind, 9)
        if kind == "quad":
            bu = np.stack([(1 - u) ** 2, 2 * u * (1 - u), u * u], axis=-1)
            bv = np.stack([(1 - v) ** 2, 2 * v * (1 - v), v * v], axis=-1)
            w = np.einsum("kj,ki->kji", bv, bu).reshape(len(u), 9)   # u fastest
        else:
            l1, l2, l3 = 1 - u, u - v, v
            w = np.stack([l1 * l1, l2 * l2, l3 * l3, 2 * l1 * l2, 2 * l2 * l3, 2 * l1 * l3], axis=-1)
        np.testing.assert_allclose(w @ poles, m.patches(kind).evaluate(u, v)[i], rtol=0, atol=1e-14)
        pos += 1 + npole + common.CORNERS[kind]
    assert lines[pos] == "END"


def test_bezier_reader_errors_name_the_line(tmp_path):
    good = bezier_text.to_text(cylinder_model())
    with pytest.raises(bezier_text.BezierFormatError, match=r"x.bez:1: not a NAGATA-BEZIER"):
        bezier_text.loads("hello\n", "x.bez")
    cut = "\n".join(good.splitlines()[:-5]) + "\n"
    with pytest.raises(bezier_text.BezierFormatError, match="cut short|expected"):
        bezier_text.loads(cut, "x.bez")
    bad = good.replace("\n1 0 0\n", "\n1 zero 0\n", 1)
    with pytest.raises(bezier_text.BezierFormatError, match="bad number"):
        bezier_text.loads(bad, "x.bez")


# ------------------------------------------------------------------ STEP / IGES
def _freecad():
    for lib in ("/usr/lib/freecad-python3/lib", "/usr/lib/freecad/lib"):
        if os.path.isdir(lib) and lib not in sys.path:
            sys.path.append(lib)
    import FreeCAD  # noqa: F401  (FreeCAD before Part)
    import Part
    return Part


def _check_cad_face(face, kind, i, model, tol):
    """A re-imported face against its patch, sampled both ways: the face at (u, v) against
    the patch at the same parameters, and patch points projected onto the face."""
    surf = face.Surface
    assert type(surf).__name__ == "BSplineSurface" and (surf.UDegree, surf.VDegree) == (2, 2)
    np.testing.assert_allclose(face.ParameterRange, (0.0, 1.0, 0.0, 1.0), rtol=0, atol=1e-12)
    u, v = RNG.random(6), RNG.random(6)
    x_cad = np.array([tuple(surf.value(a, b)) for a, b in zip(u, v)])
    if kind == "quad":
        x_ng = model.patches("quad").evaluate(u, v)[i]
    else:   # u = eta, zeta = eta * v
        x_ng = model.patches("tri").evaluate(u, u * v)[i]
    assert np.abs(x_cad - x_ng).max() <= tol
    import FreeCAD
    uu, vv = random_uv(kind, 6)
    for x in model.patches(kind).evaluate(uu, vv)[i]:
        a, b = surf.parameter(FreeCAD.Vector(*x))
        assert (FreeCAD.Vector(*x) - surf.value(a, b)).Length <= tol


def test_step_reimported_in_freecad(model, tmp_path):
    Part = _freecad()
    path = export.export(model, "step", tmp_path / "m.step")
    text = open(path).read()
    assert text.startswith("ISO-10303-21;\nHEADER;") and text.endswith("END-ISO-10303-21;\n")
    assert "FILE_NAME('m.step'" in text and ".part" not in text   # the real name, no temporary
    faces = sorted({f for _, _, f in patch_list(model)})
    plist = patch_list(model)
    for f in faces:
        assert len(re.findall(r"OPEN_SHELL\('face_%d'" % f, text)) == 1
        assert len(re.findall(r"SHELL_BASED_SURFACE_MODEL\('face_%d'" % f, text)) == 1
    assert text.count("=ADVANCED_FACE(") == len(plist)
    assert text.count("=B_SPLINE_SURFACE_WITH_KNOTS(") == len(plist)
    shape = Part.read(path)
    # several CAD faces: one sub-shape per CAD face, in face order; one: the whole shape
    groups = list(shape.SubShapes) if len(faces) > 1 else [shape]
    assert len(groups) == len(faces)
    # OpenCASCADE may reorder the faces of a shell of unconnected faces: match every face
    # to its patch by the point at (1/2, 1/2), then check it all over
    centres = np.array([_patch_point(model, kind, i, 0.5, 0.5) for kind, i, _ in plist])
    tol = 1e-9 * size(model)
    seen = set()
    for group, f in zip(groups, faces):
        assert len(group.Faces) == sum(1 for q in plist if q[2] == f)
        for face in group.Faces:
            assert face.isValid()
            x = np.array(tuple(face.Surface.value(0.5, 0.5)))
            p = int(np.argmin(np.linalg.norm(centres - x, axis=1)))
            assert p not in seen and plist[p][2] == f
            seen.add(p)
            _check_cad_face(face, plist[p][0], plist[p][1], model, tol)
    assert len(seen) == len(plist)


def _patch_point(model, kind, i, u, v):
    if kind == "tri":
        v = u * v
    return model.patches(kind).evaluate(np.array([u]), np.array([v]))[i, 0]


def test_iges_columns_and_reimport_in_freecad(model, tmp_path):
    Part = _freecad()
    path = export.export(model, "iges", tmp_path / "m.igs")
    lines = open(path).read().splitlines()
    assert all(len(line) == 80 for line in lines)
    sections = [line[72] for line in lines]
    assert sections == sorted(sections, key="SGDPT".index) and sections[-1] == "T"
    for letter in "SGDP":
        seq = [int(line[73:]) for line in lines if line[72] == letter]
        assert seq == list(range(1, len(seq) + 1))
    de = [line for line in lines if line[72] == "D"]
    plist = patch_list(model)
    assert len(de) == 2 * len(plist)
    pars = [line for line in lines if line[72] == "P"]
    for p, (kind, i, f) in enumerate(plist):
        one, two = de[2 * p], de[2 * p + 1]
        assert int(one[0:8]) == 128 and int(two[0:8]) == 128
        start, count = int(one[8:16]), int(two[24:32])
        assert two[56:64].strip() == "FACE" and int(two[64:72]) == f
        body = "".join(line[:64] for line in pars[start - 1:start - 1 + count])
        assert all(int(line[64:72]) == 2 * p + 1 for line in pars[start - 1:start - 1 + count])
        values = body.rstrip().rstrip(";").split(",")
        assert values[:10] == ["128", "2", "2", "2", "2", "0", "0", "1", "0", "0"]
        poles = np.array([float(v) for v in values[-31:-4]]).reshape(3, 3, 3)   # [j][i] u fastest
        net = (convert.tri_to_tensor_net(model.patches("tri")) if kind == "tri"
               else convert.quad_to_bezier_net(model.patches("quad")))[i]
        np.testing.assert_array_equal(poles.transpose(1, 0, 2), net)
    term = lines[-1]
    assert term[:32] == "S%7dG%7dD%7dP%7d" % tuple(sections.count(c) for c in "SGDP")
    # FreeCAD (OpenCASCADE's IGES reader) re-imports every surface as a face
    shape = Part.read(path)
    assert len(shape.Faces) == len(plist)
    tol = 1e-9 * size(model)
    for face, (kind, i, _) in zip(shape.Faces, plist):
        _check_cad_face(face, kind, i, model, tol)


@pytest.mark.parametrize("unit,to_mm", [("m", 1000.0), ("in", 25.4), ("cm", 10.0)])
def test_step_and_iges_units_are_read_as_such(unit, to_mm, tmp_path):
    """OpenCASCADE converts to millimetres on import: a model in metres or inches must
    come back scaled, which checks the unit entities of both files."""
    Part = _freecad()
    m = mixed_model()
    m.length_unit = unit
    lo = m.nodes.min(axis=0) * to_mm
    hi = m.nodes.max(axis=0) * to_mm
    for fmt in ("step", "iges"):
        shape = Part.read(export.export(m, fmt, tmp_path / ("u" + export.FORMATS[fmt].extensions[0])))
        box = shape.BoundBox
        np.testing.assert_allclose([box.XMin, box.YMin, box.ZMin], lo, atol=1e-6 * to_mm)
        np.testing.assert_allclose([box.XMax, box.YMax, box.ZMax], hi, atol=1e-6 * to_mm)


@pytest.mark.parametrize("fmt", ["step", "iges"])
def test_cad_formats_refuse_an_unknown_unit(fmt, tmp_path):
    m = cylinder_model()
    m.length_unit = "furlong"
    with pytest.raises(export.InputError, match="furlong"):
        export.export(m, fmt, tmp_path / ("u" + export.FORMATS[fmt].extensions[0]))
    assert not list(tmp_path.iterdir())


# ------------------------------------------------------------------ scale
def test_large_models_export(tmp_path):
    """A large model (2 x 10^4 patches) goes out in every vectorised format; the export
    times themselves are measured by the benchmarks, not asserted here."""
    nodes, conn, normals, _, _ = _cylinder_grid(200, 100)
    p = QuadPatches.from_normals(nodes[conn], normals[conn])
    m = ContactModel(nodes, faces=[{"index": 1, "type": "cylinder", "params": {}, "measured": {}, "status": "ok"}])
    m.add_patches("quad", conn, p.normals, p.c, 1)
    assert m.patch_count() == 20000
    for fmt in ("vtu", "inp", "k", "bez", "msh", "iges", "step"):
        path = tmp_path / ("big" + export.FORMATS[fmt].extensions[0])
        export.export(m, fmt, path)
        assert path.stat().st_size > 100 * m.patch_count()
        path.unlink()
