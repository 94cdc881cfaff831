# SPDX-License-Identifier: LGPL-2.1-or-later
"""The `nagata` command line: convert CAD files into verified Nagata patches.

    nagata convert INPUT... -o OUTDIR [--radial PCT] [--normal DEG] [--distance LEN]
                   [--elements auto|quad|tri] [--formats json,msh,...] [--jobs N] [--force]
                   [--first-node N] [--first-element N]

Exit codes: 0 every face of every input meets the tolerance; 1 outputs written but some
face misses it (the report says which); 2 bad input, option or output (one line on
standard error naming the input and the cause; nothing written for that input); 3 a
readable input could not be converted (a crash, also below Python, or an internal error:
one line naming the input and the stage; nothing written for that input).
The worst code over all inputs is returned; a failing input does not stop the others.
"""
import argparse
import math
import os
import signal
import sys
import time

from NagataWB import childproc

EXIT_OK, EXIT_TOLERANCE, EXIT_INPUT, EXIT_INTERNAL = 0, 1, 2, 3


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        # one line, like every other error of the converter (scripts grep for it)
        sys.stderr.write("nagata: error: %s (see nagata convert --help)\n" % message)
        raise SystemExit(EXIT_INPUT)


def _positive(text):
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError("not a number: %r" % text)
    if not math.isfinite(v) or v <= 0:
        raise argparse.ArgumentTypeError("must be a positive finite number, got %r" % text)
    return v


def _first_number(text):
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError("not an integer: %r" % text)
    if v < 1:
        raise argparse.ArgumentTypeError("must be a positive integer, got %r" % text)
    return v


def _optional_positive(text):
    if text.lower() in ("none", "off"):
        return None
    return _positive(text)


def _formats(text):
    from NagataWB.exporters import export
    names = [f.strip().lower() for f in text.split(",") if f.strip()]
    unknown = [f for f in names if f not in export.FORMATS]
    if unknown or not names:
        raise argparse.ArgumentTypeError("unknown format %s (known: %s)"
                                         % (",".join(unknown) or "''", ",".join(export.FORMATS)))
    return list(dict.fromkeys(names))


def build_parser():
    from NagataWB import pipeline     # (its defaults; numpy only, FreeCAD is not imported)
    p = _Parser(prog="nagata", description="Turn CAD tool geometry into verified Nagata contact surfaces.")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    c = sub.add_parser("convert", help="convert STEP/IGES/BREP files", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    c.error = p.error
    c.add_argument("inputs", nargs="+", metavar="INPUT", help="STEP, IGES or BREP files")
    c.add_argument("-o", "--output", required=True, metavar="OUTDIR", help="output folder (created if missing)")
    c.add_argument("--radial", type=_optional_positive, default=0.02, metavar="PCT",
                   help="admissible max radial error, percent of the local radius (default 0.02; 'off' disables)")
    c.add_argument("--normal", type=_optional_positive, default=0.1, metavar="DEG",
                   help="admissible max normal error, degrees (default 0.1; 'off' disables)")
    c.add_argument("--distance", type=_positive, default=None, metavar="LEN",
                   help="admissible max distance error, model length unit (default: no limit)")
    c.add_argument("--elements", choices=("auto", "quad", "tri"), default="auto",
                   help="element policy (default auto: quads, triangles on spheres)")
    c.add_argument("--max-aspect", type=_positive, default=None, metavar="RA",
                   help="cap on element aspect ratio along / across (default: none)")
    c.add_argument("--flip", action="store_true", help="contact on the other side of the faces")
    c.add_argument("--formats", type=_formats, default=["json"], metavar="LIST",
                   help="comma list of output formats (default json)")
    c.add_argument("--first-node", type=_first_number, default=None, metavar="N",
                   help="first node number of the FE decks (msh, inp, inp-exact, ccx, k, k-flat; default 1)")
    c.add_argument("--first-element", type=_first_number, default=None, metavar="N",
                   help="first element number of the FE decks (default 1)")
    c.add_argument("--max-patches", type=int, default=2_000_000, metavar="N",
                   help="refuse inputs that would need more patches (default 2000000)")
    c.add_argument("--mesh-timeout", type=_positive, default=600.0, metavar="S",
                   help="time limit of one meshing run in seconds (default 600)")
    c.add_argument("--time-limit", type=_optional_positive, default=pipeline.DEFAULT_TIME_LIMIT, metavar="S",
                   help="start no refinement pass that would end more than S seconds after the "
                        "input's start, and measure no face of a refinement pass after S seconds "
                        "(reported failed, not verified; the first pass is measured whole); the "
                        "faces still missing are reported (exit 1) "
                        "(default %g; 'off': refine up to the pass limit)" % pipeline.DEFAULT_TIME_LIMIT)
    c.add_argument("--jobs", type=int, default=1, metavar="N", help="convert N files in parallel")
    c.add_argument("--force", action="store_true", help="overwrite existing outputs")
    c.add_argument("--quiet", action="store_true", help="no progress on standard error")
    return p


def _stem(path):
    base = os.path.basename(path)
    stem, ext = os.path.splitext(base)
    return stem or base


def output_paths(args, inp):
    from NagataWB.exporters import export
    stem = _stem(inp)
    paths = {"report.json": os.path.join(args.output, stem + ".report.json"),
             "report.md": os.path.join(args.output, stem + ".report.md")}
    for fmt in args.formats:
        paths[fmt] = export.path_for(args.output, stem, fmt)
    return paths


def options_from_args(args, progress=None):
    from NagataWB.pipeline import Options
    return Options(radial_percent=args.radial, normal_deg=args.normal, distance=args.distance,
                   elements=args.elements, flip=args.flip, max_aspect=args.max_aspect,
                   max_patches=args.max_patches, mesh_timeout=args.mesh_timeout,
                   time_limit=args.time_limit, progress=progress)


def convert_one(args, inp, on_stage=None):
    """Convert one input and write its outputs. Returns (exit code, summary dict, message).
    on_stage(text) is told each stage as it starts ("meshing (pass 1)", "writing vtu")."""
    from NagataWB.exporters import export, output
    from NagataWB import report
    from NagataWB.errors import NagataError
    from NagataWB.pipeline import convert
    t0 = time.perf_counter()
    try:
        paths = output_paths(args, inp)
        for p in paths.values():
            output.check_target(p, args.force)
        def progress(message, fraction):
            if on_stage is not None:
                on_stage(message.split(": ", 1)[-1])
            if not args.quiet:
                # seconds since this input started: where a long run spent its time
                sys.stderr.write("[%3d%% %4.0f s] %s\n" % (round(100 * fraction), time.perf_counter() - t0, message))
                sys.stderr.flush()
        result = convert(inp, options_from_args(args, progress))
        numbers = {"first_node": getattr(args, "first_node", None), "first_element": getattr(args, "first_element", None)}
        for fmt in args.formats:
            if on_stage is not None:
                on_stage("writing " + fmt)
            export.export(result.model, fmt, paths[fmt], force=args.force,
                          **(numbers if fmt in export.NUMBERED else {}))
        output.write_text(paths["report.json"], report.to_json(result.report), force=args.force)
        output.write_text(paths["report.md"], report.to_markdown(result.report), force=args.force)
    except NagataError as exc:
        return exc.exit_code, None, str(exc)
    except Exception as exc:  # a defect of ours: still one line, still this input only
        return EXIT_INTERNAL, None, "%s: internal error: %s: %s" % (inp, type(exc).__name__, exc)
    tot = result.report["totals"]
    summary = {"input": inp, "faces": tot["faces"], "patches": tot["patches"],
               "max_radial_percent": tot["max_radial_percent"], "max_normal_deg": tot["max_normal_deg"],
               "max_distance": tot["max_distance"], "status": tot["status"],
               "failed_faces": tot["failed_faces"], "time_s": time.perf_counter() - t0}
    msg = None
    if result.exit_code:
        msg = "%s: tolerance missed on face(s) %s (see %s)" % (
            inp, ",".join(map(str, tot["failed_faces"])), paths["report.md"])
    return result.exit_code, summary, msg


def _serve(conn, args, parent, crash_log):
    """A per-input worker process: converts the inputs the parent sends, one at a time,
    telling it each stage, so that a crash below Python (no handler runs) costs that
    input only and the parent can say where it happened."""
    childproc.die_with_parent()
    if os.getppid() != parent:
        os._exit(1)
    # this worker's temporary folders (gmsh's) inside the parent's, which the parent
    # removes however the worker ends (killed with it, its own folders stayed in /tmp)
    import tempfile
    tempfile.tempdir = os.path.dirname(crash_log)
    from NagataWB.cadinput import cad
    cad.import_freecad()
    # a crash's Python stack goes to crash_log, not between the converter's lines on stderr
    childproc.unhandle_crashes(open(crash_log, "w"))
    # test hook, honoured only under pytest: segv@STAGE[@INPUT] segfaults this worker when
    # a stage starting with STAGE begins (on the input of that base name only)
    fault = os.environ.get("NAGATA_CONVERT_FAULT", "") if os.environ.get("PYTEST_CURRENT_TEST") else ""
    _, fault_stage, fault_input = (fault.split("@") + ["", ""])[:3]
    current = [None]

    def on_stage(stage):
        conn.send(("stage", stage))
        if fault_stage and stage.startswith(fault_stage) \
                and fault_input in ("", os.path.basename(current[0])):
            os.kill(os.getpid(), signal.SIGSEGV)

    try:
        while True:
            current[0] = conn.recv()
            if current[0] is None:
                return
            conn.send(("done", convert_one(args, current[0], on_stage)))
    except KeyboardInterrupt:   # Ctrl-C reaches the whole group: the command reports it
        os._exit(130)


HEARTBEAT_S = 10.0     # longest silence on standard error while an input converts


def _convert_isolated(args):
    """convert_one for every input, in up to --jobs worker processes (_serve): an input
    whose worker dies is reported with the stage it died in, and a new worker takes the
    inputs left.  Returns the results in input order."""
    import multiprocessing
    import shutil
    import tempfile
    from multiprocessing.connection import wait
    if childproc.can_fork():
        # a fork starts no interpreter and has numpy and the exporters loaded already:
        # about 0.01 s per worker against 0.15 s for a new /usr/bin/python3
        ctx = multiprocessing.get_context("fork")
    else:
        ctx = multiprocessing.get_context("spawn")
        ctx.set_executable(python_interpreter())
    todo = list(enumerate(args.inputs))
    results = [None] * len(args.inputs)
    workers = []     # [process, connection, (index, input) or None, stage, crash log]
    logs = tempfile.mkdtemp(prefix="nagata-cli-")
    # a SIGTERM (a CI job's timeout, kill) ends the command through its clean-up below,
    # as Ctrl-C does: the workers stopped, the temporary folders removed, exit 143
    try:
        previous = signal.signal(signal.SIGTERM, _terminated)
    except ValueError:          # not the main thread: its caller's handling stays
        previous = None

    def start():
        log = os.path.join(logs, "crash%d.log" % len(os.listdir(logs)))
        here, there = ctx.Pipe()
        proc = ctx.Process(target=_serve, args=(there, args, os.getpid(), log), daemon=True)
        proc.start()
        there.close()
        workers.append([proc, here, None, None, log])

    heard = {}       # worker process -> when it last told us anything

    def receive(w):
        kind, value = w[1].recv()
        heard[w[0]] = time.monotonic()
        if kind == "stage":
            w[3] = value
        else:
            results[w[2][0]], w[2] = value, None

    def heartbeat():
        # a long stage says nothing of its own (one large face's verification): tell the
        # user every HEARTBEAT_S that the input is still being worked on, and where
        now = time.monotonic()
        for w in workers:
            if w[2] is None or args.quiet:
                continue
            last = heard.setdefault(w[0], now)
            if now - last >= HEARTBEAT_S:
                sys.stderr.write("[...] %s: still %s (%.0f s since its last progress line)\n"
                                 % (w[2][1], w[3] or "starting", now - last))
                sys.stderr.flush()
                heard[w[0]] = now

    def died(w):
        proc, conn, job, stage, log = w
        proc.join()
        conn.close()
        workers.remove(w)
        if job is None:
            return
        how = childproc.Outcome(proc.exitcode, "").died() or "ended without a result"
        try:
            with open(log, errors="replace") as fh:
                site = childproc.crash_site(fh.read())
        except OSError:
            site = ""
        stage = stage or "starting"
        results[job[0]] = (EXIT_INTERNAL, None, "%s: the converter %s while %s%s; %s" % (
            job[1], how, stage, " (%s)" % site if site else "",
            "the outputs already complete are kept" if stage.startswith("writing")
            else "nothing written for it"))

    try:
        while todo or any(w[2] is not None for w in workers):
            while todo and len(workers) < args.jobs \
                    and sum(w[2] is None for w in workers) < len(todo):
                start()
            for w in workers:
                if w[2] is None and todo:
                    w[2], w[3] = todo.pop(0), None
                    w[1].send(w[2][1])
            by_key = {}
            for w in workers:
                by_key[w[1]] = by_key[w[0].sentinel] = w
            ready_list = wait(list(by_key), timeout=HEARTBEAT_S / 2)
            heartbeat()
            for ready in ready_list:
                w = by_key[ready]
                if w not in workers:
                    continue
                try:
                    while w[1].poll():    # what it sent before it ended comes first
                        receive(w)
                except (EOFError, OSError):
                    died(w)
                    continue
                if ready is w[0].sentinel:
                    died(w)
    finally:
        for w in workers:
            try:
                w[1].send(None)
            except OSError:
                pass
        for w in workers:
            w[0].join(timeout=5)
            if w[0].is_alive():
                w[0].kill()
                w[0].join(timeout=5)
        shutil.rmtree(logs, ignore_errors=True)
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    return results


def _terminated(signum, frame):
    raise SystemExit(128 + signum)


def summary_table(summaries):
    def f(v, spec):
        return "-" if v is None else spec % v
    lines = ["| input | faces | patches | max radial % | max normal deg | max distance | time s | status |",
             "|---|---|---|---|---|---|---|---|"]
    for s in summaries:
        lines.append("| %s | %d | %d | %s | %s | %s | %.1f | %s |" % (
            os.path.basename(s["input"]), s["faces"], s["patches"], f(s["max_radial_percent"], "%.4g"),
            f(s["max_normal_deg"], "%.4g"), f(s["max_distance"], "%.3g"), s["time_s"], s["status"]))
    return "\n".join(lines)


def run_convert(args):
    if args.jobs < 1:
        sys.stderr.write("nagata: error: --jobs must be at least 1\n")
        return EXIT_INPUT
    if args.max_patches < 1:
        sys.stderr.write("nagata: error: --max-patches must be at least 1\n")
        return EXIT_INPUT
    if os.path.exists(args.output) and not os.path.isdir(args.output):
        sys.stderr.write("nagata: error: %s: output exists and is not a folder\n" % args.output)
        return EXIT_INPUT
    # the folders this run makes (the output and any missing parents), deepest first
    created, folder = [], os.path.abspath(args.output)
    while not os.path.exists(folder):
        created.append(folder)
        folder = os.path.dirname(folder)
    try:
        os.makedirs(args.output, exist_ok=True)
    except OSError as exc:
        sys.stderr.write("nagata: error: %s: cannot create output folder (%s)\n" % (args.output, exc.strerror))
        return EXIT_INPUT
    stems = {}
    for inp in args.inputs:
        stems.setdefault(_stem(inp), []).append(inp)
    clash = [v for v in stems.values() if len(v) > 1]
    if clash:
        sys.stderr.write("nagata: error: inputs %s share the output name %s\n" % (" and ".join(clash[0]), _stem(clash[0][0])))
        return EXIT_INPUT
    results = _convert_isolated(args)
    for folder in created:
        # made here (early, so that an unwritable place fails before any work) and left
        # empty: a bad input leaves nothing behind
        if os.listdir(folder):
            break
        os.rmdir(folder)
    worst = 0
    summaries = []
    for inp, (code, summary, msg) in zip(args.inputs, results):
        worst = max(worst, code)
        if msg:
            sys.stderr.write(msg + "\n")
        if summary:
            summaries.append(summary)
    if summaries:
        print(summary_table(summaries))
    failed = [inp for inp, r in zip(args.inputs, results) if r[0] >= EXIT_INPUT]
    if failed and len(args.inputs) > 1:
        sys.stderr.write("nagata: %d of %d inputs failed: %s\n" % (len(failed), len(args.inputs), ", ".join(failed)))
    return worst


def python_interpreter():
    """FreeCAD's Python (the one whose numpy and gmsh match FreeCAD), also under FreeCAD."""
    exe = os.path.basename(sys.executable).lower()
    if exe.startswith("python"):
        return sys.executable
    return "/usr/bin/python3"


def main(argv=None):
    args = build_parser().parse_args(argv)
    if args.command == "convert":
        return run_convert(args)
    return EXIT_INPUT
