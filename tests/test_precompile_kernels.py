"""CUDA kernels compiled ahead of time on this GPU-less machine land where Warp looks for them."""

import importlib.util
import tarfile
from pathlib import Path

import warp as wp

_SCRIPT = Path(__file__).resolve().parent.parent / "scripts" / "precompile_cuda_kernels.py"


@wp.kernel
def _double(x: wp.array(dtype=float)):
    i = wp.tid()
    x[i] = 2.0 * x[i]


def _script():
    spec = importlib.util.spec_from_file_location("precompile_cuda_kernels", _SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_sm90_binaries_are_packed_at_the_path_warp_loads_them_from(tmp_path):
    module = wp.get_module(_double.__module__)
    cache = tmp_path / "cache" / wp.config.version               # Warp's layout: <cache>/<version>/<module>/
    module_dir = cache / module.get_module_identifier()
    binary = wp.compile_aot_module(module, arch=90, module_dir=module_dir, use_ptx=False)[0]
    n = _script().pack_cuda_binaries(cache, 90, tmp_path / "kernels.tgz")
    with tarfile.open(tmp_path / "kernels.tgz") as tar:
        names = set(tar.getnames())
    assert binary.name.endswith(".sm90.cubin") and binary.stat().st_size > 0
    assert str(binary.relative_to(cache.parent)) in names       # unpacked into a fresh cache root, it is found
    assert any(name.endswith(".meta") for name in names) and n == len(names)
    assert not any(name.endswith((".cu", ".cpp", ".o")) for name in names)   # binaries and metadata only
