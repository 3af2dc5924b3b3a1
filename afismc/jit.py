"""numba for afismc's compiled kernels, and where they are cached.

Every afismc module that compiles a kernel imports ``numba`` from here (``from afismc.jit import
numba``), so the cache locator below is in place before the first ``@numba.njit(cache=True)``.

Why a locator of its own (written here because numba keys a cached function by its own file's
contents only): a kernel compiled with ``cache=True`` holds the machine code of every kernel it
calls, so a cached ``pid.py`` law kept running an older ``fuzzy.py`` kernel after ``fuzzy.py``
changed (measured here once: a nondeterministic torque).  :class:`KernelLocator` puts each afismc
kernel module's cache in a folder named by a hash of the sources of that module and of every
afismc module it imports, directly or not: a change to ``fuzzy.py`` moves ``pid.py``'s cache to a
new folder, while a docstring edit in ``plots.py`` (imported by no kernel module) moves none.
It is registered through numba's ``CACHE_LOCATOR_CLASSES`` setting, ahead of numba's own
locators, which keep serving every file outside afismc (a user's own kernels) as before.

The folders are under ``__pycache__/numba`` in the package, or, when that cannot be written (a
read-only install), under the user's cache folder (``$XDG_CACHE_HOME/afismc``).  A folder that no
module points to any more is left (a process of another version may be using it); ``make clean``
removes them.
"""

from __future__ import annotations

import ast
import functools
import hashlib
import os
import re
import threading
from pathlib import Path

import numba
from numba.core import caching, config

__all__ = ["numba", "KernelLocator", "cache_root", "compiled_source", "module_digest"]

_PACKAGE = Path(__file__).resolve().parent


def compiled_source(fn):
    """Marks a Python function whose source numba compiles elsewhere (the tick's body, which
    :func:`afismc.sim.kernel.tick_for` compiles into each generated module); returns it unchanged."""
    fn.__afismc_compiled_source__ = True
    return fn


@functools.lru_cache(maxsize=1)
def cache_root() -> Path:
    """The folder the kernel caches are kept in (see the module docstring); ``AFISMC_CACHE_DIR``,
    when set, names another (``make bench`` times a cold start with an empty one)."""
    chosen = os.environ.get("AFISMC_CACHE_DIR")
    if chosen:
        Path(chosen).mkdir(parents=True, exist_ok=True)
        return Path(chosen).resolve()
    inside = _PACKAGE / "__pycache__" / "numba"
    try:
        inside.mkdir(parents=True, exist_ok=True)
        if os.access(inside, os.W_OK):
            return inside
    except OSError:
        pass
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "afismc" / "numba"
    base.mkdir(parents=True, exist_ok=True)
    return base


def _module_file(name: str) -> Path | None:
    """The source file of afismc module ``name`` (a package's ``__init__.py``), or None."""
    parts = name.split(".")
    if parts[0] != "afismc":
        return None
    base = _PACKAGE.joinpath(*parts[1:])
    for path in (base.with_suffix(".py"), base / "__init__.py"):
        if path.is_file():
            return path
    return None


#: CPython 3.11 builds AST nodes with a recursion counter that is not thread-safe: two threads
#: parsing at once (a study's workers loading kernels) raised "SystemError: AST constructor
#: recursion depth mismatch" (seen once in the hostile campaign); every ast.parse of the package
#: holds this lock
AST_LOCK = threading.Lock()


def parse(source: bytes | str):
    """``ast.parse(source)``, one thread at a time (:data:`AST_LOCK`)."""
    with AST_LOCK:
        return ast.parse(source)


#: an import statement's start at a line's beginning (any indentation), through its parenthesised
#: names or the end of its line; backslash continuations are joined first (:func:`import_statements`)
_IMPORT = re.compile(rb"^[ \t]*(?:from[ \t]+[\w.]+[ \t]+import[ \t]*(?:\([^)]*\)|[^\n]*)|import[ \t]+[^\n]*)",
                     re.MULTILINE)


def import_statements(source: bytes) -> str:
    """The import statements of ``source`` (at any depth, each dedented), as one module's text:
    what :func:`_imports` parses instead of the whole file (a tenth of the time: parsing every
    kernel module's imports whole was 0.2 s of each process's start).  A statement-looking line
    inside a string is kept too, which can only add a dependency, never lose one; a line that
    does not parse alone is left to the whole file's parse."""
    joined = source.replace(b"\\\r\n", b" ").replace(b"\\\n", b" ")
    return "\n".join(m.group(0).decode("utf-8", "replace").strip() for m in _IMPORT.finditer(joined))


@functools.lru_cache(maxsize=None)
def _imports(path: Path) -> tuple[Path, ...]:
    """The afismc source files whose code ``path`` can call: ``import afismc.x.y`` names
    ``afismc/x/y.py``; ``from afismc.x import y`` names ``afismc/x/y.py`` when ``y`` is a module,
    else ``afismc/x/__init__.py`` (a package's ``__init__`` is not counted for the modules
    imported through it: their kernels do not call its code)."""
    source = path.read_bytes()
    try:
        tree = parse(import_statements(source))
    except SyntaxError:                       # (a statement split in a way the extraction misses)
        tree = parse(source)
    found: set[Path] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            files = [_module_file(a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            files = [_module_file(f"{node.module}.{a.name}") or _module_file(node.module) for a in node.names]
        else:
            continue
        found.update(f for f in files if f is not None)
    return tuple(sorted(found))


@functools.lru_cache(maxsize=None)
def module_digest(path: Path) -> str:
    """A hash of ``path``'s source and of every afismc module it imports, directly or not."""
    seen: set[Path] = set()
    todo = [Path(path).resolve()]
    while todo:
        p = todo.pop()
        if p in seen:
            continue
        seen.add(p)
        todo.extend(_imports(p))
    digest = hashlib.sha256()
    for p in sorted(seen):
        digest.update(str(p.relative_to(_PACKAGE) if p.is_relative_to(_PACKAGE) else p.name).encode() + b"\0")
        digest.update(p.read_bytes() + b"\0")
    return digest.hexdigest()[:16]


class KernelLocator(caching.UserProvidedCacheLocator):
    """numba's cache locator for afismc's kernel modules and generated ticks (see the module
    docstring); None for any other file, which numba's own locators then serve."""

    def __init__(self, py_func, py_file):
        self._py_file = py_file
        self._lineno = py_func.__code__.co_firstlineno
        path = Path(py_file).resolve()
        stem = path.stem if path.parent.parent == cache_root() else \
            path.relative_to(_PACKAGE).with_suffix("").as_posix().replace("/", ".")
        self._cache_path = str(cache_root() / f"{stem}-{module_digest(path)}")

    @classmethod
    def from_function(cls, py_func, py_file):
        path = Path(py_file).resolve()
        ours = path.is_relative_to(_PACKAGE) or path.parent.parent == cache_root()
        if not ours or not path.is_file():
            return None
        self = cls(py_func, py_file)
        try:
            self.ensure_cache_path()
        except OSError:
            return None
        return self


_DEFAULT_LOCATORS = ("UserProvidedCacheLocator", "InTreeCacheLocator", "UserWideCacheLocator",
                     "IPythonCacheLocator", "ZipCacheLocator")
_OURS = f"{__name__}.KernelLocator"
_theirs = getattr(config, "CACHE_LOCATOR_CLASSES", "") or ""     # numba's config module is untyped
if _OURS not in _theirs:
    setattr(config, "CACHE_LOCATOR_CLASSES",
            ",".join([_OURS, *(_theirs.split(",") if _theirs else _DEFAULT_LOCATORS)]))
