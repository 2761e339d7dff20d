#!/usr/bin/env bash
# Issue 16's synthetic study in chunks: one MLflow experiment (rawslam-study-v2) with resume, so a chunk that a
# session ends in the middle of is finished by the next run of the same chunk (finished seeds are skipped), and
# an export of every finished run into the repository after each chunk (nothing lives only in mlflow.db). Each
# chunk first imports that export into mlflow.db (`report import`), so a new machine continues where it ended.
#
#   bash scripts/study_v2.sh CHUNK [extra overrides]   # run one chunk, then export (also every
#                                                       # STUDY_EXPORT_EVERY s while it runs, default 900, 0: off)
#   bash scripts/study_v2.sh export                     # export only
#   STUDY_EXPERIMENT=x STUDY_OUT=/tmp/x.csv bash scripts/study_v2.sh CHUNK debug=smoke   # a dry pass elsewhere
#
# Chunks (300 frames, seeds 0-2, the calibrated presets; 150 frames for the stressors, as the issue allows):
#   standard                the four headline methods on synthetic/standard
#   ldr:<preset>            the ablation's 7 LDR configurations on sunlit_window | dark_candles | high_contrast
#   hdr:<preset>            the ablation's 7 HDR configurations on one hard preset
#   preset:<preset>         both: the 14 configurations in one multirun, so the launcher's two 1-thread workers
#                           stay busy to the end (7 jobs leave the last one alone, the other core idle)
#   gt_mapping              the gt_mapping sweep (7 configurations x 4 presets, GT poses)
#   stressors               the stressor sweep on high_contrast, baseline_ldr and ours_hdr
#   basin                   diagnose basin --grid full on high_contrast, 10 trials per offset size, two settings at
#                           a time (one thread each); each setting is recorded when it ends, and resume skips it
#   all                     every chunk above, in this order, each with resume (what a new session reruns)
#
# STUDY_CODE_VERSION enters config_hash (records/hashing.code_version): it stays the commit the study started at
# while the commits after it change no result (speed, launch, records only), so resume keeps matching. A commit
# that changes what is computed must start a new study (a new experiment and version), never mix into this one.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
PY=${PY:-$ROOT/.venv/bin/python}
export PYTHONPATH=$ROOT${PYTHONPATH:+:$PYTHONPATH}  # this checkout's code, also from a worktree beside the install
WORK=${STUDY_DIR:-$ROOT/study_v2}          # run dirs and mlflow.db (git-ignored); the export is the record
EXPERIMENT=${STUDY_EXPERIMENT:-rawslam-study-v2}
export RAWSLAM_CODE_VERSION=${STUDY_CODE_VERSION:-59cadccae2a0238bc6a35d2ecf597c9b4f27accf}
OUT=${STUDY_OUT:-$ROOT/reports/results/synthetic_study.csv}
LDR=baseline_ldr,ablation_ldr_log,ablation_ldr_reinhard,ablation_ldr_reinhard_log,ablation_ldr_reinhard_log_nossim,ablation_ldr_weight_reinhard_log_nossim,ours_ldr
HDR=vanilla_hdr,hdr_module,ablation_hdr_reinhard,ablation_hdr_reinhard_log,ablation_hdr_weight_reinhard_log,ablation_hdr_reinhard_log_ssim,ours_hdr
mkdir -p "$WORK"
cd "$WORK"
chunk=${1:?usage: study_v2.sh CHUNK|all|export [overrides]}
shift || true
if [ "$chunk" = all ]; then  # each chunk skips its finished seeds and exports, so a cut-off run loses only the seeds in progress
  for c in standard preset:high_contrast preset:sunlit_window preset:dark_candles gt_mapping stressors basin; do
    echo "study_v2.sh all: chunk $c ($(date -u +%FT%TZ))"
    bash "$ROOT/scripts/study_v2.sh" "$c" "$@"
  done
  exit 0
fi
# refused before anything starts (the import, the periodic exporter)
case "$chunk" in
  standard|ldr:*|hdr:*|preset:*|gt_mapping|stressors|basin|export) ;;
  *) echo "study_v2.sh: unknown chunk '$chunk' (standard, ldr:<preset>, hdr:<preset>, preset:<preset>, gt_mapping, stressors, basin, all, export)" >&2
     exit 2 ;;
esac
# the committed export back into mlflow.db first (idempotent): on a new machine resume then skips what it holds,
# and the export below never drops a committed row
if [ -f "$OUT" ]; then "$PY" -m rawslam_exp.report import --runs "$OUT" --tracking-uri sqlite:///mlflow.db; fi
sweep() { "$PY" -m rawslam_exp -m mlflow.experiment=$EXPERIMENT "$@"; }
export_now() { "$PY" -m rawslam_exp.report export --experiment $EXPERIMENT --tracking-uri sqlite:///mlflow.db --out "$OUT"; }
# while a chunk runs, the export is also rewritten every STUDY_EXPORT_EVERY seconds (default 900; 0: off), so a
# session that ends mid-chunk has every finished run in the file (the write is atomic: report/export.py)
EVERY=${STUDY_EXPORT_EVERY:-900}
if [ "$chunk" != export ] && [ "$EVERY" -gt 0 ]; then
  # the nap runs in the background and is waited for, so the TERM of the exit trap ends it too: a foreground
  # sleep would outlive its killed loop and hold the caller's stdout/stderr open until it woke
  ( trap 'kill "$nap" 2>/dev/null; exit 0' TERM
    while :; do
      sleep "$EVERY" & nap=$!
      wait "$nap"
      export_now > /dev/null 2>&1 || echo "study_v2.sh: periodic export failed" >&2
    done ) &
  exporter=$!
  trap 'kill "$exporter" 2>/dev/null || true' EXIT
fi
case "$chunk" in
  standard) sweep +sweep=synthetic_ablation "hydra.sweeper.params.method='baseline_ldr,vanilla_hdr,ours_ldr,ours_hdr'" \
              hydra.sweeper.params.scene=synthetic/standard "$@" ;;
  ldr:*|hdr:*|preset:*)
    preset=${chunk#*:}
    case "${chunk%%:*}" in ldr) methods=$LDR ;; hdr) methods=$HDR ;; preset) methods=$LDR,$HDR ;; esac
    sweep +sweep=synthetic_ablation "hydra.sweeper.params.method='$methods'" \
      hydra.sweeper.params.scene=synthetic/$preset "$@" ;;
  gt_mapping) sweep +sweep=gt_mapping "$@" ;;
  stressors) sweep +sweep=stressors hydra.sweeper.params.scene=synthetic/high_contrast \
               "hydra.sweeper.params.method='baseline_ldr,ours_hdr'" scene.max_frames=150 "$@" ;;
  basin) "$PY" -m rawslam_exp.diagnose basin synthetic/high_contrast --grid full --trials 10 --jobs 2 \
           --experiment $EXPERIMENT --uri sqlite:///mlflow.db --out "$WORK/basin" "$@" ;;  # 10 trials: one success is 10 %
  export) ;;
esac
export_now
echo "exported to $OUT: commit it; tables: python -m rawslam_exp.report synthetic_study --runs $OUT"
