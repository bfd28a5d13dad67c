#!/usr/bin/env bash
# Run (or resume) a pipeline preset on the GPU machine for at most LIMIT_S seconds, then bring back
# what it did. Usage, from the checkout on the GPU machine (after ../shared/gpu's install):
#   bash scripts/gpu_pipeline.sh PRESET OUT_DIR [LIMIT_S [--set KEY=VALUE ...]]
# scripts/prepare_gpu_session.sh makes everything the first call there carries, and prints the calls.
#
# The store is /tmp/dexforge-stores/PRESET, outside the checkout: a path carried in one device call is
# removed in the next call that does not carry it. A fresh machine's store is seeded from
# .gpu_cache/resume.tgz (`workflow pack` of a store: the upstream built on the CPU, or what an earlier
# call brought back); later calls on the same warm machine resume it and carry nothing. The seeds are
# read from .gpu_cache/ when this call carries it, else from /tmp/gpu_cache/, where the bundle's first
# call keeps a copy (`cp -r .gpu_cache /tmp/gpu_cache`: the second call has no room left to carry them).
#
# OUT_DIR gets (the device hands back at most 8 files, none more than 2 folders down):
# - light.tgz: manifests, run records, summaries, metrics, the report. `tar -xzf FILES_AT/light.tgz
#   -C DIR`, then scripts/stage_times.py DIR and scripts/training_curves.py DIR read it.
# - resume.tgz (under 15 MiB): the store less artifacts over 8 MiB. Put it at .gpu_cache/resume.tgz to
#   go on from there on the next machine. A machine can be taken back mid-call, and then nothing of
#   that call comes back: when machines are scarce keep LIMIT_S to a few minutes, so each call brings
#   its progress back.
# - warp_cache.tgz (under 15 MiB): Warp's kernel binaries (/tmp/warp-cache). A fresh machine spent
#   about 190 s more than a warm one on the same stages, mostly compiling; a carried
#   .gpu_cache/warp_cache.tgz (this file, or scripts/precompile_cuda_kernels.py's) seeds the cache.
# - card.txt, run.log.gz, rc.txt, status.txt.
#
# The GPU bundle lacks manifold3d (the pipeline imports it) and coacd; their wheels in a carried .whl/
# (at this machine's versions, so the dataset's cache key matches) are installed first.
set -u
if compgen -G ".whl/*.whl" > /dev/null; then
  pip install -q --no-deps --upgrade --target /tmp/site .whl/*.whl 2>&1 | grep -v "WARNING: Running pip as"
fi
usage="usage: gpu_pipeline.sh PRESET OUT_DIR [LIMIT_S [--set KEY=VALUE ...]]"
preset=${1:?$usage}
out=${2:?$usage}
limit=${3:-540}
shift $(($# < 3 ? $# : 3))
seeds=.gpu_cache
[ -d "$seeds" ] || seeds=/tmp/gpu_cache
export WARP_CACHE_PATH=/tmp/warp-cache
if [ ! -d "$WARP_CACHE_PATH" ] && [ -f "$seeds/warp_cache.tgz" ]; then
  mkdir -p "$WARP_CACHE_PATH" && tar -xzf "$seeds/warp_cache.tgz" -C "$WARP_CACHE_PATH" \
    && echo "warp kernel cache seeded from $seeds/warp_cache.tgz"
fi
store=/tmp/dexforge-stores/$preset
if [ ! -d "$store" ]; then
  mkdir -p "$store"
  if [ -f "$seeds/resume.tgz" ]; then
    tar -xzf "$seeds/resume.tgz" -C "$store" && echo "working store $store seeded from $seeds/resume.tgz"
  fi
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
drop_if_over_15mib() {   # the device hands back files of at most 16 MiB
  if [ "$(stat -c %s "$1")" -gt $((15 * 1024 * 1024)) ]; then
    echo "$(basename "$1") is $(du -h "$1" | cut -f1): over 15 MiB, not brought back"; rm "$1"
  fi
}
python3 -m workflow.cli pack --store "$store" "$out/resume.tgz" && drop_if_over_15mib "$out/resume.tgz"
if [ -d "$WARP_CACHE_PATH" ]; then
  (cd "$WARP_CACHE_PATH" && find . \( -name '*.cubin' -o -name '*.ptx' -o -name '*.meta' \) \
    | tar -czf "$out/warp_cache.tgz" -T -)
  drop_if_over_15mib "$out/warp_cache.tgz"
fi
cat "$out/rc.txt"
tail -n 40 "$out/status.txt"
python3 scripts/stage_times.py "$store"
