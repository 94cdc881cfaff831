# SPDX-License-Identifier: LGPL-2.1-or-later
"""The stages of a conversion (pipeline.convert), one module each:

    planning     sizes, layouts and edge node counts of a pass (Planning)
    meshing      the faces meshed by NagataWB.meshing.mesher (Meshing)
    assembly     the mesh made patches: nodes, normals, shared edges (Assembling)
    checking     the patches measured against the CAD, folds straightened (Checking)
    refinement   what the next pass refines, and why a face stops (Refining)
    records      the report's record of each face (Recording)
    settings     the thresholds they share
    plan         Plan, the state of a conversion that all of them act on
"""
