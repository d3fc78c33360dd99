#!/usr/bin/env bash
# The main job on the built-in default, on a fresh machine with no weights and
# no GPU (README command one, via `make demo`): the whole pipeline on two
# tasks with the weight-free `pixels` encoder (not a pretrained encoder):
# expert gate, a rendered expert + random collection (LeRobot v3), its latent
# cache, a small predictor, its plannable range, action identification and
# prediction error against the untrained control, a short closed-loop comparison (subgoals L = 5 against the goal
# image) with the learned world model and with the exact-dynamics reference,
# summaries, paired tests and one index.html linking every table and figure.
# Every stage resumes: rerunning after an interruption continues.
set -euo pipefail
out=${1:-out/demo}
bin=target/release/plannable
tasks=${DEMO_TASKS:-reach,door-open}
mkdir -p "$out"
start=$(date +%s)
stage() { echo "== $1 ($(( $(date +%s) - start )) s)"; }

stage "1/9 doctor"
$bin doctor

stage "2/9 expert gate on $tasks"
$bin gate --tasks "$tasks" --episodes 10 --out "$out/gate.json"

stage "3/9 collect expert + random episodes per task (rendered 256x256)"
$bin collect --tasks "$tasks" --mode expert,random --episodes "${DEMO_EPISODES:-10}" \
  --random-episodes "${DEMO_RANDOM_EPISODES:-6}" --seed-base 0 --out "$out/dataset"

stage "4/9 encode with the built-in pixels encoder (pooled)"
$bin encode --encoder pixels --dataset "$out/dataset" --out "$out/latents-pixels" --tokens pooled

stage "5/9 train a small predictor (width 128, 2 blocks, H_train 5)"
$bin train --latents "$out/latents-pixels" --out "$out/predictor-pixels" --width 128 --depth 2 \
  --heads 4 --epochs "${DEMO_EPOCHS:-10}" --resume

stage "6/9 offline diagnostics, the trained predictor against the untrained control: range, identify, probe"
for diagnostic in range identify probe; do
  $bin "$diagnostic" --checkpoint "trained=$out/predictor-pixels" --checkpoint random-init \
    --cache "$out/latents-pixels" --out "$out/$diagnostic"
done

plan_budget=(--candidates 100 --elites 10 --iterations 3 --horizon 5 --episodes "${DEMO_PLAN_EPISODES:-3}")
for critic in model sim; do
  stage "7/9 closed loop, ${critic} critic: subgoal L=5 vs goal image, CEM 100x5x3"
  critic_args=(--critic "$critic")
  if [ "$critic" = model ]; then critic_args+=(--checkpoint "$out/predictor-pixels"); fi
  $bin plan "${critic_args[@]}" --tasks "$tasks" --target subgoal --lookahead 5 "${plan_budget[@]}" \
    --out "$out/plan-$critic/subgoal-L5.jsonl"
  $bin plan "${critic_args[@]}" --tasks "$tasks" --target goal-image "${plan_budget[@]}" \
    --out "$out/plan-$critic/goal-image.jsonl"
done

stage "8/9 summaries, figures and paired comparisons"
for critic in model sim; do
  $bin summary "$out/plan-$critic/subgoal-L5.jsonl" "$out/plan-$critic/goal-image.jsonl" --plot \
    --out "$out/plan-$critic/summary"
  $bin compare "$out/plan-$critic/goal-image.jsonl" "$out/plan-$critic/subgoal-L5.jsonl" \
    --out "$out/plan-$critic/compare-goal-vs-L5.json"
done
$bin summary "$out/plan-model/subgoal-L5.jsonl" "$out/plan-sim/subgoal-L5.jsonl" --plot \
  --out "$out/model-vs-sim"

stage "9/9 index.html"
$bin report "$out" --title "plannable demo: pixels encoder (not pretrained), $tasks"

echo "demo finished in $(( $(date +%s) - start )) s; open $out/index.html"
