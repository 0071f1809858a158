"""The layout's rules (CONTRIBUTING.md): every module in a folder that names
its step, no module over 600 lines, short functions, no import cycles, and
imports inside functions only with a stated reason."""

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "catamap"
TOP_LEVEL = {"__init__.py", "__main__.py", "cli.py"}
MAX_MODULE_LINES = 600
LONG_FUNCTION_LINES = 80   # at most MAX_LONG of these, compiled kernels only
MAX_LONG = 2
MAX_FUNCTION_LINES = 120
DEFERRED = "# deferred:"   # the comment that states why an import is inside a function

MODULES = sorted(PACKAGE.rglob("*.py"))


def _name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _tree(path: Path) -> ast.Module:
    return ast.parse(path.read_text(), str(path))


def _functions(tree):
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            yield node


def _is_kernel(fn) -> bool:
    for d in fn.decorator_list:
        target = d.func if isinstance(d, ast.Call) else d
        name = target.attr if isinstance(target, ast.Attribute) else getattr(target, "id", "")
        if name in ("jit", "pjit", "njit"):
            return True
    return False


def test_every_module_sits_in_a_folder_that_names_its_step():
    loose = [p.name for p in PACKAGE.glob("*.py") if p.name not in TOP_LEVEL]
    assert not loose, f"modules directly under catamap/: {loose}"


@pytest.mark.parametrize("path", MODULES, ids=_name)
def test_module_size(path):
    n = len(path.read_text().splitlines())
    assert n <= MAX_MODULE_LINES, f"{path.relative_to(PACKAGE.parent)}: {n} lines"


def test_function_sizes():
    long, too_long = [], []
    for path in MODULES:
        for fn in _functions(_tree(path)):
            n = fn.end_lineno - fn.lineno + 1
            where = f"{_name(path)}.{fn.name} ({n} lines)"
            if n > MAX_FUNCTION_LINES:
                too_long.append(where)
            elif n > LONG_FUNCTION_LINES:
                long.append((where, _is_kernel(fn)))
    assert not too_long, f"functions over {MAX_FUNCTION_LINES} lines: {too_long}"
    assert len(long) <= MAX_LONG, f"more than {MAX_LONG} functions over {LONG_FUNCTION_LINES} lines: {long}"
    assert all(k for _, k in long), f"long functions that are not compiled kernels: {long}"


def _module_imports(path: Path) -> set[str]:
    """catamap modules imported at module level (what an import cycle needs)."""
    out = set()
    for node in _tree(path).body:
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("catamap"):
            for a in node.names:
                sub = f"{node.module}.{a.name}"
                out.add(sub if (PACKAGE.parent / sub.replace(".", "/")).with_suffix(".py").exists()
                        or (PACKAGE.parent / sub.replace(".", "/") / "__init__.py").exists() else node.module)
        elif isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.startswith("catamap")}
    return out


def test_no_import_cycles():
    graph = {_name(p): _module_imports(p) for p in MODULES}
    state: dict[str, int] = {}
    cycles = []

    def visit(m, stack):
        state[m] = 1
        for n in sorted(graph.get(m, ())):
            if n == m or n not in graph:
                continue
            if state.get(n) == 1:
                cycles.append(stack[stack.index(n):] + [n])
            elif n not in state:
                visit(n, stack + [n])
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])
    assert not cycles, "import cycles: " + "; ".join(" -> ".join(c) for c in cycles)


@pytest.mark.parametrize("path", MODULES, ids=_name)
def test_imports_inside_functions_say_why(path):
    lines = path.read_text().splitlines()
    bad = []
    for fn in _functions(_tree(path)):
        for node in ast.walk(fn):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                text = lines[node.lineno - 1] + " " + lines[node.end_lineno - 1]
                above = lines[node.lineno - 2] if node.lineno > 1 else ""
                if DEFERRED not in text and DEFERRED not in above:
                    bad.append(f"line {node.lineno}")
    assert not bad, f"{path.relative_to(PACKAGE.parent)}: imports inside functions without '{DEFERRED} <reason>': {bad}"


def test_tests_do_not_skip_on_catamaps_own_imports():
    tests = Path(__file__).resolve().parent
    offenders = [str(p.relative_to(tests)) for p in tests.rglob("*.py")
                 if p.name != Path(__file__).name and 'importorskip("catamap' in p.read_text()]
    assert not offenders, offenders
