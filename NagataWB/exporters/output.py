# SPDX-License-Identifier: LGPL-2.1-or-later
"""Atomic writing of output files, shared by everything in the workbench that writes.

A file is produced under its final name inside a private temporary folder created in the
target folder (so a writer that picks its format or header from the file name, like
gmsh.write or FreeCAD's exportStep, sees the real name), flushed and fsynced, then moved
into place with one rename on the same file system.  A reader never sees a half-written
file; a failure or an interrupt (KeyboardInterrupt included) leaves nothing behind.

An existing output is never replaced unless force=True; without force the final move
uses a hard link, which fails atomically if the name was taken in the meantime.

A writer killed outright (SIGKILL, power loss) runs no clean-up: its hidden folder
`.NAME.PID.xxxx.part` stays, never under the final name.  The next write of NAME in that
folder removes such folders whose process no longer exists.

    write_text(path, text, force=False)
    write_bytes(path, data, force=False)
    write_with(path, produce, force=False)   # produce(tmp_path) writes the file itself
    check_target(path, force=False)          # the checks alone, before expensive work
"""
import errno
import os
import shutil
import tempfile

from NagataWB.errors import InputError, NagataError


class OutputExists(InputError):
    """The output file exists and force was not given."""


class OutputError(NagataError):
    """The output cannot be written (missing or unwritable folder, full disk, ...)."""
    exit_code = 2


def check_target(path, force=False):
    """Raise OutputExists / OutputError now if `path` could not be written; returns the
    absolute path."""
    path = os.path.abspath(os.fspath(path))
    folder = os.path.dirname(path)
    if os.path.isdir(path):
        raise OutputError("%s: is a folder, not a file name" % path)
    if not os.path.exists(folder):
        raise OutputError("%s: output folder %s does not exist" % (path, folder))
    if not os.path.isdir(folder):
        raise OutputError("%s: %s is not a folder" % (path, folder))
    if os.path.lexists(path) and not force:
        raise OutputExists("%s: file exists (use force to overwrite)" % path)
    if not os.access(folder, os.W_OK | os.X_OK):
        raise OutputError("%s: output folder %s is not writable" % (path, folder))
    return path


def _fsync_path(path):
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_folder(folder):
    try:
        _fsync_path(folder)
    except OSError:
        pass  # some file systems cannot fsync a folder; the rename itself is done


def _alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:
        return True     # exists, owned by someone else
    return True


def remove_stale_parts(folder, name):
    """Remove the temporary folders of writes of `name` in `folder` whose writer process
    is gone (killed before its clean-up ran).  Returns how many were removed."""
    prefix = ".%s." % name
    removed = 0
    try:
        entries = os.listdir(folder)
    except OSError:
        return 0
    for entry in entries:
        if not (entry.startswith(prefix) and entry.endswith(".part")):
            continue
        pid = entry[len(prefix):].split(".", 1)[0]
        if not pid.isdigit() or int(pid) == os.getpid() or _alive(int(pid)):
            continue
        shutil.rmtree(os.path.join(folder, entry), ignore_errors=True)
        removed += 1
    return removed


def write_with(path, produce, force=False):
    """Let produce(tmp_path) write the file at tmp_path (same base name as path), then
    move it atomically to path.  Returns the absolute path."""
    path = check_target(path, force)
    folder, name = os.path.split(path)
    remove_stale_parts(folder, name)
    try:
        tmpdir = tempfile.mkdtemp(prefix=".%s.%d." % (name, os.getpid()), suffix=".part", dir=folder)
    except OSError as exc:
        raise OutputError("%s: cannot write in %s (%s)" % (path, folder, exc.strerror or exc)) from exc
    tmp = os.path.join(tmpdir, name)
    try:
        produce(tmp)
        if not os.path.isfile(tmp):
            raise OutputError("%s: the writer produced no file" % path)
        _fsync_path(tmp)
        if force:
            os.replace(tmp, path)
        else:
            try:
                os.link(tmp, path)
            except FileExistsError:
                raise OutputExists("%s: file exists (use force to overwrite)" % path) from None
            except OSError as exc:
                if exc.errno not in (errno.EPERM, errno.EOPNOTSUPP, errno.EXDEV, errno.EMLINK):
                    raise
                # no hard links here: check again and rename (a small race remains)
                if os.path.lexists(path):
                    raise OutputExists("%s: file exists (use force to overwrite)" % path) from None
                os.replace(tmp, path)
        _fsync_folder(folder)
    except OSError as exc:
        raise OutputError("%s: write failed (%s)" % (path, exc.strerror or exc)) from exc
    finally:
        shutil.rmtree(tmpdir, ignore_errors=True)
    return path


def write_bytes(path, data, force=False):
    def produce(tmp):
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
    return write_with(path, produce, force)


def write_text(path, text, force=False, encoding="utf-8"):
    """Write text (a str, or an iterable of str chunks) atomically."""
    def produce(tmp):
        with open(tmp, "w", encoding=encoding, newline="\n") as fh:
            if isinstance(text, str):
                fh.write(text)
            else:
                for chunk in text:
                    fh.write(chunk)
            fh.flush()
    return write_with(path, produce, force)
