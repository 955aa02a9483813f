#!/usr/bin/env bash
# The recipe of the shipped default checkpoint (consumers/ajna/weights/ajna_default.pt), on one CPU thread.
# Usage: bash consumers/ajna/recipe.sh OUT
#   renders, all ray-cast at 160x120 with the textured preview (render.raycast.textures = "all"):
#     OUT/pile_train (96 scenes), OUT/{gap,forest,dodge}_train (task generators, seeds 7001-7003),
#     OUT/pile_heldout (seed 9001), OUT/frag_ood (fragmentation: a generator never trained on),
#     OUT/task_{gap,forest,dodge} (the specs' own seeds, held out from training: for ajna apply);
#   then trains OUT/run on the four training sets. AJNA_RENDER_ONLY=1 stops before training; AJNA_320=1 also
#   renders OUT/pile320_heldout and OUT/task320_{gap,forest,dodge} at 320x240.
# The shipped file is OUT/run/model.pt copied to consumers/ajna/weights/ajna_default.pt (its log.csv beside it).
# AJNA_FULL=1 also trains the candidates the shipped one was judged against (README, "The occluded-pixel target"):
#   OUT/run_full8 (this recipe with --target full from scratch), OUT/run3_{valid,full} (3 epochs from scratch) and
#   second stages at 1e-4 started from OUT/run/model.pt: OUT/run2_full, run2_full_w10 (--occluded-weight 10) and
#   run2_valid (4 epochs; valid: the control for the extra training), run2_full16 and run2_valid16 (16 epochs).
# Rendering and training are run under nice: the machine is shared. Training: a tenth of the items are static
# pairs (zero flow: the camera holds still), and model.pt's BatchNorm statistics are recomputed over the
# pooled training pairs after the last epoch (ajna/train.py).
set -euo pipefail
OUT=${1:?usage: recipe.sh OUT}
RES='camera.resolution=[160,120]'
TEX='render.raycast.textures="all"'
LEAN='outputs.normals=false'
render() { nice worldgen render "$@" --workers 1 --set "$RES" --set "$TEX" --set "$LEAN"; }
SPIN='camera.orbit.degrees_per_second={uniform=[20.0,120.0]}'
render scenespecs/pile.toml --out "$OUT/pile_train" --set "$SPIN" --set dataset.scenes=96 --set dataset.frames=8
render scenespecs/pile.toml --out "$OUT/pile_heldout" --set "$SPIN" --set dataset.scenes=6 --set dataset.frames=8 \
    --set dataset.seed=9001
render scenespecs/fragmentation.toml --out "$OUT/frag_ood" --set dataset.scenes=6 --set outputs.flow_fw=true \
    --set outputs.boundary=true
TASK=(--set outputs.flow_fw=true --set outputs.instance=true --set outputs.depth=true)
seed=7001
for t in gap forest dodge; do
  n=24; [ "$t" = dodge ] && n=8   # dodge scenes are 40 frames long
  render scenespecs/$t.toml --out "$OUT/${t}_train" "${TASK[@]}" --set dataset.scenes=$n --set dataset.seed=$seed
  render scenespecs/$t.toml --out "$OUT/task_$t" "${TASK[@]}" --set dataset.scenes=6
  seed=$((seed + 1))
done
# AJNA_320=1: the held-out evaluation sets again at the specs' own 320x240 (the network is fully convolutional)
if [ "${AJNA_320:-0}" = 1 ]; then
  render320() { nice worldgen render "$@" --workers 1 --set 'camera.resolution=[320,240]' --set "$TEX" --set "$LEAN"; }
  render320 scenespecs/pile.toml --out "$OUT/pile320_heldout" --set "$SPIN" --set dataset.scenes=6 --set dataset.frames=8 \
      --set dataset.seed=9001
  for t in gap forest dodge; do
    n=6; [ "$t" = dodge ] && n=4
    render320 scenespecs/$t.toml --out "$OUT/task320_$t" "${TASK[@]}" --set dataset.scenes=$n
  done
fi
if [ "${AJNA_RENDER_ONLY:-0}" = 1 ]; then exit 0; fi
OMP_NUM_THREADS=1 nice ajna train "$OUT/pile_train" "$OUT/gap_train" "$OUT/forest_train" "$OUT/dodge_train" \
    --out "$OUT/run" --val "$OUT/pile_heldout" --model ajna-s \
    --crop 96,64 --epochs 8 --lr 1e-3 --lr-drop-epoch 6 --batch-size 8 --threads 1 --seed 0 \
    --static-pairs 0.1 --bn-pass
if [ "${AJNA_FULL:-0}" = 1 ]; then
  DATA=("$OUT/pile_train" "$OUT/gap_train" "$OUT/forest_train" "$OUT/dodge_train")
  COMMON=(--val "$OUT/pile_heldout" --model ajna-s --crop 96,64 --batch-size 8 --threads 1 --seed 0
          --static-pairs 0.1 --bn-pass)
  train() { OMP_NUM_THREADS=1 nice ajna train "${DATA[@]}" --out "$OUT/$1" "${COMMON[@]}" "${@:2}"; }
  train run_full8 --epochs 8 --lr 1e-3 --lr-drop-epoch 6 --target full        # the recipe on the full label
  for t in valid full; do train "run3_$t" --epochs 3 --lr 1e-3 --lr-drop-epoch 2 --target $t; done
  stage2() { train "$1" --epochs "$2" --lr 1e-4 --init "$OUT/run/model.pt" "${@:3}"; }   # from the shipped run
  stage2 run2_full 4 --target full
  stage2 run2_full_w10 4 --target full --occluded-weight 10
  stage2 run2_valid 4 --target valid
  stage2 run2_full16 16 --target full
  stage2 run2_valid16 16 --target valid
fi
