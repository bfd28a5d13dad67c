"""A stage's code identity: the project modules its module imports, found with `ast`, hashed by content.

From the module that declares the stage (`Stage.module`; for a module run with `python -m`, its
importable name), every `import` and `from ... import` is followed transitively, without importing
anything:
- inside functions too (they run when the function does), but not under `if TYPE_CHECKING:`
  (that never runs);
- relative imports resolve against the importing module's package;
- `from pkg import name` counts `pkg.name` when it is a module and only `pkg` when it is an attribute;
  `from pkg import *` counts the submodules `pkg`'s `__all__` names when every update of it is a
  literal (`=`, `: list[str] =`, `+=`, `.extend`, `.append`), and every submodule of `pkg` otherwise;
- importing `a.b.c` runs `a/__init__.py` and `a/b/__init__.py`, so those count too.
Only project modules count: those whose file lies under the project root (outside any
site-packages), by the path it is imported from: a link under the root to a folder outside is the
project's, keyed by the linked path; a third-party package enters the key through its release (`Stage.packages`).
The engine's own package (`workflow`) is neither hashed nor followed: it runs stages but computes
none of their results, and a change to how keys are made bumps `keys.KEY_FORMAT` instead.
A module this process has executed is hashed as the text Python executed (an audit hook records it
at each execution; `snapshot_loaded` reads those imported before the hook, when a graph starts), so
a key is the code that runs even if the file changes before the graph hashes it; the executor's
disk check then fails the node rather than publish it. Any other file is hashed as it is on disk.
A module loaded by name at run time (`importlib.import_module("...")`) is not seen: name its file
in `Stage.extra_sources`, as for data files. Extra sources are paths relative to the root (an
absolute one is refused: it would key this machine's folders), keyed by the declared path and the
walked path below it, links not resolved (linked sub-dirs followed, each real dir once); the disk
check walks them again, so a file added to a declared dir counts as a change.
"""

from __future__ import annotations

import ast
import hashlib
import importlib.util
import os
import sys
from pathlib import Path

PROJECT_ROOT = Path(__file__).resolve().parent.parent
"""Files under this folder are the project's; their paths in the key are relative to it."""
ENGINE = __name__.partition(".")[0]
"""The engine package, left out of every stage's code identity."""
_SKIP_DIRS = {"__pycache__", ".git", ".pytest_cache"}
_SKIP_SUFFIXES = {".pyc", ".pyo"}
_THIRD_PARTY = {"site-packages", "dist-packages"}


def project_path(path: Path, root: Path) -> Path | None:
    """`path` relative to the (resolved) project `root`, or None for a file outside it or in site-packages.
    The path as imported decides first, so a link under the root to a folder outside is the project's
    and keyed where it is linked; the resolved path second, for a root reached through a link."""
    for p in (Path(os.path.abspath(path)), path.resolve()):
        if p.is_relative_to(root):
            rel = p.relative_to(root)
            return None if _THIRD_PARTY & set(rel.parts) else rel
    return None


_EXECUTED: dict[Path, str] = {}
"""{file: sha256} of each project module's text when this process last executed it (`_record_exec`)."""


def _record_exec(event: str, args: tuple) -> None:
    """Audit hook: hash a project module's file as Python executes it, so its key is the code that
    runs even if the file is edited before a graph hashes it; a re-execution (reload) overwrites."""
    if event != "exec":
        return
    try:
        file = getattr(args[0], "co_filename", "")
        if not file.endswith(".py"):
            return
        if project_path(Path(file), PROJECT_ROOT.resolve()) is not None:
            _EXECUTED[Path(file).resolve()] = hashlib.sha256(Path(file).read_bytes()).hexdigest()
    except Exception:  # an audit hook must never fail the code it watches
        pass


sys.addaudithook(_record_exec)


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


class _ImportCollector(ast.NodeVisitor):
    """`(module, names)` of every import statement that can run: `names` are a from-import's names."""

    def __init__(self) -> None:
        self.found: list[tuple[str, int, tuple[str, ...]]] = []

    def visit_If(self, node: ast.If) -> None:
        if _is_type_checking(node.test):
            for stmt in node.orelse:
                self.visit(stmt)
        else:
            self.generic_visit(node)

    def visit_Import(self, node: ast.Import) -> None:
        self.found += [(a.name, 0, ()) for a in node.names]

    def visit_ImportFrom(self, node: ast.ImportFrom) -> None:
        self.found.append((node.module or "", node.level, tuple(a.name for a in node.names)))


def _all_update(stmt: ast.stmt) -> tuple[str, ast.expr] | None:
    """(`=`, `+=` or `append`, value) when a module-level statement sets or extends `__all__`."""
    def is_all(t: ast.expr) -> bool:
        return isinstance(t, ast.Name) and t.id == "__all__"

    if isinstance(stmt, ast.Assign) and any(is_all(t) for t in stmt.targets):
        return "=", stmt.value
    if isinstance(stmt, ast.AnnAssign) and is_all(stmt.target) and stmt.value is not None:
        return "=", stmt.value
    if isinstance(stmt, ast.AugAssign) and is_all(stmt.target) and isinstance(stmt.op, ast.Add):
        return "+=", stmt.value
    call = stmt.value if isinstance(stmt, ast.Expr) else None
    if (isinstance(call, ast.Call) and isinstance(call.func, ast.Attribute) and is_all(call.func.value)
            and call.func.attr in ("extend", "append") and len(call.args) == 1 and not call.keywords):
        return ("+=" if call.func.attr == "extend" else "append"), call.args[0]
    return None


def _parents(name: str) -> list[str]:
    """`a`, `a.b`, `a.b.c` for `a.b.c`: what importing it runs."""
    parts = name.split(".")
    return [".".join(parts[:i]) for i in range(1, len(parts) + 1)]


class SourceIndex:
    """Resolves, parses and hashes each module once. A graph makes one, so the files are read as they
    are when it declares its nodes."""

    def __init__(self, root: Path | None = None):
        self.root = (root or PROJECT_ROOT).resolve()
        self._where: dict[str, tuple[Path | None, list[Path]] | None] = {}
        self._imports: dict[str, list[str]] = {}
        self._sha: dict[Path, str] = {}

    # ---- resolving names to files
    def _locate(self, name: str) -> tuple[Path | None, list[Path]] | None:
        """(file or None for a namespace package, submodule search dirs) of a project module, else None."""
        if name not in self._where:
            self._where[name] = self._find(name)
        return self._where[name]

    def _find(self, name: str) -> tuple[Path | None, list[Path]] | None:
        parent, _, last = name.rpartition(".")
        if not parent:
            if name == ENGINE:
                return None
            mod = sys.modules.get(name)
            try:
                spec = mod.__spec__ if mod is not None and mod.__spec__ else importlib.util.find_spec(name)
            except (ImportError, ValueError):
                return None
            if spec is None:
                return None
            origin = Path(spec.origin) if spec.origin and spec.has_location else None
            where = (origin, [Path(p) for p in spec.submodule_search_locations or ()])
        else:
            up = self._locate(parent)
            if up is None:
                return None
            where = None
            for d in up[1]:
                if (d / last / "__init__.py").is_file():
                    where = (d / last / "__init__.py", [d / last])
                elif (d / last).with_suffix(".py").is_file():
                    where = ((d / last).with_suffix(".py"), [])
                elif (d / last).is_dir():
                    where = (None, [d / last])
                if where:
                    break
            if where is None:
                return None
        return where if self._is_project(where) else None

    def _is_project(self, where: tuple[Path | None, list[Path]]) -> bool:
        paths = [where[0]] if where[0] is not None else where[1]
        return bool(paths) and all(project_path(p, self.root) is not None for p in paths)

    # ---- following imports
    def imports(self, name: str) -> list[str]:
        """The project modules `name` imports directly (with the packages that importing them runs)."""
        if name in self._imports:
            return self._imports[name]
        where = self._locate(name)
        out: dict[str, None] = {}
        if where is not None and where[0] is not None:
            file = where[0]
            package = name if file.name == "__init__.py" else name.rpartition(".")[0]
            collector = _ImportCollector()
            collector.visit(ast.parse(file.read_bytes(), filename=str(file)))
            for module, level, names in collector.found:
                if level:
                    parts = package.split(".") if package else []
                    if level - 1 >= len(parts):
                        continue  # beyond the top-level package: Python refuses it too
                    module = ".".join(parts[:len(parts) - level + 1] + ([module] if module else []))
                if "*" in names:  # runs the submodules the package's __all__ names
                    names = tuple(n for n in names if n != "*") + self._all(module)
                candidates = _parents(module) + [f"{module}.{n}" for n in names]
                out.update((c, None) for c in candidates if c != name and self._locate(c) is not None)
        self._imports[name] = list(out)
        return self._imports[name]

    def _all(self, name: str) -> tuple[str, ...]:
        """The names `from name import *` imports as modules: what `__all__` lists when its every update
        reads literally (`=`, `: list[str] =`, `+=`, `.extend`, `.append`), else every submodule."""
        where = self._locate(name)
        if where is None or where[0] is None:
            return ()
        tree = ast.parse(where[0].read_bytes())
        names: list = []
        updates = 0
        for stmt in tree.body:
            if (update := _all_update(stmt)) is None:
                continue
            updates += 1
            op, value = update
            try:
                listed = ast.literal_eval(value)
                added = [listed] if op == "append" else list(listed)
                names = added if op == "=" else names + added
            except (ValueError, TypeError):
                return self._submodules(where[1])
        if updates != sum(isinstance(n, ast.Name) and n.id == "__all__" for n in ast.walk(tree)):
            return self._submodules(where[1])  # built or read some other way: count what it could name
        return tuple(map(str, names))

    @staticmethod
    def _submodules(dirs: list[Path]) -> tuple[str, ...]:
        """The names of the modules and sub-packages in a package's folders."""
        found = {e.stem if e.suffix == ".py" else e.name for d in dirs for e in d.iterdir()
                 if (e.suffix == ".py" and e.name != "__init__.py") or (e.is_dir() and e.name not in _SKIP_DIRS)}
        return tuple(sorted(n for n in found if n.isidentifier()))

    def closure(self, module: str) -> dict[str, Path]:
        """{module: file} of `module` and every project module it imports, transitively."""
        if self._locate(module) is None:
            raise LookupError(f"module {module} is not a project module under {self.root} (or does not exist); "
                              f"declare stages in a module of the project")
        seen: dict[str, Path] = {}
        todo = _parents(module)
        done: set[str] = set()
        while todo:
            name = todo.pop()
            if name in done:
                continue
            done.add(name)
            where = self._locate(name)
            if where is None:
                continue
            if where[0] is not None:
                seen[name] = where[0]
            todo.extend(self.imports(name))
        return dict(sorted(seen.items()))

    # ---- hashing
    def _rel(self, path: Path) -> str:
        return project_path(path, self.root).as_posix()

    def sha256(self, path: Path) -> str:
        """The text this process executed for a module it imported, else the file as first read."""
        path = path.resolve()
        if path in _EXECUTED:
            return _EXECUTED[path]
        if path not in self._sha:
            self._sha[path] = hashlib.sha256(path.read_bytes()).hexdigest()
        return self._sha[path]

    def snapshot_loaded(self) -> None:
        """Hash now the file of every project module imported before `_record_exec` was installed (the
        first module to import the engine): a node declared later keys it as of now, not a later edit."""
        for mod in list(sys.modules.values()):
            file = getattr(mod, "__file__", None)
            if file and file.endswith(".py") and self._is_project((Path(file), [])) and Path(file).is_file():
                self.sha256(Path(file))

    def stage_files(self, stage) -> dict[str, str]:
        """`{relpath: sha256}` of the stage's code identity plus its declared `extra_sources`."""
        files = {self._rel(p): self.sha256(p) for p in self.closure(stage.module).values()}
        for src in stage.extra_sources:
            if Path(src).is_absolute():
                raise ValueError(f"stage {stage.name!r} declares extra source {src!r}, an absolute path, which "
                                 f"would put this machine's folders in its key; name it relative to the project "
                                 f"root (a link under the root to the data will do)")
            if not (self.root / src).exists():
                raise FileNotFoundError(f"stage {stage.name!r} declares extra source {src!r}, which does not "
                                        f"exist under {self.root}; fix the stage's `extra_sources`")
        files.update((rel, self.sha256(f)) for rel, f in extra_files(stage.extra_sources, self.root).items())
        return dict(sorted(files.items()))


def extra_files(extra_sources: tuple[str, ...], root: Path) -> dict[str, Path]:
    """{path in the key: file} of every file the declared extra sources name now (dirs walked). The path
    is the declared one, links not resolved, so a checkout whose `assets` links elsewhere keys alike."""
    out = {}
    for src in extra_sources:
        top = root / src
        for f in _walk(top):
            out[(Path(src) / f.relative_to(top)).as_posix()] = f
    return out


def changed_sources(files: dict[str, str], root: Path | None = None,
                    extra_sources: tuple[str, ...] = ()) -> list[str]:
    """The files of a node's code identity (`stage_files`' {path: sha256}) whose text on disk is no
    longer what its key hashed (edited or removed), and files added since to its `extra_sources` dirs."""
    root = (root or PROJECT_ROOT).resolve()
    now = extra_files(extra_sources, root)
    out = []
    for rel in sorted(set(files) | set(now)):
        p = now.get(rel) or root / rel
        try:
            if rel not in files or hashlib.sha256(p.read_bytes()).hexdigest() != files[rel]:
                out.append(rel)
        except OSError:
            out.append(rel)
    return out


def _walk(path: Path) -> list[Path]:
    """The files of `path` (itself if a file, none if missing), sorted; caches and dot files skipped.
    Linked sub-dirs are followed (their files are the data too), each real dir once (no link cycles)."""
    if path.is_file():
        return [path]
    files, seen = [], set()
    for dirpath, dirs, names in os.walk(path, followlinks=True):
        real = Path(dirpath).resolve()
        if real in seen:
            dirs[:] = []
            continue
        seen.add(real)
        dirs[:] = sorted(d for d in dirs if d not in _SKIP_DIRS and not d.startswith("."))
        files += [Path(dirpath, n) for n in names if not n.startswith(".") and Path(n).suffix not in _SKIP_SUFFIXES]
    return sorted(files)
