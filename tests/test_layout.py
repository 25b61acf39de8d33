"""The layout shows the architecture: imports point down only, no cycle, modules one can read in a sitting."""

import ast

import pytest

from conftest import ROOT

PKG = ROOT / "prpr_nlp"
#: Each layer may import itself and the layers after it, never one before it.
LAYERS = ["cli", "sweep", "api", "runner", "reporting", "io", "methods", "evaluation", "model", "interrupt",
          "exceptions"]


def _modules():
    out = {}
    for p in PKG.rglob("*.py"):
        parts = p.relative_to(ROOT).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = p
    return out


def _imports(name, path):
    """prpr_nlp modules imported at module level (not inside functions)."""
    pkg = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    found = set()
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, ast.ImportFrom) and node.module != "__future__":
            if node.level:
                base = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.startswith("prpr_nlp"):
                found |= {f"{target}.{a.name}" for a in node.names} | {target}
        elif isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.startswith("prpr_nlp")}
    return found


def _layer(name):
    part = name.split(".")[1] if "." in name else ""
    return LAYERS.index(part) if part in LAYERS else None


def test_imports_point_down_only():
    mods = _modules()
    wrong = []
    for name, path in mods.items():
        me = _layer(name)
        for target in _imports(name, path):
            them = _layer(target)
            if me is not None and them is not None and them < me:
                wrong.append(f"{name} imports {target}")
    assert not wrong, wrong


def test_no_import_cycle():
    mods = _modules()
    graph = {n: {t for t in _imports(n, p) if t in mods and t != n and not n.startswith(t + ".")}
             for n, p in mods.items()}
    state, cycles = {}, []

    def visit(u, stack):
        state[u] = 1
        stack.append(u)
        for v in graph[u]:
            if state.get(v) == 1:
                cycles.append(stack[stack.index(v):] + [v])
            elif v not in state:
                visit(v, stack)
        stack.pop()
        state[u] = 2

    for m in graph:
        if m not in state:
            visit(m, [])
    assert not cycles, cycles


@pytest.mark.parametrize("path", sorted(PKG.rglob("*.py")), ids=lambda p: str(p.relative_to(PKG)))
def test_modules_stay_small(path):
    assert len(path.read_text().splitlines()) <= 420, f"{path.name}: split it by concept"


def test_the_cli_holds_no_solving_logic():
    names = {n.id for n in ast.walk(ast.parse((PKG / "cli.py").read_text())) if isinstance(n, ast.Name)}
    names |= {n.attr for n in ast.walk(ast.parse((PKG / "cli.py").read_text())) if isinstance(n, ast.Attribute)}
    assert not names & {"run_cases", "run_case", "write_summary", "write_case_csv", "resumable", "nlpsol"}
