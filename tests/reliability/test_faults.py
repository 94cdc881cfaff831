# SPDX-License-Identifier: LGPL-2.1-or-later
"""Faults around a conversion, through the `nagata` command: the meshing worker aborting,
hanging or killed, the converter itself killed while it writes, an output folder that
cannot be written, a bad input inside a batch.  Each must end in a clean one-line report
for the input concerned while the other inputs complete."""
import json
import os
import shutil
import signal
import subprocess
import tempfile
import time
import xml.etree.ElementTree as ET

import pytest

from conftest import ROOT, SHARED_CAD

NAGATA = os.path.join(ROOT, "nagata")
PY = "/usr/bin/python3"
ALL_FORMATS = "json,msh,vtu,inp,inp-exact,ccx,k,k-flat,bez,step,iges"
LOOSE = ("--radial", "0.5", "--normal", "2")


def nagata(args, env=None, **kw):
    full = dict(os.environ)
    full.update(env or {})
    return subprocess.run([PY, NAGATA, "convert", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                          text=True, env=full, timeout=kw.pop("timeout", 300), **kw)


def _lines(text):
    return [ln for ln in text.splitlines() if ln.strip()]


@pytest.fixture(scope="module")
def samples(tmp_path_factory):
    from NagataWB import models
    d = tmp_path_factory.mktemp("samples")
    out = {}
    for name, build in (("cone", models.cone_frustum), ("box", models.filleted_box),
                        ("punch", models.punch)):
        path = str(d / (name + ".step"))
        build().exportStep(path)
        out[name] = path
    bad = str(d / "broken.step")
    with open(out["cone"], "rb") as fh:
        data = fh.read()
    with open(bad, "wb") as fh:
        fh.write(data[: len(data) // 3])
    out["broken"] = bad
    return out


def _json_model(path):
    from core.model import read
    model = read(path)
    assert model.patch_count() > 0
    return model


# ---------------------------------------------------------------- meshing worker

@pytest.mark.parametrize("fault, words", [("abort", "gmsh crashed (signal 6, SIGABRT)"),
                                          ("exit", "gmsh worker exited with status 7"),
                                          ("hang", "gmsh took more than 3 s")])
def test_worker_fault_costs_faces_a_route_not_the_input(fault, words, samples, tmp_path):
    """Every gmsh run dies or hangs: each face goes down its mesher routes (the grid route
    needs no gmsh); a face no route meshes is left out and reported failed with the
    reason, the rest is written, exit 1 (or 0 if every face was meshed)."""
    out = str(tmp_path / "out")
    t0 = time.perf_counter()
    proc = nagata([samples["cone"], "-o", out, "--quiet", "--mesh-timeout", "3", *LOOSE],
                  env={"NAGATA_MESH_WORKER_FAULT": fault})
    elapsed = time.perf_counter() - t0
    assert proc.returncode in (0, 1), proc.stderr
    assert sorted(os.listdir(out)) == ["cone.nagata.json", "cone.report.json", "cone.report.md"]
    report = json.load(open(os.path.join(out, "cone.report.json")))
    tried = [a for f in report["faces"] for a in f["route_attempts"]]
    assert any(words in " ".join(map(str, a)) for a in tried), tried
    for f in report["faces"]:
        if f["route"] is None:
            assert f["status"] == "failed", f
    if fault == "hang":
        assert elapsed < 120.0, elapsed


def _descendants(pid):
    """Process ids below pid (from /proc)."""
    children = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open("/proc/%s/stat" % entry) as fh:
                ppid = int(fh.read().rsplit(")", 1)[1].split()[1])
        except (OSError, IndexError, ValueError):
            continue
        children.setdefault(ppid, []).append(int(entry))
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        for c in children.get(p, ()):
            out.append(c)
            todo.append(c)
    return out


def _cmdline(pid):
    try:
        with open("/proc/%d/cmdline" % pid, "rb") as fh:
            return fh.read().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


def _worker_scale(pid):
    """The model size in the jobs of a mesh_worker.py process (its work folder is its
    last argument), or None."""
    args = _cmdline(pid).split()
    if len(args) < 2 or not args[-2].endswith("mesh_worker.py"):
        return None
    try:
        with open(os.path.join(args[-1], "jobs.json")) as fh:
            return float(json.load(fh)["scale"])
    except (OSError, ValueError, KeyError):
        return None


def test_worker_killed_in_a_batch_others_complete(samples, tmp_path):
    """The gmsh worker meshing faces of the second of three inputs (punch, whose plane
    faces gmsh meshes; recognised by the model size in its jobs) is SIGKILLed from
    outside: that costs the face it was on one route; all three inputs are written and
    valid, and punch's report records the kill."""
    from NagataWB import models
    punch_size = models.punch().BoundBox.DiagonalLength
    out = str(tmp_path / "out")
    with open(str(tmp_path / "stderr.txt"), "w+") as err_file:
        proc = subprocess.Popen([PY, NAGATA, "convert", samples["cone"], samples["punch"], samples["box"],
                                 "-o", out, "--quiet", *LOOSE], stdout=subprocess.DEVNULL, stderr=err_file)
        killed = None
        deadline = time.time() + 120.0
        while killed is None and proc.poll() is None and time.time() < deadline:
            for pid in _descendants(proc.pid):
                scale = _worker_scale(pid)
                if scale is not None and abs(scale - punch_size) < 1e-6 * punch_size:
                    os.kill(pid, signal.SIGKILL)
                    killed = pid
                    break
            time.sleep(0.003)
        proc.wait(timeout=300)
        err_file.seek(0)
        stderr = err_file.read()
    assert killed is not None, "no mesh worker seen for punch.step"
    assert proc.returncode in (0, 1), stderr
    names = sorted(os.listdir(out))
    assert names == sorted("%s.%s" % (stem, ext) for stem in ("box", "cone", "punch")
                           for ext in ("nagata.json", "report.json", "report.md")), names
    for stem in ("cone", "box", "punch"):
        _json_model(os.path.join(out, stem + ".nagata.json"))
    report = json.load(open(os.path.join(out, "punch.report.json")))
    tried = " ".join(str(a) for f in report["faces"] for a in f["route_attempts"])
    # the worker may have been between faces when it died: then no face lost a route
    print("punch route attempts:", tried or "none")
    if tried:
        assert "signal 9, SIGKILL" in tried, tried


def test_bad_input_in_a_batch_others_complete(samples, tmp_path):
    out = str(tmp_path / "out")
    proc = nagata([samples["cone"], samples["broken"], samples["punch"], "-o", out, "--quiet",
                   "--formats", "json,vtu", *LOOSE])
    assert proc.returncode == 2, proc.stderr
    err = _lines(proc.stderr)
    assert [ln for ln in err if "broken.step" in ln and "not a readable STEP file" in ln], err
    assert "Traceback" not in proc.stderr
    assert sorted(os.listdir(out)) == sorted("%s.%s" % (s, e) for s in ("cone", "punch")
                                             for e in ("nagata.json", "vtu", "report.json", "report.md"))
    for stem in ("cone", "punch"):
        _json_model(os.path.join(out, stem + ".nagata.json"))
        ET.parse(os.path.join(out, stem + ".vtu"))


# ---------------------------------------------------------------- unwritable output

def test_output_folder_not_writable_as_nobody(samples):
    """Root ignores permissions: run the converter as user nobody on a root-owned folder."""
    if os.geteuid() != 0 or not shutil.which("setpriv"):
        pytest.skip("needs root and setpriv to switch to user nobody")
    base = tempfile.mkdtemp(prefix="nagata-nobody-")
    try:
        os.chmod(base, 0o755)
        src = os.path.join(base, "cone.step")
        shutil.copy(samples["cone"], src)
        os.chmod(src, 0o644)
        out, home = os.path.join(base, "out"), os.path.join(base, "home")
        os.mkdir(out)
        os.mkdir(home)
        os.chown(home, 65534, 65534)
        env = dict(os.environ, HOME=home)
        proc = subprocess.run(["setpriv", "--reuid=nobody", "--regid=nogroup", "--clear-groups",
                               PY, NAGATA, "convert", src, "-o", out, "--quiet", *LOOSE],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                              timeout=120)
        assert proc.returncode == 2, proc.stderr
        err = _lines(proc.stderr)
        assert len(err) == 1 and "cone" in err[0] and "not writable" in err[0], err
        assert os.listdir(out) == []
    finally:
        shutil.rmtree(base, ignore_errors=True)


def test_output_under_proc(samples):
    """/proc takes no new files, even from root: the write itself fails, cleanly."""
    proc = nagata([samples["cone"], "-o", "/proc", "--quiet", *LOOSE])
    assert proc.returncode == 2, proc.stderr
    err = _lines(proc.stderr)
    assert len(err) == 1 and "/proc/cone" in err[0] and "cannot write in /proc" in err[0], err
    proc = nagata([samples["cone"], "-o", "/proc/nagata-out", "--quiet", *LOOSE])
    assert proc.returncode == 2
    assert len(_lines(proc.stderr)) == 1 and "/proc/nagata-out" in proc.stderr


# ---------------------------------------------------------------- killed while writing

def without_timings(name, data):
    """A report without its measured stage times (the only part that varies by run)."""
    if name.endswith(".report.json"):
        report = json.loads(data)
        report.pop("timings_s", None)
        return json.dumps(report, sort_keys=True).encode()
    if name.endswith(".report.md"):
        return b"\n".join(ln for ln in data.splitlines() if not ln.startswith(b"Time per stage"))
    return data


def _complete(path, reference):
    """The file is byte-identical to the uninterrupted run's (stage times of the reports
    aside) and parses."""
    name = os.path.basename(path)
    with open(path, "rb") as fh:
        data = fh.read()
    with open(reference, "rb") as fh:
        assert without_timings(name, data) == without_timings(name, fh.read()), \
            "%s differs from the uninterrupted output" % path
    if name.endswith(".report.json") or name.endswith(".json"):
        json.loads(data)
    if name.endswith(".json") and not name.endswith(".report.json"):
        _json_model(path)
    elif name.endswith(".vtu"):
        ET.fromstring(data)
    elif name.endswith(".step"):
        assert data.rstrip().endswith(b"END-ISO-10303-21;")
    elif name.endswith(".iges"):
        assert data.rstrip().splitlines()[-1][72:73] == b"T"
    elif name.endswith(".msh"):
        assert data.rstrip().endswith(b"$EndElements")
    elif name.endswith(".k"):
        assert data.rstrip().endswith(b"*END")


def test_killed_while_writing_leaves_only_complete_files(samples, tmp_path):
    """SIGKILL the converter at several moments of its writing phase.  Every visible file
    left is complete; what else is left is recorded: hidden .NAME.*.part folders of the
    write in progress (SIGKILL runs no clean-up, see docs/reliability.md)."""
    ref = str(tmp_path / "ref")
    args = [samples["box"], "--quiet", "--formats", ALL_FORMATS, *LOOSE]
    proc = nagata(args + ["-o", ref])
    assert proc.returncode == 0, proc.stderr
    reference = set(os.listdir(ref))
    leftovers = []
    visible_counts = []
    for k, delay in enumerate((0.0, 0.05, 0.15, 0.3, 0.6)):
        out = str(tmp_path / ("out%d" % k))
        # (its worker crash-log folder, which a SIGKILL leaves too, under tmp_path)
        p = subprocess.Popen([PY, NAGATA, "convert", *args, "-o", out], stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL, env=dict(os.environ, TMPDIR=str(tmp_path)))
        # wait for the writing phase: the first temporary folder or file in OUT
        deadline = time.time() + 120
        while time.time() < deadline and p.poll() is None:
            if os.path.isdir(out) and os.listdir(out):
                break
            time.sleep(0.002)
        time.sleep(delay)
        p.send_signal(signal.SIGKILL)
        p.wait()
        names = os.listdir(out) if os.path.isdir(out) else []
        visible = [n for n in names if not n.startswith(".")]
        hidden = [n for n in names if n.startswith(".")]
        for n in visible:
            assert n in reference, n
            _complete(os.path.join(out, n), os.path.join(ref, n))
        for n in hidden:
            assert n.endswith(".part") and os.path.isdir(os.path.join(out, n)), n
            # .NAME.PID.random.part
            assert n[1:].rsplit(".", 3)[0] in reference, n
        leftovers.append(len(hidden))
        visible_counts.append(len(visible))
    # the kills did land inside the writing phase (at least one run was cut short)
    assert min(visible_counts) < len(reference), visible_counts
    print("visible files per kill:", visible_counts, "of", len(reference), "; .part folders left:", leftovers)
    # a new run over the debris (--force: some outputs exist) removes the dead writer's
    # folders and completes the set
    k = next(i for i, n in enumerate(leftovers) if n) if any(leftovers) else 0
    out = str(tmp_path / ("out%d" % k))
    proc = nagata(args + ["-o", out, "--force"])
    assert proc.returncode == 0, proc.stderr
    assert sorted(os.listdir(out)) == sorted(reference)
    for n in reference:
        _complete(os.path.join(out, n), os.path.join(ref, n))


def test_stale_part_folders_of_dead_writers_are_removed(tmp_path):
    from NagataWB.exporters import output
    dead = subprocess.Popen(["true"])
    dead.wait()
    stale = tmp_path / (".model.json.%d.abc.part" % dead.pid)
    live = tmp_path / (".model.json.%d.def.part" % os.getppid())
    other = tmp_path / (".other.json.%d.ghi.part" % dead.pid)
    for d in (stale, live, other):
        d.mkdir()
        (d / "partial").write_text("half")
    output.write_text(str(tmp_path / "model.json"), "{}")
    assert sorted(os.listdir(tmp_path)) == sorted([live.name, other.name, "model.json"])


def test_catia_cone_in_a_batch_exit_is_the_worst(samples, tmp_path):
    """The file that used to crash gmsh, in a batch after a good input: the pipeline
    survives it (a result, a reported miss or a clean error, never a crash), the good
    input is written, and the exit code is the worse of the two outcomes."""
    catia = os.path.join(SHARED_CAD, "occt_OCC8842_cone_CATIA.igs")
    out = str(tmp_path / "out")
    # default tolerances: the ones at which the CATIA cone once missed (apex region)
    proc = nagata([samples["cone"], catia, "-o", out, "--quiet"])
    assert "Traceback" not in proc.stderr and "internal error" not in proc.stderr, proc.stderr
    err = _lines(proc.stderr)
    names = sorted(os.listdir(out))
    assert {"cone.nagata.json", "cone.report.json", "cone.report.md"} <= set(names)
    _json_model(os.path.join(out, "cone.nagata.json"))
    assert not any("cone.step" in ln for ln in err), err
    stem = "occt_OCC8842_cone_CATIA"
    catia_lines = [ln for ln in err if stem + ".igs" in ln]
    if stem + ".nagata.json" in names:
        _json_model(os.path.join(out, stem + ".nagata.json"))
        status = json.load(open(os.path.join(out, stem + ".report.json")))["totals"]["status"]
        expected = 0 if status == "ok" else 1
        assert len(catia_lines) == (0 if expected == 0 else 1), err
        if expected:
            assert "tolerance missed" in catia_lines[0]
    else:
        expected = 3    # readable: never 2
        assert len(catia_lines) >= 1 and not any(n.startswith(stem) for n in names), (err, names)
    assert proc.returncode == expected, (proc.returncode, err)


@pytest.mark.parametrize("how", ["SIGTERM", "SIGINT"])
def test_a_terminated_conversion_leaves_no_temporary_folders(tmp_path, how):
    """A conversion stopped while gmsh meshes (a CI timeout's SIGTERM, Ctrl-C's SIGINT to
    the whole group) removes its temporary folders, the workers' included (they stayed in
    /tmp when the workers were killed with the command), and ends with 143 or 130."""
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    env = dict(os.environ, TMPDIR=str(tmp))
    path = os.path.join(SHARED_CAD, "gmsh_Kurbelwelle.stp")
    with open(tmp_path / "stderr", "w") as err:
        # (SIGINT back to its default in the child: a shell's background job, as `make
        # test` may run in, ignores it, and Python then leaves it ignored)
        p = subprocess.Popen([PY, NAGATA, "convert", path, "-o", str(tmp_path / "out")],
                             stdout=subprocess.DEVNULL, stderr=err, env=env,
                             start_new_session=True,
                             preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
        # stopped once gmsh's folder exists (the worker's, which was left behind)
        deadline = time.time() + 120
        while time.time() < deadline and p.poll() is None:
            if any(n.startswith("nagata-mesh-") for _, dirs, _ in os.walk(tmp) for n in dirs):
                break
            time.sleep(0.05)
        assert p.poll() is None, "the conversion ended before gmsh ran"
        if how == "SIGTERM":
            p.send_signal(signal.SIGTERM)
        else:
            os.killpg(p.pid, signal.SIGINT)
        p.wait(timeout=60)
    assert p.returncode == (143 if how == "SIGTERM" else 130), (tmp_path / "stderr").read_text()
    assert os.listdir(tmp) == [], list(os.walk(tmp))
