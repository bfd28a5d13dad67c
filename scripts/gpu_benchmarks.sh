#!/usr/bin/env bash
# The GPU benchmark pass, one device call: card, env throughput (state, point cloud, SensorCamera),
# the algorithm benchmark, and a PPO learning probe. Each step has its own time limit and log, so a
# failing step leaves the others' numbers. Usage: bash scripts/gpu_benchmarks.sh OUT_DIR
set -u
out=${1:?usage: gpu_benchmarks.sh OUT_DIR}
mkdir -p "$out"
step() {  # step NAME SECONDS CMD...: run CMD with a time limit, log to OUT/NAME.txt, report its status
  local name=$1 limit=$2; shift 2
  local t0=$SECONDS
  timeout "$limit" "$@" > "$out/$name.txt" 2>&1
  echo "$name: rc $? in $((SECONDS - t0)) s" | tee -a "$out/steps.txt"
  grep -v "linesearch\|warn_overflow" "$out/$name.txt" | tail -n 12
}
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv > "$out/card.txt" 2>&1
cat "$out/card.txt"
step sim_state 240 python3 -m sim.bench --worlds 1024 4096 16384 --steps 100
step sim_cloud 150 python3 -m sim.bench --worlds 1024 4096 --steps 30 --point-cloud --camera
step algo 120 python3 scripts/bench_algo.py --devices cuda --worlds 16384 --iterations 5
step probe 200 python3 scripts/probe_grasp_ppo.py --device cuda --worlds 4096 --iterations 120 --every 10 \
  --hidden 1024 1024 512 512
