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

# Train the CPU configuration on a synthetic dataset (made first if missing): about an hour on 2 cores
train data="datasets/synth-s0" out="runs/cpu":
    test -f {{data}}/manifest.json || cargo run --release -- synth --out {{data}} --areas 12 --seed 0 --passes 2
    cargo run --release -- train --config configs/cpu.toml --data {{data}} --out {{out}} {{ if path_exists(out / "checkpoint") == "true" { "--resume" } else { "" } }}
