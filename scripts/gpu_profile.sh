#!/usr/bin/env bash
# Part 2 of issue 24, first pass: where end-to-end PPO training time goes at 16384 worlds, and what
# substeps 2 and njmax 512 change, one device call. Usage: bash scripts/gpu_profile.sh OUT_DIR
set -u
out=${1:?usage: gpu_profile.sh OUT_DIR}
mkdir -p "$out"
if compgen -G ".whl/*.whl" > /dev/null; then
  pip install -q --no-deps --upgrade --target /tmp/site .whl/*.whl 2>&1 | grep -v "WARNING: Running pip as"
fi
export WARP_CACHE_PATH=/tmp/warp-cache
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader | tee "$out/card.txt"
step() {  # step NAME SECONDS CMD...: run CMD with a time limit, log to OUT/NAME.txt
  local name=$1 limit=$2; shift 2
  local t0=$SECONDS
  timeout "$limit" "$@" 2>&1 | grep --line-buffered -v "^Module\|^Warp\|linesearch\|overflow" > "$out/$name.txt"
  echo "$name: rc ${PIPESTATUS[0]} in $((SECONDS - t0)) s" | tee -a "$out/steps.txt"
  tail -n 6 "$out/$name.txt"
}
step sim_state 100 python3 -m sim.bench --worlds 16384 --steps 100 --peer mjwarp
step train_base 150 python3 scripts/bench_training.py --worlds 16384 --iterations 6 --objects 1 8
step train_njmax512 70 python3 scripts/bench_training.py --worlds 16384 --iterations 6 --objects 8 --njmax 512
step sim_collide_once 60 python3 -m sim.bench --worlds 16384 --steps 100 --collide-once
