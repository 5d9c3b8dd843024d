"""Imports run one way: server -> jenga_core; inside jenga_core, files (whole-or-nothing writes)
and sim at the bottom, then
primitives, game, store, concepts, models, baselines, inference, control, perception, robot, experiments,
science (the digest that versions them; bench and testing on top)."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LAYERS = (
    "files",
    "sim",
    "primitives",
    "game",
    "store",
    "concepts",
    "models",
    "baselines",
    "inference",
    "control",
    "perception",
    "robot",
    "experiments",
    "science",
    "bench",
    "testing",
)
WEB = ("fastapi", "uvicorn", "starlette", "viser", "rerun", "server", "pydantic_settings")


def _imports(path: Path) -> set[str]:
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def _layer(path: Path) -> str:
    rel = path.relative_to(ROOT / "jenga_core")
    return rel.parts[0] if len(rel.parts) > 1 else rel.stem


def test_jenga_core_imports_only_downwards_and_nothing_of_the_web() -> None:
    wrong = []
    for path in sorted((ROOT / "jenga_core").rglob("*.py")):
        if "migrations" in path.parts or path.stem == "__init__":
            continue
        here = LAYERS.index(_layer(path))
        for name in _imports(path):
            top = name.split(".")[0]
            if top in WEB:
                wrong.append(f"{path.relative_to(ROOT)} imports {name}")
            if top == "jenga_core" and len(name.split(".")) > 1:
                there = name.split(".")[1]
                if there in LAYERS and LAYERS.index(there) > here:
                    wrong.append(f"{path.relative_to(ROOT)} ({LAYERS[here]}) imports {name} (above it)")
    assert not wrong, "\n".join(wrong)


def test_the_layer_list_knows_every_package() -> None:
    found = {_layer(p) for p in (ROOT / "jenga_core").rglob("*.py") if p.stem != "__init__"}
    assert found <= set(LAYERS), found - set(LAYERS)
