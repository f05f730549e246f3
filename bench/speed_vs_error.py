#!/usr/bin/env python3
"""Speed against error of mirror-ball unwrapping, with peers (issue 8).

Run through bench/speed_vs_error.sh (see --help). Standard library only.

What is measured
----------------
Inputs: `mirrorball render` photos (float EXR, linear, no noise) of a ball on
the optical axis whose outline is the circle inscribed in a 512 x 512 photo
(image radius 256 px, centre at pixel (256, 256), which is also the centre
pfspanoramic assumes for a square crop, so it is given its own convention
exactly), at distance / radius D/r = 2 ... 500; plus one ball 25 degrees off
axis. Each geometry is rendered twice: with the direction-coded environment
(geometric error) and with the real HDRI tests/data/hdri/studio.exr
(radiometric error). The truth JSON is both the calibration given to `unwrap
--calib` (so resampling is measured, not detection or fitting) and the truth
for `mirrorball validate`.

Time: CPU time (user + system, from wait4) of the whole command, photo file in,
map file out, one thread (`--threads 1`; the peers are single-threaded), the
median of --reps runs on the direction-coded photo. CPU time rather than wall
time because the machine is shared; wall times and, for mirrorball, the
resampling time it reports itself (report.json timings.resample_s, wall clock)
are in the CSV too. For pfspanoramic the command is the pipeline
`pfsin photo.exr | pfspanoramic ... | pfsoutexr --float32 map.exr`.

Error: `mirrorball validate --json` on the map, its solid-angle-weighted
statistics over the directions the ball shows, outside the validator's 3-degree
rim band: geometric median and 95th percentile (degrees), on the
direction-coded render; radiometric relative error median and 95th percentile,
on the HDRI render.

Peers:
 - pfspanoramic (pfstools) `mirrorball+polar`: nearest (no flag), bilinear
   (-i), bilinear with 3 x 3 oversampling (-i -o 3). Its lat-long is OpenEXR's
   mirrored left-right (lon -> -lon) and texel-centred ((x + 0.5) / W instead
   of x / (W - 1)), found by experiment; it is aligned with an exact affine
   warp (oiiotool --warp, bilinear, periodic in longitude) before validation.
   The cost of that resampling is bounded by the "alignment control" row: our
   own map sent to pfspanoramic's grid and back (two such warps).
 - exrenvmap (OpenEXR): lat-long -> cube, from our exact adaptive lat-long,
   against our direct photo -> cube. exrenvmap writes half floats, which limits
   its geometric error to about 0.015 degrees.
"""

import argparse
import csv
import datetime
import json
import math
import os
import platform
import shutil
import signal
import statistics
import subprocess
import sys
import time

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))
STUDIO = os.path.join(ROOT, "tests", "data", "hdri", "studio.exr")

PHOTO_PX = 512  # square photo, ball inscribed
BALL_RADIUS_PX = 256.0
OFF_AXIS_DEG = 25.0


# --------------------------------------------------------------------------
# Running commands


class CommandError(RuntimeError):
    pass


def run_timed(cmd, log_path, attempts=3):
    """Runs cmd (a list, or a string for bash), returns (cpu_s, wall_s).

    Each command runs in its own session, and a run killed by a signal from
    outside (the machine is shared) is repeated, up to `attempts` times.
    """
    args = ["bash", "-c", "set -o pipefail; " + cmd] if isinstance(cmd, str) else cmd
    shown = cmd if isinstance(cmd, str) else " ".join(cmd)
    for attempt in range(attempts):
        with open(log_path, "wb") as log:
            t0 = time.perf_counter()
            proc = subprocess.Popen(args, stdout=log, stderr=subprocess.STDOUT,
                                    start_new_session=True)
            # wait4's usage includes the children the process waited for (the
            # stages of a bash pipeline).
            _, status, usage = os.wait4(proc.pid, 0)
            wall = time.perf_counter() - t0
            proc.returncode = os.waitstatus_to_exitcode(status)
        if proc.returncode == 0:
            return usage.ru_utime + usage.ru_stime, wall
        if proc.returncode > 0 or proc.returncode == -signal.SIGSEGV:
            break  # the command failed by itself
        print(f"speed_vs_error: killed by signal {-proc.returncode}, again: {shown[:100]}",
              file=sys.stderr, flush=True)
    with open(log_path, "rb") as log:
        tail = log.read()[-2000:].decode(errors="replace")
    raise CommandError(f"exit {proc.returncode}: {shown}\n{tail}")


def have(tool):
    return shutil.which(tool) is not None


# --------------------------------------------------------------------------
# Scenes


def focal_for(dr):
    """Focal length (px) that gives the ball the image radius BALL_RADIUS_PX."""
    return BALL_RADIUS_PX / math.tan(math.asin(1.0 / dr))


def render_scene(mb, work, dr, off_axis_deg, env):
    name = f"{'dir' if env == 'direction' else 'hdri'}_dr{dr:g}_off{off_axis_deg:g}"
    photo = os.path.join(work, "photos", name + ".exr")
    truth = os.path.join(work, "photos", name + ".json")
    if os.path.exists(truth):
        return photo, truth
    f = focal_for(dr)
    off = math.radians(off_axis_deg)
    if off_axis_deg == 0:
        size, principal = f"{PHOTO_PX}x{PHOTO_PX}", f"{PHOTO_PX / 2:g},{PHOTO_PX / 2:g}"
    else:
        size, principal = "1800x600", "200,299.5"
    center = f"{dr * math.sin(off):.12g},0,{dr * math.cos(off):.12g}"
    cmd = [mb, "render", "--out", photo, "--size", size, "--focal-px", f"{f:.12g}",
           "--principal", principal, "--ball-center", center, "--ball-radius", "1"]
    cmd += ["--env-generator", "direction"] if env == "direction" else ["--env", STUDIO]
    run_timed(cmd, photo + ".log")
    return photo, truth


# --------------------------------------------------------------------------
# Methods: each makes one map from a photo and returns (cpu_s, wall_s, extra)


def mirrorball_unwrap(mb, photo, truth, out_dir, m, output):
    if os.path.isdir(out_dir):
        shutil.rmtree(out_dir)
    cmd = [mb, "unwrap", photo, "--calib", truth, "--out", out_dir, "--no-preview", "--quiet",
           "--threads", "1", "--format", "exr-float", "--filter", m["filter"],
           "--mapping", m["mapping"]] + m.get("args", [])
    if output["kind"] == "latlong":
        cmd += ["--no-cube", "--latlong", str(output["size"])]
        map_path = os.path.join(out_dir, "latlong.exr")
    else:
        cmd += ["--no-latlong", "--cube", str(output["size"])]
        map_path = os.path.join(out_dir, "cube.exr")
    os.makedirs(os.path.dirname(out_dir), exist_ok=True)
    cpu, wall = run_timed(cmd, out_dir + ".log")
    with open(os.path.join(out_dir, "report.json")) as f:
        resample = json.load(f)["timings"]["resample_s"]
    return cpu, wall, {"resample_s": resample, "map": map_path}


def pfspanoramic(mb, photo, truth, out_dir, m, output):
    os.makedirs(out_dir, exist_ok=True)
    raw = os.path.join(out_dir, "pfs_raw.exr")
    cmd = (f"pfsin '{photo}' | pfspanoramic mirrorball+polar -w {output['size']} "
           f"{' '.join(m['args'])} | pfsoutexr --float32 '{raw}'")
    cpu, wall = run_timed(cmd, out_dir + ".log")
    aligned = os.path.join(out_dir, "latlong.exr")
    align_pfs_latlong(raw, aligned, output["size"], out_dir + ".align.log")
    return cpu, wall, {"map": aligned, "projection": "latlong"}


def exrenvmap_chain(mb, photo, truth, out_dir, m, output):
    """Our exact adaptive lat-long, then exrenvmap -> cube. Time: both commands."""
    src = m["source"]
    ll_dir = os.path.join(out_dir, "latlong")
    cpu1, wall1, extra = mirrorball_unwrap(mb, photo, truth, ll_dir, src,
                                           {"kind": "latlong", "size": src["latlong"]})
    cube = os.path.join(out_dir, "cube.exr")
    cpu2, wall2 = run_timed(["exrenvmap", "-c", "-w", str(output["size"])] + m["args"] +
                            [extra["map"], cube], out_dir + ".exrenvmap.log")
    # exrenvmap copies the input header, mirrorball:projection = latlong included.
    return cpu1 + cpu2, wall1 + wall2, {"map": cube, "projection": "cube"}


def alignment_control(mb, photo, truth, out_dir, m, output):
    """Our map to pfspanoramic's grid and back: what the alignment costs."""
    src = m["source"]
    _, _, extra = mirrorball_unwrap(mb, photo, truth, os.path.join(out_dir, "ours"), src, output)
    there = os.path.join(out_dir, "pfs_grid.exr")
    back = os.path.join(out_dir, "latlong.exr")
    w = output["size"]
    h = w // 2
    # Ours -> pfspanoramic's grid: X_pfs = W - W (X - 1/2) / (W - 1) (mirrored),
    # Y_pfs = H (Y - 1/2) / (H - 1), continuous pixel-edge coordinates, over a
    # 3 x 1 mosaic (periodic in longitude; the source tile at offset W).
    a = -w / (w - 1)
    tx = w + w * w / (w - 1) + 0.5 * w / (w - 1)
    d = h / (h - 1)
    ty = -0.5 * h / (h - 1)
    warp(extra["map"], there, [a, 0, 0, 0, d, 0, tx, ty, 1], w, h, out_dir + ".there.log",
         channels="R,G,B")
    align_pfs_latlong(there, back, w, out_dir + ".back.log")
    return 0.0, 0.0, {"map": back, "projection": "latlong"}


def warp(src, dst, matrix, w, h, log, channels=None):
    ch = ["--ch", channels] if channels else []
    run_timed(["oiiotool", src] + ch + [src] + ch + [src] + ch +
              ["--mosaic", "3x1", "--warp:filter=triangle",
               ",".join(f"{v:.17g}" for v in matrix), "--cut", f"{w}x{h}+0+0", "-d", "float",
               "-o", dst], log)


def align_pfs_latlong(src, dst, w, log):
    """pfspanoramic's lat-long -> OpenEXR's (mirrored, texel-centred -> edge-sampled).

    A pixel x of OpenEXR's lat-long (centre at continuous X = x + 1/2) shows
    the direction pfspanoramic puts at u = 1 - x / (W - 1), i.e. continuous
    X_pfs = W u; rows: v = y / (H - 1), Y_pfs = H v. oiiotool's matrix maps
    source (pfspanoramic, over a 3 x 1 mosaic: X_t = X_pfs + W) to destination.
    """
    h = w // 2
    a = -(w - 1) / w
    tx = 2 * w - 1.5
    d = (h - 1) / h
    ty = 0.5
    warp(src, dst, [a, 0, 0, 0, d, 0, tx, ty, 1], w, h, log)


# --------------------------------------------------------------------------
# Validation


def validate(mb, truth, map_path, projection, json_path):
    cmd = [mb, "validate", "--truth", truth, "--map", map_path, "--json", json_path, "--quiet"]
    if projection:
        cmd += ["--projection", projection]
    run_timed(cmd, json_path + ".log")
    with open(json_path) as f:
        m = json.load(f)["map"]
    out = {"compared_fraction": m["directions"]["compared"]["sphere_fraction"],
           "psnr_db": m["radiometric"].get("log_psnr_db")}
    rel = m["radiometric"].get("relative_error") or {}
    out["rad_median"] = rel.get("weighted_median")
    out["rad_p95"] = rel.get("weighted_p95")
    geo = m.get("geometric", {})
    if geo.get("available"):
        out["geo_median_deg"] = geo["error_deg"]["weighted_median"]
        out["geo_p95_deg"] = geo["error_deg"]["weighted_p95"]
    return out


# --------------------------------------------------------------------------
# The grid


def ours(mapping, filt, args=None, label=None):
    short = {"exact": "exact", "orthographic": "ortho"}[mapping]
    return {"tool": "mirrorball", "mapping": mapping, "filter": filt, "args": args or [],
            "label": label or f"mirrorball {short} {filt}", "run": mirrorball_unwrap}


def pfs(filt, args):
    return {"tool": "pfspanoramic", "mapping": "orthographic", "filter": filt, "args": args,
            "label": f"pfspanoramic {filt}", "run": pfspanoramic}


def build_grid(quick, mb):
    help_text = subprocess.run([mb, "unwrap", "--help"], capture_output=True,
                               text=True).stdout
    adaptive = [ours("exact", "adaptive")]
    # Adaptive supersampling settings, if the binary exposes them.
    for flag in ("--max-supersample", "--supersample"):
        if flag in help_text:
            adaptive = [ours("exact", "adaptive", [flag, str(k)],
                             f"mirrorball exact adaptive<={k}") for k in (2, 4, 8, 16)]
            break
    # The full set: every filter with the exact mapping, what other tools do
    # (orthographic mapping) in ours and in pfspanoramic. The small set where a
    # sweep is expensive.
    peers = []
    full = [ours("exact", "nearest"), ours("exact", "bilinear")] + adaptive + [
        ours("orthographic", "bilinear")]
    default_adaptive = adaptive[0] if len(adaptive) == 1 else adaptive[2]  # <= 8
    small = [ours("exact", "bilinear"), default_adaptive, ours("orthographic", "bilinear")]
    peers_small = []
    if all(have(t) for t in ("pfsin", "pfspanoramic", "pfsoutexr", "oiiotool")):
        peers = [pfs("nearest", []), pfs("bilinear", ["-i"]),
                 pfs("bilinear 3x3", ["-i", "-o", "3"])]
        peers_small = peers[1:2]
    ll = lambda n: {"kind": "latlong", "size": n}
    rows = []  # (group, D/r, off-axis deg, method, output)
    if quick:
        for dr in (5, 50):
            for m in small + peers_small:
                rows.append(("distance", dr, 0, m, ll(1024)))
    else:
        for dr in (2, 5, 10, 50, 500):
            for m in (full + peers) if dr == 10 else (small + peers_small):
                rows.append(("distance", dr, 0, m, ll(1024)))
        rows.append(("distance", 10, 0, ours("orthographic", "adaptive"), ll(1024)))
        for m in small + peers_small:
            rows.append(("size", 10, 0, m, ll(256)))
        for m in full + peers:
            rows.append(("size", 10, 0, m, ll(512)))
        for m in small + peers_small + peers[2:3]:
            rows.append(("size", 10, 0, m, ll(2048)))
        for m in small:
            rows.append(("off-axis", 10, OFF_AXIS_DEG, m, ll(1024)))
    cube = {"kind": "cube", "size": 256}
    cube_dr = 10 if not quick else 5
    cube_methods = [ours("exact", "bilinear"), ours("exact", "adaptive")]
    if not quick:
        cube_methods.insert(0, ours("exact", "nearest"))
    if have("exrenvmap"):
        source = ours("exact", "adaptive")
        source["latlong"] = 1024
        settings = [("-f 1 5", [])] if quick else [("-f 1 5", []), ("-f 1 2", ["-f", "1", "2"])]
        for name, args in settings:
            cube_methods.append({"tool": "exrenvmap", "mapping": "exact", "filter": name,
                                 "args": args, "source": source, "run": exrenvmap_chain,
                                 "label": f"mirrorball lat-long 1024 + exrenvmap {name}"})
    for m in cube_methods:
        rows.append(("cube", cube_dr, 0, m, cube))
    if peers and not quick:
        source = ours("exact", "adaptive")
        rows.append(("control", 10, 0,
                     {"tool": "control", "mapping": "exact", "filter": "adaptive + 2 warps",
                      "args": [], "source": source, "run": alignment_control,
                      "label": "alignment control: mirrorball exact adaptive, to pfs grid and back"},
                     ll(1024)))
    return rows


# --------------------------------------------------------------------------
# Output


COLUMNS = ["group", "dr", "off_axis_deg", "tool", "mapping", "filter", "label", "output",
           "reps", "cpu_s", "cpu_min_s", "wall_s", "resample_wall_s", "geo_median_deg",
           "geo_p95_deg", "rad_median", "rad_p95", "psnr_db", "compared_fraction"]


# Errors within this fraction of each other count as equal on the Pareto
# front: the error estimates are not better than that (and a map that is 0.1 %
# more accurate but twice as slow is not a better choice).
PARETO_ERROR_TIE = 0.05


def pareto(points):
    """Indices of the points not dominated in (time, error), both minimised."""
    def dominates(a, b):
        (ta, ea), (tb, eb) = a, b
        return ta <= tb and ea <= eb * (1 + PARETO_ERROR_TIE) and (ta < tb or ea < eb)
    return [i for i, p in enumerate(points)
            if not any(dominates(q, p) for j, q in enumerate(points) if j != i)]


def fmt(v, spec):
    return "" if v is None or v == "" else format(v, spec)


def output_name(o):
    return f"lat-long {o['size']}" if o["kind"] == "latlong" else f"cube {o['size']}"


def write_csv(path, results):
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS, extrasaction="ignore")
        w.writeheader()
        for r in results:
            w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in COLUMNS})


def markdown_table(results, mark_pareto=True):
    lines = ["| D/r | setting | output | time (CPU s) | geometric median / p95 (deg) | "
             "radiometric median / p95 (%) | Pareto |",
             "| ---: | --- | --- | ---: | ---: | ---: | :---: |"]
    for r in results:
        geo = (f"{fmt(r.get('geo_median_deg'), '.3g')} / {fmt(r.get('geo_p95_deg'), '.3g')}"
               if r.get("geo_median_deg") is not None else "")
        rad = (f"{fmt(100 * r['rad_median'], '.3g')} / {fmt(100 * r['rad_p95'], '.3g')}"
               if r.get("rad_median") is not None else "")
        d = f"{r['dr']:g}" + (f", {r['off_axis_deg']:g} deg off axis" if r["off_axis_deg"] else "")
        t = fmt(r.get("cpu_s"), ".3f") if r["tool"] != "control" else "-"
        star = r.get("pareto") or ""
        lines.append(f"| {d} | {r['label']} | {r['output']} | {t} | {geo} | {rad} | "
                     f"{star if mark_pareto else ''} |")
    return "\n".join(lines)


COLOURS = {("mirrorball", "exact"): "#1f5fbf", ("mirrorball", "orthographic"): "#e08a00",
           ("pfspanoramic", "orthographic"): "#c0282d", ("exrenvmap", "exact"): "#2a9d3a"}
SHAPES = {"nearest": "square", "bilinear": "circle"}


def marker(shape, cx, cy, colour, extra="", title=""):
    t = f"<title>{title}</title>" if title else ""
    if shape == "square":
        return (f'<rect x="{cx - 4:.1f}" y="{cy - 4:.1f}" width="8" height="8" fill="{colour}"'
                f'{extra}>{t}</rect>')
    if shape == "circle":
        return f'<circle cx="{cx:.1f}" cy="{cy:.1f}" r="4.5" fill="{colour}"{extra}>{t}</circle>'
    return (f'<path d="M{cx:.1f},{cy - 5.5:.1f} L{cx + 5:.1f},{cy + 4:.1f} L{cx - 5:.1f},'
            f'{cy + 4:.1f} Z" fill="{colour}"{extra}>{t}</path>')


class LogAxes:
    """A log-log panel at (x0, y0) of size w x h covering the given values."""

    def __init__(self, x0, y0, w, h, xs, ys, half_decades_x=True):
        self.x0, self.y0, self.w, self.h = x0, y0, w, h
        lx = [math.log10(v) for v in xs]
        ly = [math.log10(v) for v in ys]
        step = 0.5 if half_decades_x else 1.0
        self.xmin = math.floor(min(lx) / step) * step
        self.xmax = max(math.ceil(max(lx) / step) * step, self.xmin + step)
        self.ymin = math.floor(min(ly))
        self.ymax = max(math.ceil(max(ly)), self.ymin + 1)
        self.xstep = step

    def sx(self, v):
        return self.x0 + (math.log10(v) - self.xmin) / (self.xmax - self.xmin) * self.w

    def sy(self, v):
        return self.y0 + self.h - (math.log10(v) - self.ymin) / (self.ymax - self.ymin) * self.h

    def frame(self, title, xlabel, ylabel):
        x0, y0, w, h = self.x0, self.y0, self.w, self.h
        out = [f'<text x="{x0 + w / 2}" y="{y0 - 8}" text-anchor="middle" font-size="12">'
               f'{title}</text>',
               f'<rect x="{x0}" y="{y0}" width="{w}" height="{h}" fill="none" stroke="#444"/>']
        e = self.xmin
        while e <= self.xmax + 1e-9:
            v = 10 ** e
            out.append(f'<line x1="{self.sx(v):.1f}" y1="{y0}" x2="{self.sx(v):.1f}" '
                       f'y2="{y0 + h}" stroke="#ddd"/><text x="{self.sx(v):.1f}" '
                       f'y="{y0 + h + 14}" text-anchor="middle">{v:.3g}</text>'
                       if v < 1000 else
                       f'<line x1="{self.sx(v):.1f}" y1="{y0}" x2="{self.sx(v):.1f}" '
                       f'y2="{y0 + h}" stroke="#ddd"/><text x="{self.sx(v):.1f}" '
                       f'y="{y0 + h + 14}" text-anchor="middle">{v:.0f}</text>')
            e += self.xstep
        for e in range(int(self.ymin), int(self.ymax) + 1):
            v = 10.0 ** e
            out.append(f'<line x1="{x0}" y1="{self.sy(v):.1f}" x2="{x0 + w}" '
                       f'y2="{self.sy(v):.1f}" stroke="#ddd"/><text x="{x0 - 4}" '
                       f'y="{self.sy(v) + 4:.1f}" text-anchor="end">{v:g}</text>')
        out.append(f'<text x="{x0 + w / 2}" y="{y0 + h + 32}" text-anchor="middle">{xlabel}</text>')
        out.append(f'<text transform="translate({x0 - 48},{y0 + h / 2}) rotate(-90)" '
                   f'text-anchor="middle">{ylabel}</text>')
        return out


def scatter_panel(ax, title, xlabel, ylabel, points):
    """points: (time, error, colour, shape, label). The Pareto front is
    numbered, and listed under the panel."""
    out = ax.frame(title, xlabel, ylabel)
    front = pareto([(p[0], p[1]) for p in points])
    fp = sorted((points[i] for i in front), key=lambda p: p[0])
    if fp:
        d = f"M{ax.sx(fp[0][0]):.1f},{ax.y0:.1f} L{ax.sx(fp[0][0]):.1f},{ax.sy(fp[0][1]):.1f}"
        for a, b in zip(fp, fp[1:]):
            d += (f" L{ax.sx(b[0]):.1f},{ax.sy(a[1]):.1f} "
                  f"L{ax.sx(b[0]):.1f},{ax.sy(b[1]):.1f}")
        d += f" L{ax.x0 + ax.w:.1f},{ax.sy(fp[-1][1]):.1f}"
        out.append(f'<path d="{d}" fill="none" stroke="#777" stroke-dasharray="4,3"/>')
    for i, (x, y, colour, shape, label) in enumerate(points):
        if i not in front:
            out.append(marker(shape, ax.sx(x), ax.sy(y), colour, title=label))
    for n, p in enumerate(fp, 1):
        x, y, colour, shape, label = p
        out.append(marker(shape, ax.sx(x), ax.sy(y), colour,
                          ' stroke="black" stroke-width="1.5"', label))
        out.append(f'<text x="{ax.sx(x) + 6:.1f}" y="{ax.sy(y) + 14:.1f}" font-size="11" '
                   f'font-weight="bold">{n}</text>')
        out.append(f'<text x="{ax.x0}" y="{ax.y0 + ax.h + 50 + 14 * n}" font-size="10">{n}: '
                   f'{label} ({x:.2f} s)</text>')
    return out


def line_panel(ax, title, xlabel, ylabel, series):
    """series: (label, colour, shape, [(x, y)])."""
    out = ax.frame(title, xlabel, ylabel)
    for label, colour, shape, pts in series:
        pts = sorted(pts)
        if len(pts) > 1:
            d = " ".join(f"{'M' if k == 0 else 'L'}{ax.sx(x):.1f},{ax.sy(y):.1f}"
                         for k, (x, y) in enumerate(pts))
            out.append(f'<path d="{d}" fill="none" stroke="{colour}" stroke-width="1.2"/>')
        for x, y in pts:
            out.append(marker(shape, ax.sx(x), ax.sy(y), colour, title=label))
    return out


def plot(path, results, title):
    pw, ph, ml, mt = 430, 300, 70, 44
    panels = []
    sel = [r for r in results if r["group"] in ("distance", "size") and r["dr"] == 10
           and r.get("cpu_s")]
    for key, name, scale, unit in (("geo_median_deg", "geometric error", 1, "deg"),
                                   ("rad_median", "radiometric error", 100, "%")):
        pts = [(r["cpu_s"], r[key] * scale, COLOURS.get((r["tool"], r["mapping"]), "#666"),
                SHAPES.get(r["filter"], "triangle"),
                f"{r['label'].replace('mirrorball ', '')}, {r['output']}")
               for r in sel if r.get(key)]
        panels.append(("scatter", f"{name} against time, D/r = 10", "time, CPU s",
                       f"{name} (weighted median), {unit}", pts))
    cube = [r for r in results if r["group"] == "cube" and r.get("cpu_s") and r.get("rad_median")]
    if cube:
        pts = [(r["cpu_s"], r["rad_median"] * 100,
                COLOURS.get((r["tool"], r["mapping"]), "#666"),
                SHAPES.get(r["filter"], "triangle"), r["label"].replace("mirrorball ", ""))
               for r in cube]
        panels.append(("scatter", f"cube 256, D/r = {cube[0]['dr']:g}: radiometric",
                       "time, CPU s", "radiometric error (weighted median), %", pts))
    dist = [r for r in results if r["group"] == "distance" and r.get("geo_median_deg")]
    series = {}
    for r in dist:
        key = r["label"]
        series.setdefault(key, (key.replace("mirrorball ", ""),
                                COLOURS.get((r["tool"], r["mapping"]), "#666"),
                                SHAPES.get(r["filter"], "triangle"), []))[3].append(
            (r["dr"], r["geo_median_deg"]))
    if series:
        panels.append(("line", "geometric error against distance (lat-long 1024)",
                       "distance / radius", "geometric error (weighted median), deg",
                       list(series.values())))
    cols = 2
    rows = (len(panels) + cols - 1) // cols
    width, height = pw * cols + 40, (ph + 120) * rows + 125
    out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" '
           f'font-family="sans-serif" font-size="11">',
           f'<rect width="{width}" height="{height}" fill="white"/>',
           f'<text x="{width / 2}" y="18" text-anchor="middle" font-size="14">{title}</text>']
    for k, (kind, ptitle, xlabel, ylabel, data) in enumerate(panels):
        x0 = (k % cols) * pw + ml
        y0 = (k // cols) * (ph + 120) + mt
        w, h = pw - ml - 20, ph - 80
        if kind == "scatter":
            ax = LogAxes(x0, y0, w, h, [p[0] for p in data], [p[1] for p in data])
            out += scatter_panel(ax, ptitle, xlabel, ylabel, data)
        else:
            xs = [x for s_ in data for x, _ in s_[3]]
            ys = [y for s_ in data for _, y in s_[3]]
            ax = LogAxes(x0, y0, w, h, xs, ys, half_decades_x=False)
            out += line_panel(ax, ptitle, xlabel, ylabel, data)
            for n, (label, colour, shape, _) in enumerate(data):
                out.append(marker(shape, x0 + 6, y0 + h + 50 + 13 * n, colour))
                out.append(f'<text x="{x0 + 16}" y="{y0 + h + 54 + 13 * n}" font-size="10">'
                           f'{label}</text>')
    ly = rows * (ph + 120) + 20
    items = [("#1f5fbf", "mirrorball, exact finite-distance mapping"),
             ("#e08a00", "mirrorball, orthographic mapping (what other tools assume)"),
             ("#c0282d", "pfspanoramic (orthographic)"),
             ("#2a9d3a", "mirrorball lat-long + exrenvmap (cube)")]
    for i, (c, text) in enumerate(items):
        out.append(marker("circle", ml + 6, ly + 15 * i, c))
        out.append(f'<text x="{ml + 16}" y="{ly + 15 * i + 4}">{text}</text>')
    sx0 = ml + 400
    for i, (shape, text) in enumerate([("square", "nearest"), ("circle", "bilinear"),
                                       ("triangle", "supersampled (adaptive, pfspanoramic "
                                                    "-o 3, exrenvmap's filter)")]):
        out.append(marker(shape, sx0 + 6, ly + 15 * i, "#666"))
        out.append(f'<text x="{sx0 + 16}" y="{ly + 15 * i + 4}">{text}</text>')
    out.append(f'<text x="{ml}" y="{ly + 70}" fill="#333">Numbered, outlined markers and the '
               f'dashed staircase: the Pareto front (errors within '
               f'{PARETO_ERROR_TIE * 100:g} % count as equal).</text>')
    out.append(f'<text x="{ml}" y="{ly + 86}" fill="#333">Time: CPU seconds, one thread, '
               f'photo file to map file (process start included).</text>')
    out.append("</svg>")
    with open(path, "w") as f:
        f.write("\n".join(out) + "\n")


def mark_pareto(results):
    """r['pareto']: on the front of its group (D/r 10 lat-longs; cubes)."""
    groups = [[r for r in results if r["group"] in ("distance", "size") and r["dr"] == 10],
              [r for r in results if r["group"] == "cube"]]
    for g in groups:
        g = [r for r in g if r.get("cpu_s")]
        for key in ("geo_median_deg", "rad_median"):
            have_key = [r for r in g if r.get(key) is not None]
            for i in pareto([(r["cpu_s"], r[key]) for r in have_key]):
                r = have_key[i]
                tag = "geo" if key == "geo_median_deg" else "rad"
                r["pareto"] = "+".join(filter(None, [r.get("pareto"), tag]))


# --------------------------------------------------------------------------


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="small grid, one run each")
    ap.add_argument("--binary", default=os.path.join(ROOT, "build", "mirrorball"))
    ap.add_argument("--reps", type=int, default=None, help="timed runs per setting (default 3)")
    ap.add_argument("--work", default=None, help="scratch folder (default build/speed_vs_error_work)")
    ap.add_argument("--from-json", default=None,
                    help="re-write the table and plot from a previous run's speed_vs_error.json")
    ap.add_argument("--groups", default=None,
                    help="measure only these groups (comma-separated: distance, size, off-axis, "
                         "cube, control)")
    ap.add_argument("--resume", default=None,
                    help="reuse the settings already measured in this earlier (or interrupted) "
                         "run's speed_vs_error.json / results.json; measure the rest")
    ap.add_argument("--out", default=None,
                    help="results folder (default bench/results, --quick: build/speed_vs_error_quick)")
    args = ap.parse_args()
    mb = os.path.abspath(args.binary)
    if not os.access(mb, os.X_OK):
        sys.exit(f"speed_vs_error: {mb} not found: build first (bash scripts/setup.sh)")
    reps = args.reps or (1 if args.quick else 3)
    work = os.path.abspath(args.work or os.path.join(ROOT, "build", "speed_vs_error_work"))
    if args.out:
        out = os.path.abspath(args.out)
    elif args.quick:
        out = os.path.join(ROOT, "build", "speed_vs_error_quick")
    else:
        out = os.path.join(ROOT, "bench", "results")
    os.makedirs(out, exist_ok=True)
    if args.from_json:
        with open(args.from_json) as f:
            saved = json.load(f)
        write_outputs(out, saved["results"], saved["overhead"], saved["info"])
        return
    earlier = []
    if args.resume:
        with open(args.resume) as f:
            earlier = json.load(f)["results"]
        args.resume = os.path.relpath(os.path.abspath(args.resume), ROOT)
    if os.path.isdir(work):
        shutil.rmtree(work)
    os.makedirs(os.path.join(work, "photos"))

    start = time.time()
    load_start = os.getloadavg()
    rows = build_grid(args.quick, mb)
    groups = args.groups.split(",") if args.groups else None
    if groups:
        rows = [r for r in rows if r[0] in groups]
    missing = [t for t in ("pfspanoramic", "exrenvmap", "oiiotool") if not have(t)]
    print(f"speed_vs_error: {len(rows)} settings, {reps} timed run(s) each"
          + (f"; not installed (skipped): {', '.join(missing)}" if missing else ""), flush=True)

    results = []
    reused = 0
    for n, (group, dr, off, m, output) in enumerate(rows):
        key = (group, dr, off, m["label"], output_name(output))
        done = [r for r in earlier
                if (r["group"], r["dr"], r["off_axis_deg"], r["label"], r["output"]) == key]
        if done:
            results.append(done[0])
            reused += 1
            continue
        tag = f"{n:03d}_{group}_dr{dr:g}_{m['tool']}_{m['filter']}_{output['size']}".replace(" ", "")
        d_photo, d_truth = render_scene(mb, work, dr, off, "direction")
        h_photo, h_truth = render_scene(mb, work, dr, off, "hdri")
        cpus, walls, resamples = [], [], []
        extra = {}
        for k in range(reps if m["tool"] != "control" else 1):
            cpu, wall, extra = m["run"](mb, d_photo, d_truth, os.path.join(work, tag, "dir"), m,
                                        output)
            cpus.append(cpu)
            walls.append(wall)
            if "resample_s" in extra:
                resamples.append(extra["resample_s"])
        r = {"group": group, "dr": dr, "off_axis_deg": off, "tool": m["tool"],
             "mapping": m["mapping"], "filter": m["filter"], "label": m["label"],
             "output": output_name(output), "reps": len(cpus),
             "cpu_s": statistics.median(cpus) if m["tool"] != "control" else None,
             "cpu_min_s": min(cpus) if m["tool"] != "control" else None,
             "wall_s": statistics.median(walls) if m["tool"] != "control" else None,
             "resample_wall_s": statistics.median(resamples) if resamples else None}
        geo = validate(mb, d_truth, extra["map"], extra.get("projection"),
                       os.path.join(work, tag + "_dir_validate.json"))
        r["geo_median_deg"] = geo.get("geo_median_deg")
        r["geo_p95_deg"] = geo.get("geo_p95_deg")
        r["compared_fraction"] = geo["compared_fraction"]
        _, _, hextra = m["run"](mb, h_photo, h_truth, os.path.join(work, tag, "hdri"), m, output)
        rad = validate(mb, h_truth, hextra["map"], hextra.get("projection"),
                       os.path.join(work, tag + "_hdri_validate.json"))
        r["rad_median"] = rad["rad_median"]
        r["rad_p95"] = rad["rad_p95"]
        r["psnr_db"] = rad["psnr_db"]
        results.append(r)
        with open(os.path.join(work, "results.json"), "w") as f:
            json.dump({"results": results}, f)
        print(f"[{n + 1}/{len(rows)}] D/r {dr:g}{' off ' + str(off) if off else ''} "
              f"{m['label']}, {r['output']}: {fmt(r['cpu_s'], '.3f')} s, geo "
              f"{fmt(r['geo_median_deg'], '.4f')} / {fmt(r['geo_p95_deg'], '.4f')} deg, "
              f"rad {fmt(100 * r['rad_median'], '.3f')} %", flush=True)

    # What every time above includes besides the resampling: starting the
    # process (mirrorball links ~270 shared libraries) and the file formats.
    photo, _ = render_scene(mb, work, 10, 0, "direction")
    overhead = {}
    for name, cmd in (("mirrorball --version", [mb, "--version"]),
                      ("pfsin photo.exr | pfsoutexr --float32", 
                       f"pfsin '{photo}' | pfsoutexr --float32 '{work}/passthrough.exr'")):
        if name.startswith("pfsin") and not have("pfsin"):
            continue
        overhead[name] = statistics.median(
            run_timed(cmd, os.path.join(work, "overhead.log"))[0] for _ in range(reps))

    elapsed = time.time() - start
    load_end = os.getloadavg()
    version = subprocess.run([mb, "--version"], capture_output=True, text=True).stdout.strip()
    commit = subprocess.run(["git", "-C", ROOT, "describe", "--always", "--dirty"],
                            capture_output=True, text=True).stdout.strip()
    info = {"command": "bash bench/speed_vs_error.sh" + (" --quick" if args.quick else "") +
                       (f" --groups {args.groups}" if args.groups else "") +
                       (f" --resume {args.resume}" if args.resume else ""),
            "date": datetime.date.today().isoformat(), "version": version, "commit": commit,
            "machine": f"{platform.machine()}, {os.cpu_count()} CPUs",
            "load": [load_start[0], load_end[0]], "minutes": elapsed / 60, "reps": reps}
    if reused:
        info["merged"] = (f"{reused} of the {len(rows)} settings reused from an earlier run "
                          f"({args.resume})")
    for path in (os.path.join(work, "results.json"), os.path.join(out, "speed_vs_error.json")):
        with open(path, "w") as f:
            json.dump({"results": results, "overhead": overhead, "info": info}, f, indent=1)
    write_outputs(out, results, overhead, info)
    print(f"speed_vs_error: wrote {out}/speed_vs_error.{{md,csv,svg}} in {elapsed / 60:.1f} min")


def write_outputs(out, results, overhead, info):
    mark_pareto(results)
    write_csv(os.path.join(out, "speed_vs_error.csv"), results)
    title = "Speed against error: 512 px photo, ball radius 256 px, one thread"
    plot(os.path.join(out, "speed_vs_error.svg"), results, title)
    with open(os.path.join(out, "speed_vs_error.md"), "w") as f:
        f.write("# Speed against error\n\n")
        f.write(f"Written by `{info['command']}` on {info['date']}: {info['version']} (commit "
                f"{info['commit']}), {info['machine']}, load average {info['load'][0]:.1f} at "
                f"the start and {info['load'][1]:.1f} at the end (the machine is shared), "
                f"{info['minutes']:.1f} minutes" +
                (f"; {info['merged']}" if info.get("merged") else "") + ".\n\n")
        f.write("Photo: 512 x 512 float EXR rendered by `mirrorball render`, ball on the optical "
                "axis, outline inscribed in the frame (radius 256 px); `unwrap --calib truth.json` "
                "(resampling only). Time: CPU seconds (user + system) of the whole command, "
                "photo file in, map file out, one thread, median of "
                f"{info['reps']} run(s). Errors from "
                "`mirrorball validate --json`, solid-angle weighted, outside a 3-degree rim band: "
                "geometric on a direction-coded render, radiometric (relative) on "
                "tests/data/hdri/studio.exr. Pareto: on the front of time against that error "
                "among the D/r = 10 lat-long settings (or among the cube settings). "
                "Method: bench/speed_vs_error.py. Plot: speed_vs_error.svg.\n\n")
        f.write("Fixed costs inside every time: " + "; ".join(
            f"`{k}` {v:.2f} s" for k, v in overhead.items()) + ".\n\n")
        for group, heading in (("distance", "Distance sweep (lat-long 1024 x 512)"),
                               ("size", "Output size (D/r = 10)"),
                               ("off-axis", f"Ball {OFF_AXIS_DEG:g} degrees off axis"),
                               ("cube", "Cube maps (face 256): direct, or lat-long + exrenvmap"),
                               ("control", "Alignment control (what aligning pfspanoramic's "
                                           "grid costs)")):
            g = [r for r in results if r["group"] == group]
            if g:
                f.write(f"## {heading}\n\n{markdown_table(g)}\n\n")


if __name__ == "__main__":
    main()
