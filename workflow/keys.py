"""Cache keys, and the explanation of why a key differs from the one recorded last time.

key = sha256 of the canonical JSON (sorted keys, no whitespace) of
`{key_format, stage, partition, code_version, sources_hash, params, inputs, versions}` where
`sources_hash` covers the stage's code identity (workflow/sources.py: the project modules its
module imports, plus declared extra files), `inputs` maps each input name to a key or a sorted
list of keys, and `versions` holds the releases of the packages the stage names
(`Stage.packages`), without local build tags: torch 2.13.0+cpu and 2.13.0+cu130 are one release,
so a store built on a CPU machine is reused on a GPU one where the stage's packages match (the
key never held the device either).
"""

from __future__ import annotations

import dataclasses
import functools
import json
from importlib import metadata
from typing import Any

from artifacts.manifest import canonical_json, components_key, sha256_text

KEY_FORMAT = 3
"""Version of what a key covers and how: bumped whenever the hashing changes, which changes every key
once. 1: hand-listed `Stage.sources`; 2: the modules a stage imports, found by workflow/sources.py;
3: the text a module executed, every `__all__` form, extra sources by declared path, linked folders."""
DEFAULT_PACKAGES = ("torch", "warp-lang", "newton", "mujoco-warp")
"""Packages whose release enters a stage's key unless the stage names its own."""
PHYSICS_PACKAGES = ("warp-lang", "newton", "mujoco-warp")
"""What a simulation-only stage (no torch) depends on."""


@functools.cache
def installed_version(name: str) -> str:
    """The installed version of package `name` as pip reports it ("not installed" if absent)."""
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return "not installed"


def package_versions(names: tuple[str, ...], release_only: bool = True) -> dict[str, str]:
    """{package: version} of `names`; `release_only` drops local build tags ("2.13.0+cpu" -> "2.13.0")."""
    return {n: installed_version(n).split("+")[0] if release_only else installed_version(n) for n in names}


def params_dict(params: Any) -> dict:
    return dataclasses.asdict(params)


def _not_plain(stage_name: str, e: Exception) -> TypeError:
    return TypeError(f"stage {stage_name}: params must be plain data (numbers, strings, bools, lists, dicts, "
                     f"nested dataclasses) to enter the cache key: {e}")


def _plain_params(stage, params: Any) -> dict:
    """The params as the manifest records them (tuples as lists); TypeError naming the stage otherwise."""
    try:
        return json.loads(canonical_json(params_dict(params)))
    except (TypeError, ValueError) as e:
        raise _not_plain(stage.name, e) from None


def key_components(stage, params: Any, partition: str | None, inputs: dict[str, Any],
                   source_hashes: dict[str, str]) -> dict:
    """The dict hashed into the key. `inputs` values are keys or lists of keys."""
    return {
        "key_format": KEY_FORMAT,
        "stage": stage.name,
        "partition": partition,
        "code_version": str(stage.code_version),
        "sources_hash": sha256_text(canonical_json(source_hashes)),
        "params": _plain_params(stage, params),
        "inputs": {k: sorted(v) if isinstance(v, list) else v for k, v in inputs.items()},
        "versions": package_versions(stage.packages),
    }


def cache_key(components: dict) -> str:
    """The key of `key_components(...)` (artifacts.manifest.components_key, which `verify` uses to
    recompute a key from its manifest)."""
    try:
        return components_key(components)
    except (TypeError, ValueError) as e:
        raise _not_plain(components["stage"], e) from None


def _flatten(d: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(d, dict) and d:
        out = {}
        for k, v in d.items():
            out.update(_flatten(v, f"{prefix}{k}."))
        return out
    return {prefix[:-1]: d}


def _short(v: Any) -> str:
    if isinstance(v, str) and len(v) == 64:
        return v[:10]
    if isinstance(v, list) and v and all(isinstance(x, str) and len(x) == 64 for x in v):
        return f"[{len(v)} keys]"
    return json.dumps(v)


def explain_change(old: dict, new: dict, old_files: dict | None = None,
                   new_files: dict | None = None) -> list[str]:
    """Human reasons why `new` key components differ from `old` ([] if they are equal). A change of
    key format changes every key: that alone is the reason, not the list of every file."""
    old_format, new_format = old.get("key_format", 1), new.get("key_format", 1)
    if old_format != new_format:
        return [f"key format changed ({old_format} -> {new_format}): every key is new once"]
    reasons = []
    if old.get("stage") != new.get("stage"):
        reasons.append(f"stage {old.get('stage')} -> {new.get('stage')}")
    if old.get("partition") != new.get("partition"):
        reasons.append(f"partition {old.get('partition')} -> {new.get('partition')}")
    if old.get("code_version") != new.get("code_version"):
        reasons.append(f"code_version {old.get('code_version')} -> {new.get('code_version')}")
    if old.get("sources_hash") != new.get("sources_hash"):
        if old_files is not None and new_files is not None:
            changed = sorted(f for f in set(old_files) | set(new_files) if old_files.get(f) != new_files.get(f))
            shown = ", ".join(changed[:5]) + (f" (+{len(changed) - 5} more)" if len(changed) > 5 else "")
            reasons.append(f"sources changed: {shown}")
        else:
            reasons.append("sources changed")
    op, np_ = _flatten(old.get("params", {})), _flatten(new.get("params", {}))
    for name in sorted(set(op) | set(np_)):
        if name not in op:
            reasons.append(f"param {name} added (= {_short(np_[name])})")
        elif name not in np_:
            reasons.append(f"param {name} removed")
        elif op[name] != np_[name]:
            reasons.append(f"param {name}: {_short(op[name])} -> {_short(np_[name])}")
    oi, ni = old.get("inputs", {}), new.get("inputs", {})
    for name in sorted(set(oi) | set(ni)):
        if oi.get(name) != ni.get(name):
            if name not in oi:
                reasons.append(f"input {name} added")
            elif name not in ni:
                reasons.append(f"input {name} removed")
            elif isinstance(oi[name], list) and isinstance(ni[name], list):
                gone = len(set(oi[name]) - set(ni[name]))
                reasons.append(f"input {name} changed: {gone} of {len(oi[name])} keys replaced"
                               + (f", now {len(ni[name])} keys" if len(ni[name]) != len(oi[name]) else ""))
            else:
                reasons.append(f"input {name} changed: {_short(oi[name])} -> {_short(ni[name])}")
    ov, nv = old.get("versions", {}), new.get("versions", {})
    for name in sorted(set(ov) | set(nv)):
        if ov.get(name) != nv.get(name):
            reasons.append(f"{name} {ov.get(name)} -> {nv.get(name)}")
    return reasons
