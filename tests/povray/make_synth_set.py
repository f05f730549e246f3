#!/usr/bin/env python3
"""Renders a set of mirror-ball photos with this project's own renderer
(`mirrorball render`), in the layout of make_set.py (index.json, truth
beside each photo), for fitting the detector's verification next to the
POV-Ray training set: two renderers, so that the fit does not learn one
renderer's manner.

    tests/povray/make_synth_set.py --mirrorball build/mirrorball --hdri-dir DIR --out DIR

Never used to measure the detector (that is the POV-Ray matrix and the real
photos).
"""

import argparse
import json
import math
import os
import random
import subprocess
import sys

HDRIS = ["city", "courtyard", "forest", "interior", "night", "studio", "sunrise", "sunset"]


def main():
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--mirrorball", required=True)
    ap.add_argument("--hdri-dir", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--count", type=int, default=60)
    ap.add_argument("--seed", type=int, default=5)
    args = ap.parse_args()
    rng = random.Random(args.seed)
    os.makedirs(args.out, exist_ok=True)
    index = []
    for i in range(args.count):
        name = "sy%02d" % i
        w = rng.choice([640, 800, 1024, 1280])
        h = int(w * rng.choice([0.75, 0.5625, 1.0])) // 2 * 2
        r_px = math.exp(rng.uniform(math.log(20), math.log(0.4 * min(w, h))))
        dr = math.exp(rng.uniform(math.log(2.0), math.log(60.0)))
        f = r_px / math.tan(math.asin(1.0 / dr))
        f = max(f, (w / 2.0) / math.tan(math.radians(55)))
        dr = 1.0 / math.sin(math.atan(r_px / f))
        visible = rng.random() < 0.8
        m = 1.15 * r_px if visible else 0.3 * r_px
        u = rng.uniform(m, w - 1 - m) if w - 2 * m > 2 else w / 2
        v = rng.uniform(m, h - 1 - m) if h - 2 * m > 2 else h / 2
        hdri = os.path.join(args.hdri_dir, rng.choice(HDRIS) + ".exr")
        cmd = [args.mirrorball, "render", "--out", os.path.join(args.out, name + ".png"),
               "--env", hdri, "--size", "%dx%d" % (w, h), "--focal-px", "%.3f" % f,
               "--ball-pixel", "%.2f,%.2f" % (u, v), "--distance-ratio", "%.4f" % dr,
               "--env-rotate", "%.1f,%.1f,0" % (rng.uniform(0, 360), rng.uniform(-30, 30)),
               "--exposure", "%.4g" % (2.0 ** rng.uniform(-2, 1)),
               "--noise", "%d,%.4f" % (rng.choice([0, 2000, 20000]), rng.choice([0.0, 0.002])),
               "--seed", str(i), "--supersample", "4"]
        bg = rng.random()
        if bg < 0.2:
            cmd += ["--background", "constant:%.3f" % rng.choice([0.05, 0.2, 0.5, 1.0])]
        if rng.random() < 0.3:
            cmd += ["--reflectance", "fresnel:%.2f,%.2f" % (rng.uniform(2.5, 3.5), rng.uniform(3, 4))]
        r = subprocess.run(cmd, capture_output=True, text=True)
        if r.returncode != 0:
            sys.stderr.write("skipped %s: %s\n" % (name, r.stderr.strip()[-300:]))
            continue
        index.append({"image": name + ".png", "truth": name + ".json", "kind": "synth"})
        print("rendered", name, flush=True)
    with open(os.path.join(args.out, "index.json"), "w") as fp:
        json.dump(index, fp, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
