#!/usr/bin/env bash
# The main job on the built-in default, on a fresh machine with no weights and
# no GPU (README command one, via `make demo`): the whole pipeline on two
# tasks, and the three-way decomposition of a closed-loop failure on the same
# episodes: the exact-dynamics critic (true dynamics, true state), the learned
# critic on privileged state (learned dynamics, true state: the
# perfect-perception control) and the learned critic on the weight-free
# visual default `thumbnail` (learned dynamics, visual latents; not a
# pretrained encoder). Stages: expert gate, a rendered expert + random
# collection (LeRobot v3), two latent caches, two small predictors, the
# visual predictor's plannable range, action identification and prediction
# error against the untrained control, closed loop at subgoal L = 5 for the
# three critics and L = 20 for the state critic, one video per critic,
# summaries with distance curves, paired tests and one index.html.
# Every stage resumes: rerunning after an interruption continues.
set -euo pipefail
out=${1:-out/demo}
bin=target/release/plannable
tasks=${DEMO_TASKS:-reach,drawer-close}
mkdir -p "$out"
start=$(date +%s)
stage() { echo "== $1 ($(( $(date +%s) - start )) s)"; }

stage "1/10 doctor"
$bin doctor

stage "2/10 expert gate on $tasks"
$bin gate --tasks "$tasks" --episodes 10 --out "$out/gate.json"

stage "3/10 collect expert + random episodes per task (rendered 256x256)"
$bin collect --tasks "$tasks" --mode expert,random --episodes "${DEMO_EPISODES:-10}" \
  --random-episodes "${DEMO_RANDOM_EPISODES:-6}" --seed-base 0 --out "$out/dataset"

stage "4/10 encode: the visual default thumbnail (not pretrained) and privileged state"
$bin encode --encoder thumbnail --dataset "$out/dataset" --out "$out/latents-thumbnail"
$bin encode --encoder state --dataset "$out/dataset" --out "$out/latents-state"

stage "5/10 train a small predictor on each (width 128, 2 blocks, H_train 5)"
for latent in thumbnail state; do
  $bin train --latents "$out/latents-$latent" --out "$out/predictor-$latent" --width 128 \
    --depth 2 --heads 4 --epochs "${DEMO_EPOCHS:-10}" --resume
done

stage "6/10 offline diagnostics of the thumbnail predictor against the untrained control: range, identify, probe"
for diagnostic in range identify probe; do
  $bin "$diagnostic" --checkpoint "trained=$out/predictor-thumbnail" --checkpoint random-init \
    --cache "$out/latents-thumbnail" --out "$out/$diagnostic"
done

plan=(--tasks "$tasks" --target subgoal --candidates 100 --elites 10 --iterations 3 --horizon 5
  --episodes "${DEMO_PLAN_EPISODES:-3}" --jobs 2 --video-episodes 1)
stage "7/10 closed loop on the same episodes, subgoal L=5, CEM 100x5x3: exact, learned state, learned thumbnail"
$bin plan sim "${plan[@]}" --lookahead 5 --video "$out/watch/exact" --out "$out/plan/exact-L5.jsonl"
for latent in state thumbnail; do
  $bin plan model --checkpoint "$out/predictor-$latent" "${plan[@]}" --lookahead 5 \
    --video "$out/watch/$latent" --out "$out/plan/$latent-L5.jsonl"
done
stage "8/10 closed loop on the same episodes, the learned state critic at subgoal L=20"
$bin plan model --checkpoint "$out/predictor-state" "${plan[@]}" --lookahead 20 \
  --video "$out/watch/state-L20" --out "$out/plan/state-L20.jsonl"

stage "9/10 summaries, distance curves and paired comparisons"
$bin summary "$out"/plan/{exact-L5,state-L5,thumbnail-L5,state-L20}.jsonl --plot \
  --out "$out/plan/summary"
for latent in state thumbnail; do
  $bin compare "$out/plan/exact-L5.jsonl" "$out/plan/$latent-L5.jsonl" \
    --out "$out/plan/compare-exact-vs-$latent.json"
done
$bin compare "$out/plan/state-L5.jsonl" "$out/plan/state-L20.jsonl" \
  --out "$out/plan/compare-state-L5-vs-L20.json"

stage "10/10 index.html"
$bin report "$out" --title "plannable demo: exact vs learned state vs learned thumbnail (not pretrained), $tasks"

echo "demo finished in $(( $(date +%s) - start )) s; open $out/index.html"
