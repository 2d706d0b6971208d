"""What an example outside the package may import: the public API, checked on its source."""

from __future__ import annotations

import ast
from pathlib import Path

PUBLIC_MODULES = {"guardian_policy", "guardian_policy.envs", "guardian_policy.pilots",
                  "guardian_policy.policies", "guardian_policy.coop", "guardian_policy.experiment"}
"""The package's public modules: their ``__all__`` is the API a user's code may import."""


def private_imports(source: str) -> list[str]:
    """Every import of ``source`` that reaches past the package's public API: a module under
    guardian_policy other than :data:`PUBLIC_MODULES`, or a name starting with ``_``."""
    bad = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] == "guardian_policy" and alias.name not in PUBLIC_MODULES:
                    bad.append(f"import {alias.name}")
        elif isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] == "guardian_policy":
            if node.module not in PUBLIC_MODULES:
                bad.append(f"from {node.module} import ...")
                continue
            for alias in node.names:
                # "from guardian_policy import training" reaches a private layer too
                submodule = node.module == "guardian_policy" and alias.name in _SUBMODULES
                if alias.name.startswith("_") or (submodule and f"guardian_policy.{alias.name}"
                                                  not in PUBLIC_MODULES):
                    bad.append(f"from {node.module} import {alias.name}")
        elif isinstance(node, ast.Attribute) and node.attr.startswith("_"):
            root = node.value
            while isinstance(root, ast.Attribute):
                root = root.value
            if isinstance(root, ast.Name) and root.id == "guardian_policy":
                bad.append(f"guardian_policy...{node.attr}")
    return bad


_SUBMODULES = {p.stem if p.is_file() else p.name
               for p in (Path(__file__).resolve().parents[1] / "guardian_policy").iterdir()
               if not p.name.startswith(("_", "."))}
