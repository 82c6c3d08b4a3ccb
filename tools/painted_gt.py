#!/usr/bin/env python3
"""The painted part of a GeoJSON lane map: drop the boundaries marked `none` (no paint), as
the synthetic ground truth leaves them out (`VisibilityOptions`), and the links to them.

    cargo run --release -- convert ../shared/data/argoverse2/<log> -o gt.geojson
    python3 tools/painted_gt.py gt.geojson gt-painted.geojson
    cargo run --release -- map ../shared/data/argoverse2/<log> -o out.geojson --gt gt-painted.geojson

A diagnostic for real logs (docs/results.md, "Argoverse 2"): the scores issue 24 sets are on
the whole observed ground truth, painted or not.
"""
import json
import sys


def main(src, dst):
    with open(src) as f:
        doc = json.load(f)
    feats = doc["features"]
    unpainted = {
        f["properties"]["id"]
        for f in feats
        if f["geometry"]["type"] == "LineString" and f["properties"].get("marking") == "none"
    }
    kept = []
    for f in feats:
        p = f["properties"]
        if f["geometry"]["type"] == "LineString" and p.get("id") in unpainted:
            continue
        for link in ("parent", "merges_into"):
            if p.get(link) in unpainted:
                p[link] = None
        kept.append(f)
    doc["features"] = kept
    with open(dst, "w") as f:
        json.dump(doc, f)
    print(f"{src}: kept {sum(f['geometry']['type'] == 'LineString' for f in kept)} boundaries, dropped {len(unpainted)} unpainted")


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    main(sys.argv[1], sys.argv[2])
