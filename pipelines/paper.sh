#!/usr/bin/env bash
# The paper's experiment at the paper's scale, with the four verbs: record the paper cohort's
# train (814), val (102) and bench (60) splits, build the 81,400 / 10,200-sample dataset, train
# FutureRay with the paper's settings, run the closed-loop bench under each forecaster and each
# simulator seed of [bench] seeds, and replay-eval over every seed. Every setting comes from pipelines/paper.toml (or --config); see
# docs/paper_scale.md. Outputs: ROOT/{runs,datasets,models,reports}/NAME; wall times per step
# in ROOT/runs/NAME/wall_times.tsv.
#
#   bash pipelines/paper.sh [--config TOML] [--executor local|ray] [--ray-address ADDR]
#        [--workers N] [--root DIR] [--scenes A:B] [--robot go1|go2|base] [--epochs N]
#        [--steps LIST] [--dry-run]
#
# --steps runs only the named steps, comma-separated from record, dataset, train, bench, eval
# (default: all five, in that order), so a run that stopped resumes where it stopped; the wall
# times of the steps run are appended to wall_times.tsv (a full run starts it afresh).
# --scenes A:B records only that index range of every split (a smoke check; the sample counts
# are then not the paper's); --dry-run prints the commands without running them.
set -euo pipefail
cd "$(dirname "$0")/.."

FRTOOLS=${FRTOOLS:-.venv/bin/frtools}
PYTHON=${PYTHON:-.venv/bin/python}
CONFIG=pipelines/paper.toml
DRY=0
STEPS=record,dataset,train,bench,eval
SCENES="" EXECUTOR="" RAY_ADDRESS="" WORKERS="" ROOT="" ROBOT="" EPOCHS=""

while [ $# -gt 0 ]; do
  case "$1" in
    --config) CONFIG=$2; shift 2 ;;
    --executor) EXECUTOR=$2; shift 2 ;;
    --ray-address) RAY_ADDRESS=$2; shift 2 ;;
    --workers) WORKERS=$2; shift 2 ;;
    --root) ROOT=$2; shift 2 ;;
    --scenes) SCENES=$2; shift 2 ;;
    --robot) ROBOT=$2; shift 2 ;;
    --epochs) EPOCHS=$2; shift 2 ;;
    --steps) STEPS=$2; shift 2 ;;
    --dry-run) DRY=1; shift ;;
    -h|--help) sed -n '2,18p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
    *) echo "paper.sh: unknown option $1 (see --help)" >&2; exit 2 ;;
  esac
done

for name in ${STEPS//,/ }; do
  case "$name" in
    record|dataset|train|bench|eval) ;;
    *) echo "paper.sh: --steps: unknown step '$name' (record, dataset, train, bench, eval)" >&2
       exit 2 ;;
  esac
done
# wanted STEP: whether --steps names it.
wanted() { case ",$STEPS," in *",$1,"*) return 0 ;; *) return 1 ;; esac; }

# cfg KEY.PATH: one value of the config (lists space-separated, booleans as true/false).
cfg() {
  "$PYTHON" - "$CONFIG" "$1" <<'PY'
import sys, tomllib
value = tomllib.load(open(sys.argv[1], "rb"))
for part in sys.argv[2].split("."):
    value = value[part]
if isinstance(value, bool):
    value = str(value).lower()
elif isinstance(value, list):
    value = " ".join(map(str, value))
print(value)
PY
}

COHORT=$(cfg run.cohort)
NAME=$(cfg run.name)
SEED=$(cfg run.seed)
ROBOT=${ROBOT:-$(cfg run.robot)}
ROOT=${ROOT:-$(cfg run.root)}
EXECUTOR=${EXECUTOR:-$(cfg executor.kind)}
WORKERS=${WORKERS:-$(cfg executor.workers)}
RAY_ADDRESS=${RAY_ADDRESS:-$(cfg executor.ray_address)}
EPOCHS=${EPOCHS:-$(cfg train.epochs)}
RUNS=$ROOT/runs/$NAME DATA=$ROOT/datasets/$NAME MODELS=$ROOT/models/$NAME
REPORTS=$ROOT/reports/$NAME
TIMES=$RUNS/wall_times.tsv  # not under REPORTS: replay-eval replaces that folder

EXEC_OPTS=(--executor "$EXECUTOR" --workers "$WORKERS")
[ -n "$RAY_ADDRESS" ] && EXEC_OPTS+=(--ray-address "$RAY_ADDRESS")
SCENE_OPTS=()
[ -n "$SCENES" ] && SCENE_OPTS=(--scenes "$SCENES")
PERTURB=()
[ "$(cfg record.perturb)" = true ] && PERTURB=(--perturb)
PERCEPTION=()
[ "$(cfg build_dataset.perception)" = true ] && PERCEPTION=(--perception)

# Bold step headers on a terminal; plain text in a pipe or a log file (and with NO_COLOR).
if [ -t 1 ] && [ -z "${NO_COLOR:-}" ]; then BOLD=$'\033[1m' PLAIN=$'\033[0m'; else BOLD='' PLAIN=''; fi
step() { printf '\n%s== %s%s\n' "$BOLD" "$*" "$PLAIN"; }
# run STEP CMD...: print the command, run it (unless --dry-run), append its wall time.
run() {
  local name=$1; shift
  printf '+ %s\n' "$*"
  [ "$DRY" = 1 ] && return 0
  local t0 ms
  t0=$(date +%s%N)
  "$@"
  ms=$(( ($(date +%s%N) - t0) / 1000000 ))
  printf '%s\t%d.%03d\t%s\n' "$name" $((ms / 1000)) $((ms % 1000)) "$*" >> "$TIMES"
}

if [ "$DRY" = 0 ]; then
  mkdir -p "$RUNS"
  if [ "$STEPS" = record,dataset,train,bench,eval ] || [ ! -s "$TIMES" ]; then
    printf 'step\twall_s\tcommand\n' > "$TIMES"
  fi
fi

if wanted record; then
step "1/5 record the $COHORT cohort's training and validation scenes ($ROBOT, $EXECUTOR x $WORKERS)"
for split in $(cfg record.splits); do
  run "record-$split" "$FRTOOLS" record --cohort "$COHORT" --split "$split" \
    --out "$RUNS/$split" --robot "$ROBOT" --controller "$(cfg record.controller)" \
    --forecaster "$(cfg record.forecaster)" "${PERTURB[@]}" "${SCENE_OPTS[@]}" \
    "${EXEC_OPTS[@]}" --seed "$SEED"
done
fi

if wanted dataset; then
step "2/5 build the Parquet sample tables ($(cfg build_dataset.samples_per_log) anchors per log)"
run build-dataset "$FRTOOLS" build-dataset --train "$RUNS/train" --val "$RUNS/val" \
  --out "$DATA" --samples-per-log "$(cfg build_dataset.samples_per_log)" "${PERCEPTION[@]}" \
  "${EXEC_OPTS[@]}" --seed "$SEED"
if [ "$DRY" = 0 ] && [ -z "$SCENES" ]; then
  "$PYTHON" - "$DATA/dataset.json" "$(cfg build_dataset.expected_samples.train)" \
    "$(cfg build_dataset.expected_samples.val)" <<'PY'
import json, sys
splits = json.load(open(sys.argv[1]))["splits"]
for name, want in zip(("train", "val"), map(int, sys.argv[2:4])):
    got = splits[name]["labels"]["samples"]
    note = "as in the paper" if got == want else f"the paper has {want}"
    print(f"{name}: {got} samples ({note})")
PY
fi
fi

if wanted train; then
step "3/5 train FutureRay (Adam $(cfg train.lr), batch $(cfg train.batch_size), $EPOCHS epochs at most, patience $(cfg train.patience))"
run train "$FRTOOLS" train "$DATA" --out "$MODELS" --config "$(cfg train.config)" \
  --epochs "$EPOCHS" --patience "$(cfg train.patience)" --batch-size "$(cfg train.batch_size)" \
  --lr "$(cfg train.lr)" --device "$(cfg train.device)" --seed "$SEED"
fi

BENCH_SEEDS=$(cfg bench.seeds)
if wanted bench; then
step "4/5 closed-loop bench runs: the same $(cfg bench.split) scenes under each forecaster, simulator seeds ${BENCH_SEEDS// /, }"
# One folder per simulator seed (the log names are the same for every seed); replay-eval reads
# each log's seed from its metadata and reports every seed and their pool.
for bench_seed in $BENCH_SEEDS; do
  for forecaster in $(cfg bench.forecasters); do
    model_opt=()
    [ "$forecaster" = futureray ] && model_opt=(--model "$MODELS/best.pt")
    run "bench-$forecaster-seed$bench_seed" "$FRTOOLS" record --cohort "$COHORT" \
      --split "$(cfg bench.split)" --out "$RUNS/bench/seed$bench_seed" --robot "$ROBOT" \
      --controller "$(cfg bench.controller)" --forecaster "$forecaster" "${model_opt[@]}" \
      "${SCENE_OPTS[@]}" "${EXEC_OPTS[@]}" --seed "$bench_seed"
  done
done
fi

if wanted eval; then
step "5/5 replay-eval: Tables I and II per seed and pooled, the forecast figures, the paired bootstrap"
FORECASTERS=$(cfg replay_eval.forecasters)
run replay-eval "$FRTOOLS" replay-eval "$RUNS/bench" --out "$REPORTS" \
  --model "$MODELS/best.pt" --forecasters "${FORECASTERS// /,}" \
  --reference "$(cfg replay_eval.reference)" --bootstrap "$(cfg replay_eval.bootstrap)" \
  --workers "$WORKERS" --seed "$SEED"
fi

[ "$DRY" = 1 ] && exit 0
step "wall time per step ($EXECUTOR x $WORKERS workers; reruns of a step added up)"
"$PYTHON" - "$TIMES" <<'PY'
import csv, sys
rows = list(csv.DictReader(open(sys.argv[1]), delimiter="\t"))
groups: dict[str, float] = {}
for row in rows:  # the twelve bench runs as one line, each step's reruns added up
    name = "bench" if row["step"].startswith("bench-") else row["step"]
    groups[name] = groups.get(name, 0.0) + float(row["wall_s"])
for name, seconds in groups.items():
    print(f"  {name:<14} {seconds:8.1f} s")
total = sum(groups.values())
print(f"  {'total':<14} {total:8.1f} s ({total / 60:.1f} min)")
PY
cat <<MSG

Paper-scale run finished. Outputs:
  logs      $RUNS/{train,val}/*.mcap, $RUNS/bench/seed{${BENCH_SEEDS// /,}}/*.mcap
  dataset   $DATA/
  model     $MODELS/best.pt, best.onnx
  report    $REPORTS/report.md   (wall times per step: $TIMES)
MSG
