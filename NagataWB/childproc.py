# SPDX-License-Identifier: LGPL-2.1-or-later
"""Running a step in a child /usr/bin/python3 process, where its death can be seen.

FreeCAD, OpenCASCADE and gmsh can end a process below Python (a segmentation fault, an
abort, OpenCASCADE's own handler calling exit(1)): no `except` clause runs then.  What may
do that runs here, in a process of its own; the caller gets an Outcome and decides what
the death means (a fallback, a one-line error).  The gmsh worker (meshing/mesher.py) and
the shape-preparation worker (cadinput/prep_worker.py) are run this way.
"""
import os
import select
import signal
import subprocess
import sys
import time
import traceback
from dataclasses import dataclass

SYSTEM_PYTHON = "/usr/bin/python3"
POLL_S = 0.2     # how often a running child checks the caller's poll (cancel)


def python():
    """$NAGATA_PYTHON or /usr/bin/python3: FreeCAD's Python, whose numpy and gmsh match
    FreeCAD's (never FreeCAD's own binary, which opens arguments as documents); None
    when there is no such interpreter."""
    path = os.environ.get("NAGATA_PYTHON") or SYSTEM_PYTHON
    return path if os.path.isfile(path) and os.access(path, os.X_OK) else None


@dataclass
class Outcome:
    returncode: int          # negative: killed by that signal
    log: str                 # the child's stdout and stderr
    timed_out: bool = False

    def died(self):
        """A few words on how the child ended, or None for exit 0."""
        if self.timed_out:
            return "timed out"
        if self.returncode < 0:
            try:
                name = signal.Signals(-self.returncode).name
            except ValueError:
                name = "unknown"
            return "crashed (signal %d, %s)" % (-self.returncode, name)
        if self.returncode:
            return "exited with status %d" % self.returncode
        return None


def tail(text, n=400):
    """The last error lines of a child's log (or its last line), on one line."""
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    errors = [ln for ln in lines if "rror" in ln or "xception" in ln or "terminate" in ln]
    pick = errors[-2:] if errors else lines[-1:]
    return " | ".join(pick)[-n:]


def crash_site(text):
    """Where faulthandler saw the child die ("prep_worker.py:80 in main"; the innermost
    Python frame), or the tail of the log when it printed no stack."""
    lines = text.splitlines()
    for k, ln in enumerate(lines):
        if "most recent call first" in ln and k + 1 < len(lines):
            frame = lines[k + 1].strip()     # File "/path/x.py", line N in func
            if frame.startswith("File "):
                path, _, rest = frame[5:].partition(", line ")
                return "at %s:%s" % (os.path.basename(path.strip('"')), rest.replace(" in ", " in ", 1))
    return tail(text)


def kill(proc):
    """SIGKILL the child's whole session (it may have children of its own) and reap it."""
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.wait()


def run(argv, workdir, timeout, poll=None, log_name="child.log"):
    """Run argv (the interpreter first) in workdir, its output to workdir/log_name.

    poll() is called every POLL_S while it runs and may raise (the user's cancel), which
    kills the child first.  Returns an Outcome; a child past `timeout` seconds is killed
    and reported timed out."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONHOME", "PYTHONPATH")}
    log_path = os.path.join(workdir, log_name)
    deadline = time.monotonic() + timeout
    timed_out = False
    with open(log_path, "w") as log:
        proc = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, cwd=workdir, env=env,
                                start_new_session=True)
        while True:
            try:
                rc = proc.wait(timeout=max(0.0, min(POLL_S, deadline - time.monotonic())))
                break
            except subprocess.TimeoutExpired:
                if time.monotonic() >= deadline:
                    kill(proc)
                    rc, timed_out = proc.returncode, True
                    break
            if poll is not None:
                try:
                    poll()
                except BaseException:
                    kill(proc)
                    raise
    with open(log_path, errors="replace") as fh:
        return Outcome(rc, fh.read(), timed_out)


def can_fork():
    """True where run_forked may be used: fork() exists and FreeCAD's GUI is not up (its
    threads may hold locks that a forked child would wait on for ever)."""
    freecad = sys.modules.get("FreeCAD")
    return hasattr(os, "fork") and not (freecad is not None and getattr(freecad, "GuiUp", 0))


def run_forked(target, workdir, timeout, poll=None, log_name="child.log"):
    """run() for a function of this process: target() runs in a fork() of it, which
    starts no interpreter and imports nothing anew (the modules loaded here, FreeCAD's
    among them, are there already): a few milliseconds instead of the 0.15 s of a new
    /usr/bin/python3 importing FreeCAD.  The child's exit status is 0 when target
    returned, 1 when it raised (the traceback in the log)."""
    log_path = os.path.join(workdir, log_name)
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()   # else the child would write the parent's pending output again
        except Exception:
            pass
    log_fd = os.open(log_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    pid = os.fork()
    if pid == 0:   # the child: never returns
        code = 1
        try:
            os.dup2(log_fd, 1)
            os.dup2(log_fd, 2)
            target()
            code = 0
        except BaseException:
            traceback.print_exc()
        finally:
            try:
                sys.stdout.flush()
                sys.stderr.flush()
            finally:
                os._exit(code)
    os.close(log_fd)
    deadline = time.monotonic() + timeout
    timed_out = False
    waiter = os.pidfd_open(pid) if hasattr(os, "pidfd_open") else None
    try:
        while True:
            done, status = os.waitpid(pid, os.WNOHANG)
            if done:
                break
            left = deadline - time.monotonic()
            if left <= 0:
                os.kill(pid, signal.SIGKILL)
                _, status = os.waitpid(pid, 0)
                timed_out = True
                break
            if waiter is not None:   # woken the moment the child ends
                select.select([waiter], [], [], min(POLL_S, left))
            else:
                time.sleep(min(0.01, left))
            if poll is not None:
                try:
                    poll()
                except BaseException:
                    os.kill(pid, signal.SIGKILL)
                    os.waitpid(pid, 0)
                    raise
    finally:
        if waiter is not None:
            os.close(waiter)
    with open(log_path, errors="replace") as fh:
        return Outcome(os.waitstatus_to_exitcode(status), fh.read(), timed_out)


def unhandle_crashes(log=None):
    """In a child, after `import FreeCAD`: FreeCAD's SIGSEGV handler turns a segmentation
    fault into exit(1), which looks like an ordinary error; give the signal back its
    default action, with faulthandler printing the Python stack first (to `log`, an open
    file, else to standard error)."""
    import faulthandler
    for sig in (signal.SIGSEGV, signal.SIGBUS, signal.SIGFPE, signal.SIGILL, signal.SIGABRT):
        signal.signal(sig, signal.SIG_DFL)
    faulthandler.enable(**({"file": log} if log is not None else {}))


def die_with_parent():
    """Linux: this process gets SIGKILL when its parent dies (a killed converter must
    not leave its per-input worker writing on)."""
    try:
        import ctypes
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGKILL)    # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass
