# SPDX-License-Identifier: LGPL-2.1-or-later
"""The `nagata` command line: convert CAD files into verified Nagata patches.

    nagata convert INPUT... -o OUTDIR [--radial PCT] [--normal DEG] [--distance LEN]
                   [--elements auto|quad|tri] [--formats json,msh,...] [--jobs N] [--force]
                   [--first-node N] [--first-element N]

Exit codes: 0 every face of every input meets the tolerance; 1 outputs written but some
face misses it (the report says which); 2 bad input, option or output (one line on
standard error naming the input and the cause; nothing written for that input).
The worst code over all inputs is returned; a failing input does not stop the others.
"""
import argparse
import math
import os
import sys
import time

EXIT_OK, EXIT_TOLERANCE, EXIT_INPUT = 0, 1, 2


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
                   max_patches=args.max_patches, mesh_timeout=args.mesh_timeout, progress=progress)


def convert_one(args, inp):
    """Convert one input and write its outputs. Returns (exit code, summary dict, message)."""
    from NagataWB.exporters import export, output
    from NagataWB import report
    from NagataWB.errors import NagataError
    from NagataWB.pipeline import convert
    t0 = time.perf_counter()
    try:
        paths = output_paths(args, inp)
        for p in paths.values():
            output.check_target(p, args.force)
        progress = None
        if not args.quiet:
            def progress(message, fraction):
                sys.stderr.write("[%3d%%] %s\n" % (round(100 * fraction), message))
                sys.stderr.flush()
        result = convert(inp, options_from_args(args, progress))
        numbers = {"first_node": getattr(args, "first_node", None), "first_element": getattr(args, "first_element", None)}
        for fmt in args.formats:
            export.export(result.model, fmt, paths[fmt], force=args.force,
                          **(numbers if fmt in export.NUMBERED else {}))
        output.write_text(paths["report.json"], report.to_json(result.report), force=args.force)
        output.write_text(paths["report.md"], report.to_markdown(result.report), force=args.force)
    except NagataError as exc:
        return exc.exit_code, None, str(exc)
    except Exception as exc:  # a defect of ours: still one line, still this input only
        return EXIT_INPUT, None, "%s: internal error: %s: %s" % (inp, type(exc).__name__, exc)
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


def _worker(payload):
    args, inp = payload
    return convert_one(args, inp)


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
    if args.jobs > 1 and len(args.inputs) > 1:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor
        ctx = multiprocessing.get_context("spawn")
        ctx.set_executable(python_interpreter())
        with ProcessPoolExecutor(max_workers=args.jobs, mp_context=ctx) as pool:
            results = list(pool.map(_worker, [(args, inp) for inp in args.inputs]))
    else:
        results = [convert_one(args, inp) for inp in args.inputs]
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
    failed = [inp for inp, r in zip(args.inputs, results) if r[0] == EXIT_INPUT]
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
