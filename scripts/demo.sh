#!/usr/bin/env bash
# The main job on the built-in default, on a fresh machine with no weights and
# no GPU (README command one, via `make demo`). At this stage of the project:
# the expert gate, a small rendered expert + random collection on two tasks
# (a LeRobot v3 dataset), its latent cache with the built-in `pixels`
# encoder, a small predictor trained on it, and a short exact-dynamics
# planning comparison (subgoals L = 5
# against the goal) with its summary, figure and paired test.
set -euo pipefail
out=${1:-out/demo}
bin=target/release/plannable
tasks=${DEMO_TASKS:-reach,door-open}
mkdir -p "$out"
start=$(date +%s)

echo "== 1/7 doctor"
$bin doctor

echo "== 2/7 expert gate on $tasks"
$bin gate --tasks "$tasks" --episodes 10 --out "$out/gate.json"

echo "== 3/7 collect 4 expert + 2 random episodes per task (rendered 256x256)"
$bin collect --tasks "$tasks" --mode expert,random --episodes "${DEMO_EPISODES:-4}" \
  --random-episodes "${DEMO_RANDOM_EPISODES:-2}" --seed-base 0 --out "$out/dataset"

echo "== 4/7 encode with the built-in pixels encoder (2x4x4 tokens)"
$bin encode --encoder pixels --dataset "$out/dataset" --out "$out/latents-pixels" --tokens 2x4x4

echo "== 5/7 train a small predictor on the pixels latents (width 64, 2 blocks, H_train 5)"
$bin train --latents "$out/latents-pixels" --out "$out/predictor-pixels" --width 64 --depth 2 --heads 2 --epochs "${DEMO_EPOCHS:-10}"

echo "== 6/7 exact-dynamics planning: subgoal L=5 vs goal, CEM 50x5x2, 2 episodes per task"
budget=(--candidates 50 --elites 5 --iterations 2 --horizon 5 --episodes "${DEMO_PLAN_EPISODES:-2}")
$bin plan --critic sim --tasks "$tasks" --target subgoal --lookahead 5 "${budget[@]}" --out "$out/plan/sim-subgoal-L5.jsonl"
$bin plan --critic sim --tasks "$tasks" --target goal-image "${budget[@]}" --out "$out/plan/sim-goal.jsonl"

echo "== 7/7 summary, figure and paired comparison"
$bin summary "$out/plan/sim-subgoal-L5.jsonl" "$out/plan/sim-goal.jsonl" --plot --out "$out/plan/summary"
$bin compare "$out/plan/sim-goal.jsonl" "$out/plan/sim-subgoal-L5.jsonl" --out "$out/plan/compare-goal-vs-L5.json"

echo "demo finished in $(( $(date +%s) - start )) s; outputs in $out/"
