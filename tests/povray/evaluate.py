#!/usr/bin/env python3
"""Runs `mirrorball detect` on a set made by make_set.py and scores it
against the truth, as a user would run it: no options, the exit status and
the JSON.

    tests/povray/evaluate.py --set DIR --mirrorball build/mirrorball [--table FILE]
        [--require-found F] [--require-no-wrong] [--max-wrong N]

Each image is one of:
- found: the first ball's centre and equivalent radius are within 2 % of the
  radius of a true ball (and every other ball reported is one too);
- wrong: exit 0 with a first ball that is no true ball;
- refused: exit 3 (no ball found, with advice).
For found balls: the centre error, the semi-axes error (the larger of the
two), and those errors in units of the reported sigmas.
With --require-*, exits 1 when the set misses the requirement (for CTest).
"""

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor


def _detect(mirrorball, image, extra):
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "d.json")
        r = subprocess.run([mirrorball, "detect", image, "--json", out, "-q", "--no-points"] +
                           extra, capture_output=True, text=True)
        result = None
        if r.returncode == 0 and os.path.exists(out):
            with open(out) as fp:
                result = json.load(fp)
        return r.returncode, result, r.stderr


def _match(ball, truths):
    """The true ball this detection is, or None; and the errors."""
    c = ball["ellipse"]["center"]
    axes = ball["ellipse"]["axes"]
    r = math.sqrt(axes[0] * axes[1])
    best = None
    for t in truths:
        el = t["outline_ellipse"]
        tc = el["center_px"]
        tr = t["equivalent_radius_px"]
        dc = math.hypot(c[0] - tc[0], c[1] - tc[1])
        dr = abs(r - tr)
        if dc <= 0.02 * tr and dr <= 0.02 * tr:
            da = max(abs(axes[0] - el["semi_major_px"]), abs(axes[1] - el["semi_minor_px"]))
            cand = {"center_err_px": dc, "radius_err_px": r - tr, "axes_err_px": da,
                    "truth_radius_px": tr}
            if best is None or dc < best["center_err_px"]:
                best = cand
    return best


def _truth_balls(truth):
    """The true balls: a POV-Ray set's "balls", or the one "ball" of a scene
    written by the project's own renderer (make_synth_set.py)."""
    if truth.get("balls"):
        return truth["balls"]
    ball = dict(truth.get("ball") or {})
    el = ball.get("outline_ellipse")
    if not el:
        return []
    ball.setdefault("equivalent_radius_px", math.sqrt(el["semi_major_px"] * el["semi_minor_px"]))
    return [ball]


def evaluate(set_dir, mirrorball, extra, jobs):
    with open(os.path.join(set_dir, "index.json")) as fp:
        index = json.load(fp)

    def one(item):
        with open(os.path.join(set_dir, item["truth"])) as fp:
            truth = json.load(fp)
        status, result, stderr = _detect(mirrorball, os.path.join(set_dir, item["image"]), extra)
        ball = truth.get("ball") or {}
        expect = truth.get("expect", "find")
        row = {"image": item["image"], "kind": item["kind"], "status": status, "expect": expect,
               "radius_px": ball.get("equivalent_radius_px", 0.0),
               "in_frame": ball.get("in_frame_fraction", 0.0),
               "dr": ball.get("distance_over_radius", 0.0),
               "off_axis_deg": ball.get("off_axis_deg", 0.0),
               "background": truth.get("scene", {}).get("background", "env")}
        if status == 3:
            row["outcome"] = "refused" if expect == "find" else "rightly refused"
            row["message"] = stderr.strip().splitlines()[-1] if stderr.strip() else ""
        elif status != 0 or not result or not result.get("balls"):
            row["outcome"] = "error"
            row["message"] = stderr.strip()[-300:]
        else:
            b = result["balls"][0]
            row["confidence"] = b.get("confidence")
            row["found_by"] = b.get("found_by", "")
            row["rim_probability"] = b.get("rim_probability")
            truths = _truth_balls(truth)
            m = _match(b, truths)
            extras = [x for x in result["balls"][1:] if _match(x, truths) is None]
            row["false_extra"] = len(extras)
            if m is None:
                row["outcome"] = "wrong"
                row["got"] = [b["ellipse"]["center"], b["ellipse"]["axes"]]
            else:
                row["outcome"] = "found"
                row.update(m)
                sc = b.get("center_sigma_px") or 0.0
                sr = b.get("radius_sigma_px") or 0.0
                row["center_sigmas"] = m["center_err_px"] / sc if sc > 0 else float("inf")
                row["radius_sigmas"] = abs(m["radius_err_px"]) / sr if sr > 0 else float("inf")
        return row

    with ThreadPoolExecutor(max_workers=jobs) as ex:
        return list(ex.map(one, index))


def _pct(values, q):
    if not values:
        return float("nan")
    v = sorted(values)
    k = (len(v) - 1) * q
    lo = int(math.floor(k))
    hi = min(lo + 1, len(v) - 1)
    return v[lo] + (v[hi] - v[lo]) * (k - lo)


def summary(rows):
    n = len(rows)
    count = {k: sum(1 for r in rows if r["outcome"] == k) for k in
             ("found", "wrong", "refused", "rightly refused", "error")}
    found = [r for r in rows if r["outcome"] == "found"]
    sub = [r for r in found if r["truth_radius_px"] >= 100 and r["in_frame"] >= 0.5]
    s = {"images": n, **count,
         "found_fraction": (count["found"] / sum(1 for r in rows if r["expect"] == "find")
                            if any(r["expect"] == "find" for r in rows) else 1.0),
         "center_err_median_px": _pct([r["center_err_px"] for r in found], 0.5),
         "axes_err_median_px": _pct([r["axes_err_px"] for r in found], 0.5),
         "r100_center_median_px": _pct([r["center_err_px"] for r in sub], 0.5),
         "r100_center_p95_px": _pct([r["center_err_px"] for r in sub], 0.95),
         "r100_axes_median_px": _pct([r["axes_err_px"] for r in sub], 0.5),
         "r100_axes_p95_px": _pct([r["axes_err_px"] for r in sub], 0.95),
         "center_within_3_sigma": (sum(1 for r in found if r["center_sigmas"] <= 3) / len(found)
                                   if found else float("nan")),
         "radius_within_3_sigma": (sum(1 for r in found if r["radius_sigmas"] <= 3) / len(found)
                                   if found else float("nan"))}
    return s


def table(rows):
    lines = ["| image | kind | background | radius px | D/r | off axis deg | in frame | outcome |"
             " found by | confidence | centre err px | axes err px | centre err / sigma |",
             "|---|---|---|---:|---:|---:|---:|---|---|---:|---:|---:|---:|"]
    for r in sorted(rows, key=lambda r: r["image"]):
        def f(k, fmt="%.3f"):
            v = r.get(k)
            return fmt % v if isinstance(v, (int, float)) and math.isfinite(v) else ""
        lines.append("| %s | %s | %s | %.0f | %.1f | %.1f | %.2f | %s | %s | %s | %s | %s | %s |" % (
            r["image"], r["kind"], r["background"], r["radius_px"], r["dr"], r["off_axis_deg"],
            r["in_frame"], r["outcome"], r.get("found_by", ""), f("confidence", "%.2f"),
            f("center_err_px"),
            f("axes_err_px"), f("center_sigmas", "%.1f")))
    return "\n".join(lines) + "\n"


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--set", required=True)
    ap.add_argument("--mirrorball", required=True)
    ap.add_argument("--table", help="write the per-image table (markdown) here")
    ap.add_argument("--json", help="write the rows and the summary (JSON) here")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--require-found", type=float, default=None,
                    help="fail unless at least this fraction is found")
    ap.add_argument("--require-no-wrong", action="store_true",
                    help="fail if any image gives a wrong ball with exit 0")
    ap.add_argument("--max-wrong", type=int, default=None,
                    help="fail if more than this many images give a wrong ball with exit 0 "
                         "(a guard against regressions where the target of none is not met)")
    ap.add_argument("--extra", default="", help="extra options for detect, space-separated")
    args = ap.parse_args()
    rows = evaluate(args.set, args.mirrorball, args.extra.split(), args.jobs)
    s = summary(rows)
    for r in sorted(rows, key=lambda r: r["image"]):
        if r["outcome"] != "found":
            print("%-28s %-8s %s" % (r["image"], r["outcome"],
                                     r.get("got", r.get("message", ""))))
    print(json.dumps(s, indent=1))
    if args.table:
        with open(args.table, "w") as fp:
            fp.write(table(rows))
    if args.json:
        with open(args.json, "w") as fp:
            json.dump({"summary": s, "rows": rows}, fp, indent=1)
    ok = True
    if args.require_found is not None and s["found_fraction"] < args.require_found:
        print("FAIL: found %.3f < %.3f" % (s["found_fraction"], args.require_found))
        ok = False
    if args.require_no_wrong and s["wrong"] + s["error"] > 0:
        print("FAIL: %d wrong balls with exit 0, %d errors" % (s["wrong"], s["error"]))
        ok = False
    if args.max_wrong is not None and s["wrong"] + s["error"] > args.max_wrong:
        print("FAIL: %d wrong balls with exit 0, %d errors (at most %d)" %
              (s["wrong"], s["error"], args.max_wrong))
        ok = False
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
