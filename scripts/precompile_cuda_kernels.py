"""Compile the pipeline's Warp kernels for a CUDA architecture on a machine without a GPU.

    python scripts/precompile_cuda_kernels.py [--arch 90] [--out .gpu_cache/warp_cache.tgz]

A fresh GPU machine spends minutes of device time compiling Warp and MuJoCo-Warp kernels. This runs
the smoke DAG here on the CPU (which loads every Warp module the pipeline uses), compiles each loaded
module ahead of time for the architecture (sm_90: H100 and H200) with Warp's own NVRTC, and packs
the binaries and their metadata as a kernel cache that scripts/gpu_pipeline.sh seeds a fresh
machine with. A module whose source differs on the GPU run (a kernel specialised on a model size the
smoke DAG does not have) gets another hash there and is compiled as before, so a stale cache costs
nothing but its transfer.
"""

from __future__ import annotations

import argparse
import os
import shutil
import tarfile
import tempfile
import time
from pathlib import Path


def pack_cuda_binaries(cache: Path, arch: int, out: Path) -> int:
    """Pack the sm_<arch> binaries and the metadata under `cache` (Warp's versioned kernel cache
    directory) as `out`, as <version>/<module>/<file>: what loading needs, not the sources. Returns
    how many files it packed."""
    files = [p for p in cache.rglob("*") if p.suffix == ".meta" or p.name.endswith(f".sm{arch}.cubin")]
    out.parent.mkdir(parents=True, exist_ok=True)
    partial = out.with_name(out.name + ".partial")   # a run killed mid-pack leaves no cache that looks whole
    with tarfile.open(partial, "w:gz") as tar:
        for p in files:
            tar.add(p, arcname=str(p.relative_to(cache.parent)))
    partial.replace(out)
    return len(files)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--arch", type=int, default=90, help="CUDA compute capability x10 (90: H100/H200)")
    ap.add_argument("--out", type=Path, default=Path(".gpu_cache/warp_cache.tgz"))
    args = ap.parse_args(argv)

    work = Path(tempfile.mkdtemp(prefix="dexforge-kernels-"))
    os.environ["WARP_CACHE_PATH"] = str(work / "cache")   # before Warp is imported: a cache of only this run
    import warp as wp
    import warp._src.context as warp_context
    from workflow import cli

    t0 = time.perf_counter()
    if cli.main(["run", "smoke", "--store", str(work / "store")]) not in (0, None):
        raise SystemExit("the smoke DAG failed; fix it before precompiling its kernels")
    loaded = [m for m in warp_context.user_modules.values() if m.execs]
    t1 = time.perf_counter()
    for module in loaded:
        wp.compile_aot_module(module, arch=args.arch, use_ptx=False)
    t2 = time.perf_counter()

    n = pack_cuda_binaries(Path(wp.config.kernel_cache_dir), args.arch, args.out)
    print(f"| step | seconds |\n|---|---|\n| smoke DAG on the CPU | {t1 - t0:.0f} |\n"
          f"| compile {len(loaded)} modules for sm_{args.arch} | {t2 - t1:.0f} |\n\n"
          f"{args.out}: {args.out.stat().st_size / 2**20:.1f} MiB, {n} files")
    shutil.rmtree(work)


if __name__ == "__main__":
    main()
