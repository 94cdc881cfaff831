# SPDX-License-Identifier: LGPL-2.1-or-later
"""Exceptions of the workbench.  Every message names the input and the cause, in one
line, because the converter prints it as is and the GUI shows it in the report view.

Exit codes (README, docs/reliability.md): 2 for what is really bad on the user's side:
InputError (a file that is not a readable shape, a shape without faces or with faces no
contact side can be given, a bad option) and the output errors of exporters/output.py
(a bad output folder); 3 for a readable input that could not be converted (InternalError,
MeshError: a crash, also below Python, or a failure no route gets around), never 1
("tolerance missed") nor 2."""


class NagataError(Exception):
    """Base class; `exit_code` is what the converter returns for it (3, an internal
    failure, unless the subclass is a bad input, option or output)."""
    exit_code = 3


class InputError(NagataError):
    """Bad input file, shape or option: nothing is written."""
    exit_code = 2


class InternalError(NagataError):
    """A readable input could not be converted: a step crashed (below Python too) or
    failed in a way the converter has no route around.  Nothing is written."""
    exit_code = 3


class MeshError(NagataError):
    """The mesher failed, crashed or timed out on an input (a readable one: exit 3)."""
    exit_code = 3


class CapExceeded(InputError):
    """The tolerance would need more patches than the configured cap."""
