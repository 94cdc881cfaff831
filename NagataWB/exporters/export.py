# SPDX-License-Identifier: LGPL-2.1-or-later
"""Export of a contact-surface model (core.model.ContactModel) to every supported format.

    export(model, fmt, path, force=False, **options) -> absolute path written
        options of the FE decks (NUMBERED): first_node, first_element (positive ints),
        thickness, material
    write_all(model, outdir, stem, formats, force=False) -> [paths]
    FORMATS: {name: Format(name, extensions, description, ...)}

Every file is written atomically through NagataWB.exporters.output (nothing partial is ever left,
an existing file is kept unless force=True).  Formats and their conventions are described
in docs/formats.md.  gmsh (msh) is imported only when used; no exporter needs FreeCAD
(the STEP and IGES files are re-imported in FreeCAD by the tests)."""
import os
from dataclasses import dataclass, field
from typing import Callable, Tuple

from core import model as native

from NagataWB.exporters import output
from NagataWB.errors import InputError


@dataclass(frozen=True)
class Format:
    name: str
    extensions: Tuple[str, ...]
    description: str
    write: Callable = field(repr=False, compare=False)   # write(model, path, force, **options)
    needs: str = ""                                        # "" or "gmsh"


def _text(render):
    def write(model, path, force=False, **options):
        return output.write_text(path, render(model, **options), force=force)
    return write


def _produced(produce):
    def write(model, path, force=False, **options):
        return output.write_with(path, lambda tmp: produce(model, tmp, **options), force=force)
    return write


def _json(model):
    return native.dumps(model)


def _msh(model, tmp, binary=False, first_node=None, first_element=None):
    from NagataWB.exporters import gmsh_msh
    gmsh_msh.write(model, tmp, binary=binary, first_node=first_node, first_element=first_element)


def _vtu(model):
    from NagataWB.exporters import vtu
    return vtu.to_text(model)


def _inp(exact):
    def render(model, thickness=None, material=None, first_node=None, first_element=None):
        from NagataWB.exporters import abaqus
        return abaqus.to_text(model, exact=exact, thickness=thickness, material=material,
                              first_node=first_node, first_element=first_element)
    return render


def _ccx(model, thickness=None, material=None, first_node=None, first_element=None):
    from NagataWB.exporters import calculix
    return calculix.to_text(model, thickness=thickness, material=material,
                            first_node=first_node, first_element=first_element)


def _k(exact):
    def render(model, thickness=None, material=None, first_node=None, first_element=None):
        from NagataWB.exporters import lsdyna
        return lsdyna.to_text(model, exact=exact, thickness=thickness, material=material,
                              first_node=first_node, first_element=first_element)
    return render


def _bez(model):
    from NagataWB.exporters import bezier_text
    return bezier_text.to_text(model)


def _step(model, path, force=False):
    from NagataWB.exporters import step
    return output.write_text(path, step.to_text(model, os.path.basename(os.fspath(path))), force=force)


def _iges(model, path, force=False):
    from NagataWB.exporters import iges
    return output.write_text(path, iges.to_text(model, os.path.basename(os.fspath(path))), force=force)


FORMATS = {f.name: f for f in (
    Format("json", (".nagata.json", ".json"), "Native Nagata patches (JSON)", _text(_json)),
    Format("msh", (".msh",), "Gmsh MSH 4.1, exact TRI6/QUAD8 elements", _produced(_msh), "gmsh"),
    Format("vtu", (".vtu",), "VTK XML for ParaView, quadratic cells, normals, errors", _text(_vtu)),
    Format("inp", (".inp",), "Abaqus, flat rigid R3D4/R3D3 with *NORMAL", _text(_inp(False))),
    Format("inp-exact", (".exact.inp",), "Abaqus, exact S8R/STRI65 shells in a rigid body", _text(_inp(True))),
    Format("ccx", (".ccx.inp",), "CalculiX, exact S8R/S6 shells in a rigid body, for *INCLUDE", _text(_ccx)),
    Format("k", (".k",), "LS-DYNA keyword, exact 8-node/6-node rigid shells", _text(_k(True))),
    Format("k-flat", (".flat.k",), "LS-DYNA keyword, flat 4-node rigid shells", _text(_k(False))),
    Format("bez", (".bez",), "Plain-text degree-2 Bezier control nets", _text(_bez)),
    Format("step", (".step", ".stp"), "STEP AP214, degree-2 B-spline faces, a shell per CAD face", _step),
    Format("iges", (".iges", ".igs"), "IGES 5.3, degree-2 B-spline patches", _iges),
)}


# the formats whose node and element numbers start at first_node / first_element
NUMBERED = ("msh", "inp", "inp-exact", "ccx", "k", "k-flat")


def _format(fmt):
    spec = FORMATS.get(str(fmt).lower())
    if spec is None:
        raise InputError("export format %r: unknown (known: %s)" % (fmt, ", ".join(FORMATS)))
    return spec


def export(model, fmt, path, force=False, **options):
    """Write model in format fmt (a FORMATS key) to path; returns the absolute path."""
    spec = _format(fmt)
    if model.patch_count() == 0:
        raise InputError("%s: the model has no patches to export" % path)
    output.check_target(path, force)
    return spec.write(model, path, force=force, **options)


def path_for(outdir, stem, fmt):
    return os.path.join(os.fspath(outdir), stem + _format(fmt).extensions[0])


def write_all(model, outdir, stem, formats, force=False, first_node=None, first_element=None):
    """Write several formats as outdir/stem + extension; every target is checked before
    the first is written, so an existing file stops the whole set, not half of it.  The
    NUMBERED formats number from first_node / first_element."""
    paths = [path_for(outdir, stem, f) for f in formats]
    if len(set(paths)) != len(paths):
        raise InputError("%s: the formats %s repeat an output file" % (stem, ", ".join(formats)))
    for p in paths:
        output.check_target(p, force)
    numbers = {"first_node": first_node, "first_element": first_element}
    return [export(model, f, p, force=force, **(numbers if _format(f).name in NUMBERED else {}))
            for f, p in zip(formats, paths)]
