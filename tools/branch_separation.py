#!/usr/bin/env python3
"""How fast a branch leaves its parent at the forks and merges of a synthetic dataset's ground truth.

    python3 tools/branch_separation.py DATASET [DATASET ...]

For every boundary with a parent (a fork) or a `merges_into` (a merge, read backwards from
its end), the distance from the point 0, 2, 5, 10 and 20 m along it to the other boundary,
over every crop's `gt/*.json` (`LaneGraph` JSON in pixels; the manifest gives the pixel size).
Prints the median per distance (docs/training.md, "The event header on real road geometry").
"""
import glob
import json
import math
import os
import statistics
import sys

ARCS_M = (0, 2, 5, 10, 20)


def seg_dist(p, a, b):
    dx, dy = b[0] - a[0], b[1] - a[1]
    ll = dx * dx + dy * dy
    t = 0.0 if ll == 0 else max(0.0, min(1.0, ((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / ll))
    return math.hypot(p[0] - a[0] - t * dx, p[1] - a[1] - t * dy)


def dist_to(p, poly):
    return min(seg_dist(p, poly[i], poly[i + 1]) for i in range(len(poly) - 1))


def at_arc(poly, s):
    acc = 0.0
    for i in range(len(poly) - 1):
        d = math.dist(poly[i], poly[i + 1])
        if acc + d >= s:
            t = (s - acc) / d if d else 0.0
            return (poly[i][0] + t * (poly[i + 1][0] - poly[i][0]),
                    poly[i][1] + t * (poly[i + 1][1] - poly[i][1]))
        acc += d
    return None


def separations(dataset):
    manifest = json.load(open(os.path.join(dataset, "manifest.json")))
    mpp = {c["ground_truth"]: c["grid"]["metres_per_pixel"] for c in manifest["crops"]}
    out = {s: [] for s in ARCS_M}
    for path in sorted(glob.glob(os.path.join(dataset, "gt", "*.json"))):
        m = mpp[os.path.relpath(path, dataset)]
        g = json.load(open(path))
        polys = {}
        for v in g["vertices"]:
            polys.setdefault(v["boundary"], []).append(v["position"])
        for b in g["boundaries"]:
            for key in ("parent", "merges_into"):
                other = b[key]
                if other is None or b["id"] not in polys or len(polys.get(other, [])) < 2:
                    continue
                line = polys[b["id"]] if key == "parent" else polys[b["id"]][::-1]
                for s in ARCS_M:
                    p = at_arc(line, s / m)
                    if p is not None:
                        out[s].append(dist_to(p, polys[other]) * m)
    return out


def main():
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    print("| metres after the event | " + " | ".join(str(s) for s in ARCS_M) + " |")
    print("|---|" + "---:|" * len(ARCS_M))
    for d in sys.argv[1:]:
        sep = separations(d)
        cells = [f"{statistics.median(sep[s]):.2f}" if sep[s] else "-" for s in ARCS_M]
        print(f"| `{os.path.basename(d.rstrip('/'))}` (n = {len(sep[0])}) | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
