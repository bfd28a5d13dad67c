"""What a cache key hashes: the project modules a stage imports, found with ast, and nothing else."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path
from types import SimpleNamespace

import pytest
from toy.harness import ROOT, TESTS_DIR, last_run

from workflow import sources
from workflow.cli import main
from workflow.registry import REGISTRY_ENV
from workflow.sources import SourceIndex


def _tree(root: Path, files: dict[str, str]) -> None:
    for rel, text in files.items():
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_text(textwrap.dedent(text))


@pytest.fixture
def importable(tmp_path, monkeypatch):
    """A folder on sys.path whose packages are project modules; forgets them afterwards."""
    root = tmp_path / "proj"
    root.mkdir()
    monkeypatch.syspath_prepend(str(root))
    monkeypatch.setattr(sources, "PROJECT_ROOT", root)
    yield root
    for name, mod in list(sys.modules.items()):
        if str(getattr(mod, "__file__", None) or "").startswith(str(root)):
            del sys.modules[name]


def test_walk_follows_relative_function_level_and_submodule_imports_only(importable):
    _tree(importable, {
        "pkg/__init__.py": "",
        "pkg/sub/__init__.py": "from .helper import VALUE\n",
        "pkg/sub/helper.py": "VALUE = 1\n",
        "pkg/stage.py": """
            from typing import TYPE_CHECKING
            import json
            from . import mod_as_name
            from .sub import VALUE
            from pkg.attrs import CONSTANT
            from pkg.starred import *
            if TYPE_CHECKING:
                from pkg import typing_only
            else:
                from pkg import runtime_else
            def run():
                from ..outside import nothing  # beyond the top-level package: skipped
                import pkg.lazy
            """,
        "pkg/mod_as_name.py": "",
        "pkg/starred/__init__.py": "__all__ = ['named']\n",
        "pkg/starred/named.py": "",
        "pkg/starred/unnamed.py": "",
        "pkg/attrs.py": "CONSTANT = 2\n",
        "pkg/typing_only.py": "",
        "pkg/runtime_else.py": "",
        "pkg/lazy.py": "from pkg.deeper import x\n",
        "pkg/deeper.py": "x = 0\n",
        "pkg/unrelated.py": "",
    })
    got = set(SourceIndex().closure("pkg.stage"))
    assert got == {"pkg", "pkg.stage", "pkg.mod_as_name", "pkg.sub", "pkg.sub.helper", "pkg.attrs",
                   "pkg.runtime_else", "pkg.lazy", "pkg.deeper", "pkg.starred", "pkg.starred.named"}
    # `from pkg.attrs import CONSTANT` is an attribute: pkg.attrs counts, no pkg.attrs.CONSTANT module
    assert "pkg.typing_only" not in got and "pkg.unrelated" not in got


def test_star_import_follows_every_literal_form_of_all_and_else_every_submodule(importable):
    _tree(importable, {
        "ann/__init__.py": "__all__: list[str] = ['a']\n", "ann/a.py": "", "ann/b.py": "",
        "aug/__init__.py": "__all__ = []\n__all__ += ['a']\n__all__.extend(['b'])\n__all__.append('c')\n",
        "aug/a.py": "", "aug/b.py": "", "aug/c.py": "", "aug/d.py": "",
        "built/__init__.py": "__all__ = [n for n in ('a',)]\n", "built/a.py": "", "built/sub/__init__.py": "",
        "stars.py": "from ann import *\nfrom aug import *\nfrom built import *\n",
    })
    assert set(SourceIndex().closure("stars")) == {"stars", "ann", "ann.a", "aug", "aug.a", "aug.b", "aug.c",
                                                   "built", "built.a", "built.sub"}


def test_a_stage_in_a_module_run_with_python_m_is_named_and_walked_as_that_module(importable):
    """`python -m pkg.run` runs the module as `__main__`: the stage takes its importable name, so its
    relative imports resolve; run by path it has none, which is one line naming the fix."""
    _tree(importable, {
        "runpkg/__init__.py": "", "runpkg/helper.py": "K = 3\n",
        "runpkg/run.py": """
            from dataclasses import dataclass
            from pathlib import Path
            from workflow.stage import Stage
            from workflow.sources import SourceIndex
            from .helper import K
            @dataclass
            class P:
                x: int = 1
            def run(ctx, inputs, p):
                return {"k": K}
            st = Stage("s", P, run, packages=())
            print(st.module, sorted(SourceIndex(Path(__file__).resolve().parent.parent).closure(st.module)))
            """,
    })
    env = dict(os.environ, PYTHONPATH=f"{importable}{os.pathsep}{ROOT}")
    r = subprocess.run([sys.executable, "-m", "runpkg.run"], cwd=importable, env=env, capture_output=True, text=True)
    assert r.stdout.split("\n")[0] == "runpkg.run ['runpkg', 'runpkg.helper', 'runpkg.run']", r.stderr[-2000:]
    (importable / "script.py").write_text((importable / "runpkg/run.py").read_text().replace(".helper", "runpkg.helper"))
    r = subprocess.run([sys.executable, "script.py"], cwd=importable, env=env, capture_output=True, text=True)
    assert r.stderr.splitlines()[-1] == ("ValueError: stage 's' is declared in a script run by path; declare "
                                         "stages in an importable module (run it as `python -m package.module`, "
                                         "or import the stage from one)")


def test_a_package_linked_under_the_root_from_outside_is_a_project_module_keyed_where_linked(importable, tmp_path):
    _tree(tmp_path / "shared", {"common/__init__.py": "", "common/physics.py": "G = 9.81\n"})
    _tree(importable, {"lnk/__init__.py": "", "lnk/stage.py": "from lnk.common.physics import G\n"})
    (importable / "lnk/common").symlink_to(tmp_path / "shared/common")
    stage = SimpleNamespace(name="s", module="lnk.stage", extra_sources=())
    before = SourceIndex().stage_files(stage)
    (tmp_path / "shared/common/physics.py").write_text("G = 1.62\n")
    assert set(before) == {"lnk/__init__.py", "lnk/stage.py", "lnk/common/__init__.py", "lnk/common/physics.py"}
    assert SourceIndex().stage_files(stage) != before


def test_the_engine_and_third_party_modules_are_not_hashed(importable):
    _tree(importable, {"mystage.py": "import json\nimport numpy\nimport workflow.graph\nfrom workflow.stage import Stage\n"})
    assert set(SourceIndex().closure("mystage")) == {"mystage"}


@pytest.fixture
def chain(tmp_path, monkeypatch, importable):
    """A copy of tests/toy/chain as the project package `chaintoy`, its pipeline registered."""
    shutil.copytree(TESTS_DIR / "toy" / "chain", importable / "chaintoy", ignore=shutil.ignore_patterns("__pycache__"))
    monkeypatch.setenv(REGISTRY_ENV, os.environ.get(REGISTRY_ENV, "") + ",chaintoy.registry")
    cfg = tmp_path / "chain.toml"
    cfg.write_text('pipeline = "chaintoy.pipeline:build"\n')
    store = tmp_path / "store"
    return importable / "chaintoy", [str(cfg), "--store", str(store)], store


def _forget(package: str) -> None:
    """Drop an edited package's modules, as a new `workflow` process would start without them."""
    for name in [n for n in sys.modules if n == package or n.startswith(package + ".")]:
        del sys.modules[name]


def _status(args, capsys) -> dict[str, str]:
    capsys.readouterr()
    assert main(["status", *args]) == 0
    return {line.split()[1]: line for line in capsys.readouterr().out.splitlines() if line.startswith("  ")}


def test_editing_a_module_two_imports_away_misses_the_stage_and_descendants(chain, capsys):
    """`status` after an edit forgets the loaded modules first, as a new `workflow` process starts
    without them: in this process the key describes the code it executed, which is the old text."""
    pkg, args, store = chain
    assert main(["run", *args]) == 0
    first = {n: r["key"] for n, r in last_run(store)["nodes"].items()}
    assert store.joinpath("objects", first["total"][:2], first["total"], "summary.json").exists()

    (pkg / "unrelated.py").write_text('NOTE = "edited"\n')
    status = _status(args, capsys)
    assert all(status[n].split()[0] == "hit" for n in ("source", "scale", "total"))
    assert main(["run", *args]) == 0
    assert {n: r["key"] for n, r in last_run(store)["nodes"].items()} == first  # no key changed

    (pkg / "deep.py").write_text('"""Two imports away from the scale stage."""\n\nFACTOR = 4\n')
    _forget("chaintoy")
    status = _status(args, capsys)
    assert status["source"].split()[0] == "hit"
    assert status["scale"].split()[0] == "pending" and "sources changed: chaintoy/deep.py" in status["scale"]
    assert status["total"].split()[0] == "pending" and "input scaled changed" in status["total"]
    _forget("chaintoy")
    assert main(["run", *args]) == 0
    nodes = last_run(store)["nodes"]
    assert {n: r["state"] for n, r in nodes.items()} == {"source": "hit", "scale": "computed", "total": "computed"}
    total = json.loads(store.joinpath("objects", nodes["total"]["key"][:2], nodes["total"]["key"],
                                      "summary.json").read_text())
    assert total["total"] == 4 * (1 + 2 + 3)  # the edited code ran: a stale hit would say 18


def _rerun_computes_the_edit(args, store, failed_key: str) -> dict:
    """A new run (the modules imported afresh) computes `scale` with deep.py's FACTOR = 4 under a new
    key; returns its nodes."""
    _forget("chaintoy")
    assert main(["run", *args]) == 0
    nodes = last_run(store)["nodes"]
    assert nodes["scale"]["key"] != failed_key
    assert json.loads(store.joinpath("objects", nodes["scale"]["key"][:2], nodes["scale"]["key"],
                                     "summary.json").read_text())["total"] == 4 * (1 + 2 + 3)
    return nodes


def test_code_edited_during_a_run_is_never_filed_under_the_key_of_the_code_it_replaced(chain, capsys):
    """A dynamic pipeline declares nodes late: a module edited after the run imported it keeps the
    key of the code that runs, and the node fails in a line naming the file instead of publishing;
    the next run computes it with the edited code."""
    from chaintoy.scale import ScaleParams, scale_stage
    from chaintoy.source import SourceParams, source_stage

    from artifacts.store import Store
    from workflow.graph import Graph, StageFailed

    pkg, args, store = chain
    g = Graph(Store(store))
    src = g.node(source_stage, SourceParams(), label="source")
    g.result(src)
    (pkg / "deep.py").write_text("FACTOR = 4\n")            # edited while the run goes on
    scale = g.node(scale_stage, ScaleParams(), label="scale", inputs={"source": src})
    with pytest.raises(StageFailed) as failed:
        g.result(scale)
    assert "chaintoy/deep.py changed on disk after this run made the key of scale" in failed.value.message
    assert not Store(store).has(scale.key)
    nodes = _rerun_computes_the_edit(args, store, scale.key)
    assert nodes["source"]["state"] == "hit"


def test_a_module_edited_after_its_import_keys_the_code_that_runs_not_the_file(chain, capsys):
    """The CLI imports a pipeline's stages before it makes the graph: an edit in between is not the
    code this process runs, so the key hashes the text Python executed and the node fails on the
    disk check instead of filing the old code's result under the new code's key."""
    from chaintoy.scale import ScaleParams, scale_stage
    from chaintoy.source import SourceParams, source_stage

    from artifacts.manifest import sha256_text
    from artifacts.store import Store
    from workflow.graph import Graph, StageFailed

    pkg, args, store = chain
    executed = (pkg / "deep.py").read_text()
    (pkg / "deep.py").write_text("FACTOR = 4\n")            # edited after the import, before the graph
    g = Graph(Store(store))
    src = g.node(source_stage, SourceParams(), label="source")
    scale = g.node(scale_stage, ScaleParams(), label="scale", inputs={"source": src})
    assert scale.source_files["chaintoy/deep.py"] == sha256_text(executed)
    with pytest.raises(StageFailed) as failed:
        g.result(scale)
    assert "chaintoy/deep.py changed on disk after this run made the key of scale" in failed.value.message
    assert not Store(store).has(scale.key)
    _rerun_computes_the_edit(args, store, scale.key)


_DATA_STAGE = """
    from dataclasses import dataclass
    from workflow.stage import Stage
    @dataclass
    class P:
        pass
    def run(ctx, inputs, p):
        return {}
    data_stage = Stage("data_reader", P, run, extra_sources=("data",), packages=())
    """


def test_a_file_added_to_an_extra_sources_dir_after_the_key_fails_the_node(importable, tmp_path):
    """The disk check walks the declared dirs again: a file that was not there when the key was made
    is not in the key, so the result must not be filed under it."""
    from artifacts.store import Store
    from workflow.graph import Graph, StageFailed

    _tree(importable, {"datastage.py": _DATA_STAGE, "data/a.csv": "1\n"})
    from datastage import data_stage

    store = Store(tmp_path / "store")
    store.prepare()
    g = Graph(store)
    node = g.node(data_stage)
    assert set(node.source_files) == {"datastage.py", "data/a.csv"}
    (importable / "data/sub").mkdir()
    (importable / "data/sub/b.csv").write_text("2\n")
    with pytest.raises(StageFailed) as failed:
        g.result(node)
    assert "data/sub/b.csv changed on disk after this run made the key of data_reader" in failed.value.message
    assert not store.has(node.key)


def test_an_extra_sources_dir_follows_a_linked_sub_dir_once_through_a_cycle(importable):
    _tree(importable, {"linker.py": "", "assets/real/mesh.obj": "v 0 0 0\n", "data/top.txt": "x\n"})
    (importable / "data/meshes").symlink_to(importable / "assets/real")
    (importable / "data/loop").symlink_to(importable / "data")      # a cycle: walked once
    stage = SimpleNamespace(name="s", module="linker", extra_sources=("data",))
    before = SourceIndex().stage_files(stage)
    (importable / "assets/real/mesh.obj").write_text("v 1 1 1\n")
    after = SourceIndex().stage_files(stage)
    assert len(before) == 3 and before != after


def test_extra_sources_are_keyed_by_their_declared_path_so_two_checkouts_key_alike(tmp_path, monkeypatch):
    """Links are not resolved into the key (a checkout's `assets` may link to a shared data folder),
    and an absolute path, which would name this machine's folders, is refused."""
    shared = tmp_path / "shared"
    _tree(shared, {"table.csv": "same\n"})
    keyed = []
    for clone in ("clone1", "clone2"):
        root = tmp_path / clone
        _tree(root, {"st.py": "", "intree/real.csv": "r\n"})
        (root / "assets").symlink_to(shared)
        (root / "intree/linked.csv").symlink_to(root / "intree/real.csv")
        monkeypatch.syspath_prepend(str(root))
        stage = SimpleNamespace(name="s", module="st", extra_sources=("assets", "intree/linked.csv"))
        keyed.append(SourceIndex(root).stage_files(stage))
    assert keyed[0] == keyed[1] and set(keyed[0]) == {"st.py", "assets/table.csv", "intree/linked.csv"}
    with pytest.raises(ValueError, match=r"extra source '/.*shared', an absolute path"):
        SourceIndex(root).stage_files(SimpleNamespace(name="s", module="st", extra_sources=(str(shared),)))


def test_a_key_format_change_is_named_as_such_not_as_every_file(chain, capsys, monkeypatch):
    from workflow import keys

    _pkg, args, _store = chain
    assert main(["run", *args]) == 0
    monkeypatch.setattr(keys, "KEY_FORMAT", keys.KEY_FORMAT + 1)
    status = _status(args, capsys)
    assert f"key format changed ({keys.KEY_FORMAT - 1} -> {keys.KEY_FORMAT})" in status["source"]
    assert "sources changed" not in "".join(status.values())


def test_real_stages_hash_what_they_reach_and_not_the_other_experiment():
    """The walk reads files and imports nothing, so this needs no torch or Newton."""
    idx = SourceIndex()
    files = {m: {p.relative_to(ROOT).as_posix() for p in idx.closure(m).values()}
             for m in ("stages.unidexgrasp.evaluation", "stages.unidexgrasp.task_samples", "stages.metaworld.train")}
    assert "stages/algo/training.py" in files["stages.unidexgrasp.evaluation"]  # reached through an import
    assert {"stages/unidexgrasp/tasks.py", "sim/env.py", "sim/scene.py"} <= files["stages.unidexgrasp.task_samples"]
    assert not any(f.startswith("stages/metaworld/") for f in files["stages.unidexgrasp.evaluation"])
    assert not any(f.startswith("sim/") for f in files["stages.metaworld.train"])
    assert not any(f.startswith("workflow/") for fs in files.values() for f in fs)


def test_meta_world_keys_follow_the_benchmark_and_its_physics_not_the_grasp_simulator():
    """A metaworld, mujoco or gymnasium release changes the Meta-World stages' versions component;
    a newton or warp release does not (they run none of it)."""
    from workflow.keys import package_versions
    from stages.metaworld.goals import goals_stage
    from stages.metaworld.train import distill_stage, generalist_stage, specialist_stage

    for stage in (goals_stage, generalist_stage, specialist_stage, distill_stage):
        names = set(package_versions(stage.packages))
        assert {"metaworld", "mujoco", "gymnasium"} <= names and not {"newton", "warp-lang"} & names, stage.name


_PROBE = r"""
import builtins, importlib, importlib.util, json, os, pkgutil, sys

edges = {}
ours = {n.removesuffix(".py") for n in os.listdir(".")}  # the project's top-level names (cwd: its root)
_import = builtins.__import__


def _parents(name):
    parts = name.split(".")
    return [".".join(parts[:i]) for i in range(1, len(parts) + 1)]


def hook(name, globals=None, locals=None, fromlist=(), level=0):
    module = _import(name, globals, locals, fromlist, level)
    caller = (globals or {}).get("__name__") or ""
    if caller.partition(".")[0] in ours:
        target = importlib.util.resolve_name("." * level + name, globals.get("__package__")) if level else name
        got = set(_parents(target)) if target else set()
        got |= {f"{target}.{n}" for n in fromlist or () if f"{target}.{n}" in sys.modules}
        edges.setdefault(caller, set()).update(got)
    return module


builtins.__import__ = hook
import stages
for info in pkgutil.walk_packages(stages.__path__, "stages."):
    importlib.import_module(info.name)
from workflow.stage import Stage
stage_modules = sorted({v.module for m in list(sys.modules.values()) for v in vars(m).values() if isinstance(v, Stage)})
files = {n: getattr(m, "__file__", None) for n, m in sys.modules.items()}
print(json.dumps({"edges": {k: sorted(v) for k, v in edges.items()}, "stages": stage_modules, "files": files}))
"""


def test_hashed_modules_cover_every_project_module_a_stage_really_imports():
    """Every stage module of stages/ is imported in a fresh interpreter that records each import it
    runs; the project modules a stage's import graph reaches (not through the engine) must all be
    in the ast walk's set."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    r = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, text=True, timeout=300, env=env, cwd=ROOT)
    assert r.returncode == 0, r.stderr[-3000:]
    probe = json.loads(r.stdout.splitlines()[-1])
    edges, files = probe["edges"], probe["files"]

    def project(name: str) -> bool:
        f = files.get(name)
        return (name.partition(".")[0] != sources.ENGINE and f is not None
                and Path(f).resolve().is_relative_to(ROOT) and "site-packages" not in f)

    assert len(probe["stages"]) >= 10, probe["stages"]
    idx = SourceIndex()
    for module in probe["stages"]:
        reached, todo = set(), [module]
        while todo:
            name = todo.pop()
            if name in reached or not project(name):
                continue
            reached.add(name)
            todo += edges.get(name, [])
        hashed = set(idx.closure(module))
        assert reached <= hashed, f"{module}: imported but not hashed: {sorted(reached - hashed)}"
