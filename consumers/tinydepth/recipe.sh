#!/usr/bin/env bash
# The recipe of TinyDepth-S's shipped default weights (consumers/tinydepth/weights/): render the WorldGen mix
# with the realistic L5, train on it with the reading curriculum, export int8, evaluate. Rerun it as is:
#   consumers/tinydepth/recipe.sh [OUT]        (default OUT = out/tinydepth_recipe; every stage resumes)
# Small on purpose (CPU, one torch thread): 128 px renders, 64 px network input, 14 epochs. Scale
# SCENES/EPOCHS/SIZE up with the environment variables below when a bigger machine is at hand. The defaults are
# the shipped weights' settings: the ZoneFit layer with full trust (kappa 100) on the 4x mix (80 pile + 3 x 20 task
# scenes, 700 pairs; ~6 min of training on one core); retrained from scratch they give the shipped float weights'
# tensors back bit for bit (README, "Shipped weights"). Other settings of README's tables, not shipped:
#   previous weights (no layer, 1x mix; not their bytes today):  ZONE_FIT=0 PILE_SCENES=20 TASK_SCENES=5 ... OUT
#   ZoneFit trusting by disagreement:     ZONE_FIT=0.15 consumers/tinydepth/recipe.sh OUT
#   gated:  ZONE_FIT=0 EPOCHS=40 LR_SCHEDULE=cosine TRUST=1.0 GATE=1 consumers/tinydepth/recipe.sh OUT
set -euo pipefail
OUT=${1:-out/tinydepth_recipe}
SIZE=${SIZE:-64}
EPOCHS=${EPOCHS:-14}
LR=${LR:-2e-3}
LR_SCHEDULE=${LR_SCHEDULE:-constant}
TRUST=${TRUST:-0.5}
GATE=${GATE:-0}  # 1: --gate (a per-pixel confidence on the correction)
READING_MIX=${READING_MIX:-1,1,1}  # curriculum weights of the exact, realistic and thesis-augmented reading
ZONE_FIT=${ZONE_FIT:-100}  # kappa of the ZoneFit output layer (model.py: zone levels follow the reading); 0: off
RUN=$OUT/${RUN:-run}
PILE_SCENES=${PILE_SCENES:-80}
TASK_SCENES=${TASK_SCENES:-20}
HELDOUT_SCENES=${HELDOUT_SCENES:-6}  # pile_heldout, fragmentation and each generator's validation split
WORKERS=${WORKERS:-2}
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
SPECS=$(cd "$(dirname "$0")/../../scenespecs" && pwd)
LEAN=(--set outputs.flow_fw=false --set outputs.flow_bw=false --set outputs.normals=false
      --set outputs.semantic=false --set outputs.rgb=true --set outputs.depth=true
      --set outputs.instance=true --set outputs.boundary=true --set dataset.frames=6)
PILE=(--set camera.resolution=[128,128] --set "sensors[0].realistic.ambient={ uniform = [0.0, 0.1] }")
render() { worldgen render "$@" --workers "$WORKERS" --quiet; }

# training mix: pile, city street level, forest and gap task scenes; held out: pile (other seeds) and
# fragmentation (a generator never trained on: the out-of-domain test)
render "$SPECS/tinydepth_pile.toml" --out "$OUT/pile" "${LEAN[@]}" "${PILE[@]}" --set dataset.scenes="$PILE_SCENES"
render "$SPECS/tinydepth_city.toml" --out "$OUT/city" "${LEAN[@]}" --set dataset.scenes="$TASK_SCENES"
render "$SPECS/tinydepth_forest.toml" --out "$OUT/forest" "${LEAN[@]}" --set dataset.scenes="$TASK_SCENES"
render "$SPECS/tinydepth_gap.toml" --out "$OUT/gap" "${LEAN[@]}" --set dataset.scenes="$TASK_SCENES"
render "$SPECS/tinydepth_pile.toml" --out "$OUT/pile_heldout" "${LEAN[@]}" "${PILE[@]}" --set dataset.seed=9001 \
    --set dataset.scenes="$HELDOUT_SCENES"
# validation splits of the other training generators (another seed): with pile_heldout, what model and
# hyper-parameter choices are made on -- never the fragmentation test set
for g in city forest gap; do
    render "$SPECS/tinydepth_$g.toml" --out "$OUT/${g}_val" "${LEAN[@]}" --set dataset.seed=9001 \
        --set dataset.scenes="$HELDOUT_SCENES"
done
render "$SPECS/tinydepth_fragmentation.toml" --out "$OUT/fragmentation" "${LEAN[@]}" --set dataset.scenes="$HELDOUT_SCENES"
[ "${RENDER_ONLY:-0}" = 1 ] && exit 0

# curriculum: each pair's L5 is the exact reading, the realistic model or the thesis augmentation (READING_MIX);
# the ZoneFit layer pins each zone's level to a reading the network agrees with, the trust term (and with GATE=1
# the confidence gate) keeps the output at the prior where the prior is right
RESUME=(); [ -f "$RUN/last.pt" ] && RESUME=(--resume)
GATED=(); [ "$GATE" = 1 ] && GATED=(--gate)
ZONED=(); [ "$ZONE_FIT" != 0 ] && ZONED=(--zone-fit "$ZONE_FIT")
tinydepth train "$OUT/pile" "$OUT/city" "$OUT/forest" "$OUT/gap" --out "$RUN" --val "$OUT/pile_heldout" \
    --model tinydepth-s --size "$SIZE" --epochs "$EPOCHS" --batch-size 8 --lr "$LR" --lr-schedule "$LR_SCHEDULE" \
    --loss l1 "${GATED[@]}" "${ZONED[@]}" --reading-mix "$READING_MIX" --trust-weight "$TRUST" --val-reading realistic --threads 1 "${RESUME[@]}"
tinydepth export "$RUN/model.pt" --data "$OUT/pile" --size "$SIZE" --out "$RUN/model_int8.pt"
# the validation splits (what choices are made on), exact and realistic reading
for v in pile_heldout city_val forest_val gap_val; do
    for reading in realistic none; do
        tinydepth eval "$OUT/$v" --checkpoint "$RUN/model.pt" --size "$SIZE" --l5-noise "$reading" \
            --json "$RUN/val_${v}_$reading.json" > /dev/null
    done
done
# issue 19's target table: both held-out sets under the exact, realistic and thesis readings, float and int8
python "$(dirname "$0")/../../bench/bench_tinydepth_targets.py" --in-domain "$OUT/pile_heldout" \
    --out-of-domain "$OUT/fragmentation" --checkpoint "$RUN/model.pt" --torchscript "$RUN/model_int8.pt" \
    --size "$SIZE" --json "$RUN/targets.json" | tee "$RUN/targets.txt"
