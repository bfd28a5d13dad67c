#!/usr/bin/env bash
# Make, on this CPU machine, everything a GPU session of a preset carries, check that each device call
# fits its 64 MiB, and print the calls. Usage: bash scripts/prepare_gpu_session.sh [PRESET]   (small)
#
# - .gpu/a, .gpu/b: the warp/newton bundle (../shared/gpu/stage.sh; about 4 min the first time).
# - .whl/: manifold3d and coacd wheels for Python 3.12 at this machine's versions.
# - .gpu_cache/warp_cache.tgz: the pipeline's CUDA kernels for sm_90 (scripts/precompile_cuda_kernels.py,
#   about 7 min, beside the upstream), rebuilt when sim/ or stages/ changed after it was made.
# - .gpu_cache/resume.tgz: .gpu_store packed less its artifacts over 8 MiB (the task samples' clouds,
#   recomputed there in about 12 s). This script computes the preset's upstream into it through the task
#   samples and evaluation task sets (rest poses at `small` size: about 200 s); whatever else the store
#   holds travels too (session 6 added the `small` autoencoder and features, 85 min on this CPU).
# Each step is skipped when its output is there and current. The seeds (.gpu_cache) travel with the
# bundle's first call, which keeps a copy in /tmp/gpu_cache for gpu_pipeline.sh: the second call is full.
set -euo pipefail
cd "$(dirname "$0")/.."
preset=${1:-small}

[ -f .gpu/a/recv.sh ] && [ -f .gpu/b/install.sh ] || bash ../shared/gpu/stage.sh

if ! compgen -G ".whl/manifold3d-*.whl" > /dev/null || ! compgen -G ".whl/coacd-*.whl" > /dev/null; then
  versions=$(python3 -c "import importlib.metadata as m; print(*(f'{p}=={m.version(p)}' for p in ('manifold3d', 'coacd')))")
  python3 -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 --implementation cp \
    --platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 --platform manylinux_2_17_x86_64 \
    --platform manylinux2014_x86_64 -d .whl $versions
fi

mkdir -p .gpu_cache
newest_source=$(find sim stages -name '*.py' -newer .gpu_cache/warp_cache.tgz 2>/dev/null | head -1 || true)
precompile=""
if [ ! -f .gpu_cache/warp_cache.tgz ] || [ -n "$newest_source" ]; then
  # Both the precompile and the upstream below are single-threaded Warp CPU work: run them side by side.
  log=$(mktemp /tmp/precompile.XXXX.log)
  echo "precompiling the CUDA kernels beside the upstream (log $log)"
  python3 scripts/precompile_cuda_kernels.py --out .gpu_cache/warp_cache.tgz > "$log" 2>&1 &
  precompile=$!
fi

python3 -m workflow.cli run "$preset" --store .gpu_store --until task_samples \
  --until eval_tasks.train --until eval_tasks.test_seen --until eval_tasks.test_unseen
python3 -m workflow.cli pack --store .gpu_store .gpu_cache/resume.tgz
if [ -n "$precompile" ] && ! wait "$precompile"; then
  echo "error: the kernel precompile failed (log $log); the calls below would compile on the device" >&2
  tail -n 5 "$log" >&2
  exit 1
fi
[ -z "$precompile" ] || tail -n 6 "$log"

tree_bytes=$(git ls-files -z --cached --others --exclude-standard | du -cb --files0-from=- | tail -1 | cut -f1)
limit=$((64 * 1024 * 1024))
carry1=(.gpu/a .gpu_cache)   # what each device call carries beside the working tree
carry2=(.gpu/b .whl)
quoted() { printf '"%s", ' "$@" | sed 's/, $//'; }
for n in 1 2; do
  declare -n carry="carry$n"
  set -- "${carry[@]}"
  bytes=$(( $(du -cb "$@" | tail -1 | cut -f1) + tree_bytes ))
  echo "call $n carries $((bytes / 1024 / 1024)) MiB of $((limit / 1024 / 1024))"
  if [ "$bytes" -gt "$limit" ]; then
    echo "error: call $n is over the device's 64 MiB (carry: $*); pack less: workflow pack --max-artifact-mib" >&2
    exit 1
  fi
done
cat <<EOF

Device calls, each at once after the last (a machine idle for 30 s is given back):
  1. run(command="bash .gpu/a/recv.sh && rm -rf /tmp/gpu_cache && cp -r .gpu_cache /tmp/gpu_cache",
         carry=[$(quoted "${carry1[@]}")])
  2. run(command="bash .gpu/b/install.sh >/dev/null && . /tmp/site/env.sh && bash scripts/gpu_pipeline.sh $preset \$OUT 300",
         carry=[$(quoted "${carry2[@]}")])
  3. run(command=". /tmp/site/env.sh && bash scripts/gpu_pipeline.sh $preset \$OUT 540"), again until status shows the report.
After each: copy FILES_AT/resume.tgz to .gpu_cache/resume.tgz (a fresh machine then goes on from it),
and read FILES_AT/light.tgz with scripts/stage_times.py and scripts/training_curves.py.
EOF
