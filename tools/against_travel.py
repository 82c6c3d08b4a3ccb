#!/usr/bin/env python3
"""How much of a dataset's ground truth runs against the crop's direction of travel (+u).

Reads `dagmap eval --predictions DIR` output. The crop's +u is taken from our predictions
(every trace runs along +u: the length-weighted mean direction of the predicted lines), and a
ground-truth line runs against it when its start-to-end chord turns more than 90 degrees from
it. Prints the share of ground-truth length and the fork and merge points on such lines. Needs
shapely. Analysis only.

    python3 tools/against_travel.py DIR [DIR ...]
"""
import glob
import json
import math
import os
import sys

from shapely.geometry import LineString


def heading(line):
    (x0, y0), (x1, y1) = line.coords[0], line.coords[-1]
    return math.atan2(y1 - y0, x1 - x0)


def lines_of(path):
    return [
        (f, LineString(f["geometry"]["coordinates"]))
        for f in json.load(open(path))["features"]
        if f["geometry"]["type"] == "LineString"
    ]


def main(dirs):
    for d in dirs:
        against_m = total_m = 0.0
        events_against = events = 0
        for path in sorted(glob.glob(os.path.join(d, "*_gt.geojson"))):
            crop = os.path.basename(path)[: -len("_gt.geojson")]
            ours = [l for _, l in lines_of(os.path.join(d, f"{crop}_ours.geojson"))]
            sx = sum(l.length * math.cos(heading(l)) for l in ours)
            sy = sum(l.length * math.sin(heading(l)) for l in ours)
            u = math.atan2(sy, sx)
            against = {}
            for f, l in lines_of(path):
                back = abs((heading(l) - u + math.pi) % (2 * math.pi) - math.pi) > math.pi / 2
                total_m += l.length
                against_m += l.length * back
                against[f["properties"]["id"]] = back
            for f in json.load(open(path))["features"]:
                if f["geometry"]["type"] == "Point":
                    events += 1
                    events_against += against.get(f["properties"]["boundary"], False)
        share = against_m / total_m if total_m else 0.0
        print(
            f"{d}: {share:.0%} of the ground-truth length runs against +u; "
            f"{events_against} of {events} fork and merge points lie on such lines"
        )


if __name__ == "__main__":
    main(sys.argv[1:])
