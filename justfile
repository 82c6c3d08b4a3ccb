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

# Evaluate a model like the paper (synthetic test split, unseen procedural areas, exiD worlds) into docs/results.md; datasets are made first if missing
eval model="models/cpu-s0":
    test -f datasets/synth-s0/manifest.json || cargo run --release -- synth --out datasets/synth-s0 --areas 12 --seed 0 --passes 2
    test -f datasets/synth-s1/manifest.json || cargo run --release -- synth --out datasets/synth-s1 --areas 10 --seed 1 --passes 2
    test -f datasets/synth-exid/manifest.json || cargo run --release -- synth --out datasets/synth-exid --areas 0 --seed 3 --passes 2 {{ EXID_MAPS }}
    cargo run --release -- eval --model {{model}} --data datasets/synth-s0 --split 0 --part test --results docs/results.md --section synth-s0-test --json runs/eval/synth-s0-test.json
    cargo run --release -- eval --model {{model}} --data datasets/synth-s1 --part all --results docs/results.md --section synth-s1-all --json runs/eval/synth-s1-all.json --overlays runs/eval/synth-s1
    cargo run --release -- eval --model {{model}} --data datasets/synth-exid --part all --results docs/results.md --section exid --json runs/eval/exid.json --overlays runs/eval/exid

# Train the CPU configuration on a synthetic dataset (made first if missing): about an hour on 2 cores
train data="datasets/synth-s0" out="runs/cpu":
    test -f {{data}}/manifest.json || cargo run --release -- synth --out {{data}} --areas 12 --seed 0 --passes 2
    cargo run --release -- train --config configs/cpu.toml --data {{data}} --out {{out}} {{ if path_exists(out / "checkpoint") == "true" { "--resume" } else { "" } }}
