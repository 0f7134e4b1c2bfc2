#!/usr/bin/env bash
# The whole pipeline on the small demo cohort: record -> build-dataset -> train -> closed-loop
# bench runs -> replay-eval. `make demo` runs this; every step is a plain frtools command, so this
# file doubles as a worked example. Outputs: runs/demo, datasets/demo, models/demo, reports/demo.
set -euo pipefail
cd "$(dirname "$0")/.."

FRTOOLS=${FRTOOLS:-.venv/bin/frtools}
WORKERS=${WORKERS:-2}
ROBOT=${ROBOT:-go1}   # the legged robot at the paper's 1.9 / 0.8 m/s envelope (README: robots)
SEED=${SEED:-0}
EPOCHS=${EPOCHS:-12}

# Bold step headers on a terminal; plain text in a pipe or a log file (and with NO_COLOR).
if [ -t 1 ] && [ -z "${NO_COLOR:-}" ]; then BOLD=$'\033[1m' PLAIN=$'\033[0m'; else BOLD='' PLAIN=''; fi
step() { printf '\n%s== %s%s\n' "$BOLD" "$*" "$PLAIN"; }

# The demo's outputs are regenerated from scratch each time.
rm -rf runs/demo datasets/demo models/demo reports/demo

step "1/5 record training and validation scenes ($ROBOT robot, planner + persistence with seeded perturbations)"
for split in train val; do
  "$FRTOOLS" record --cohort demo --split "$split" --out "runs/demo/$split" --robot "$ROBOT" \
    --controller planner --forecaster persistence --perturb --workers "$WORKERS" --seed "$SEED"
done

step "2/5 build the Parquet sample tables"
"$FRTOOLS" build-dataset --train runs/demo/train --val runs/demo/val --out datasets/demo \
  --workers "$WORKERS" --seed "$SEED"
"$FRTOOLS" inspect datasets/demo

step "3/5 train the FutureRay predictor ($EPOCHS epochs at most)"
"$FRTOOLS" train datasets/demo --out models/demo --epochs "$EPOCHS" --patience 4 --seed "$SEED"

step "4/5 closed-loop bench runs: the same scenes under each forecaster"
for forecaster in persistence kalman futureray; do
  model_opt=()
  [ "$forecaster" = futureray ] && model_opt=(--model models/demo/best.pt)
  "$FRTOOLS" record --cohort demo --split bench --out runs/demo/bench --robot "$ROBOT" \
    --controller planner --forecaster "$forecaster" "${model_opt[@]}" --workers "$WORKERS" \
    --seed "$SEED"
done

step "5/5 replay-eval: the paper's tables and figures from the logs"
"$FRTOOLS" replay-eval runs/demo/bench --out reports/demo --model models/demo/best.pt \
  --reference futureray --seed "$SEED"

cat <<MSG

Demo finished. Outputs:
  logs      runs/demo/{train,val,bench}/*.mcap   (open in Foxglove; frtools inspect LOG)
  dataset   datasets/demo/                       (Parquet + dataset.json; frtools inspect datasets/demo)
  model     models/demo/best.pt, best.onnx       (metrics.jsonl per epoch)
  report    reports/demo/report.md               (tables, plots, metrics.json, CSVs)
MSG
