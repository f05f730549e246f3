#!/usr/bin/env python3
"""Writes, renders and post-processes a set of POV-Ray mirror-ball photos.

    tests/povray/make_set.py --set ci --hdri-dir tests/data/hdri --out build/povray/ci
    tests/povray/make_set.py --set matrix --hdri-dir DIR --out DIR [--only NAME_REGEX]

For each scene: NAME.pov, NAME.json (the truth, tests/povray/scene.py), the
render NAME.exr (POV-Ray's own half-float OpenEXR, linear), and 8-bit sRGB
versions made by oiiotool: NAME.png (metered: the median luminance at 0.18
times 2^ev), and where the scene asks for it NAME_noise.png (Gaussian noise,
sigma 2 codes), NAME_jpeg.jpg (quality 80) or NAME_blur.png (a Gaussian blur
of the linear render before encoding). index.json lists every image with its
scene. Renders already made with the same scene text are kept (a re-run only
renders what changed). Needs povray and oiiotool on the PATH.
"""

import argparse
import hashlib
import json
import math
import os
import random
import re
import subprocess
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import scene as sc  # noqa: E402

HDRIS = ["city", "courtyard", "forest", "interior", "night", "studio", "sunrise", "sunset"]


# --------------------------------------------------------------- the sets


def _place(rng, width, height, r_px, visible):
    """A pixel centre for a ball of radius r_px: inside the frame when visible
    is 1, else cut by an edge so that about that fraction of the outline
    remains."""
    if visible >= 1.0:
        m = 1.15 * r_px + 2
        return rng.uniform(m, width - 1 - m), rng.uniform(m, height - 1 - m)
    # Cut by one edge: a circle cut by a line at distance d from its centre
    # keeps the arc 2 acos(-d/r) / 2pi of its outline.
    d = -r_px * math.cos(math.pi * visible)
    side = rng.choice(["left", "right", "top", "bottom"])
    along_w = rng.uniform(1.2 * r_px, max(1.2 * r_px + 1, width - 1.2 * r_px))
    along_h = rng.uniform(1.2 * r_px, max(1.2 * r_px + 1, height - 1.2 * r_px))
    if side == "left":
        return -0.5 + d, along_h
    if side == "right":
        return width - 0.5 - d, along_h
    if side == "top":
        return along_w, -0.5 + d
    return along_w, height - 0.5 - d


def _frame_for(r_px, rng, min_w=640, max_w=4000):
    w = int(min(max_w, max(min_w, r_px * rng.uniform(2.6, 6.0))))
    w -= w % 16
    h = int(w * rng.choice([0.75, 0.667, 0.5625, 1.0]))
    h -= h % 8
    return w, h


def _extras(rng, spec, p):
    """Background and objects beside the ball, each with probability p[key]."""
    spec["hdri"] = rng.choice(HDRIS)
    spec["turn_deg"] = round(rng.uniform(0, 360), 1)
    u = rng.random()
    if u < p.get("wall", 0.25):
        spec["background"] = "wall"
        spec["wall_pattern"] = rng.choice(sorted(sc.WALL_PATTERNS))
        spec["wall_distance"] = round(rng.uniform(1.6, 6.0), 2)
    elif u < p.get("wall", 0.25) + p.get("plain", 0.2):
        spec["background"] = "plain"
        spec["plain_level"] = round(rng.choice([0.05, 0.2, 0.5, 1.0, 3.0]), 2)
        spec["wall_distance"] = round(rng.uniform(1.6, 8.0), 2)
    else:
        spec["background"] = "env"
    for key in ("stand", "orange", "lamp", "ring_light", "photographer"):
        if rng.random() < p.get(key, 0.0):
            spec[key] = True
    spec["ev"] = round(rng.uniform(-1.0, 1.0), 2)
    spec["degrade"] = rng.choice(["none", "none", "noise", "jpeg", "blur"])


def _scene(name, rng, r_px, dr, width, height, visible=1.0, off_axis_corner=False,
           finish="mirror", probs=None, max_hfov_deg=110.0, max_off_axis_deg=35.0):
    """A scene with a ball of about r_px at D/r = dr. The focal length follows
    from both (f = r_px / tan(asin(1 / dr))); D/r is raised where the frame
    would otherwise span more than max_hfov_deg, and the ball is kept within
    max_off_axis_deg of the optical axis (near that limit with
    off_axis_corner)."""
    cx, cy = (width - 1) / 2.0, (height - 1) / 2.0
    f_min = (width / 2.0) / math.tan(math.radians(max_hfov_deg / 2.0))
    f = r_px / math.tan(math.asin(1.0 / dr))
    if f < f_min:
        f = f_min
        dr = 1.0 / math.sin(math.atan(r_px / f))
    max_off = f * math.tan(math.radians(max_off_axis_deg))
    best = None
    for _ in range(400):
        u, v = _place(rng, width, height, r_px, visible)
        off = math.hypot(u - cx, v - cy)
        if off > max_off:
            continue
        if not off_axis_corner:
            best = (u, v)
            break
        if best is None or off > math.hypot(best[0] - cx, best[1] - cy):
            best = (u, v)  # the farthest from the axis within the limit
    if best is None:
        best = (cx, cy)
    u, v = best
    ball = sc.ball_for_pixel(f, cx, cy, u, v, dr)
    ball.finish = finish
    spec = {"width": width, "height": height, "focal_px": round(f, 3), "balls": [ball]}
    _extras(rng, spec, probs or {})
    return sc.Scene(name, spec)


def matrix_set(seed=27, prefix=""):
    """The independent matrix: D/r 1.5 to 200, radius 20 to 1500 px, off axis
    to 35 degrees, 50 to 100 % of the outline in the frame, the environment,
    near textured walls and plain backdrops, stands, objects beside the ball,
    perfect mirrors and chrome."""
    rng = random.Random(seed)
    scenes = []
    probs = {"wall": 0.25, "plain": 0.2, "stand": 0.4, "orange": 0.12, "lamp": 0.12,
             "ring_light": 0.1, "photographer": 0.25}
    # General: radius log-uniform 20..1500 px, D/r log-uniform 3..200.
    for i in range(60):
        r_px = math.exp(rng.uniform(math.log(20), math.log(1500)))
        dr = math.exp(rng.uniform(math.log(3), math.log(200)))
        w, h = _frame_for(r_px, rng)
        r_px = min(r_px, 0.42 * min(w, h))
        visible = 1.0 if rng.random() < 0.75 else rng.uniform(0.5, 0.95)
        finish = "chrome" if rng.random() < 0.2 else "mirror"
        scenes.append(_scene(prefix + "m%02d" % i, rng, r_px, dr, w, h, visible, finish=finish,
                             probs=probs))
    # Close and off axis: D/r 1.5..6, near a corner, up to 35 degrees.
    for i in range(16):
        dr = rng.uniform(1.5, 6.0)
        w, h = rng.choice([(1600, 1200), (2048, 1536), (1920, 1080)])
        r_px = rng.uniform(100, 0.3 * h)
        finish = "chrome" if rng.random() < 0.2 else "mirror"
        scenes.append(_scene(prefix + "w%02d" % i, rng, r_px, dr, w, h, 1.0 if i % 3 else 0.8,
                             off_axis_corner=True, finish=finish, probs=probs))
    # Tiny balls in a large frame.
    for i in range(6):
        r_px = rng.uniform(20, 40)
        dr = math.exp(rng.uniform(math.log(3), math.log(100)))
        scenes.append(_scene(prefix + "t%02d" % i, rng, r_px, dr, 1600, 1200, probs=probs))
    # Two balls: a second mirror ball, or a diffuse grey one (as capture kits
    # have), beside the first.
    for i in range(8):
        r_px = rng.uniform(60, 260)
        dr = math.exp(rng.uniform(math.log(4), math.log(40)))
        w, h = 1600, 1200
        sc_ = _scene(prefix + "b%02d" % i, rng, r_px, dr, w, h, probs=probs)
        _add_second_ball(sc_, rng, "grey" if i % 2 else "mirror")
        scenes.append(sc_)
    # Cropped to the ball, as light-probe photos often are: the ball nearly
    # fills a square frame.
    for i in range(8):
        size = rng.choice([1024, 1536, 2048])
        r_px = size * rng.uniform(0.40, 0.47)
        dr = math.exp(rng.uniform(math.log(4), math.log(60)))
        sc_ = _scene(prefix + "f%02d" % i, rng, r_px, dr, size, size, probs=probs)
        b = sc_.spec["balls"][0]
        f = sc_.spec["focal_px"]
        c = (size - 1) / 2.0
        sc_.spec["balls"][0] = sc.ball_for_pixel(f, c, c, c + rng.uniform(-0.03, 0.03) * size,
                                                 c + rng.uniform(-0.03, 0.03) * size,
                                                 math.sqrt(sum(x * x for x in b.center)))
        sc_.spec["balls"][0].finish = b.finish
        scenes.append(sc_)
    return scenes


def _add_second_ball(scene, rng, finish):
    """A second ball beside the first, at the same depth, its radius 0.5 to
    1.3 times, placed towards the frame's centre so that both show."""
    s = scene.spec
    main = s["balls"][0]
    f = s["focal_px"]
    cx, cy = (s["width"] - 1) / 2.0, (s["height"] - 1) / 2.0
    k = rng.uniform(0.5, 1.3)
    z = main.center[2]
    u = f * main.center[0] / z + cx
    v = f * main.center[1] / z + cy
    # Step towards the centre (or sideways if at it), by the two radii and a gap.
    dx, dy = cx - u, cy - v
    n = math.hypot(dx, dy)
    if n < 1e-6:
        dx, dy, n = 1.0, 0.0, 1.0
    gap = (1.0 + k) * main.radius * rng.uniform(1.3, 2.0)
    c = [main.center[0] + gap * dx / n, main.center[1] + gap * dy / n, z]
    s["balls"].append(sc.Ball(c, k * main.radius, finish))


def negative_set():
    """Photos without a mirror ball: a diffuse grey ball, an orange on its
    own, a view from inside a ball's reflection (the ball fills the frame);
    the detector must refuse every one (exit 3). The HDRIs themselves, given
    as photos, are added by main() (--with-hdris)."""
    rng = random.Random(99)
    out = []
    for i in range(4):
        s = _scene("n_grey%d" % i, rng, rng.uniform(80, 250), rng.uniform(5, 30), 1280, 960)
        s.spec["balls"][0].finish = "grey"
        out.append(s)
    for i in range(2):
        s = _scene("n_orange%d" % i, rng, rng.uniform(80, 200), rng.uniform(5, 30), 1280, 960)
        s.spec["balls"][0].finish = "grey"
        s.spec["orange"] = True
        out.append(s)
    for i in range(3):
        # A ball much larger than the frame, seen from close by: only its
        # reflection shows.
        s = _scene("n_inside%d" % i, rng, 2500, rng.uniform(2.0, 4.0), 960, 720)
        w, h, f = s.spec["width"], s.spec["height"], s.spec["focal_px"]
        dr = s.spec["balls"][0].center[2]  # the ball's distance in radii (radius 1)
        s.spec["balls"][0] = sc.ball_for_pixel(f, (w - 1) / 2.0, (h - 1) / 2.0,
                                               (w - 1) / 2.0 + rng.uniform(-50, 50),
                                               (h - 1) / 2.0 + rng.uniform(-50, 50), dr)
        out.append(s)
    for s in out:
        s.spec["degrade"] = "none"
    return out


def ci_set(seed=7):
    """A small set for the test suite: every background and object kind once
    or more, radius 30 to 420 px, frames up to 1600 x 1200."""
    rng = random.Random(seed)
    out = []

    def add(name, r_px, dr, w, h, visible=1.0, corner=False, finish="mirror", **kw):
        s = _scene(name, rng, r_px, dr, w, h, visible, off_axis_corner=corner, finish=finish)
        s.spec.update(kw)
        out.append(s)

    add("env_a", 180, 10, 1024, 768, background="env", hdri="courtyard", degrade="none")
    add("env_b", 260, 40, 1280, 960, background="env", hdri="forest", degrade="noise", stand=True)
    add("env_c", 120, 6, 1024, 768, background="env", hdri="city", degrade="jpeg")
    add("env_night", 220, 12, 1280, 960, background="env", hdri="night", degrade="none")
    add("wall_checker", 200, 8, 1280, 960, background="wall", wall_pattern="checker",
        wall_distance=2.0, hdri="courtyard", degrade="none", stand=True)
    add("wall_brick", 150, 15, 1024, 768, background="wall", wall_pattern="brick",
        wall_distance=3.0, hdri="studio", degrade="blur")
    add("wall_onion", 170, 9, 1024, 768, background="wall", wall_pattern="onion",
        wall_distance=2.5, hdri="sunrise", degrade="none")
    add("plain_grey", 210, 20, 1280, 960, background="plain", plain_level=0.2,
        wall_distance=4.0, hdri="interior", degrade="noise", stand=True)
    add("orange", 160, 10, 1280, 960, background="env", hdri="courtyard", orange=True,
        degrade="none")
    add("ring", 230, 5, 1280, 960, background="env", hdri="studio", ring_light=True,
        ring_radius=0.5, degrade="none")
    add("tiny", 26, 40, 1600, 1200, background="env", hdri="city", degrade="none")
    add("cut", 300, 10, 1280, 960, visible=0.8, background="env", hdri="sunrise", degrade="none")
    add("close_wide", 480, 1.5, 1600, 1200, background="env", hdri="courtyard",
        degrade="none")
    add("corner", 260, 3.0, 1600, 1200, corner=True, background="wall", wall_pattern="granite",
        wall_distance=3.0, hdri="forest", degrade="none", photographer=True)
    add("chrome", 240, 12, 1280, 960, finish="chrome", background="env", hdri="sunrise",
        degrade="none", lamp=True)
    add("big", 420, 25, 1280, 960, background="env", hdri="interior", degrade="jpeg")
    add("two", 150, 12, 1280, 960, background="env", hdri="city", degrade="none")
    _add_second_ball(out[-1], rng, "mirror")
    add("kit", 170, 10, 1280, 960, background="env", hdri="courtyard", degrade="none")
    _add_second_ball(out[-1], rng, "grey")
    return out


def train_set():
    """Scenes of the matrix's kinds from another seed: for fitting the
    detector's verification score, never for measuring it."""
    return matrix_set(seed=1001, prefix="tr_")


SETS = {"ci": ci_set, "matrix": matrix_set, "train": train_set, "negatives": negative_set}


# ------------------------------------------------------------- rendering


def _run(cmd, **kw):
    r = subprocess.run(cmd, capture_output=True, text=True, **kw)
    if r.returncode != 0:
        sys.stderr.write("failed: %s\n%s%s" % (" ".join(cmd), r.stdout[-2000:], r.stderr[-2000:]))
        raise SystemExit(1)
    return r.stdout


def _median_luminance(exr):
    """Median luminance of a 64-px-wide box-filtered copy (oiiotool prints it)."""
    small = exr + ".meter.exr"
    _run(["oiiotool", exr, "--resize:filter=box", "64x0", "-o", small])
    out = _run(["oiiotool", "--info", "--dumpdata", small])
    os.remove(small)
    lum = []
    for line in out.splitlines():
        m = re.match(r"\s*Pixel \(\d+, \d+\):\s+(\S+)\s+(\S+)\s+(\S+)", line)
        if m:
            r, g, b = (float(x) for x in m.groups())
            lum.append(0.2126 * r + 0.7152 * g + 0.0722 * b)
    lum.sort()
    return max(lum[len(lum) // 2], 1e-6)


def _aa_args(width, height):
    # Adaptive supersampling, no jitter (deterministic): up to 9x9 samples per
    # pixel where neighbours differ (the rim), 5x5 on the largest frames.
    depth = 3 if width * height <= 4.0e6 else 2
    return ["+A0.02", "+AM2", "+R%d" % depth, "-J"]


def render(scene, out_dir, hdri_dir):
    spec = scene.spec
    spec["hdri"] = os.path.abspath(os.path.join(hdri_dir, spec["hdri"] + ".exr")) \
        if not spec["hdri"].endswith(".exr") else spec["hdri"]
    pov_text = scene.pov()
    base = os.path.join(out_dir, scene.name)
    digest = hashlib.sha1((pov_text + repr(_aa_args(spec["width"], spec["height"])))
                          .encode()).hexdigest()
    stamp = base + ".sha1"
    exr = base + ".exr"
    if not (os.path.exists(exr) and os.path.exists(stamp) and open(stamp).read() == digest):
        with open(base + ".pov", "w") as fp:
            fp.write(pov_text)
        _run(["povray", "-I" + base + ".pov", "-O" + exr, "+FE", "+W%d" % spec["width"],
              "+H%d" % spec["height"], "-D", "+Q9", "-GA"] + _aa_args(spec["width"],
                                                                     spec["height"]))
        with open(stamp, "w") as fp:
            fp.write(digest)
    truth = scene.truth()
    truth["scene"]["hdri"] = os.path.basename(spec["hdri"])
    sc.write_truth(base + ".json", truth)
    images = [{"image": scene.name + ".exr", "truth": scene.name + ".json", "kind": "float"}]
    exposure = 0.18 / _median_luminance(exr) * 2.0 ** spec.get("ev", 0.0)
    enc = ["oiiotool", exr, "--mulc", "%.6g" % exposure]
    png = base + ".png"
    _run(enc + ["--colorconvert", "linear", "sRGB", "-d", "uint8", "-o", png])
    images.append({"image": scene.name + ".png", "truth": scene.name + ".json", "kind": "8bit"})
    deg = spec.get("degrade", "none")
    if deg == "noise":
        name = scene.name + "_noise.png"
        _run(enc + ["--colorconvert", "linear", "sRGB", "--noise:type=gaussian:stddev=0.008:seed=1",
                    "-d", "uint8", "-o", os.path.join(out_dir, name)])
        images.append({"image": name, "truth": scene.name + ".json", "kind": "8bit+noise"})
    elif deg == "jpeg":
        name = scene.name + "_jpeg.jpg"
        _run(enc + ["--colorconvert", "linear", "sRGB", "-d", "uint8", "--compression", "jpeg:80",
                    "-o", os.path.join(out_dir, name)])
        images.append({"image": name, "truth": scene.name + ".json", "kind": "8bit+jpeg"})
    elif deg == "blur":
        name = scene.name + "_blur.png"
        _run(enc + ["--blur:kernel=gaussian", "7x7", "--colorconvert", "linear", "sRGB",
                    "-d", "uint8", "-o", os.path.join(out_dir, name)])
        images.append({"image": name, "truth": scene.name + ".json", "kind": "8bit+blur"})
    return images


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--set", choices=sorted(SETS), required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--hdri-dir", required=True, help="folder with the HDRIs (NAME.exr)")
    ap.add_argument("--only", default="", help="render only scenes whose name matches")
    ap.add_argument("--with-hdris", action="store_true",
                    help="also the HDRIs themselves as photos (no ball: to be refused)")
    args = ap.parse_args()
    os.makedirs(args.out, exist_ok=True)
    index = []
    for s in SETS[args.set]():
        if args.only and not re.search(args.only, s.name):
            continue
        hdri = os.path.join(args.hdri_dir, s.spec["hdri"] + ".exr")
        if not os.path.exists(hdri):
            sys.stderr.write("make_set.py: %s: no such HDRI (for scene %s)\n" % (hdri, s.name))
            return 2
        index += render(s, args.out, args.hdri_dir)
        print("rendered", s.name, flush=True)
    if args.with_hdris:
        index += hdri_photos(args.hdri_dir, args.out)
    with open(os.path.join(args.out, "index.json"), "w") as fp:
        json.dump(index, fp, indent=1)
    return 0


def hdri_photos(hdri_dir, out_dir):
    """Each HDRI as a photo (its EXR, and an 8-bit sRGB PNG metered like the
    renders): a lat-long panorama with lamps and suns, no ball."""
    images = []
    for name in HDRIS:
        src = os.path.join(hdri_dir, name + ".exr")
        if not os.path.exists(src):
            continue
        base = "n_hdri_" + name
        _run(["oiiotool", src, "-o", os.path.join(out_dir, base + ".exr")])
        exposure = 0.18 / _median_luminance(src)
        _run(["oiiotool", src, "--mulc", "%.6g" % exposure, "--colorconvert", "linear", "sRGB",
              "-d", "uint8", "-o", os.path.join(out_dir, base + ".png")])
        w, h = 1024, 512
        truth = {"format": "mirrorball-synth-scene", "version": 1, "generator": "an HDRI as a photo",
                 "image": {"width": w, "height": h}, "ball": None, "balls": [],
                 "expect": "refuse", "scene": {"background": "hdri", "hdri": name}}
        sc.write_truth(os.path.join(out_dir, base + ".json"), truth)
        for ext, kind in ((".exr", "float"), (".png", "8bit")):
            images.append({"image": base + ext, "truth": base + ".json", "kind": kind})
    return images


if __name__ == "__main__":
    sys.exit(main())
