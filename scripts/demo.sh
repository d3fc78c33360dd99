#!/usr/bin/env bash
# The main job on the built-in default, on a fresh machine with no weights and
# no GPU (README command one, via `make demo`). At this stage of the project:
# the expert gate and a small rendered expert + random collection on two
# tasks, written as a LeRobot v3 dataset.
set -euo pipefail
out=${1:-out/demo}
bin=target/release/plannable
tasks=${DEMO_TASKS:-reach,door-open}
mkdir -p "$out"
start=$(date +%s)

echo "== 1/3 doctor"
$bin doctor

echo "== 2/3 expert gate on $tasks"
$bin gate --tasks "$tasks" --episodes 10 --out "$out/gate.json"

echo "== 3/3 collect 4 expert + 2 random episodes per task (rendered 256x256)"
$bin collect --tasks "$tasks" --mode expert,random --episodes "${DEMO_EPISODES:-4}" \
  --random-episodes "${DEMO_RANDOM_EPISODES:-2}" --seed-base 0 --out "$out/dataset"

echo "demo finished in $(( $(date +%s) - start )) s; outputs in $out/"
