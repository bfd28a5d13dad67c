#!/usr/bin/env bash
# Run (or resume) a pipeline preset on the GPU machine for at most LIMIT seconds, then pack the
# light part of the store (manifests, run records, summaries, metrics, report) into OUT_DIR/light.tgz.
# Usage: bash scripts/gpu_pipeline.sh PRESET SEED_STORE OUT_DIR [LIMIT_S [--set KEY=VALUE ...]]
#
# The store it runs in is /tmp/dexforge-stores/<name of SEED_STORE>, outside the checkout: a path
# carried in one device call is removed in the next call that does not carry it, so a store inside
# the checkout loses every finished stage between calls. The first call on a machine seeds the
# working store from SEED_STORE (carry it then, e.g. the upstream built on the CPU); later calls on
# the same warm machine resume it and need not carry anything.
#
# The device hands back at most 8 files, none more than 2 folders down, so the light store travels
# as one tarball: `tar -xzf FILES_AT/light.tgz -C DIR`, then scripts/stage_times.py DIR and
# scripts/training_curves.py DIR read it.
#
# OUT_DIR/resume.tgz (`workflow pack`, under 15 MiB) holds the store less artifacts over 8 MiB; put
# it at .gpu_cache/resume.tgz to seed a fresh machine's store with it. A machine can be taken back
# mid-call, and then nothing of that call comes back: keep LIMIT_S to a few minutes per call when
# machines are scarce, so each call brings back its progress.
#
# Warp's kernel cache lives in /tmp/warp-cache and comes back as OUT_DIR/warp_cache.tgz (when under
# 15 MiB): a fresh machine spent about 190 s more than a warm one on the same stages, mostly first
# compilation. Put that file (or what scripts/precompile_cuda_kernels.py builds on the CPU) at
# .gpu_cache/warp_cache.tgz and carry .gpu_cache in the call that runs this script on a fresh machine
# to seed the cache (same Warp version; H100 and H200 are both sm_90).
#
# The GPU bundle (../shared/gpu) lacks manifold3d (the pipeline imports it) and coacd; with both
# installed at this machine's versions, the dataset's cache key matches there. Fetch their wheels
# once and carry `.whl` in the first call; this script installs them:
#   pip download manifold3d==3.5.4 coacd==1.0.14 --python-version 3.12 --only-binary=:all: --no-deps \
#       --platform manylinux_2_28_x86_64 --platform manylinux_2_17_x86_64 -d .whl
set -u
if compgen -G ".whl/*.whl" > /dev/null; then
  pip install -q --no-deps --upgrade --target /tmp/site .whl/*.whl 2>&1 | grep -v "WARNING: Running pip as"
fi
preset=${1:?usage: gpu_pipeline.sh PRESET SEED_STORE OUT_DIR [LIMIT_S [--set KEY=VALUE ...]]}
seed=${2:?seed store}
out=${3:?out dir}
limit=${4:-540}
shift $(($# < 4 ? $# : 4))
export WARP_CACHE_PATH=/tmp/warp-cache
if [ ! -d "$WARP_CACHE_PATH" ] && [ -f .gpu_cache/warp_cache.tgz ]; then
  mkdir -p "$WARP_CACHE_PATH" && tar -xzf .gpu_cache/warp_cache.tgz -C "$WARP_CACHE_PATH" \
    && echo "warp kernel cache seeded from .gpu_cache/warp_cache.tgz"
fi
store=/tmp/dexforge-stores/$(basename "$seed")
if [ ! -d "$store" ]; then
  mkdir -p "$store"
  if [ -d "$seed" ]; then cp -a "$seed"/. "$store"/; fi
  if [ -f .gpu_cache/resume.tgz ]; then tar -xzf .gpu_cache/resume.tgz -C "$store"; fi
  echo "working store $store seeded from $seed"
else
  echo "working store $store resumed"
fi
mkdir -p "$out"
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader > "$out/card.txt" 2>&1
timeout "$limit" python3 -m workflow.cli run "$preset" --store "$store" "$@" 2>&1 \
  | grep --line-buffered -v "linesearch\|overflow\|iterations limit" | gzip > "$out/run.log.gz"
echo "run rc ${PIPESTATUS[0]}" > "$out/rc.txt"
python3 -m workflow.cli status "$preset" --store "$store" "$@" > "$out/status.txt" 2>&1
(cd "$store" && find runs objects -type f -size -4M \
  \( -path 'runs/*' -o -name manifest.json -o -name summary.json -o -name metrics.mcap -o -name '*.md' \
     -o -name '*.csv' -o -name '*.png' \) | tar -czf "$out/light.tgz" -T -)
# Everything needed to resume on another machine, less artifacts over 8 MiB (task samples: cheap to
# rebuild, too big to travel); seed the next machine with it when a session ran out of device time.
python3 -m workflow.cli pack --store "$store" "$out/resume.tgz"
if [ "$(stat -c %s "$out/resume.tgz")" -gt $((15 * 1024 * 1024)) ]; then
  echo "resume.tgz is $(du -h "$out/resume.tgz" | cut -f1): over 15 MiB, not brought back"; rm "$out/resume.tgz"
fi
if [ -d "$WARP_CACHE_PATH" ]; then
  (cd "$WARP_CACHE_PATH" && find . \( -name '*.cubin' -o -name '*.ptx' -o -name '*.meta' \) \
    | tar -czf "$out/warp_cache.tgz" -T -)   # binaries and metadata: what loading needs, not the sources
  if [ "$(stat -c %s "$out/warp_cache.tgz")" -gt $((15 * 1024 * 1024)) ]; then
    echo "warp kernel cache is $(du -h "$out/warp_cache.tgz" | cut -f1) packed: over 15 MiB, not brought back"
    rm "$out/warp_cache.tgz"
  fi
fi
cat "$out/rc.txt"
tail -n 40 "$out/status.txt"
python3 scripts/stage_times.py "$store"
