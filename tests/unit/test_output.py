# SPDX-License-Identifier: LGPL-2.1-or-later
"""Atomic output writing: no overwrite without force, nothing partial left behind, clear
errors for folders that cannot take the file."""
import os
import shutil
import subprocess
import sys
import tempfile

import pytest

from NagataWB.exporters import output
from NagataWB.errors import InputError, NagataError

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def leftovers(folder, keep=()):
    return sorted(n for n in os.listdir(folder) if n not in keep)


def test_writes_text_and_bytes(tmp_path):
    p = output.write_text(tmp_path / "a.txt", "héllo\n")
    assert p == str(tmp_path / "a.txt") and open(p, encoding="utf-8").read() == "héllo\n"
    output.write_text(tmp_path / "b.txt", ("chunk%d\n" % i for i in range(3)))
    assert (tmp_path / "b.txt").read_text() == "chunk0\nchunk1\nchunk2\n"
    output.write_bytes(tmp_path / "c.bin", b"\x00\x01")
    assert (tmp_path / "c.bin").read_bytes() == b"\x00\x01"
    assert leftovers(tmp_path) == ["a.txt", "b.txt", "c.bin"]


def test_existing_file_kept_without_force(tmp_path):
    target = tmp_path / "tool.k"
    target.write_text("old")
    with pytest.raises(output.OutputExists) as err:
        output.write_text(target, "new")
    assert str(target) in str(err.value) and "force" in str(err.value)
    assert isinstance(err.value, InputError)
    assert target.read_text() == "old"
    assert leftovers(tmp_path) == ["tool.k"]
    output.write_text(target, "new", force=True)
    assert target.read_text() == "new"
    assert leftovers(tmp_path) == ["tool.k"]


def test_file_appearing_during_the_write_is_not_replaced(tmp_path):
    target = tmp_path / "late.txt"

    def produce(tmp):
        with open(tmp, "w") as fh:
            fh.write("mine")
        target.write_text("someone else's")   # taken while we were writing
    with pytest.raises(output.OutputExists):
        output.write_with(target, produce)
    assert target.read_text() == "someone else's"
    assert leftovers(tmp_path) == ["late.txt"]


@pytest.mark.parametrize("error", [RuntimeError("writer broke"), KeyboardInterrupt()])
def test_failing_write_leaves_nothing(tmp_path, error):
    target = tmp_path / "half.msh"

    def produce(tmp):
        assert os.path.basename(tmp) == "half.msh"   # writers see the real name
        with open(tmp, "w") as fh:
            fh.write("$MeshFormat\n4.1 0 8\n")         # half a file, then the failure
        raise error
    with pytest.raises(type(error)):
        output.write_with(target, produce)
    assert leftovers(tmp_path) == []


def test_failing_overwrite_keeps_the_old_file(tmp_path):
    target = tmp_path / "keep.vtu"
    target.write_text("previous result")

    def produce(tmp):
        open(tmp, "w").write("partial")
        raise RuntimeError("disk full")
    with pytest.raises(RuntimeError):
        output.write_with(target, produce, force=True)
    assert target.read_text() == "previous result"
    assert leftovers(tmp_path) == ["keep.vtu"]


def test_writer_that_writes_nothing(tmp_path):
    with pytest.raises(output.OutputError, match="produced no file"):
        output.write_with(tmp_path / "none.step", lambda tmp: None)
    assert leftovers(tmp_path) == []


def test_missing_folder_and_file_as_folder(tmp_path):
    with pytest.raises(output.OutputError, match="does not exist") as err:
        output.write_text(tmp_path / "nope" / "a.json", "{}")
    assert "a.json" in str(err.value) and isinstance(err.value, NagataError)
    (tmp_path / "plain").write_text("")
    with pytest.raises(output.OutputError, match="not a folder"):
        output.write_text(tmp_path / "plain" / "a.json", "{}")
    (tmp_path / "dir.json").mkdir()
    with pytest.raises(output.OutputError, match="is a folder"):
        output.write_text(tmp_path / "dir.json", "{}", force=True)


SCRIPT = r"""
import os, sys
sys.path.insert(0, sys.argv[1])
if os.geteuid() == 0:
    os.setgid(65534)
    os.setuid(65534)        # root ignores permission bits: drop to nobody
from NagataWB.exporters import output
try:
    output.write_text(os.path.join(sys.argv[2], "out.inp"), "*NODE\n")
except output.OutputError as exc:
    print("ERROR", exc)
    sys.exit(3)
print("WROTE")
"""


def test_unwritable_folder_gives_a_clear_error():
    # a folder nobody may write, in a place everybody may reach (pytest's tmp_path is
    # private to root, so the unprivileged child could not even see it)
    folder = tempfile.mkdtemp(prefix="nagata-locked-")
    os.chmod(folder, 0o555)
    try:
        run = subprocess.run([sys.executable, "-c", SCRIPT, ROOT, folder],
                             capture_output=True, text=True, timeout=60)
        assert run.returncode == 3, run.stdout + run.stderr
        assert "ERROR" in run.stdout and "out.inp" in run.stdout and "not writable" in run.stdout
        assert leftovers(folder) == []
    finally:
        os.chmod(folder, 0o755)
        shutil.rmtree(folder)
