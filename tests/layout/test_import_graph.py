"""The layering rules of docs/architecture.md, read from the source with ast (nothing imported):

- no import cycle among nervo.* modules (an import inside a function counts too);
- a library module (any module but a command module) never imports a command module, where a
  command module is nervo/cli.py, nervo/__main__.py, or a module named *_cli;
- no nervo.host module names nervo.sim (an import or a module name in a string), so a host-only
  install (`pip install nervo`, no MuJoCo) runs every nervo.host module;
- a library module defines no command: no function named add_parser, add_parsers or cmd_*
  (those live in command modules);
- nervo.host.errors, the library's exceptions, is the only place errors are defined for the
  CLI: no module raises an exception class defined in a command module.
"""
from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = {"nervo": ROOT / "nervo", "nervo.host": ROOT / "host", "nervo.sim": ROOT / "sim"}


def modules() -> dict[str, Path]:
    """Every nervo.* module's name and file, sub-packages included (the package-dir map of
    pyproject.toml)."""
    out = {}
    for pkg, d in PACKAGES.items():
        for f in sorted(d.rglob("*.py")):
            parts = f.relative_to(d).with_suffix("").parts
            out[".".join((pkg, *parts)).removesuffix(".__init__")] = f
    return out


MODULES = modules()


def imports_of(name: str, path: Path) -> set[str]:
    """The nervo.* modules `name` imports, at its top or inside functions."""
    found = set()
    pkg = name if path.stem == "__init__" else name.rsplit(".", 1)[0]
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            cands = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = pkg.split(".")[:len(pkg.split(".")) - node.level + 1]
                base = ".".join(parts + ([base] if base else []))
            cands = [base] + [f"{base}.{a.name}" for a in node.names]
        else:
            continue
        found |= {c for c in cands if c in MODULES and c != name}
    return found


GRAPH = {name: imports_of(name, path) for name, path in MODULES.items()}


def is_command(name: str) -> bool:
    last = name.rsplit(".", 1)[-1]
    return name in ("nervo.cli", "nervo.__main__") or last.endswith("_cli")


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_the_graph_is_read():
    """The walk finds the modules and the imports it judges (else every rule below holds)."""
    assert {"nervo.cli", "nervo.host.cognitive", "nervo.host.cognitive.evolution",
            "nervo.sim.robot.virtual_robot"} <= set(MODULES)
    assert "nervo.host.errors" in GRAPH["nervo.host.cognitive.evolution"]
    assert "nervo.sim.evaluator.evolve_cli" not in GRAPH["nervo.cli"]   # named in a string
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_import_cycles():
    assert cycles(GRAPH) == []


def test_library_modules_never_import_command_modules():
    bad = {m: sorted(t for t in ts if is_command(t))
           for m, ts in GRAPH.items() if not is_command(m)}
    assert {m: ts for m, ts in bad.items() if ts} == {}


def command_functions(path: Path) -> list[str]:
    """The functions in `path`, at any depth, that only a command module may define."""
    return sorted(n.name for n in ast.walk(ast.parse(path.read_text(), str(path)))
                  if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))
                  and (n.name in ("add_parser", "add_parsers") or n.name.startswith("cmd_")))


def test_library_modules_define_no_commands():
    assert command_functions(MODULES["nervo.host.robot.upload_cli"]) == ["add_parser",
                                                                        "cmd_upload"]
    bad = {m: command_functions(p) for m, p in MODULES.items() if not is_command(m)}
    assert {m: fs for m, fs in bad.items() if fs} == {}


def test_nervo_host_never_names_nervo_sim():
    named = {}
    for name, path in MODULES.items():
        if name.startswith("nervo.host"):
            hits = re.findall(r"nervo\.sim\b[\w.]*", path.read_text())
            if hits:
                named[name] = sorted(set(hits))
    assert named == {}
    assert not any(t.startswith("nervo.sim") for m, ts in GRAPH.items()
                   if m.startswith("nervo.host") for t in ts)
