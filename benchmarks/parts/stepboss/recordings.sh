#!/usr/bin/env bash
# Recordings of a new user's stepped block (session 21): `vpp simulate` of PART at the four
# configs in configs/, with the physics terms of terms/NAME.json (none: no terms), at scale 0.25,
# seed 7, each recording's config.json and points.ply in OUT/POSE (what `vpp diagnose` reads).
#   bash benchmarks/parts/stepboss/recordings.sh NAME OUT [PART]
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
name=$1; out=$2; part=${3:-$here/stepboss.step}
terms=(); [ "$name" != none ] && terms=(--terms "$here/terms/$name.json")
for p in top px mx py; do
  vpp simulate "$part" --edge-length 1 --config "$here/configs/$p.json" "${terms[@]}" --scale 0.25 --seed 7 \
      --out "$out/.sim_$p" -q
  mkdir -p "$out/$p"; cp "$out/.sim_$p/config.json" "$out/.sim_$p/points.ply" "$out/$p/"; rm -rf "$out/.sim_$p"
done
