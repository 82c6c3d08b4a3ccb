#!/usr/bin/env bash
# The Slurm test of issue 21, run by .ci/run as root: a one-node Slurm cluster on this machine
# (munged, slurmctld, slurmd, deploy/slurm/slurm.conf.in), a small synthetic survey cut into
# tiles and planned, mapped three ways (locally with --jobs 2 after a kill -9 half way, and as
# a Slurm job array with a dependent merge), and the merged outputs compared byte for byte.
# It stops the daemons it started.
#
#   deploy/slurm/ci-test.sh DAGMAP_BINARY WORKDIR
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
dagmap=$(realpath "$1")
work=$(realpath -m "$2")
rm -rf "$work"
mkdir -p "$work"

if ! command -v slurmctld >/dev/null || ! command -v munged >/dev/null; then
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq slurm-wlm munge >/dev/null
fi

state="$work/slurm"
mkdir -p "$state/ctld" "$state/d"
sed "s|@HOST@|$(hostname -s)|g; s|@CPUS@|$(nproc)|; s|@STATE@|$state|g" \
  "$here/slurm.conf.in" > "$state/slurm.conf"
export SLURM_CONF="$state/slurm.conf"

ours_munged=0
stop() {
  # Each daemon is waited for: slurmctld still writes its state while it shuts down, and a
  # caller removing $work at once would race it.
  for d in slurmd slurmctld; do
    if [ -f "$state/$d.pid" ]; then
      pid=$(cat "$state/$d.pid")
      kill "$pid" 2>/dev/null || true
      for _ in $(seq 100); do
        kill -0 "$pid" 2>/dev/null || break
        sleep 0.1
      done
    fi
  done
  if [ "$ours_munged" = 1 ]; then pkill -x munged 2>/dev/null || true; fi
}
trap stop EXIT
if ! pgrep -x munged >/dev/null; then
  mkdir -p /run/munge /var/log/munge /var/lib/munge
  chown munge:munge /run/munge /var/log/munge /var/lib/munge 2>/dev/null || true
  [ -f /etc/munge/munge.key ] || mungekey --create --keyfile /etc/munge/munge.key
  chown munge:munge /etc/munge/munge.key 2>/dev/null || true
  munged --force
  ours_munged=1
fi
slurmctld -f "$SLURM_CONF"
slurmd -f "$SLURM_CONF"
for _ in $(seq 60); do
  if sinfo -h -o %t 2>/dev/null | grep -qx idle; then break; fi
  sleep 1
done
sinfo
sinfo -h -o %t | grep -qx idle || { cat "$state"/*.log; echo "error: the Slurm node did not come up" >&2; exit 1; }

echo "--- a small synthetic survey: one 180 m highway, tiled, planned into crops"
cat > "$work/small.json" <<'JSON'
{
  "highway": { "length_m": 180.0 },
  "crop": { "length_m": 100.0 },
  "drive": { "min_passes": 1, "max_passes": 1 },
  "sensor": { "beams": 32, "max_elevation_deg": 15.0, "min_elevation_deg": -25.0 }
}
JSON
"$dagmap" synth --out "$work/ds" --areas 1 --seed 5 --config "$work/small.json" --clouds > /dev/null
"$dagmap" tile "$work/ds/clouds/area0000.laz" --size 60 --out "$work/tiles" --crs EPSG:32632
plan() {
  "$dagmap" plan --clouds "$work/tiles/*.laz" --trajectory "$work/ds/clouds/area0000_trajectory.csv" \
    --crop-length 80 --crop-width 40 --out "$1"
}
plan "$work/local"
plan "$work/cluster"
cmp "$work/local/plan.json" "$work/cluster/plan.json"
n=$(grep -c '"index":' "$work/local/plan.json")

echo "--- locally, --jobs 2, killed (-9) once the first crop is done, then run again"
setsid "$dagmap" map-region "$work/local" --jobs 2 > "$work/first.log" 2>&1 &
pid=$!
for _ in $(seq 600); do
  # A crop is done when its status NNNNN.json exists (NNNNN.png.json is its image's sidecar).
  if compgen -G "$work/local/crops/[0-9][0-9][0-9][0-9][0-9].json" > /dev/null; then break; fi
  sleep 0.1
done
kill -9 -- "-$pid" 2>/dev/null || true
wait "$pid" 2>/dev/null || true
done_before=$(find "$work/local/crops" -name '[0-9][0-9][0-9][0-9][0-9].json' | wc -l)
"$dagmap" map-region "$work/local" --jobs 2 | tee "$work/second.log"
grep -q "$((n - done_before)) crops mapped, $done_before done already, 0 failed (of $n)" "$work/second.log"
"$dagmap" merge "$work/local" -o "$work/local.geojson" --lanelet2 "$work/local.osm"

echo "--- on Slurm: a job array over the $n crops, the merge after it"
DAGMAP="$dagmap" WAIT=1 "$here/submit.sh" "$work/cluster" "$work/cluster.geojson" --lanelet2 "$work/cluster.osm"
squeue
cat "$work"/cluster/logs/slurm-merge-*.log
cmp "$work/local.geojson" "$work/cluster.geojson"
cmp "$work/local.osm" "$work/cluster.osm"
if [ -n "${DAGMAP_LANELET2_PYTHON:-}" ]; then
  # The merged Lanelet2 loads in the real library (its origin: the plan's UTM frame's).
  origin=$(sed -n 's/.*local origin at lat \([-0-9.]*\), lon \([-0-9.]*\)$/\1 \2/p' "$work/cluster/logs"/slurm-merge-*.log)
  "$DAGMAP_LANELET2_PYTHON" "$here/../../tests/lanelet2_check.py" "$work/cluster.osm" $origin
fi
echo "slurm: $n crops as a job array; the merged GeoJSON and Lanelet2 equal the local run's ($done_before crops were done before the kill)"
