#!/usr/bin/env bash
# Run (or resume) a pipeline preset on the GPU machine for at most LIMIT seconds, then copy the
# light part of the store (manifests, run records, metrics, report, files under 2 MB) to OUT_DIR.
# Usage: bash scripts/gpu_pipeline.sh PRESET STORE OUT_DIR [LIMIT_S [--set KEY=VALUE ...]]
# The GPU bundle (../shared/gpu) lacks manifold3d (the pipeline imports it) and coacd; with both
# installed at this machine's versions, the dataset's cache key matches there and a store built
# here is reused. Fetch their wheels once and carry `.whl` in the device call; this script installs them:
#   pip download manifold3d==3.5.4 coacd==1.0.14 --python-version 3.12 --only-binary=:all: --no-deps \
#       --platform manylinux_2_28_x86_64 --platform manylinux_2_17_x86_64 -d .whl
set -u
if compgen -G ".whl/*.whl" > /dev/null; then
  pip install -q --no-deps --target /tmp/site .whl/*.whl
fi
preset=${1:?usage: gpu_pipeline.sh PRESET STORE OUT_DIR [LIMIT_S [--set KEY=VALUE ...]]}
store=${2:?store}
out=${3:?out dir}
limit=${4:-540}
shift $(($# < 4 ? $# : 4))
mkdir -p "$out"
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader > "$out/card.txt" 2>&1
timeout "$limit" python3 -m workflow.cli run "$preset" --store "$store" "$@" 2>&1 \
  | grep --line-buffered -v "linesearch\|warn_overflow\|iterations limit" > "$out/run.log"
echo "run rc ${PIPESTATUS[0]}" | tee -a "$out/run.log"
python3 -m workflow.cli status "$preset" --store "$store" "$@" > "$out/status.txt" 2>&1
(cd "$store" && find objects runs -type f -size -2M | tar -cf - -T -) | tar -xf - -C "$out"
tail -n 40 "$out/status.txt"
