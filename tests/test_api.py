"""Package-wide meta-tests: the shape of the code, not its numbers.

No import cycles (imports inside functions count), no access to another module's private names,
every config field documented with a unit, every public type documented, every module saying its
job, no function longer than 80 lines outside the compiled kernels, no keyword sinks.
"""

from __future__ import annotations

import ast
import dataclasses
import importlib
import inspect
import pkgutil
import re
import typing
from pathlib import Path

import afismc

PACKAGE = Path(afismc.__file__).resolve().parent
MODULES = sorted(m.name for m in pkgutil.walk_packages(afismc.__path__, "afismc."))


def _source(name: str) -> tuple[Path, ast.Module]:
    mod = importlib.import_module(name)
    path = Path(mod.__file__)
    return path, ast.parse(path.read_text(), filename=str(path))


def _resolve(module: str, node: ast.ImportFrom) -> str:
    if node.level == 0:
        return node.module or ""
    base = module.split(".")
    is_pkg = Path(importlib.import_module(module).__file__).name == "__init__.py"
    parts = base if is_pkg else base[:-1]
    parts = parts[: len(parts) - (node.level - 1)]
    return ".".join(parts + ([node.module] if node.module else []))


def import_graph() -> dict[str, set[str]]:
    """afismc module -> the afismc modules it imports anywhere (top level or inside functions)."""
    graph: dict[str, set[str]] = {}
    for name in ["afismc"] + MODULES:
        _, tree = _source(name)
        deps = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                deps |= {a.name for a in node.names if a.name.startswith("afismc")}
            elif isinstance(node, ast.ImportFrom):
                target = _resolve(name, node)
                if not target.startswith("afismc"):
                    continue
                for a in node.names:            # `from . import x` may name a submodule
                    sub = f"{target}.{a.name}"
                    deps.add(sub if sub in MODULES else target)
        graph[name] = {d for d in deps if d != name}
    return graph


def find_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Every cycle a depth-first walk meets (a package importing its own submodules is none)."""
    state: dict[str, int] = {}
    cycles = []

    def visit(node, path):
        state[node] = 1
        for dep in sorted(graph.get(node, ())):
            if dep.startswith(node + "."):
                continue
            if state.get(dep) == 1:
                cycles.append(path[path.index(dep):] + [dep])
            elif state.get(dep) is None:
                visit(dep, path + [dep])
        state[node] = 2

    for node in graph:
        if state.get(node) is None:
            visit(node, [node])
    return cycles


def test_the_cycle_finder_finds_a_cycle():
    assert find_cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == [["a", "b", "c", "a"]]
    assert find_cycles({"p": {"p.x"}, "p.x": {"q"}, "q": set()}) == []


def test_no_import_cycles():
    assert find_cycles(import_graph()) == []


#: the package's layers, bottom up, by module prefix: a module imports only from its own layer or
#: the ones below (the data flow of the README: robots -> controllers -> sim -> logs -> studies ->
#: experiment -> apps; config, errors, files, interrupts and plots serve everyone)
LAYERS = (("afismc.config", "afismc.errors", "afismc.files", "afismc.interrupts", "afismc.jit", "afismc.plots",
           "afismc.shipped", "afismc.signals"),
          ("afismc.robots",), ("afismc.controllers",), ("afismc.sim",), ("afismc.logs",), ("afismc.studies",),
          ("afismc.experiment",), ("afismc.apps", "afismc.envs"))


def layer_of(module: str) -> int:
    if module == "afismc":              # the package's own __init__: its version, nothing else
        return 0
    for i, prefixes in enumerate(LAYERS):
        if any(module == p or module.startswith(p + ".") for p in prefixes):
            return i
    raise AssertionError(f"{module} is in no layer of LAYERS: put it in a package (or add its prefix)")


def test_the_layer_check_catches_an_upward_import():
    assert layer_of("afismc.sim.plant") > layer_of("afismc.robots.planar3")
    assert layer_of("afismc.apps.cli") == len(LAYERS) - 1


def test_every_module_imports_only_its_layer_or_below():
    graph = import_graph()
    offenders = sorted(f"{m} imports {d}" for m, deps in graph.items() if m != "afismc"
                       for d in deps if layer_of(d) > layer_of(m))
    assert offenders == []


def test_the_package_is_one_level_deep():
    deep = [m for m in MODULES if m.count(".") > 2]
    assert deep == []


#: private names the package may touch on objects it does not own, and why
ALLOWED_PRIVATE = {
    "_address": "MuJoCo's bindings give a struct's C pointer only as `_address` (plant.kernel_view)",
    "_fields": "NamedTuple's public field list", "_replace": "NamedTuple's public API",
    "_asdict": "NamedTuple's public API",
    "_trial_id": "Optuna's FrozenTrial gives the id its storage's public set_trial_state_values takes only as "
                 "_trial_id (tuning fails the trials a kill left RUNNING)",
}


def private_accesses(tree: ast.Module, where: str) -> list[str]:
    """`obj._x` where neither obj is self/cls nor _x a name this module defines, and
    `from m import _x`; the names in :data:`ALLOWED_PRIVATE` are exempt."""
    own = {n.id for n in ast.walk(tree) if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Store)}
    own |= {n.name for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.ClassDef))}
    own |= {n.attr for n in ast.walk(tree) if isinstance(n, ast.Attribute) and isinstance(n.ctx, ast.Store)}
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            for a in node.names:
                if a.name.startswith("_") and not a.name.startswith("__"):
                    found.append(f"{where}:{node.lineno}: from {node.module} import {a.name}")
        if not isinstance(node, ast.Attribute):
            continue
        attr = node.attr
        if not attr.startswith("_") or attr.startswith("__") or attr in ALLOWED_PRIVATE:
            continue
        if isinstance(node.value, ast.Name) and node.value.id in ("self", "cls"):
            continue
        if attr not in own:
            found.append(f"{where}:{node.lineno}: {ast.unparse(node)}")
    return found


def test_the_private_access_check_catches_one():
    src = "import foo\nclass A:\n    def f(self, p):\n        self._own = 1\n        return p._qadr, p._own\n"
    assert private_accesses(ast.parse(src), "x.py") == ["x.py:5: p._qadr"]
    assert private_accesses(ast.parse("from m import _hidden\n"), "y.py") == ["y.py:1: from m import _hidden"]


def test_no_access_to_another_modules_private_names():
    offenders = []
    for name in ["afismc"] + MODULES:
        path, tree = _source(name)
        offenders += private_accesses(tree, path.name)
    assert offenders == []


def _is_kernel(fn: ast.FunctionDef) -> bool:
    return any(k in ast.unparse(d) for d in fn.decorator_list for k in ("njit", "numba", "compiled_source"))


def test_no_function_over_80_lines_outside_compiled_kernels():
    long = []
    for name in ["afismc"] + MODULES:
        path, tree = _source(name)
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and not _is_kernel(node):
                length = node.end_lineno - node.lineno + 1
                if length > 80:
                    long.append(f"{path.name}:{node.lineno} {node.name} ({length} lines)")
    assert long == []


def test_every_module_says_its_job_in_its_first_docstring_line():
    missing = []
    for name in ["afismc"] + MODULES:
        doc = importlib.import_module(name).__doc__ or ""
        first = doc.strip().splitlines()[0] if doc.strip() else ""
        if len(first) < 20:
            missing.append(name)
    assert missing == []


def test_the_experiment_module_is_only_the_file_format_and_its_outputs():
    assert len((PACKAGE / "experiment.py").read_text().splitlines()) < 250


# --- configs ------------------------------------------------------------------------------------

def config_types() -> set[type]:
    """Every config dataclass reachable from a case, a study or a tuning table."""
    from afismc.controllers import REGISTRY
    from afismc.sim.case import CaseConfig
    from afismc.sim.references import REFERENCE_KINDS
    from afismc.studies.claims import ClaimsConfig
    from afismc.studies.readings import ReadingsConfig
    from afismc.studies.study import MonteCarloConfig
    from afismc.studies.tuning import TuningConfig

    roots = [CaseConfig, MonteCarloConfig, TuningConfig, ClaimsConfig, ReadingsConfig, *REFERENCE_KINDS.values(),
             *(c.Config for c in REGISTRY.values())]
    seen: set[type] = set()
    todo = list(roots)
    while todo:
        cls = todo.pop()
        if cls in seen:
            continue
        seen.add(cls)
        for hint in typing.get_type_hints(cls).values():
            for t in (hint, *typing.get_args(hint)):
                if isinstance(t, type) and dataclasses.is_dataclass(t):
                    todo.append(t)
    return seen


UNIT_SUFFIX = re.compile(r"_(s|s2|rad|rad_s|rad_s2|nm|m|hz|kg|kg_m2|m_s2|per_s|per_s2|nm_per_rad|"
                         r"nm_per_rad_s|nm_s_per_rad|pct)$")
UNIT_IN_DOC = re.compile(r"(, |\()(s|rad|rad/s|N m|kg|m|m\^2|Hz|1|1/s|1/s\^2|kg m\^2|N m s/rad)( |\)|$|,)")


def test_every_config_field_has_a_doc_and_a_unit():
    problems = []
    for cls in sorted(config_types(), key=lambda c: c.__name__):
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            if not f.init or f.name == "kind":
                continue
            doc = f.metadata.get("doc", "")
            if not doc:
                problems.append(f"{cls.__name__}.{f.name}: no doc")
                continue
            hint = hints[f.name]
            args = typing.get_args(hint)
            numeric = hint is float or float in args
            if numeric and not (UNIT_SUFFIX.search(f.name) or UNIT_IN_DOC.search(doc)):
                problems.append(f"{cls.__name__}.{f.name}: no unit in the name or the doc ({doc!r})")
    assert problems == []


def test_every_config_and_result_type_and_controller_is_documented():
    from afismc.controllers import REGISTRY
    from afismc.sim import results

    types = list(config_types()) + [results.RunResult, results.BatchResult] + list(REGISTRY.values())
    undocumented = []
    for cls in types:
        doc = cls.__dict__.get("__doc__") or ""
        if not doc.strip() or doc.startswith(f"{cls.__name__}("):      # dataclass's generated repr-doc
            undocumented.append(cls.__name__)
    assert undocumented == []


def test_controller_signals_have_units_in_order():
    from afismc.controllers import REGISTRY

    for cls in REGISTRY.values():
        assert tuple(cls.SIGNAL_UNITS) == cls.SIGNALS, cls.name
        assert cls.MODEL in ("full", "gravity", "none")


def test_the_recording_is_the_measured_signals():
    from afismc import signals
    from afismc.sim import kernel

    assert kernel.Recording._fields[:-1] == tuple(s.name for s in signals.MEASURED)


def signal_name_literals(tree: ast.Module, names: set[str], prefix: str = "ctrl_") -> list[tuple[int, str]]:
    """(line, text) of every string constant in ``tree`` (an f-string's pieces too) that is one of
    ``names`` or starts with ``prefix`` (docstrings aside)."""
    docstrings = {id(n.body[0].value) for n in ast.walk(tree)
                  if isinstance(n, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef))
                  and n.body and isinstance(n.body[0], ast.Expr) and isinstance(n.body[0].value, ast.Constant)}
    return [(n.lineno, n.value) for n in ast.walk(tree)
            if isinstance(n, ast.Constant) and isinstance(n.value, str)
            and (n.value in names or n.value.startswith(prefix)) and id(n) not in docstrings]


def test_the_signal_check_catches_a_literal():
    tree = ast.parse('"""q_rad in a docstring is fine"""\nx = sig["q_rad"]\ny = sig[signals.Q_RAD]\n'
                     'z = sig[f"ctrl_{g}"]\n')
    assert signal_name_literals(tree, {"q_rad"}) == [(2, "q_rad"), (4, "ctrl_")]


def test_every_signal_name_comes_from_the_signals_table():
    """No module but afismc.signals writes a recorded signal's name (or a built-in law's
    ``ctrl_`` signal) as a string, and the controllers name their shared signals by its constants."""
    from afismc import signals

    recorded = {s.name for s in signals.REFERENCE + signals.MEASURED + signals.DERIVED}
    recorded |= {signals.ctrl(n) for n in signals.CONTROLLER_SIGNALS}
    offenders = []
    for name in MODULES:
        if name == "afismc.signals":
            continue
        path, tree = _source(name)
        names = recorded | (set(signals.CONTROLLER_SIGNALS) if name.startswith("afismc.controllers.") else set())
        offenders += [f"{path.relative_to(PACKAGE.parent)}:{line}: {text!r}"
                      for line, text in signal_name_literals(tree, names, signals.CONTROLLER_PREFIX)]
    assert offenders == []
    for name in signals.CONTROLLER_SIGNALS + tuple(s.name for s in signals.RUN_SIGNALS + signals.DERIVED):
        assert getattr(signals, name.upper()) == name, name


def test_config_reference_on_the_command_line():
    from click.testing import CliRunner

    from afismc.apps.cli import main

    r = CliRunner().invoke(main, ["list", "--params", "afismc"])
    assert r.exit_code == 0, r.output
    for field in ("e_scale_rad", "phi_rad_s", "spread_kp", "gamma_nm"):
        assert field in r.output
    assert "boundary layer" in r.output
    r = CliRunner().invoke(main, ["list", "--params", "lqr"])
    assert r.exit_code == 2 and "allowed:" in r.output and "afismc" in r.output
    r = CliRunner().invoke(main, ["list", "--params", "montecarlo"], terminal_width=200)
    assert "``[montecarlo]`` table" in r.output          # brackets are text, not console markup


def test_messages_keep_their_brackets(tmp_path):
    """What the user is told is printed as written: TOML table names like [[cases]] are not
    swallowed as console markup."""
    from click.testing import CliRunner

    from afismc.apps.cli import main

    bad = tmp_path / "nocases.toml"
    bad.write_text('description = "no cases"\n')
    r = CliRunner().invoke(main, ["run", str(bad)], terminal_width=200)
    assert r.exit_code == 2 and "array of tables ([[cases]])" in r.output, r.output


def test_no_public_function_takes_arbitrary_keywords():
    """Nothing public swallows misspelled keywords (**kwargs sinks)."""
    offenders = []
    for mod_name in MODULES:
        mod = importlib.import_module(mod_name)
        for name, obj in vars(mod).items():
            if name.startswith("_") or getattr(obj, "__module__", None) != mod.__name__:
                continue
            targets = [obj]
            if inspect.isclass(obj) and getattr(obj, "_is_protocol", False):
                continue                  # typing.Protocol installs a (*args, **kwargs) __init__
            if inspect.isclass(obj):
                targets = [v for k, v in vars(obj).items()
                           if callable(v) and (k == "__init__" or not k.startswith("_"))]
            for fn in targets:
                try:
                    sig = inspect.signature(fn)
                except (TypeError, ValueError):
                    continue
                if any(p.kind is p.VAR_KEYWORD for p in sig.parameters.values()):
                    offenders.append(f"{mod.__name__}.{name}")
    assert offenders == []


_IMPORT_EACH_ALONE = """
import importlib, sys
failed, package = [], sys.argv[1]
for name in sys.argv[2:]:
    for k in [k for k in sys.modules if k == package or k.startswith(package + ".")]:
        del sys.modules[k]                     # nothing of afismc imported before this module
    try:
        importlib.import_module(name)
    except Exception as exc:
        failed.append(f"{name}: {type(exc).__name__}: {exc}")
print("\\n".join(failed))
"""


def test_every_module_imports_alone():
    """Each module imports in a process where no other afismc module was imported before it (one
    fresh interpreter, afismc's modules removed from sys.modules before each): a module that works
    only after another has run fails here."""
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-c", _IMPORT_EACH_ALONE, "afismc", *MODULES], capture_output=True, text=True,
                         timeout=600)
    assert out.returncode == 0 and out.stdout.strip() == "", out.stdout + out.stderr[-2000:]


def test_the_import_check_catches_a_module_that_needs_another_first(tmp_path):
    import subprocess
    import sys

    pkg = tmp_path / "pkg_under_test"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "needs.py").write_text("import pkg_under_test\nVALUE = pkg_under_test.other.VALUE\n")   # unimported
    (pkg / "other.py").write_text("VALUE = 1\n")
    out = subprocess.run([sys.executable, "-c", _IMPORT_EACH_ALONE, "pkg_under_test", "pkg_under_test.other",
                          "pkg_under_test.needs"],
                         capture_output=True, text=True, env={"PYTHONPATH": str(tmp_path), "PATH": "/usr/bin:/bin"})
    assert "pkg_under_test.needs: AttributeError" in out.stdout


def test_no_test_module_imports_conftest_or_another_test_module():
    """Shared test code lives in plain modules (tests/helpers.py, tests/rrd_read.py, tests/cdp.py)."""
    offenders = []
    for path in sorted(Path(__file__).parent.glob("*.py")):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            for name in names:
                leaf = name.split(".")[-1]
                if leaf == "conftest" or leaf.startswith("test_"):
                    offenders.append(f"{path.name}:{node.lineno}: {name}")
    assert offenders == []


def test_the_kernel_cache_keys_read_the_same_imports_as_a_whole_parse():
    """:func:`afismc.jit._imports` parses only the import statements (:func:`import_statements`);
    for every afismc module and generated tick it finds what parsing the whole file finds, and
    no module needs the whole file's parse."""
    import ast

    from afismc import jit

    def whole(path):
        found = set()
        for node in ast.walk(ast.parse(path.read_bytes())):
            if isinstance(node, ast.Import):
                files = [jit._module_file(a.name) for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                files = [jit._module_file(f"{node.module}.{a.name}") or jit._module_file(node.module)
                         for a in node.names]
            else:
                continue
            found.update(f for f in files if f is not None)
        return tuple(sorted(found))

    files = sorted(p.resolve() for p in PACKAGE.rglob("*.py"))
    assert len(files) > 60
    jit._imports.cache_clear()
    assert [jit._imports(p) for p in files] == [whole(p) for p in files]
    for p in files:
        ast.parse(jit.import_statements(p.read_bytes()))          # no fallback to the whole file
    tricky = (b"import os\nif x:\n    from afismc.sim import \\\n        kernel\n"
              b"from afismc.controllers import (\n    fuzzy,  # the sets\n    ismc,\n)\n")
    tree = ast.parse(jit.import_statements(tricky))
    names = sorted(a.name for n in ast.walk(tree) if isinstance(n, (ast.Import, ast.ImportFrom)) for a in n.names)
    assert names == ["fuzzy", "ismc", "kernel", "os"]
