# List the recipes
default:
    @just --list

# Run the test suite (the README's test command)
test:
    cargo test --workspace

# Run every criterion benchmark; copy the medians into docs/benchmarks.md
bench:
    cargo bench --workspace

# Run exactly what CI runs: fmt, clippy -D warnings, docs, tests
ci:
    bash .ci/run

# Score a predicted GeoJSON lane graph against ground truth, with an overlay PNG
score pred gt overlay="score.png":
    cargo run --release -- score --pred {{pred}} --gt {{gt}} --overlay {{overlay}}

# Score the committed synthetic example (a fork, a merge, an imperfect prediction)
example:
    cargo run --release -- score --pred tests/fixtures/fork_merge_pred.geojson --gt tests/fixtures/fork_merge_gt.geojson --overlay score.png

# Draw a lane map (CommonRoad XML, Argoverse 2 map, GeoJSON) to a PNG
render-map map out="map.png" res="0.5":
    cargo run --release -- render-map {{map}} -o {{out}} --res {{res}}

# Convert a lane map to GeoJSON
convert map out:
    cargo run --release -- convert {{map}} -o {{out}}

# Make a synthetic fork/merge dataset (procedural highways scanned by the LiDAR simulator)
synth out="datasets/synth-s0" areas="10" seed="0":
    cargo run --release -- synth --out {{out}} --areas {{areas}} --seed {{seed}} --preview

# The README's main command: synthesize a highway crop with a fork and a merge, map it with the bundled model, write ./dagmap-demo/
demo:
    cargo run --release -- demo

# Map a BEV PNG (with its .json sidecar) or a LAS/LAZ cloud / Argoverse 2 log to GeoJSON, with an overlay PNG
map input out="map.geojson" model="models/cpu-s0":
    cargo run --release -- map --model {{model}} {{input}} -o {{out}} --overlay {{out}}.png

EXID := "../shared/data/commonroad/exiD"
EXID_MAPS := "--map " + EXID + "/DEU_AachenBrand-1.xml --map " + EXID + "/DEU_AachenLaurensberg-1.xml --map " + EXID + "/DEU_BergheimRoemer-1.xml --map " + EXID + "/DEU_CologneButzweiler-1.xml --map " + EXID + "/DEU_CologneFortiib-1.xml"

# Evaluate the default model like the paper into docs/results.md's "The default model" sections: Table 1 on split 0's test part of synth-r0, the three-split mean (each split's model on its own test part; split 0 is cvmodel, the session-25 recipe, as the cross-validation models have no ensemble), the 24 unseen procedural areas, the crops of every exiD fork/merge area; each beside the separately trained DT network (synthetic data; score once, settings come from the dev sets)
eval model="models/cpu-roi-events-ens" dt="models/dt-baseline/r0" cvmodel="models/cpu-roi-events-real" cv="models/cv-roi/s1 models/cv-roi/s2" cvdt="models/dt-baseline/r1 models/dt-baseline/r2": datasets-roi
    cargo run --release -- eval --model {{model}} --dt-model {{dt}} --data datasets/synth-r0 --split 0 --part test --results docs/results.md --section now-r0-test --json runs/eval/now-r0-test.json --overlays runs/eval/now-r0-test
    cargo run --release -- eval --model {{cvmodel}} --cv {{cv}} --dt-model {{dt}} {{cvdt}} --data datasets/synth-r0 --part test --results docs/results.md --section now-cv --json runs/eval/now-cv.json
    cargo run --release -- eval --model {{model}} --dt-model {{dt}} --data datasets/synth-u24 --part all --results docs/results.md --section now-u24 --json runs/eval/now-u24.json --overlays runs/eval/now-u24
    cargo run --release -- eval --model {{model}} --dt-model {{dt}} --data datasets/synth-exid-events --part all --results docs/results.md --section now-exid --json runs/eval/now-exid.json --overlays runs/eval/now-exid

# The paper's Table 2 (ablation of G, M, R, S) on the default recipe: models/cpu-roi (the full row's tracer) and the three models trained without G and M, M or S (just train-ablation-roi), on the unseen procedural areas and split 0's test part of synth-r0, into docs/results.md
ablation models="models/cpu-roi models/ablation-roi/no-g-m models/ablation-roi/no-m models/ablation-roi/no-s": datasets-roi
    cargo run --release -- ablation --models {{models}} --data datasets/synth-u24 --part all --results docs/results.md --section now-ablation-u24 --json runs/eval/now-ablation-u24.json
    cargo run --release -- ablation --models {{models}} --data datasets/synth-r0 --split 0 --part test --results docs/results.md --section now-ablation-r0-test --json runs/eval/now-ablation-r0-test.json

# Session 1's tables: its recipe's models (models/cpu-s0, cv/, dt-baseline/s0-s2) on synth-s0's test split, the three-split mean, the unseen areas of synth-s1 and the exiD worlds; datasets are made first if missing
eval-s0 model="models/cpu-s0" dt="models/dt-baseline/s0" cv="models/cv/s1 models/cv/s2" cvdt="models/dt-baseline/s1 models/dt-baseline/s2":
    test -f datasets/synth-s0/manifest.json || cargo run --release -- synth --out datasets/synth-s0 --areas 12 --seed 0 --passes 2
    test -f datasets/synth-s1/manifest.json || cargo run --release -- synth --out datasets/synth-s1 --areas 10 --seed 1 --passes 2
    test -f datasets/synth-exid/manifest.json || cargo run --release -- synth --out datasets/synth-exid --areas 0 --seed 3 --passes 2 {{ EXID_MAPS }}
    cargo run --release -- eval --model {{model}} --dt-model {{dt}} --data datasets/synth-s0 --split 0 --part test --results docs/results.md --section synth-s0-test --json runs/eval/synth-s0-test.json
    cargo run --release -- eval --model {{model}} --cv {{cv}} --dt-model {{dt}} {{cvdt}} --data datasets/synth-s0 --part test --results docs/results.md --section synth-s0-cv --json runs/eval/synth-s0-cv.json
    cargo run --release -- eval --model {{model}} --dt-model {{dt}} --data datasets/synth-s1 --part all --results docs/results.md --section synth-s1-all --json runs/eval/synth-s1-all.json --overlays runs/eval/synth-s1
    cargo run --release -- eval --model {{model}} --dt-model {{dt}} --data datasets/synth-exid --part all --results docs/results.md --section exid --json runs/eval/exid.json --overlays runs/eval/exid

# Session 1's Table 2 (ablation of G, M, R, S): its recipe's ablation models on synth-s0's test split and the unseen areas of synth-s1, into docs/results.md
ablation-s0 models="models/cpu-s0 models/ablation/no-g-m models/ablation/no-m models/ablation/no-s":
    test -f datasets/synth-s0/manifest.json || cargo run --release -- synth --out datasets/synth-s0 --areas 12 --seed 0 --passes 2
    test -f datasets/synth-s1/manifest.json || cargo run --release -- synth --out datasets/synth-s1 --areas 10 --seed 1 --passes 2
    cargo run --release -- ablation --models {{models}} --data datasets/synth-s0 --split 0 --part test --results docs/results.md --section ablation-s0-test --json runs/eval/ablation-s0-test.json
    cargo run --release -- ablation --models {{models}} --data datasets/synth-s1 --part all --results docs/results.md --section ablation-s1-all --json runs/eval/ablation-s1-all.json

# Train the models behind the ablation, cross-validation and DT-baseline rows (eight runs, one thread each, one after another; each 25-60 min on a free core)
train-all data="datasets/synth-s0":
    test -f {{data}}/manifest.json || cargo run --release -- synth --out {{data}} --areas 12 --seed 0 --passes 2
    for c in no-g-m no-m no-s; do RAYON_NUM_THREADS=1 cargo run --release -- train --config configs/ablation/$c.toml --data {{data}} --out runs/abl-$c; done
    for s in 1 2; do RAYON_NUM_THREADS=1 cargo run --release -- train --config configs/cpu.toml --data {{data}} --split $s --out runs/cv-s$s; done
    for s in 0 1 2; do RAYON_NUM_THREADS=1 cargo run --release -- train --config configs/dt-baseline.toml --data {{data}} --split $s --out runs/dt-s$s; done

# The datasets of issue 19: 86 training areas (60 in split 0's train part), the dev set, 24 unseen procedural areas, and one crop of every fork/merge area of the five exiD maps, three scans of each
datasets-roi:
    test -f datasets/synth-r0/manifest.json || cargo run --release -- synth --out datasets/synth-r0 --areas 86 --seed 20
    test -f datasets/synth-dev/manifest.json || cargo run --release -- synth --out datasets/synth-dev --areas 10 --seed 5 --passes 2
    test -f datasets/synth-u24/manifest.json || cargo run --release -- synth --out datasets/synth-u24 --areas 24 --seed 31 --passes 2
    test -f datasets/synth-exid-events/manifest.json || cargo run --release -- synth --out datasets/synth-exid-events --areas 0 --seed 3 --passes 2 --event-crops --scans-per-map 3 {{ EXID_MAPS }}

# A second procedural dev set, twice the first (20 areas, 207 boundaries; session 23): one boundary is half a point of topology there
datasets-dev2:
    test -f datasets/synth-dev2/manifest.json || cargo run --release -- synth --out datasets/synth-dev2 --areas 20 --seed 55 --passes 2

# Procedural areas whose events are all sharp (short tapers, ramps leaving at an angle; session 28, docs/synth.md): extra training data for the event header
datasets-sharp:
    test -f datasets/synth-sharp/manifest.json || cargo run --release -- synth --out datasets/synth-sharp --areas 50 --seed 70 --config configs/synth-sharp.json
    test -f datasets/synth-sharp-dev/manifest.json || cargo run --release -- synth --out datasets/synth-sharp-dev --areas 10 --seed 75 --passes 2 --config configs/synth-sharp.json

# Issue 19, session 28 (docs/training.md, "Sharp events"): the default's second event-header stage with the sharp areas beside synth-r0 and the real-map crops, from models/cpu-roi-events, to the given step (resumes); map.json is cpu-roi-events'; 16000 steps gave models/cpu-roi-events-sharp
train-events-sharp steps="16000": datasets-events datasets-sharp
    cargo run --release -- train --config configs/cpu-roi-events-real.toml --data datasets/synth-r0 --also-data datasets/synth-real-events --also-data datasets/synth-sharp --init models/cpu-roi-events --out runs/cpu-roi-events-sharp --no-calibrate --steps {{steps}} {{ if path_exists("runs/cpu-roi-events-sharp/checkpoint") == "true" { "--resume" } else { "" } }}
    cp models/cpu-roi-events/map.json runs/cpu-roi-events-sharp/checkpoint/

# Issue 19, session 29 (docs/training.md, "An ensemble of event headers"): the default model, models/cpu-roi-events-ens: models/cpu-roi-events-real with models/cpu-roi-events-sharp's event header beside its own (the event maps are their pixelwise maximum); out is a new folder
ensemble-events out="runs/cpu-roi-events-ens":
    cargo run --release -- ensemble --base models/cpu-roi-events-real --event-header models/cpu-roi-events-sharp --out {{out}}

CR := "../shared/data/commonroad"
# Real maps with forks and merges that no test set uses (the exiD maps are the test set of real geometry)
REAL_EVENT_MAPS := "--map " + CR + "/mona/DEU_MONAEast-2.xml --map " + CR + "/mona/DEU_MONAWest-2.xml --map " + CR + "/mona/DEU_MONAMerge-2.xml --map " + CR + "/commonroad-io/DEU_A9-3_1_T-1.xml --map " + CR + "/commonroad-io/USA_US101-3_3_T-1.xml --map " + CR + "/commonroad-io/USA_US101-4_1_T-1.xml --map " + CR + "/interaction/DEU_Merging-1.xml --map " + CR + "/interaction/CHN_Merging-1.xml --map " + CR + "/route-planner/ZAM_Merge-1_1_T-1.xml --map " + CR + "/route-planner/USA_US101-22_2_T-1.xml --map " + CR + "/route-planner/USA_US101-24_2_T-1.xml --map " + CR + "/route-planner/USA_US101-14_4_T-1.xml --map " + CR + "/route-planner/USA_US101-9_2_T-1.xml --map " + CR + "/route-planner/USA_US101-33_1_T-1.xml --map " + CR + "/route-planner/USA_US101-10_2_T-1.xml --map " + CR + "/route-planner/USA_US101-27_2_T-1.xml"

# Event crops of the real non-exiD maps, three scans each (training data of the event header; synthetic scans of real geometry)
datasets-events: datasets-roi
    test -f datasets/synth-real-events/manifest.json || cargo run --release -- synth --out datasets/synth-real-events --areas 0 --seed 7 --passes 2 --event-crops --scans-per-map 3 {{ REAL_EVENT_MAPS }}

# Train the event header of issue 19 (configs/cpu-roi-events.toml, 6602 steps) on the frozen models/cpu-roi, as models/cpu-roi-events was; resumes from runs/cpu-roi-events/checkpoint
train-events: datasets-roi
    cargo run --release -- train --config configs/cpu-roi-events.toml --data datasets/synth-r0 --init models/cpu-roi --out runs/cpu-roi-events --no-calibrate {{ if path_exists("runs/cpu-roi-events/checkpoint") == "true" { "--resume" } else { "" } }}

# Issue 19's third stage tried in session 18 and not bundled (configs/cpu-roi-state-events.toml, docs/training.md): the state header, reading the event maps too, trained alone on the frozen models/cpu-roi-events for 9234 steps (55 minutes); resumes from runs/cpu-roi-state-events/checkpoint
train-state-events: datasets-roi
    cargo run --release -- train --config configs/cpu-roi-state-events.toml --data datasets/synth-r0 --init models/cpu-roi-events --out runs/cpu-roi-state-events --no-calibrate --steps 9234 {{ if path_exists("runs/cpu-roi-state-events/checkpoint") == "true" { "--resume" } else { "" } }}
    cp models/cpu-roi-events/map.json runs/cpu-roi-state-events/checkpoint/

# Issue 19's third stage tried in session 26 and not bundled (configs/cpu-roi-state-max.toml, docs/training.md): the state header reads the event maps and pools their peak (max beside mean), trained alone on the frozen default for 6000 steps (about 11 minutes); resumes from runs/cpu-roi-state-max/checkpoint
train-state-max: datasets-events
    cargo run --release -- train --config configs/cpu-roi-state-max.toml --data datasets/synth-r0 --also-data datasets/synth-real-events --init models/cpu-roi-events-real --out runs/cpu-roi-state-max --no-calibrate {{ if path_exists("runs/cpu-roi-state-max/checkpoint") == "true" { "--resume" } else { "" } }}
    cp models/cpu-roi-events-real/map.json runs/cpu-roi-state-max/checkpoint/

# The state signal's AUROC of the paper's own state labels given as 0/1 scores, per dataset (docs/training.md): ground truth only, no model
state-label-bound: datasets-events datasets-dev2
    python3 tools/state_label_bound.py datasets/synth-dev datasets/synth-dev2 datasets/synth-real-events datasets/synth-u24 datasets/synth-exid-events

# Issue 19, session 26 (docs/training.md, "The tracer on real road geometry too"): models/cpu-roi's tracer fine-tuned, every weight, on synth-r0 and the real-map event crops (40 minutes; resumes)
train-real: datasets-events
    cargo run --release -- train --config configs/cpu-roi-real.toml --data datasets/synth-r0 --also-data datasets/synth-real-events --init models/cpu-roi --out runs/cpu-roi-real --no-calibrate --max-minutes 40 {{ if path_exists("runs/cpu-roi-real/checkpoint") == "true" { "--resume" } else { "" } }}

# Its second stage: the default's event header trained on, alone, on the frozen fine-tuned tracer (configs/cpu-roi-events-real.toml, 10 minutes), then calibrated on 12 training crops
train-real-events: train-real
    cargo run --release -- train --config configs/cpu-roi-events-real.toml --data datasets/synth-r0 --also-data datasets/synth-real-events --init models/cpu-roi-events-real --init runs/cpu-roi-real/checkpoint --out runs/cpu-roi-real-events --no-calibrate --max-minutes 10 {{ if path_exists("runs/cpu-roi-real-events/checkpoint") == "true" { "--resume" } else { "" } }}

# Where the ground truth's forks and merges part from their line, and which boundaries lie on another (docs/training.md, session 27; ground truth only, no model)
event-visibility: datasets-events datasets-dev2
    python3 tools/event_visibility.py datasets/synth-dev datasets/synth-dev2 datasets/synth-real-events:train datasets/synth-real-events:val datasets/synth-real-events:test datasets/synth-exid-events

# Issue 19, session 27 (docs/training.md): train-real's recipe at 2e-4 (configs/cpu-roi-real-slow.toml), 12000 steps, a copy of the weights every 1000 steps under runs/cpu-roi-real-slow/snapshots/ (about 36 minutes at session 26's 0.18 s a step; resumes)
train-real-slow: datasets-events
    cargo run --release -- train --config configs/cpu-roi-real-slow.toml --data datasets/synth-r0 --also-data datasets/synth-real-events --init models/cpu-roi --out runs/cpu-roi-real-slow --no-calibrate --steps 12000 {{ if path_exists("runs/cpu-roi-real-slow/checkpoint") == "true" { "--resume" } else { "" } }}

# Issues 19 and 24, session 32 (docs/training.md): models/cpu-roi fine-tuned at 2e-4 on synth-r0 with 30% of the windows turned by up to 90 degrees (configs/cpu-roi-rot.toml), for at most `minutes` of this run, a copy of the weights every 1000 steps under runs/cpu-roi-rot/snapshots/ (resumes)
train-rot minutes="55":
    test -f datasets/synth-r0/manifest.json || cargo run --release -- synth --out datasets/synth-r0 --areas 86 --seed 20
    cargo run --release -- train --config configs/cpu-roi-rot.toml --data datasets/synth-r0 --init models/cpu-roi --out runs/cpu-roi-rot --no-calibrate --max-minutes {{minutes}} {{ if path_exists("runs/cpu-roi-rot/checkpoint") == "true" { "--resume" } else { "" } }}

# The same at 1e-4 with 15% of the windows turned (configs/cpu-roi-rot-gentle.toml), into runs/cpu-roi-rot-gentle/ (resumes)
train-rot-gentle minutes="55":
    test -f datasets/synth-r0/manifest.json || cargo run --release -- synth --out datasets/synth-r0 --areas 86 --seed 20
    cargo run --release -- train --config configs/cpu-roi-rot-gentle.toml --data datasets/synth-r0 --init models/cpu-roi --out runs/cpu-roi-rot-gentle --no-calibrate --max-minutes {{minutes}} {{ if path_exists("runs/cpu-roi-rot-gentle/checkpoint") == "true" { "--resume" } else { "" } }}

# A tracer (a checkpoint or snapshot) with the default model's event header and inference settings, unchanged (20 steps at learning rate 0), into OUT/checkpoint: for scoring a snapshot on the dev sets before its event header is trained
with-default-events tracer out:
    test -f datasets/synth-r0/manifest.json || cargo run --release -- synth --out datasets/synth-r0 --areas 86 --seed 20
    mkdir -p {{out}}
    sed 's/^lr = .*/lr = 0.0/' configs/cpu-roi-events-real.toml > {{out}}/lr0.toml
    cargo run --release -- train --config {{out}}/lr0.toml --data datasets/synth-r0 --init models/cpu-roi-events-real --init {{tracer}} --out {{out}} --no-calibrate --steps 20
    cp models/cpu-roi-events-real/map.json {{out}}/checkpoint/

# The second stage tried and not bundled (docs/training.md): on to step 16000 with the real-map event crops too
train-events-more: datasets-events train-events
    cargo run --release -- train --config configs/cpu-roi-events.toml --data datasets/synth-r0 --also-data datasets/synth-real-events --out runs/cpu-roi-events --no-calibrate --resume --steps 16000

# Train the default model's event header (session 21; configs/cpu-roi-events-real.toml, docs/training.md): from models/cpu-roi-events' header, 4000 more steps with the real-map event crops beside synth-r0 (9 minutes), as models/cpu-roi-events-real was; resumes from runs/cpu-roi-events-real/checkpoint
train-events-real: datasets-events
    cargo run --release -- train --config configs/cpu-roi-events-real.toml --data datasets/synth-r0 --also-data datasets/synth-real-events --init models/cpu-roi-events --out runs/cpu-roi-events-real --no-calibrate {{ if path_exists("runs/cpu-roi-events-real/checkpoint") == "true" { "--resume" } else { "" } }}
    cp models/cpu-roi-events/map.json runs/cpu-roi-events-real/checkpoint/

# Train the RoI-labelled model of issue 19 (configs/cpu-roi.toml) on datasets/synth-r0; resumes from runs/cpu-roi/checkpoint
train-roi: datasets-roi
    cargo run --release -- train --config configs/cpu-roi.toml --data datasets/synth-r0 --out runs/cpu-roi {{ if path_exists("runs/cpu-roi/checkpoint") == "true" { "--resume" } else { "" } }}

# Score the bundled RoI-labelled model (models/cpu-roi) against the old one and the DT network on the issue-19 test sets, into docs/results.md
eval-roi model="models/cpu-roi" old="models/cpu-s0" dt="models/dt-baseline/s0": datasets-roi
    cargo run --release -- eval --model {{model}} --dt-model {{dt}} --data datasets/synth-u24 --part all --results docs/results.md --section roi-u24 --json runs/eval/roi-u24.json --overlays runs/eval/roi-u24
    cargo run --release -- eval --model {{old}} --dt-model {{dt}} --data datasets/synth-u24 --part all --results docs/results.md --section roi-u24-old --json runs/eval/roi-u24-old.json
    cargo run --release -- eval --model {{model}} --dt-model {{dt}} --data datasets/synth-exid-events --part all --results docs/results.md --section roi-exid-events --json runs/eval/roi-exid-events.json --overlays runs/eval/roi-exid-events
    cargo run --release -- eval --model {{old}} --data datasets/synth-exid-events --part all --results docs/results.md --section roi-exid-events-old --json runs/eval/roi-exid-events-old.json

# Train the separately trained DT network of issue 19 on cpu-roi's data and steps (configs/dt-baseline-r0.toml, 11 220 steps, at most 75 minutes a run); resumes from runs/dt-r0/checkpoint
train-dt-r0: datasets-roi
    cargo run --release -- train --config configs/dt-baseline-r0.toml --data datasets/synth-r0 --out runs/dt-r0 --no-calibrate --max-minutes 75 {{ if path_exists("runs/dt-r0/checkpoint") == "true" { "--resume" } else { "" } }}

# Issue 19's item 6: the default model's recipe on splits 1 and 2 of datasets/synth-r0 (the cross-validation models): the RoI-labelled tracer (configs/cpu-roi.toml, cpu-roi's 11 220 steps, calibrated on 12 training crops), then its event header in cpu-roi-events-real's two stages (6602 steps on synth-r0, 4000 more with the real-map event crops); every stage resumes from its checkpoint; models in runs/cv-roi-s1 and runs/cv-roi-s2
train-cv-roi split="1": datasets-events
    cargo run --release -- train --config configs/cpu-roi.toml --data datasets/synth-r0 --split {{split}} --steps 11220 --max-minutes 90 --out runs/cv-roi-s{{split}}-tracer --no-calibrate {{ if path_exists("runs/cv-roi-s" + split + "-tracer/checkpoint") == "true" { "--resume" } else { "" } }}
    python3 tools/map_json.py check runs/cv-roi-s{{split}}-tracer/checkpoint 11220
    cargo run --release -- calibrate --model runs/cv-roi-s{{split}}-tracer/checkpoint --data datasets/synth-r0 --split {{split}} --part train --limit 12 --write
    cargo run --release -- train --config configs/cpu-roi-events.toml --data datasets/synth-r0 --split {{split}} --init runs/cv-roi-s{{split}}-tracer/checkpoint --out runs/cv-roi-s{{split}}-events --no-calibrate {{ if path_exists("runs/cv-roi-s" + split + "-events/checkpoint") == "true" { "--resume" } else { "" } }}
    cargo run --release -- train --config configs/cpu-roi-events-real.toml --data datasets/synth-r0 --also-data datasets/synth-real-events --split {{split}} --init runs/cv-roi-s{{split}}-events/checkpoint --out runs/cv-roi-s{{split}} --no-calibrate {{ if path_exists("runs/cv-roi-s" + split + "/checkpoint") == "true" { "--resume" } else { "" } }}
    python3 tools/map_json.py runs/cv-roi-s{{split}}-tracer/checkpoint/map.json models/cpu-roi-events-real/map.json runs/cv-roi-s{{split}}/checkpoint/map.json

# The separately trained DT network on split 1 or 2 of datasets/synth-r0 (configs/dt-baseline-r0.toml, as models/dt-baseline/r0 on split 0); resumes from runs/dt-r{split}/checkpoint
train-dt-cv split="1": datasets-roi
    cargo run --release -- train --config configs/dt-baseline-r0.toml --data datasets/synth-r0 --split {{split}} --out runs/dt-r{{split}} --no-calibrate --max-minutes 90 {{ if path_exists("runs/dt-r" + split + "/checkpoint") == "true" { "--resume" } else { "" } }}

# Issue 19's item 6: the paper's Table 2 on the RoI-labelled recipe: configs/ablation-roi/*.toml on split 0 of datasets/synth-r0 (models/cpu-roi is the full row; one after another); each resumes from runs/abl-roi-NAME/checkpoint and is calibrated as cpu-roi was
train-ablation-roi: datasets-roi
    for c in no-g-m no-m no-s; do cargo run --release -- train --config configs/ablation-roi/$c.toml --data datasets/synth-r0 --out runs/abl-roi-$c --no-calibrate --max-minutes 90 $( [ -d runs/abl-roi-$c/checkpoint ] && echo --resume ) && python3 tools/map_json.py check runs/abl-roi-$c/checkpoint 11220 && cargo run --release -- calibrate --model runs/abl-roi-$c/checkpoint --data datasets/synth-r0 --split 0 --part train --limit 12 --write; done

# Issue 19's three-split mean: the default recipe's model on each split of datasets/synth-r0 (split 0: the default; 1 and 2: just train-cv-roi), each scored on its own split's test part beside the DT network trained on the same split, into docs/results.md (score once; settings come from the dev sets)
eval-cv-roi s1="models/cv-roi/s1" s2="models/cv-roi/s2" dt="models/dt-baseline/r0 models/dt-baseline/r1 models/dt-baseline/r2": datasets-roi
    cargo run --release -- eval --model models/cpu-roi-events-real --cv {{s1}} {{s2}} --dt-model {{dt}} --data datasets/synth-r0 --part test --results docs/results.md --section s24-cv --json runs/eval/s24-cv.json

# The development sets of issue 19 (choose models and settings here, never on the test sets): the two procedural dev sets, the four real roads held out of synth-real-events (its split-0 val and test parts), and the sharp-event procedural dev set (session 28); tables in runs/eval/dev-*.txt
eval-dev model="models/cpu-roi-events-ens": datasets-events datasets-dev2 datasets-sharp
    mkdir -p runs/eval
    cargo run --release -- eval --model {{model}} --data datasets/synth-dev --part all --json runs/eval/dev-procedural.json > runs/eval/dev-procedural.txt
    cargo run --release -- eval --model {{model}} --data datasets/synth-dev2 --part all --json runs/eval/dev2-procedural.json > runs/eval/dev2-procedural.txt
    cargo run --release -- eval --model {{model}} --data datasets/synth-real-events --part val --json runs/eval/dev-real-val.json > runs/eval/dev-real-val.txt
    cargo run --release -- eval --model {{model}} --data datasets/synth-real-events --part test --json runs/eval/dev-real-test.json > runs/eval/dev-real-test.txt
    cargo run --release -- eval --model {{model}} --data datasets/synth-sharp-dev --part all --json runs/eval/dev-sharp.json > runs/eval/dev-sharp.txt
    grep -h "^| Ours |\|Event header" runs/eval/dev-procedural.txt runs/eval/dev2-procedural.txt runs/eval/dev-real-val.txt runs/eval/dev-real-test.txt runs/eval/dev-sharp.txt

# Score the default model (models/cpu-roi-events-real) and the DT network on the issue-19 test sets, into docs/results.md's session-23 sections (score once; settings come from the dev set; the older sections' own Command lines rerun them with the decoder of their day)
eval-events model="models/cpu-roi-events-real" dt="models/dt-baseline/r0": datasets-roi
    cargo run --release -- eval --model {{model}} --dt-model {{dt}} --data datasets/synth-u24 --part all --results docs/results.md --section s23-u24 --json runs/eval/s23-u24.json --overlays runs/eval/s23-u24
    cargo run --release -- eval --model {{model}} --dt-model {{dt}} --data datasets/synth-exid-events --part all --results docs/results.md --section s23-exid --json runs/eval/s23-exid.json --overlays runs/eval/s23-exid

# Issue 24's sparse, cluttered synthetic scans (configs/synth-urban.json: 32 beams, 1-2 passes keeping one sweep in 1-20, roadside clutter, sensor gain, ground truth cut to observed road)
datasets-urban:
    test -f datasets/synth-urban/manifest.json || cargo run --release -- synth --out datasets/synth-urban --areas 48 --seed 40 --config configs/synth-urban.json

# Issue 24's training mix, stage 1: models/cpu-roi fine-tuned on synth-r0 and synth-urban (30 minutes); resumes from runs/cpu-roi-urban/checkpoint
train-urban: datasets-roi datasets-urban
    cargo run --release -- train --config configs/cpu-roi-urban.toml --data datasets/synth-r0 --also-data datasets/synth-urban --init models/cpu-roi --out runs/cpu-roi-urban --no-calibrate --max-minutes 30 {{ if path_exists("runs/cpu-roi-urban/checkpoint") == "true" { "--resume" } else { "" } }}

# Stage 2: the event header, started from models/cpu-roi-events' and trained on the frozen stage-1 network (10 minutes)
train-urban-events: train-urban
    cargo run --release -- train --config configs/cpu-roi-events.toml --data datasets/synth-r0 --also-data datasets/synth-urban --init models/cpu-roi-events --init runs/cpu-roi-urban/checkpoint --out runs/cpu-roi-urban-events --no-calibrate --max-minutes 10 {{ if path_exists("runs/cpu-roi-urban-events/checkpoint") == "true" { "--resume" } else { "" } }}

# Issue 24's sparsest synthetic scans (configs/synth-sweeps.json: synth-urban's, keeping one sweep in 30-80, so a 520 m area holds a handful of sweeps per pass, as a sensor log's crop does)
datasets-sweeps:
    test -f datasets/synth-sweeps/manifest.json || cargo run --release -- synth --out datasets/synth-sweeps --areas 40 --seed 60 --config configs/synth-sweeps.json

# Session 19's first try (not bundled, docs/training.md): models/cpu-roi-urban fine-tuned on synth-r0, synth-urban and synth-sweeps for 65 minutes; resumes from runs/cpu-roi-sweeps/checkpoint
train-sweeps: datasets-roi datasets-urban datasets-sweeps
    cargo run --release -- train --config configs/cpu-roi-urban.toml --data datasets/synth-r0 --also-data datasets/synth-urban --also-data datasets/synth-sweeps --init models/cpu-roi-urban --out runs/cpu-roi-sweeps --no-calibrate --max-minutes 65 {{ if path_exists("runs/cpu-roi-sweeps/checkpoint") == "true" { "--resume" } else { "" } }}

# synth-sweeps' scans with whole ground-truth lines (configs/synth-sweeps-whole.json: observed_ground_truth off)
datasets-sweeps-whole:
    test -f datasets/synth-sweeps-whole/manifest.json || cargo run --release -- synth --out datasets/synth-sweeps-whole --areas 40 --seed 60 --config configs/synth-sweeps-whole.json

# Session 19's second try, stage 1: models/cpu-roi-urban fine-tuned on synth-r0, synth-urban and synth-sweeps-whole for 40 minutes; resumes from runs/cpu-roi-sweeps-whole/checkpoint
train-sweeps-whole: datasets-roi datasets-urban datasets-sweeps-whole
    cargo run --release -- train --config configs/cpu-roi-urban.toml --data datasets/synth-r0 --also-data datasets/synth-urban --also-data datasets/synth-sweeps-whole --init models/cpu-roi-urban --out runs/cpu-roi-sweeps-whole --no-calibrate --max-minutes 40 {{ if path_exists("runs/cpu-roi-sweeps-whole/checkpoint") == "true" { "--resume" } else { "" } }}

# Stage 2: the event header, started from models/cpu-roi-urban's and trained on the frozen stage-1 network (10 minutes)
train-sweeps-whole-events: train-sweeps-whole
    cargo run --release -- train --config configs/cpu-roi-events.toml --data datasets/synth-r0 --also-data datasets/synth-urban --also-data datasets/synth-sweeps-whole --init models/cpu-roi-urban --init runs/cpu-roi-sweeps-whole/checkpoint --out runs/cpu-roi-sweeps-whole-events --no-calibrate --max-minutes 10 {{ if path_exists("runs/cpu-roi-sweeps-whole-events/checkpoint") == "true" { "--resume" } else { "" } }}

# synth-urban's scans with whole ground-truth lines (configs/synth-urban-whole.json: observed_ground_truth off)
datasets-urban-whole:
    test -f datasets/synth-urban-whole/manifest.json || cargo run --release -- synth --out datasets/synth-urban-whole --areas 48 --seed 40 --config configs/synth-urban-whole.json

# Session 20's try, stage 1: the second try with synth-urban-whole for synth-urban (no ground truth cut to observed road anywhere), 4850 steps; resumes from runs/cpu-roi-sweeps-uw/checkpoint
train-sweeps-uw: datasets-roi datasets-urban-whole datasets-sweeps-whole
    cargo run --release -- train --config configs/cpu-roi-urban.toml --data datasets/synth-r0 --also-data datasets/synth-urban-whole --also-data datasets/synth-sweeps-whole --init models/cpu-roi-urban --out runs/cpu-roi-sweeps-uw --no-calibrate --steps 4850 {{ if path_exists("runs/cpu-roi-sweeps-uw/checkpoint") == "true" { "--resume" } else { "" } }}

# Stage 2: the event header, started from models/cpu-roi-urban's and trained for 6602 steps on the frozen stage-1 network
train-sweeps-uw-events: train-sweeps-uw
    cargo run --release -- train --config configs/cpu-roi-events.toml --data datasets/synth-r0 --also-data datasets/synth-urban-whole --also-data datasets/synth-sweeps-whole --init models/cpu-roi-urban --init runs/cpu-roi-sweeps-uw/checkpoint --out runs/cpu-roi-sweeps-uw-events --no-calibrate --steps 6602 {{ if path_exists("runs/cpu-roi-sweeps-uw-events/checkpoint") == "true" { "--resume" } else { "" } }}

# Sparse synthetic drives with their clouds, trajectories and world ground truth: a development set scored like a sensor log (issue 24)
datasets-drives-dev:
    test -f datasets/synth-drives-dev/manifest.json || cargo run --release -- synth --out datasets/synth-drives-dev --areas 8 --seed 90 --config configs/synth-sweeps-whole.json --clouds

# Map each synthetic drive along its trajectory (road surface and evidence rule as on a log), score it with the sensor-log rule, pool by length
eval-drives model="models/cpu-roi-sweeps" *flags="": datasets-drives-dev
    cargo build --release
    bash tools/eval_drives.sh {{model}} datasets/synth-drives-dev runs/eval/drives {{flags}}

# Map both real Argoverse 2 logs (../shared/data) with a model and score them on the observed ground truth: with the evidence rule and the road surface, with the evidence rule only, with neither (issue 24; docs/results.md)
eval-av2 model="models/cpu-roi-events-ens":
    mkdir -p runs/av2
    python3 -c 'import json; m = json.load(open("{{model}}/map.json")); m["road_surface"] = None; json.dump(m, open("runs/av2/no-road.json", "w")); m["evidence"] = None; json.dump(m, open("runs/av2/no-evidence.json", "w"))'
    for log in adcf7d18-0510-35b0-a2fa-b4cea13a6d76 7fab2350-7eaf-3b7e-a39d-6937a4c1bede; do \
        cargo run --release -- map --model {{model}} ../shared/data/argoverse2/$log -o runs/av2/$log.geojson --gt ../shared/data/argoverse2/$log --json runs/av2/$log.json --overlay runs/av2/$log.png --road-overlay runs/av2/$log-road.png; \
        cargo run --release -- map --model {{model}} ../shared/data/argoverse2/$log -o runs/av2/$log-no-road.geojson --gt ../shared/data/argoverse2/$log --json runs/av2/$log-no-road.json --config runs/av2/no-road.json; \
        cargo run --release -- map --model {{model}} ../shared/data/argoverse2/$log -o runs/av2/$log-no-evidence.geojson --gt ../shared/data/argoverse2/$log --json runs/av2/$log-no-evidence.json --config runs/av2/no-evidence.json; \
    done

# Train the CPU configuration on a synthetic dataset (made first if missing): about an hour on 2 cores
train data="datasets/synth-s0" out="runs/cpu":
    test -f {{data}}/manifest.json || cargo run --release -- synth --out {{data}} --areas 12 --seed 0 --passes 2
    cargo run --release -- train --config configs/cpu.toml --data {{data}} --out {{out}} {{ if path_exists(out / "checkpoint") == "true" { "--resume" } else { "" } }}

# A synthetic survey (5 km, two drives, UTM LAZ tiles) planned, mapped in 2 workers and merged with its scores (docs/survey.md); about 15 minutes on 2 cores
survey out="runs/survey" km="5" seed="21":
    test -f {{out}}/survey/survey.json || cargo run --release -- synth --survey --length-km {{km}} --drives 2 --seed {{seed}} --out {{out}}/survey
    test -f {{out}}/region/plan.json || cargo run --release -- plan --clouds '{{out}}/survey/tiles/*.laz' --trajectory {{out}}/survey/trajectory_0.csv --trajectory {{out}}/survey/trajectory_1.csv --out {{out}}/region
    cargo run --release -- map-region {{out}}/region --jobs 2
    cargo run --release -- merge {{out}}/region -o {{out}}/region.geojson --lanelet2 {{out}}/region.osm --gt {{out}}/survey/ground_truth.geojson --json {{out}}/eval.json --overlay {{out}}/region.png

# The Slurm test CI runs: a one-node cluster on this machine (root; installs slurm-wlm and munge if missing), a small survey as a job array, compared with a local run
slurm-test:
    cargo build --release
    bash deploy/slurm/ci-test.sh target/release/dagmap runs/slurm-test
