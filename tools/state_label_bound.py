#!/usr/bin/env python3
"""How the paper's state labels, given as 0/1 scores, score on the state signal's AUROC (issue 19).

    python3 tools/state_label_bound.py DATASET [DATASET ...]

The state signal of `dagmap eval` ranks each decoded step by P(Fork or Terminate) against
"this step's RoI (6.4 m ahead of the parent, 4.8 m wide) holds a ground-truth fork or merge",
any boundary's. The paper's labels, which our state header learns (supplementary, "Training
Details"; `dagmap_nn::roi_state`), are the traced boundary's own: Fork when the RoI holds one
of its fork points, Terminate when it holds its end (a merge, or an end inside the crop),
Normal otherwise; a through line passing a merge, or a branch leaving its fork, is Normal.

This walks every ground-truth boundary of each crop's `gt/*.json` (the whole ground truth,
not cut to observed road) in 1.6 m steps (the CPU recipe's step), gives each step the
paper's label as a perfect header would (1 for Fork or Terminate, 0 for Normal) and prints
the AUROC of that 0/1 score against the signal's "holds a ground-truth event". It is what a
header that gave exactly its labels would score on the ground truth's own paths. It is not a
bound on a header's probabilities: one that is unsure near other lines' events ranks those
steps above the ones far from every event, and scores higher.
"""
import glob
import json
import math
import os
import sys

STEP_M = 1.6
AHEAD_M = 6.4
ACROSS_M = 4.8


def in_roi(parent, theta, p):
    vx, vy = p[0] - parent[0], p[1] - parent[1]
    c, s = math.cos(theta), math.sin(theta)
    along = vx * c + vy * s
    side = -vx * s + vy * c
    return 0.0 <= along < AHEAD_M and abs(side) <= ACROSS_M / 2


def resample(poly, step):
    out = [poly[0]]
    acc = 0.0
    for a, b in zip(poly, poly[1:]):
        d = math.dist(a, b)
        while acc + d >= step and d > 0:
            t = (step - acc) / d
            a = (a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]))
            out.append(a)
            d = math.dist(a, b)
            acc = 0.0
        acc += d
    return out


def counts(dataset):
    """(positives labelled 1, positives labelled 0, negatives labelled 1, negatives labelled 0)."""
    manifest = json.load(open(os.path.join(dataset, "manifest.json")))
    crops = {c["ground_truth"]: c for c in manifest["crops"]}
    tally = [0, 0, 0, 0]
    for path in sorted(glob.glob(os.path.join(dataset, "gt", "*.json"))):
        crop = crops[os.path.relpath(path, dataset)]
        m = crop["grid"]["metres_per_pixel"]
        w, h = crop["grid"]["width"] * m, crop["grid"]["height"] * m
        g = json.load(open(path))
        polys = {}
        for v in g["vertices"]:
            polys.setdefault(v["boundary"], []).append((v["position"][0] * m, v["position"][1] * m))
        bounds = {b["id"]: b for b in g["boundaries"] if len(polys.get(b["id"], [])) >= 2}
        forks_of = {i: [] for i in bounds}
        events = []
        for b in bounds.values():
            if b["parent"] is not None:
                start = polys[b["id"]][0]
                events.append(start)
                if b["parent"] in forks_of:
                    forks_of[b["parent"]].append(start)
            if b["merges_into"] is not None:
                events.append(polys[b["id"]][-1])
        for i, b in bounds.items():
            end = polys[i][-1]
            inside = 0.1 < end[0] < w - 0.1 and 0.1 < end[1] < h - 0.1
            own = list(forks_of[i])
            if b["merges_into"] is not None or inside:
                own.append(end)
            pts = resample(polys[i], STEP_M)
            for a, c in zip(pts, pts[1:]):
                theta = math.atan2(c[1] - a[1], c[0] - a[0])
                label = any(in_roi(a, theta, e) for e in own)
                holds = any(in_roi(a, theta, e) for e in events)
                tally[(0 if holds else 2) + (0 if label else 1)] += 1
    return tally


def main():
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    print("| dataset | event steps | of them labelled Normal | other steps labelled Fork or Terminate | AUROC of the perfect header |")
    print("|---|---:|---:|---:|---:|")
    for d in sys.argv[1:]:
        pp, pn, np_, nn = counts(d)
        pos, neg = pp + pn, np_ + nn
        tpr = pp / pos if pos else float("nan")
        fpr = np_ / neg if neg else float("nan")
        # A 0/1 score: AUROC = P(score_pos > score_neg) + P(tie) / 2.
        auroc = tpr * (1 - fpr) + 0.5 * (tpr * fpr + (1 - tpr) * (1 - fpr))
        print(f"| `{os.path.basename(d.rstrip('/'))}` | {pos} | {pn} ({100 * pn / max(pos, 1):.0f}%) | {np_} ({100 * fpr:.1f}%) | {auroc:.3f} |")


if __name__ == "__main__":
    main()
