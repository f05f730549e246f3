#!/usr/bin/env python3
"""Fits the detector's verification models (capture/internal/score.cc) to
traces of the detector on sets with known truth, and measures them.

    build/bench/detect_trace SET > trace.tsv          # one per set
    tests/povray/fit_score.py --train a.tsv,b.tsv --test c.tsv [--emit]

The traces list every outline the detector judged (coarse and refined) with
its features (capture/internal/score.h kFeatureNames) and its error against
the truth (the larger of the centre and the radius error over the true
radius). Two logistic models are fitted by iteratively reweighted least
squares with a small ridge:
- coarse: which coarse outlines lead to the ball (error <= 5 %, negatives
  >= 10 %); it ranks the outlines to refine;
- ball: is a refined outline the ball's rim (error <= 2 %, negatives > 2 %).
The test set's table gives, per threshold, the photos whose best refined
outline is right (found), wrong (a wrong ball reported), or below the
threshold (refused). With --emit, prints the weights as C++ for score.cc.
Training and test sets must differ: fit on one seed's renders, measure on
another's and on real photos.
"""

import argparse
import collections
import csv
import math
import sys

PHOTO_LEVEL = {"visible", "log_rms"}


def load(paths):
    rows = []
    for p in paths:
        with open(p) as fp:
            rows += list(csv.DictReader(fp, delimiter="\t"))
    return rows


def feature_names(rows):
    skip = {"image", "stage", "err", "score", "reported", "hinted"}
    return [k for k in rows[0].keys() if k not in skip]


def solve(a, b):
    n = len(b)
    m = [row[:] + [b[i]] for i, row in enumerate(a)]
    for c in range(n):
        piv = max(range(c, n), key=lambda r: abs(m[r][c]))
        m[c], m[piv] = m[piv], m[c]
        if abs(m[c][c]) < 1e-300:
            continue
        for r in range(n):
            if r != c:
                f = m[r][c] / m[c][c]
                if f:
                    for k in range(c, n + 1):
                        m[r][k] -= f * m[c][k]
    return [m[i][n] / m[i][i] if abs(m[i][i]) > 1e-300 else 0.0 for i in range(n)]


def fit_logistic(xs, ys, ridge=1.0, iterations=30):
    """Weights (bias first) of a logistic model on standardised features,
    returned for the raw features."""
    d = len(xs[0])
    mean = [sum(x[i] for x in xs) / len(xs) for i in range(d)]
    std = [math.sqrt(sum((x[i] - mean[i]) ** 2 for x in xs) / len(xs)) or 1.0 for i in range(d)]
    zs = [[1.0] + [(x[i] - mean[i]) / std[i] for i in range(d)] for x in xs]
    w = [0.0] * (d + 1)
    for _ in range(iterations):
        h = [[ridge * (i == j and i > 0) for j in range(d + 1)] for i in range(d + 1)]
        g = [ridge * w[i] * (i > 0) for i in range(d + 1)]
        for z, y in zip(zs, ys):
            t = sum(a * b for a, b in zip(w, z))
            p = 1.0 / (1.0 + math.exp(-max(-30.0, min(30.0, t))))
            s = p * (1.0 - p)
            for i in range(d + 1):
                g[i] += (p - y) * z[i]
                zi = z[i] * s
                row = h[i]
                for j in range(i, d + 1):
                    row[j] += zi * z[j]
        for i in range(d + 1):
            for j in range(i):
                h[i][j] = h[j][i]
        step = solve(h, g)
        w = [a - b for a, b in zip(w, step)]
        if max(abs(s) for s in step) < 1e-7:
            break
    raw = [w[0] - sum(w[i + 1] * mean[i] / std[i] for i in range(d))]
    raw += [w[i + 1] / std[i] for i in range(d)]
    return raw


def prob(w, x):
    t = w[0] + sum(a * b for a, b in zip(w[1:], x))
    return 1.0 / (1.0 + math.exp(-max(-30.0, min(30.0, t))))


def vector(row, names, drop=()):
    return [0.0 if n in drop else float(row[n]) for n in names]


def outcomes(rows, names, w, thresholds, margin=0.15, right=0.02):
    """Per threshold: found, wrong, refused (the photo's best refined outline
    against the threshold; refused also when an outline of the same ball
    that is not the same rim is within `margin` of it)."""
    by = collections.defaultdict(list)
    for r in rows:
        if r["stage"] == "refined":
            by[r["image"]].append((prob(w, vector(r, names)), float(r["err"])))
    images = sorted({r["image"] for r in rows})
    table = []
    for thr in thresholds:
        found = wrong = refused = 0
        wrong_list = []
        for img in images:
            c = sorted(by.get(img, []), reverse=True)
            if not c or c[0][0] < thr:
                refused += 1
                continue
            p, e = c[0]
            ambiguous = any(q >= p - margin and abs(f - e) > 0.03 for q, f in c[1:])
            if ambiguous:
                refused += 1
            elif e <= right:
                found += 1
            else:
                wrong += 1
                wrong_list.append((round(p, 3), img, round(e, 3)))
        table.append((thr, found, wrong, refused, wrong_list))
    return len(images), table


def main():
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--train", required=True)
    ap.add_argument("--test", required=True)
    ap.add_argument("--emit", action="store_true")
    ap.add_argument("--max-negatives", type=int, default=12000)
    ap.add_argument("--drop", default="", help="features left out of the ball model, comma-separated")
    args = ap.parse_args()
    train = load(args.train.split(","))
    # The classic path's outlines (detect_trace's "classic" rows) are refined
    # outlines the ball model must judge too.
    for r in train:
        if r["stage"] == "classic":
            r["stage"] = "refined"
    names = feature_names(train)
    models = {}
    for stage, pos, neg in (("coarse", 0.05, 0.10), ("refined", 0.02, 0.02)):
        rows = [r for r in train if r["stage"] == stage]
        rows = [r for r in rows if float(r["err"]) <= pos or float(r["err"]) > neg]
        positives = [r for r in rows if float(r["err"]) <= pos]
        negatives = [r for r in rows if float(r["err"]) > neg]
        step = max(1, len(negatives) // args.max_negatives)
        negatives = negatives[::step]
        drop = PHOTO_LEVEL if stage == "coarse" else set(filter(None, args.drop.split(",")))
        xs = [vector(r, names, drop) for r in positives + negatives]
        ys = [1.0] * len(positives) + [0.0] * len(negatives)
        w = fit_logistic(xs, ys)
        models[stage] = w
        print("%s: %d positives, %d negatives" % (stage, len(positives), len(negatives)))
        for n, v in zip(["bias"] + names, w):
            print("  %-16s %9.4f" % (n, v))
    test = load(args.test.split(","))
    thresholds = [0.3, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95]
    for label, rows in (("train", train), ("test", test)):
        n, table = outcomes(rows, names, models["refined"], thresholds)
        print("%s (%d photos): threshold found wrong refused" % (label, n))
        for thr, f, wr, rf, wl in table:
            print("  %.2f %4d %4d %4d  %s" % (thr, f, wr, rf, wl[:6] if label == "test" else ""))
    if args.emit:
        for stage, const in (("coarse", "kCoarseWeights"), ("refined", "kBallWeights")):
            vals = ", ".join("%.6g" % v for v in models[stage])
            print("constexpr std::array<double, kNumFeatures + 1> %s = {%s};" % (const, vals))
    return 0


if __name__ == "__main__":
    sys.exit(main())
