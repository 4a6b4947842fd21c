#!/usr/bin/env bash
# four parts (poses 0-6 train, pose 7 val) and three parts (car left out); group 5 vs 6; centred points
set -euo pipefail
cd /work/main
source .venv/bin/activate
W=/work/ds17
run() { # name group parts...
  local name=$1 g=$2; shift 2
  local train=() val=()
  for p in "$@"; do train+=($W/train/$p/scan_00[0-6]_*.npz); val+=($W/train/$p/scan_007_*.npz); done
  vpp train "${train[@]}" --val "${val[@]}" --out $W/models/$name.pt --m 8 --depth 4 --voxel-size 0.6 \
    --lr 1e-3 --batch 4 --epochs 30 --patience 8 --seed 0 --centre-points --group $g > $W/models/$name.log 2>&1
}
run four_g5 5 pocket stair cylinder car &
run four_g6 6 pocket stair cylinder car &
wait
run three_g5 5 pocket stair cylinder &
run three_g6 6 pocket stair cylinder &
wait
