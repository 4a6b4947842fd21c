#!/usr/bin/env bash
# Session 17's group-5/group-6 models (the shipped model's recipe, centred points): four parts
# (poses 0-6 train, pose 7 validation) and three parts (the car left out).
#   W=/work/ds17 bash train_models.sh             seed 0: four_g5, four_g6, three_g5, three_g6
#   W=/work/ds17 SEED=1 ONLY=three bash train_models.sh   seed 1: three_g5_s1, three_g6_s1
# W holds the datasets of scripts/shipped_model.sh steps 1 and 3 (W/train, W/test).
set -euo pipefail
cd "$(dirname "$0")/../../.."
source .venv/bin/activate
W=${W:?set W to the datasets folder}
SEED=${SEED:-0}
SUFFIX=$([ "$SEED" = 0 ] && echo "" || echo "_s$SEED")
run() { # name group parts...
  local name=$1$SUFFIX g=$2; shift 2
  local train=() val=()
  for p in "$@"; do train+=($W/train/$p/scan_00[0-6]_*.npz); val+=($W/train/$p/scan_007_*.npz); done
  vpp train "${train[@]}" --val "${val[@]}" --out $W/models/$name.pt --m 8 --depth 4 --voxel-size 0.6 \
    --lr 1e-3 --batch 4 --epochs 30 --patience 8 --seed $SEED --centre-points --group $g > $W/models/$name.log 2>&1
}
mkdir -p $W/models
if [ "${ONLY:-}" != three ]; then
  run four_g5 5 pocket stair cylinder car &
  run four_g6 6 pocket stair cylinder car &
  wait
fi
run three_g5 5 pocket stair cylinder &
run three_g6 6 pocket stair cylinder &
wait
