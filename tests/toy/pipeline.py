"""Small real stages for the workflow tests.

Every stage appends a line `<label> <key> <pid> <what>` to the file named by $TOY_EXEC_LOG when
its code runs: the tests count executions through that file, across processes.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, field

from workflow.stage import Stage

def _trace(ctx, what: str = "run") -> None:
    path = os.environ.get("TOY_EXEC_LOG")
    name = ctx.label if ctx.partition is None else f"{ctx.label}[{ctx.partition}]"
    if path:
        with open(path, "a") as f:
            f.write(f"{name} {ctx.key} {os.getpid()} {what}\n")


@dataclass
class SourceParams:
    n: int = 4
    """How many numbers."""
    offset: int = 1
    """Added to each number."""
    sleep_s: float = 0.0
    """Pause (s), so concurrent runs overlap."""


def run_source(ctx, inputs, p: SourceParams) -> dict:
    _trace(ctx)
    time.sleep(p.sleep_s)
    numbers = [i + p.offset for i in range(p.n)]
    (ctx.out_dir / "numbers.json").write_text(json.dumps(numbers))
    return {"total": sum(numbers)}


source_stage = Stage("toy_source", SourceParams, run_source)


@dataclass
class PowerParams:
    power: int = 2
    """Exponent applied to each number, plus the partition index."""


def run_power(ctx, inputs, p: PowerParams) -> dict:
    _trace(ctx)
    k = int(ctx.partition)
    values = [(v + k) ** p.power for v in inputs["source"].json("numbers.json")]
    (ctx.out_dir / "values.json").write_text(json.dumps(values))
    return {"total": sum(values), "partition": k}


power_stage = Stage("toy_power", PowerParams, run_power)


@dataclass
class MergeParams:
    scale: float = 1.0
    """Multiplies the merged total."""
    fail_with: str = ""
    """If set, the stage raises ValueError with this message."""


def _check(p: MergeParams) -> None:
    if p.fail_with:
        raise ValueError(p.fail_with)


def run_merge(ctx, inputs, p: MergeParams) -> dict:
    _trace(ctx)
    _check(p)
    totals = sorted(a.summary["total"] for a in inputs["parts"])
    return {"value": p.scale * sum(totals), "parts": len(totals)}


merge_stage = Stage("toy_merge", MergeParams, run_merge)


@dataclass
class TrainParams:
    steps: int = 10
    """Gradient steps fitting w to the source total."""
    lr: float = 0.3
    """Step size."""
    sleep_s: float = 0.0
    """Pause per step (s), so a test can kill the stage mid-run."""


def run_train(ctx, inputs, p: TrainParams) -> dict:
    """Least-squares fit of one weight by gradient descent, checkpointed every step."""
    import torch

    target = torch.tensor(float(inputs["source"].summary["total"]))
    w, start = torch.zeros(()), 0
    if (ck := ctx.checkpoint.load()) is not None:
        start, state = ck
        w = state["w"]
    for step in range(start, p.steps):
        _trace(ctx, f"step {step}")
        loss = (w - target) ** 2
        w = w - p.lr * 2 * (w - target)
        ctx.metrics.log({"iteration": step, "env_steps": 10 * (step + 1), "loss/fit": float(loss)})
        ctx.checkpoint.save(step + 1, {"w": w})
        time.sleep(p.sleep_s)
    torch.save({"w": w}, ctx.out_dir / "weights.pt")
    return {"w": float(w), "resumed_from": start}


train_stage = Stage("toy_train", TrainParams, run_train)


@dataclass
class RefineParams:
    target: float = 100.0
    """The value refinement moves towards."""
    gain: float = 0.5
    """Fraction of the remaining gap closed per iteration."""
    tolerance: float = 1.0
    """Saturated when the remaining gap is below this."""


def run_refine(ctx, inputs, p: RefineParams) -> dict:
    _trace(ctx)
    value = inputs["previous"].summary["value"]
    value += p.gain * (p.target - value)
    return {"value": value, "saturated": abs(p.target - value) < p.tolerance}


refine_stage = Stage("toy_refine", RefineParams, run_refine)


@dataclass
class ToyConfig:
    source: SourceParams = field(default_factory=SourceParams)
    """The source numbers."""
    power: PowerParams = field(default_factory=PowerParams)
    """The per-partition stage."""
    merge: MergeParams = field(default_factory=MergeParams)
    """The fan-in."""
    train: TrainParams = field(default_factory=TrainParams)
    """The resumable training stage."""
    refine: RefineParams = field(default_factory=RefineParams)
    """The iterated block."""
    partitions: int = 3
    """Fan-out width."""
    max_iterations: int = 3
    """Most refine iterations (fewer when one reports saturation)."""
    with_train: bool = True
    """Declare the train node."""


def build(cfg: ToyConfig, g) -> None:
    src = g.node(source_stage, cfg.source, label="source")
    parts = [g.node(power_stage, cfg.power, label="power", partition=k, inputs={"source": src})
             for k in range(cfg.partitions)]
    prev = g.node(merge_stage, cfg.merge, label="merge", inputs={"parts": parts})
    if cfg.with_train:
        g.node(train_stage, cfg.train, label="train", inputs={"source": src})
    for i in range(cfg.max_iterations):
        prev = g.node(refine_stage, cfg.refine, label=f"iter{i}.refine", inputs={"previous": prev})
        if g.result(prev)["saturated"]:
            break


def compare_row(nodes: list) -> dict[str, str] | None:
    """`workflow compare`'s row of a toy config: the merge value and the last refine value."""
    done = {n.label: n.summary for n in nodes if n.summary is not None}
    refines = [label for label in done if label.endswith(".refine")]
    if "merge" not in done or not refines:
        return None
    return {"merge": f"{done['merge']['value']:g}", "refined": f"{done[refines[-1]]['value']:g}"}
