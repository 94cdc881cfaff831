# SPDX-License-Identifier: LGPL-2.1-or-later
"""Conversion report: per face and totals, as JSON and Markdown (pipeline stage 8)."""
import json


def _fmt(v, spec="%.4g"):
    if v is None:
        return "-"
    if isinstance(v, float):
        return spec % v
    return str(v)


def build(source, options, faces, totals, timings, slowest_faces=(), face_seconds=None):
    """faces: the native-JSON face dicts (with rule, counts, predicted, measured, status);
    timings: seconds per stage; face_seconds {face: {mesh, verify}} and the slowest faces
    go with them under timings_s (the only part of a report that varies by run)."""
    times = {k: round(v, 4) for k, v in timings.items()}
    times["slowest_faces"] = list(slowest_faces)
    times["faces"] = {str(k): v for k, v in (face_seconds or {}).items()}
    return {"format": "nagata-report", "version": 1, "source": source,
            "tolerance": options.tolerance_dict(), "elements": options.elements,
            "flip": options.flip, "faces": faces, "totals": totals, "timings_s": times}


def to_json(report):
    return json.dumps(report, indent=1, sort_keys=False, allow_nan=False, default=float) + "\n"


def to_markdown(report):
    t = report["tolerance"]
    tot = report["totals"]
    lines = ["# Nagata conversion report: %s" % report["source"], "",
             "Tolerance: radial %s %%, normal %s deg, distance %s; elements: %s%s." % (
                 _fmt(t["radial_percent"]), _fmt(t["normal_deg"]), _fmt(t["distance"]),
                 report["elements"], ", flipped" if report["flip"] else ""), "",
             "| total | value |", "|---|---|"]
    for key in ("faces", "faces_failed", "patches", "tri", "quad", "nodes", "max_radial_percent",
                "max_normal_deg", "max_distance", "max_gap", "averaged_edges", "split_quads", "flipped_triangles", "straightened_edges", "boundary_edges", "orientation_errors",
                "refine_passes", "status"):
        if key in tot:
            lines.append("| %s | %s |" % (key, _fmt(tot[key])))
    if tot.get("refinement_stopped"):
        lines += ["", "Refinement stopped: %s." % tot["refinement_stopped"].rstrip(".")]
    prep = tot.get("preparation")
    if isinstance(prep, dict) and prep.get("route"):
        tried = prep.get("route_attempts") or []
        lines += ["", "Shape prepared by route `%s`%s." % (prep["route"], "".join(
            "; `%s` %s" % (a[0], a[1]) if isinstance(a, (list, tuple)) and len(a) > 1 else ""
            for a in tried))]
    lines += ["", "| face | type | rule | quads | triangles | counts | counts fixed by | route "
              "| min angle deg | predicted radial % | measured radial % "
              "| predicted normal deg | measured normal deg | measured distance | status |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for f in report["faces"]:
        pred = f.get("predicted") or {}
        meas = f.get("measured") or {}
        counts = ", ".join("%s %s" % kv for kv in (f.get("counts") or {}).items())
        status = f["status"] if not f.get("reason") else "%s: %s" % (f["status"], f["reason"])
        lines.append("| %d | %s | %s | %s | %s | %s | %s | %s | %s | %s | %s | %s | %s | %s | %s |" % (
            f["index"], f["type"], f.get("rule", "-"), f.get("quads", "-"), f.get("triangles", "-"),
            counts or "-", f.get("counts_fixed_by", "-"), f.get("route") or "-",
            _fmt(f.get("min_angle_deg")), _fmt(pred.get("max_abs_radial_percent")),
            _fmt(meas.get("max_radial_percent")), _fmt(pred.get("max_normal_deg")),
            _fmt(meas.get("max_normal_deg")), _fmt(meas.get("max_distance")), status))
    times = report["timings_s"]
    line = "Time per stage (s): " + ", ".join("%s %.3f" % kv for kv in times.items()
                                               if isinstance(kv[1], (int, float)))
    slow = times.get("slowest_faces") or []
    if slow:
        # (on the same line: every figure that varies by run is on this one line)
        line += "; slowest faces (last pass): " + ", ".join(
            "face %d %s (%s)" % (f["face"], f["type"], ", ".join(
                "%s %.2f" % (k, f[k]) for k in ("mesh", "verify") if k in f)) for f in slow)
    lines += ["", line, ""]
    return "\n".join(lines)
