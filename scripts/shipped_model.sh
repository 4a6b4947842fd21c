#!/usr/bin/env bash
# Reproduce the shipped coverage model, vpp/data/models/scpnet_cpu.pt (see that folder's README).
#
#   bash scripts/shipped_model.sh [WORK_DIR]      (default WORK_DIR: ./shipped-model)
#
# 1. Reality-twin scans of the four example parts: 8 poses of the sphere cap each, at the
#    planner's four exposures (250, 1000, 4000, 16000 µs), every scan its own twin setup
#    (128 scans, ~16 min with 2 workers on a 2-core machine; resumable).
# 2. 3DSCP-Net at CPU size trained on poses 0-6 of every part, validated on pose 7 of every part
#    (a whole pose held out: the exposures of one pose are not independent samples),
#    barycentres relative to each scan's mean (a part's CAD origin is arbitrary); ~15 min.
# 3. The unseen-pose test set the RESULTS table uses: 4 other poses of the Stair, Cylinder and
#    Car (48 scans), and `vpp evaluate` of the new model on it.
# 4. The setup spread of the planner's --learned-objective setups: ρ fitted on the test set, κ on
#    two datasets whose scans share one setup per part (vpp dataset --one-setup, 96 scans,
#    ~13 min), with the probability map of step 2 kept (vpp calibrate --keep-map).
# 5. The correlation of a face's latent between two exposures of one pose in one setup: a
#    --one-setup dataset at six exposures one stop apart (500-16000 µs, seed 3, 72 scans, ~11 min
#    with 2 workers), fitted with ρ and κ kept (vpp calibrate --keep-map --keep-spread).
# 6. The inter-reflection-aware model, vpp/data/models/scpnet_cpu_ir.pt: the scans of steps 1 and 3
#    given what the nominal scanner with inter-reflection decodes (vpp dataset --terms adds it to
#    finished scans, ~4 min), 3DSCP-Net trained on the 54 features and that decoding (--group 6
#    --decode simulated, its decision threshold chosen on the validation scans; ~7 min), and its
#    evaluation on the test set beside the simulation with inter-reflection.
set -euo pipefail
cd "$(dirname "$0")/.."
WORK=${1:-shipped-model}
[ -x .venv/bin/vpp ] || bash scripts/setup.sh
VPP=.venv/bin/vpp
EX=vpp/data/examples
$VPP dataset $EX/pocket/part.step $EX/stair/part.step $EX/cylinder/part.step $EX/car/part.step \
    --out "$WORK/train" --poses 8 --scale 0.25 --edge-length 1.0 --workers 2 --seed 1
train=() val=()
for p in pocket stair cylinder car; do
    train+=("$WORK"/train/$p/scan_00[0-6]_*.npz)
    val+=("$WORK"/train/$p/scan_007_*.npz)
done
$VPP train "${train[@]}" --val "${val[@]}" --out "$WORK/scpnet_cpu.pt" --m 8 --depth 4 --voxel-size 0.6 \
    --lr 1e-3 --batch 4 --epochs 30 --patience 8 --seed 0 --centre-points
$VPP dataset $EX/stair/part.step $EX/cylinder/part.step $EX/car/part.step \
    --out "$WORK/test" --poses 4 --scale 0.25 --edge-length 1.0 --workers 2 --seed 0
$VPP evaluate "$WORK/test" --model "$WORK/scpnet_cpu.pt" --out "$WORK/evaluate.json"
for s in 1 2; do
    $VPP dataset $EX/stair/part.step $EX/cylinder/part.step $EX/car/part.step \
        --out "$WORK/one$s" --poses 4 --scale 0.25 --edge-length 1.0 --workers 2 --seed $s --one-setup
done
$VPP calibrate "$WORK/test" --model "$WORK/scpnet_cpu.pt" --keep-map --one-setup "$WORK/one1" "$WORK/one2" \
    --out "$WORK/scpnet_cpu.pt"
$VPP dataset $EX/stair/part.step $EX/cylinder/part.step $EX/car/part.step \
    --out "$WORK/one7" --poses 4 --scale 0.25 --edge-length 1.0 --workers 2 --seed 3 --one-setup \
    --exposures 500 1000 2000 4000 8000 16000
$VPP calibrate --model "$WORK/scpnet_cpu.pt" --keep-map --keep-spread --one-setup "$WORK/one7" \
    --out "$WORK/scpnet_cpu.pt"
IR=benchmarks/parts/flange/terms_interreflection.json
$VPP dataset $EX/pocket/part.step $EX/stair/part.step $EX/cylinder/part.step $EX/car/part.step \
    --out "$WORK/train" --poses 8 --scale 0.25 --edge-length 1.0 --workers 2 --seed 1 --terms $IR
$VPP dataset $EX/stair/part.step $EX/cylinder/part.step $EX/car/part.step \
    --out "$WORK/test" --poses 4 --scale 0.25 --edge-length 1.0 --workers 2 --seed 0 --terms $IR
$VPP train "${train[@]}" --val "${val[@]}" --out "$WORK/scpnet_cpu_ir.pt" --m 8 --depth 4 --voxel-size 0.6 \
    --lr 1e-3 --batch 4 --epochs 30 --patience 8 --seed 0 --centre-points --group 6 --decode simulated \
    --calibrate-threshold
$VPP evaluate "$WORK/test" --model "$WORK/scpnet_cpu_ir.pt" --out "$WORK/evaluate_ir.json"
