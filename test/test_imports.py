"""The package's import map: no circle, and no import that runs back up the layers.

Every ``import`` / ``from ... import`` of ``torchrl_dadp`` in the package's source, function-local
ones included, is an arrow from one module to another (a name imported from a package's
``__init__`` points at the package). Modules are grouped into the layers below; an arrow may
only point to the same or a lower layer, and the arrows between modules form no cycle.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "torchrl_dadp"

# lowest first: each may import only from its own layer and those before it
LAYERS = [
    {
        "_version",
        "_kernels",
        "_checks",
        "files",
        "mazes",
        "normalization",
        "scores",
        "runtime",
        "loggers",
    },
    {"modules"},
    {"objectives", "envs"},
    {"data"},
    {"checkpoints", "trainers"},
    {"pretrained"},
    {"loading"},
    {""},  # the package's __init__
]


def _modules() -> dict[str, Path]:
    out = {}
    for path in ROOT.rglob("*.py"):
        parts = path.relative_to(ROOT.parent).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def import_map() -> dict[str, set[str]]:
    """``{module: modules it imports}`` over the package's own modules."""
    modules = _modules()

    def known(name: str) -> str:
        while name not in modules:
            name = name.rsplit(".", 1)[0]
        return name

    graph = {}
    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
        targets = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    anchor = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                    base = f"{anchor}.{base}" if base else anchor
                if not base.startswith("torchrl_dadp"):
                    continue
                for alias in node.names:
                    full = f"{base}.{alias.name}"
                    targets.add(full if full in modules else known(base))
            elif isinstance(node, ast.Import):
                targets |= {known(a.name) for a in node.names if a.name.startswith("torchrl_dadp")}
        graph[name] = targets - {name}
    return graph


def _layer(module: str) -> int:
    top = module.split(".")[1] if "." in module else ""
    for level, names in enumerate(LAYERS):
        if top in names:
            return level
    raise AssertionError(f"{module} belongs to no layer of test_imports.LAYERS: add it there")


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(node):
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return path[path.index(nxt) :] + [nxt]
            if nxt not in state and (found := visit(nxt)):
                return found
        path.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (found := visit(node)):
            return found
    return None


def test_no_module_imports_in_a_circle():
    assert _cycle(import_map()) is None, " -> ".join(_cycle(import_map()))


def test_no_subpackage_imports_in_a_circle():
    def top(m):
        return ".".join(m.split(".")[:2])

    graph: dict[str, set[str]] = {}
    for a, targets in import_map().items():
        graph.setdefault(top(a), set()).update(top(b) for b in targets if top(b) != top(a))
    assert _cycle(graph) is None, " -> ".join(_cycle(graph))


def test_no_import_runs_back_up_the_layers():
    up = [
        f"{a} (layer {_layer(a)}) imports {b} (layer {_layer(b)})"
        for a, targets in sorted(import_map().items())
        for b in sorted(targets)
        if _layer(b) > _layer(a)
    ]
    assert not up, "\n".join(up)


# inside a subpackage, lowest first: the modules (or sub-packages) of each, by their name in it
SUBLAYERS = {
    "torchrl_dadp.modules": [
        {"layout", "defaults"},  # the packing of transitions and its inpainting; the defaults
        {"models"},  # tensor-only networks
        {"diffusion"},  # the diffusion process, samplers, the trajectory model
        {"guidance", "feasibility", "world_model"},
        {"planner"},
        {""},
    ],
    "torchrl_dadp.modules.diffusion": [{"schedules"}, {"process"}, {"model"}, {""}],
    "torchrl_dadp.modules.planner": [
        {"action_rules", "proposal"},
        {"spec", "policy"},
        {"factory"},
        {""},
    ],
    "torchrl_dadp.pretrained": [
        {"codec", "digests"},
        {"bundle"},
        {"export"},
        {"cli"},
        {"", "__main__"},
    ],
    "torchrl_dadp.data": [
        {"errors", "episodes", "returns", "windows", "formats"},
        {"readers"},
        {"transitions"},
        {"offline"},
        {"generation", "generate"},
        {""},
    ],
    "torchrl_dadp.envs": [
        {"simulator", "reference_scores", "statistics", "plots", "locomotion", "maze2d", "custom"},
        {"evaluation", "plan_check", "tasks"},
        {"planner_evaluation"},
        {""},
    ],
}


def _sublayer(package: str, module: str) -> int | None:
    """The layer of ``module`` inside ``package`` (``None``: not inside it)."""
    if module != package and not module.startswith(package + "."):
        return None
    name = module[len(package) + 1 :].split(".")[0] if module != package else ""
    for level, names in enumerate(SUBLAYERS[package]):
        if name in names:
            return level
    raise AssertionError(f"{module} belongs to no layer of test_imports.SUBLAYERS[{package!r}]")


def test_no_import_runs_back_up_inside_a_subpackage():
    """The same rule one level down: in ``modules/``, networks below the diffusion process below
    the guidance below the planner; in ``planner/``, the parts below the factory; and so on."""
    up = []
    for package in SUBLAYERS:
        for a, targets in sorted(import_map().items()):
            la = _sublayer(package, a)
            for b in sorted(targets):
                lb = _sublayer(package, b)
                if la is not None and lb is not None and lb > la:
                    up.append(f"{a} (layer {la} of {package}) imports {b} (layer {lb})")
    assert not up, "\n".join(up)


@pytest.mark.parametrize(
    "graph,cycle",
    [
        ({"a": {"b"}, "b": {"c"}, "c": set()}, None),
        ({"a": {"b"}, "b": {"c"}, "c": {"a"}}, ["a", "b", "c", "a"]),
        ({"a": {"a2"}, "a2": set(), "x": {"y"}, "y": {"x"}}, ["x", "y", "x"]),
    ],
)
def test_the_cycle_finder(graph, cycle):
    assert _cycle(graph) == cycle


def test_the_import_map_sees_function_local_and_relative_imports(tmp_path, monkeypatch):
    pkg = tmp_path / "torchrl_dadp"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "low.py").write_text("X = 1\n")
    (pkg / "sub" / "__init__.py").write_text("from .mod import f\n")
    (pkg / "sub" / "mod.py").write_text("def f():\n    from torchrl_dadp.low import X\n")
    monkeypatch.setattr(sys.modules[__name__], "ROOT", pkg)
    graph = import_map()
    assert graph["torchrl_dadp.sub.mod"] == {"torchrl_dadp.low"}
    assert graph["torchrl_dadp.sub"] == {"torchrl_dadp.sub.mod"}
