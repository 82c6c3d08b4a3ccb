#!/usr/bin/env python3
"""The inference settings (`map.json`) of a model trained in stages: the ridge weight and its
calibration from the tracer stage's `map.json`, the event header's decoding settings from the
model whose recipe it repeats. Used by `just train-cv-roi` (the cross-validation models of
issue 19 take the default model's event settings, `models/cpu-roi-events-real/map.json`,
and their own calibrated ridge weight).

    python3 tools/map_json.py check CHECKPOINT STEPS
    python3 tools/map_json.py TRACER_MAP_JSON RECIPE_MAP_JSON OUT_MAP_JSON

`check` exits non-zero when CHECKPOINT's `state.json` holds fewer than STEPS steps: a run cut
short by `--max-minutes` (resume it before the next stage starts from it).
"""

import json
import os
import sys


def check_finished(checkpoint, steps):
    with open(os.path.join(checkpoint, "state.json")) as f:
        step = json.load(f)["step"]
    if step < steps:
        sys.exit(f"{checkpoint}: trained {step} of {steps} steps; run the recipe again to resume")


def main():
    if len(sys.argv) == 4 and sys.argv[1] == "check":
        check_finished(sys.argv[2], int(sys.argv[3]))
        return
    if len(sys.argv) != 4:
        sys.exit(__doc__)
    tracer, recipe, out = sys.argv[1:]
    with open(tracer) as f:
        settings = json.load(f)
    with open(recipe) as f:
        events = json.load(f).get("events")
    if events is not None:
        settings["events"] = events
    tmp = out + ".tmp"
    with open(tmp, "w") as f:
        json.dump(settings, f, indent=2)
    os.replace(tmp, out)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
