"""Naming a trained policy on the command line, and finding what it was trained with.

A policy is named by a key prefix (`workflow ls` lists them) or by `CONFIG:LABEL`
(`small:vision_gigsl1.distill`: that node of the config's pipeline, resolved from the cache like
`workflow status`). What it was trained with (its task samples, rest poses, geometry features and
the autoencoder behind them) is found through the store's lineage: the input keys its manifest
records.
"""

from __future__ import annotations

import dataclasses
import json
import typing
from dataclasses import dataclass
from typing import Any

from artifacts.store import Store
from workflow.config import from_dict
from workflow.keys import canonical_json

POLICY_FILES = ("policy.pt", "policy.json")
"""What makes an artifact a policy (stages.algo.actor_critic.save_policy writes both)."""


class PolicyError(ValueError):
    """A policy that cannot be named or used; the message names it and the fix."""


@dataclass
class PolicyRef:
    """A policy artifact in a store."""

    key: str
    manifest: dict
    config: dict
    """Its policy.json: the ActorCriticConfig as a dict."""

    @property
    def vision(self) -> bool:
        """True when the actor reads point clouds through a backbone."""
        return self.config.get("backbone") is not None

    @property
    def kind(self) -> str:
        return "vision" if self.vision else "state"

    @property
    def name(self) -> str:
        """Its node name: `label` or `label[partition]`."""
        m = self.manifest
        label = str(m.get("label") or m.get("stage"))
        return label if m.get("partition") is None else f"{label}[{m['partition']}]"

    def describe(self) -> str:
        return f"{self.key[:12]} ({self.kind} policy {self.name})"


def _config_node_key(store: Store, spec: str) -> str:
    """The key of node LABEL of config CONFIG (`spec` = "CONFIG:LABEL"), from the cache only."""
    from workflow.config import load_config
    from workflow.runner import cached_nodes

    config, label = spec.rsplit(":", 1)
    nodes, _ = cached_nodes(load_config(config), store)
    node = next((n for n in nodes if n.name == label), None)
    if node is None:
        policies = sorted({n.name for n in nodes if n.stage.name in ("state_ppo", "specialist", "distill")})
        raise PolicyError(f"config {config} has no node {label!r} (among the nodes its cached results declare); "
                          f"policy nodes: {', '.join(policies) or '(none yet)'}")
    if node.state != "hit":
        raise PolicyError(f"{spec}: node {node.name} of config {config} is not computed in store {store.root}; "
                          f"train it first: workflow run {config} --until {node.name}")
    return node.key


def resolve_policy(store: Store, spec: str) -> PolicyRef:
    """The policy named by a key prefix or by "CONFIG:LABEL"; PolicyError (one line) if it is not one."""
    key = _config_node_key(store, spec) if ":" in spec else store.resolve(spec)
    art = store.open(key)
    m = art.manifest
    if not all(f in m.get("files", {}) for f in POLICY_FILES):
        raise PolicyError(f"artifact {key[:12]} ({m.get('stage')} {m.get('label', '')}) is not a policy: it has no "
                          f"{' / '.join(POLICY_FILES)}; name a state_ppo, specialist or distill artifact "
                          f"(`workflow ls` lists them) or CONFIG:LABEL")
    return PolicyRef(key, m, art.json("policy.json"))


def upstream(store: Store, manifest: dict, *names: str) -> dict | None:
    """The manifest reached from `manifest` through input `names[0]`, then `names[1]`, ...; None
    where an input is not recorded or its artifact is not in the store."""
    for name in names:
        key = manifest.get("inputs", {}).get(name)
        if not isinstance(key, str) or not store.has(key):
            return None
        manifest = store.manifest(key)
    return manifest


def _given(cls: type, data: dict) -> dict:
    """`data` less the fields a `cls` computes itself (init=False, e.g. a hand's file digest)."""
    hints = typing.get_type_hints(cls)
    out = {}
    for f in dataclasses.fields(cls):
        if f.init and f.name in data:
            v = data[f.name]
            out[f.name] = _given(hints[f.name], v) if dataclasses.is_dataclass(hints[f.name]) and isinstance(v, dict) else v
    return out


def params_of(cls: type, manifest: dict | None, field: str | None = None) -> Any:
    """The `cls` dataclass of a manifest's params (or of its params' `field`); the defaults when the
    manifest or the field is absent. PolicyError when they no longer rebuild to what was recorded
    (a field it computes, such as a hand file's digest, came out different: the file changed)."""
    if manifest is None:
        return cls()
    data = manifest.get("params", {})
    if field is not None:
        data = data.get(field)
    if data is None:
        return cls()
    params = from_dict(cls, _given(cls, data))
    if json.loads(canonical_json(dataclasses.asdict(params))) != data:
        where = f"{manifest.get('label')}'s params" + (f" {field}" if field else "")
        raise PolicyError(f"{where} ({manifest['key'][:12]}) no longer rebuild to what was recorded: a file they "
                          f"name (a hand, a mesh folder) changed since; restore it to use this artifact's settings")
    return params
