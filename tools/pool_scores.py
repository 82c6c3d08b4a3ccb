#!/usr/bin/env python3
"""Pool the `--json` scores of several `dagmap map --gt` runs by length.

    python3 tools/pool_scores.py RUN1.json RUN2.json ...

Precision is weighted by each run's predicted length, recall by its ground-truth length (as
`dagmap eval` pools crops), so a long drive counts for more than a short one.
"""
import json
import sys


def main():
    runs = [json.load(open(p)) for p in sys.argv[1:]]
    pred = sum(r["pred_length_m"] for r in runs)
    gt = sum(r["gt_length_m"] for r in runs)
    print(f"{len(runs)} runs, predicted {pred:.0f} m, ground truth {gt:.0f} m")
    print("| px | P | R | F1 |")
    print("|---:|---:|---:|---:|")
    for k, t in enumerate(runs[0]["thresholds"]):
        p = sum((r["thresholds"][k]["precision"] or 0) * r["pred_length_m"] for r in runs)
        rc = sum((r["thresholds"][k]["recall"] or 0) * r["gt_length_m"] for r in runs)
        p = p / pred if pred else 0.0
        rc = rc / gt if gt else 0.0
        f1 = 2 * p * rc / (p + rc) if p + rc else 0.0
        print(f"| {t['threshold_px']:g} | {100 * p:.1f} | {100 * rc:.1f} | {100 * f1:.1f} |")


if __name__ == "__main__":
    main()
