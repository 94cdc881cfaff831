# SPDX-License-Identifier: LGPL-2.1-or-later
"""As few patches as the tolerance needs (issue 12): planes graded from their boundary,
no fine spacing inherited along straight edges, counts and element kinds reported.
Real FreeCAD and gmsh on generated tools and on the L-bracket of shared/cad."""
import os

import numpy as np
import pytest

from conftest import SHARED_CAD

pytest.importorskip("FreeCAD")

from NagataWB import models, pipeline  # noqa: E402


def plane_patches_and_boundary_nodes(model):
    """{face: (patches, boundary nodes)} of the plane faces, from the written patches:
    a face's boundary edges are the patch edges it uses once."""
    out = {}
    for f in model.faces:
        if f["type"] != "plane":
            continue
        uses, n = {}, 0
        for kind in model.KINDS:
            b = model.blocks[kind]
            conn = b["conn"][b["face"] == f["index"]]
            n += len(conn)
            k = conn.shape[1]
            for j in range(k):
                a, c = conn[:, j], conn[:, (j + 1) % k]
                for x, y in zip(np.minimum(a, c).tolist(), np.maximum(a, c).tolist()):
                    if x != y:
                        uses[(x, y)] = uses.get((x, y), 0) + 1
        boundary = {v for e, u in uses.items() if u == 1 for v in e}
        out[f["index"]] = (n, len(boundary))
    return out


TOOLS = {
    "punch": lambda: models.punch(radius=18.0, nose_radius=4.0, height=35.0),
    "die": lambda: models.die(hole_radius=20.0, entry_radius=5.0, outer_radius=45.0, thickness=25.0),
    "filleted box": lambda: models.filleted_box(length=36.0, width=28.0, height=18.0, radius=3.5),
    "cross punch": lambda: models.cross_punch(arm=57.0, width=19.0, height=17.0, corner_radius=3.0,
                                              edge_radius=1.1),
}


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(TOOLS))
def test_planes_get_few_patches_and_the_tolerance_holds(name):
    result = pipeline.convert(TOOLS[name](), pipeline.Options(), name=name)
    assert result.exit_code == 0, [f for f in result.report["faces"] if f["status"] != "ok"]
    planes = plane_patches_and_boundary_nodes(result.model)
    assert planes
    for face, (patches, boundary) in planes.items():
        assert patches <= 3 * boundary + 4, (face, patches, boundary)
    for f in result.report["faces"]:
        # the element kinds as written, and no folded or degenerate element on a plane
        assert f["quads"] + f["triangles"] == f["patches"]
        if f["type"] == "plane" and f["triangles"]:
            assert f["min_angle_deg"] >= 5.0, f
        assert f["counts_fixed_by"]
    if name == "cross punch":
        # the 57 mm cross punch with R1.1 fillets had 18 288 patches
        assert result.model.patch_count() <= 3500


@pytest.mark.slow
def test_l_bracket_at_most_3000_patches():
    path = os.path.join(SHARED_CAD, "caxif_xr2-ct-214_l-bracket.stp")
    if not os.path.exists(path):
        pytest.skip("shared/cad not beside the repository")
    result = pipeline.convert(path, pipeline.Options())
    assert result.exit_code == 0
    assert result.model.patch_count() <= 3000
    for face, (patches, boundary) in plane_patches_and_boundary_nodes(result.model).items():
        assert patches <= 3 * boundary + 4, (face, patches, boundary)


def test_a_cylinder_fillet_keeps_one_element_axially_where_its_planes_allow():
    """Straight edges take the count their faces need, not a global size: a filleted box's
    R3.5 edge fillets are grids with one axial element unless a graded plane's quality
    asks for more (and then graded, far fewer than the plane's boundary spacing)."""
    result = pipeline.convert(TOOLS["filleted box"](), pipeline.Options(), name="box")
    cylinders = [f for f in result.report["faces"] if f["type"] == "cylinder"]
    assert cylinders
    for f in cylinders:
        assert f["route"] == "grid", f
        # circumferential count from the rule; the grid's axial count is what is left
        circ = f["counts"]["circumferential"]
        assert f["patches"] <= circ * 12, f
