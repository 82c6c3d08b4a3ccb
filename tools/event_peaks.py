#!/usr/bin/env python3
"""How the event header's peaks and the graph's fork and merge points sit against the ground
truth's events.

Reads `dagmap eval --predictions DIR` output of a model with the event header: per crop
`<crop>_gt.geojson`, `<crop>_ours.geojson` and `<crop>_event_peaks.json`. For each kind
(fork, merge) it counts the ground-truth events with a peak of that kind within R metres
(default 5, the event metric's middle radius), those with a predicted event of that kind
within R, and those with a peak but no predicted event; and how many peaks there are and how
many lie within R of a ground-truth event of their kind. Standard library only. Analysis only.

    python3 tools/event_peaks.py DIR [DIR ...] [--radius R]
"""
import glob
import json
import math
import os
import sys


def points(path, kind):
    return [
        f["geometry"]["coordinates"]
        for f in json.load(open(path))["features"]
        if f["geometry"]["type"] == "Point" and f["properties"]["kind"] == kind
    ]


def nearest(p, qs):
    return min((math.dist(p, q) for q in qs), default=math.inf)


def main(args):
    radius = 5.0
    if "--radius" in args:
        i = args.index("--radius")
        radius = float(args[i + 1])
        args = args[:i] + args[i + 2 :]
    for d in args:
        for kind in ("fork", "merge"):
            gt_n = peak_near = pred_near = peak_only = peaks_n = peaks_on_gt = 0
            for path in sorted(glob.glob(os.path.join(d, "*_gt.geojson"))):
                crop = os.path.basename(path)[: -len("_gt.geojson")]
                gt = points(path, kind)
                pred = points(os.path.join(d, f"{crop}_ours.geojson"), kind)
                peaks = [
                    p["position_in_world"]
                    for p in json.load(open(os.path.join(d, f"{crop}_event_peaks.json")))
                    if p["kind"] == kind
                ]
                for g in gt:
                    gt_n += 1
                    by_peak = nearest(g, peaks) <= radius
                    by_pred = nearest(g, pred) <= radius
                    peak_near += by_peak
                    pred_near += by_pred
                    peak_only += by_peak and not by_pred
                peaks_n += len(peaks)
                peaks_on_gt += sum(nearest(p, gt) <= radius for p in peaks)
            print(
                f"{d} {kind}s: {gt_n} in the ground truth; within {radius:g} m, "
                f"{peak_near} have a peak and {pred_near} a predicted {kind} "
                f"({peak_only} a peak but no predicted {kind}); "
                f"{peaks_n} peaks, {peaks_on_gt} of them within {radius:g} m of one"
            )


if __name__ == "__main__":
    main(sys.argv[1:])
