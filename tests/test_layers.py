"""The package's folders are its layers, and no module imports from a layer above its own
(README.md "Layers" tables them in this order)."""

from __future__ import annotations

import ast
import re
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "guardian_policy"
README = PACKAGE.parent / "README.md"

#: top-level module or folder -> layer, bottom 0; one row per README row
LAYERS: dict[str, int] = {
    "keys": 0, "utils": 0, "pretrained": 0,
    "data": 1,
    "envs": 2, "pilots": 2,
    "attention": 3,
    "policies": 4,
    "coop": 5, "recording": 5,
    "training": 6, "sysid": 6,
    "lerobot": 7, "experiment": 7,
    "bench": 8, "apps": 8,
    "cli": 9, "__init__": 9,
}


def _imports(path: Path) -> list[tuple[int, str]]:
    """(line, top-level part under guardian_policy) of every import of the package in a file,
    function-local ones included."""
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        names = []
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        out += [(node.lineno, n.split(".")[1]) for n in names if n.startswith("guardian_policy.")]
    return out


def test_every_folder_has_a_layer():
    parts = {p.name.removesuffix(".py") for p in PACKAGE.iterdir()
             if (p.is_dir() and (p / "__init__.py").exists()) or p.suffix == ".py"}
    assert parts - {"pretrained"} <= set(LAYERS), sorted(parts - set(LAYERS))


def test_no_module_imports_from_a_layer_above_its_own():
    upward = []
    for path in PACKAGE.rglob("*.py"):
        own = path.relative_to(PACKAGE).parts[0].removesuffix(".py")
        for line, other in _imports(path):
            if LAYERS[other] > LAYERS[own]:
                upward.append(f"{path.relative_to(PACKAGE.parent)}:{line} imports guardian_policy.{other}")
    assert not upward, "\n".join(upward)


def test_the_readme_tables_the_same_layers():
    """Each row of the README's layer block names one layer's folders (before its
    description), top layer first."""
    section = re.search(r"^## Layers\n(.*?)^## ", README.read_text(), re.S | re.M).group(1)
    rows = [line.strip() for line in section.split("```")[1].splitlines() if line.strip()]
    tabled = [set(re.split(r",\s*", re.split(r"\s{2,}", row)[0])) for row in rows]
    shown = {k: v for k, v in LAYERS.items() if k not in ("__init__", "pretrained")}
    want = [{k for k, v in shown.items() if v == layer} for layer in sorted(set(shown.values()), reverse=True)]
    assert tabled == want


def _module_graph() -> dict[str, set[str]]:
    """Module -> the package's modules it imports anywhere in its file (function-local
    imports included: a circle hidden in a function is still a circle)."""
    mods = {".".join(p.relative_to(PACKAGE.parent).with_suffix("").parts).removesuffix(".__init__"): p
            for p in PACKAGE.rglob("*.py")}
    graph: dict[str, set[str]] = {}
    for name, path in mods.items():
        deps = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                # ``from pkg import sub`` imports the submodule; ``from pkg import name``, pkg
                targets = [f"{node.module}.{a.name}" if f"{node.module}.{a.name}" in mods else node.module
                           for a in node.names]
            elif isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            else:
                continue
            for t in targets:
                while t not in mods and "." in t:
                    t = t.rsplit(".", 1)[0]
                if t in mods and t != name and t.startswith("guardian_policy"):
                    deps.add(t)
        graph[name] = deps
    return graph


def test_no_import_circle():
    graph = _module_graph()
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(m: str) -> list[str] | None:
        state[m] = 1
        path.append(m)
        for d in sorted(graph[m]):
            if state.get(d) == 1:
                return path[path.index(d):] + [d]
            if d not in state and (found := visit(d)):
                return found
        path.pop()
        state[m] = 2
        return None

    for m in sorted(graph):
        if m not in state and (circle := visit(m)):
            raise AssertionError(" -> ".join(circle))
