# SPDX-License-Identifier: LGPL-2.1-or-later
"""Same input and options, separate processes: byte-identical outputs in every format.
The reports differ only in their measured stage times."""
import os
import subprocess

import pytest

from conftest import ROOT
from test_faults import ALL_FORMATS, without_timings

NAGATA = os.path.join(ROOT, "nagata")
PY = "/usr/bin/python3"


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    from NagataWB import models
    d = tmp_path_factory.mktemp("det")
    out = []
    for name, build in (("chamfered_cylinder", models.chamfered_cylinder), ("punch", models.punch),
                        ("sphere_indenter_quarter", models.sphere_indenter_quarter)):
        path = str(d / (name + ".step"))
        build().exportStep(path)
        out.append(path)
    return out


def _run(inputs, out, *extra):
    env = {k: v for k, v in os.environ.items() if k != "SOURCE_DATE_EPOCH"}
    proc = subprocess.run([PY, NAGATA, "convert", *inputs, "-o", out, "--quiet", "--formats", ALL_FORMATS,
                           *extra], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                          env=env, timeout=600)
    assert proc.returncode == 0, proc.stderr
    return {n: open(os.path.join(out, n), "rb").read() for n in sorted(os.listdir(out))}


def _same(first, second):
    assert sorted(first) == sorted(second)
    # 3 inputs x (10 formats + 2 reports)
    assert len(first) == 3 * (len(ALL_FORMATS.split(",")) + 2), sorted(first)
    differ = [n for n in first if first[n] != second[n]]
    assert [n for n in differ if ".report." not in n] == []
    assert [n for n in first if without_timings(n, first[n]) != without_timings(n, second[n])] == []


@pytest.fixture(scope="module")
def first_run(inputs, tmp_path_factory):
    return _run(inputs, str(tmp_path_factory.mktemp("first")))


def test_two_processes_give_identical_bytes(inputs, first_run, tmp_path):
    _same(first_run, _run(inputs, str(tmp_path / "b")))


def test_parallel_jobs_give_the_same_bytes(inputs, first_run, tmp_path):
    _same(first_run, _run(inputs, str(tmp_path / "b"), "--jobs", "2"))
