#!/usr/bin/env bash
# The recipe of the shipped default checkpoint (consumers/ajna/weights/ajna_default.pt), on one CPU thread.
# Usage: bash consumers/ajna/recipe.sh OUT   (renders OUT/pile_train, OUT/pile_heldout, OUT/frag_ood, trains OUT/run;
#        AJNA_TASKS=1 also renders OUT/task_{gap,forest,dodge} for ajna apply; AJNA_RENDER_ONLY=1 stops before training)
# The shipped file is OUT/run/model.pt copied to consumers/ajna/weights/ajna_default.pt (its log.csv beside it).
set -euo pipefail
OUT=${1:?usage: recipe.sh OUT}
RES='camera.resolution=[160,120]'
SPIN='camera.orbit.degrees_per_second={uniform=[20.0,120.0]}'
LEAN='outputs.normals=false'
worldgen render scenespecs/pile.toml --out "$OUT/pile_train" --workers 1 --set "$RES" --set "$SPIN" --set "$LEAN" \
    --set dataset.scenes=96 --set dataset.frames=8
worldgen render scenespecs/pile.toml --out "$OUT/pile_heldout" --workers 1 --set "$RES" --set "$SPIN" --set "$LEAN" \
    --set dataset.scenes=6 --set dataset.frames=8 --set dataset.seed=9001
worldgen render scenespecs/fragmentation.toml --out "$OUT/frag_ood" --workers 1 --set "$RES" --set "$LEAN" \
    --set dataset.scenes=6 --set outputs.flow_fw=true --set outputs.boundary=true
# Task scenes of the applications (ajna apply), small and held out from training:
if [ "${AJNA_TASKS:-0}" = 1 ]; then
  for t in gap forest dodge; do
    worldgen render scenespecs/$t.toml --out "$OUT/task_$t" --workers 1 --set "$RES" --set outputs.flow_fw=true \
        --set outputs.instance=true --set outputs.depth=true --set dataset.scenes=6
  done
fi
if [ "${AJNA_RENDER_ONLY:-0}" = 1 ]; then exit 0; fi
OMP_NUM_THREADS=1 ajna train "$OUT/pile_train" --out "$OUT/run" --val "$OUT/pile_heldout" --model ajna-s \
    --crop 96,64 --epochs 8 --lr 1e-3 --lr-drop-epoch 7 --batch-size 8 --threads 1 --seed 0
