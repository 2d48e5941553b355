"""The layering of the code, read from its imports (every import, those inside functions too).

Each module belongs to one layer; a module imports only from its own layer or below. So the
simulator never imports a policy, library code never reaches a node (nor rclpy), and the
robot-side control code never reaches the sim bridge or the evaluation.
"""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("crowdnav_dsrnn", "perception", "sim_bridge")

# Lowest first. A module is placed by the longest prefix of its dotted name found here.
LAYERS = (
    ("base", ("crowdnav_dsrnn.frames", "crowdnav_dsrnn.paths", "crowdnav_dsrnn.seeds", "crowdnav_dsrnn.strict_json",
              "crowdnav_dsrnn.outputs", "crowdnav_dsrnn.argtypes", "crowdnav_dsrnn.health", "crowdnav_dsrnn.bags", "crowdnav_dsrnn.config")),
    ("simulator", ("crowdnav_dsrnn.sim", "crowdnav_dsrnn.envs", "crowdnav_dsrnn")),
    ("policies", ("crowdnav_dsrnn.policies",)),
    ("learning", ("crowdnav_dsrnn.rl",)),
    ("methods", ("crowdnav_dsrnn.methods",)),
    ("robot library", ("crowdnav_dsrnn.control", "crowdnav_dsrnn.ros_interface", "crowdnav_dsrnn.launch_spec",
                       "perception")),
    ("sim bridge and evaluation", ("sim_bridge", "crowdnav_dsrnn.eval")),
    ("nodes", ("crowdnav_dsrnn.nodes", "perception.perception_node", "perception.lidar_people_node",
               "sim_bridge.crowdsim_node")),
    ("commands", ("crowdnav_dsrnn.graph", "crowdnav_dsrnn.graph_processes", "crowdnav_dsrnn.graph_monitor",
                  "crowdnav_dsrnn.replay", "crowdnav_dsrnn.demo", "crowdnav_dsrnn.cli")),
)
ROS_LAYERS = ("nodes", "commands")
"""The only layers whose modules may import rclpy."""


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for package in PACKAGES for p in sorted((ROOT / package).rglob("*.py"))}


def _imports(path: Path, modules: dict[str, Path]) -> tuple[set[str], set[str]]:
    """(the project's modules that ``path`` imports, the top-level names of every import)."""
    own, top = set(), set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            # "from a.b import c": the module a.b.c if there is one, else a.b.
            names = [f"{node.module}.{a.name}" if f"{node.module}.{a.name}" in modules else node.module
                     for a in node.names]
        else:
            continue
        for name in names:
            top.add(name.split(".")[0])
            while name and name not in modules:
                name = name.rpartition(".")[0]
            if name:
                own.add(name)
    return own, top


def _layer(module: str) -> int:
    best, layer = -1, None
    for k, (_, prefixes) in enumerate(LAYERS):
        for prefix in prefixes:
            if (module == prefix or module.startswith(prefix + ".")) and len(prefix) > best:
                best, layer = len(prefix), k
    if layer is None or (best == len("crowdnav_dsrnn") and module != "crowdnav_dsrnn"):
        pytest.fail(f"{module} is in no layer: add it to LAYERS in {Path(__file__).name}")
    return layer


@pytest.fixture(scope="module")
def graph():
    modules = _modules()
    return {m: _imports(p, modules) for m, p in modules.items()}


def test_no_module_imports_from_a_higher_layer(graph):
    names = [name for name, _ in LAYERS]
    wrong = [f"{m} ({names[_layer(m)]}) imports {t} ({names[_layer(t)]})"
             for m, (own, _) in sorted(graph.items()) for t in sorted(own) if _layer(t) > _layer(m)]
    assert wrong == []


def test_library_code_never_imports_rclpy(graph):
    ros = {k for k, (name, _) in enumerate(LAYERS) if name in ROS_LAYERS}
    assert sorted(m for m, (_, top) in graph.items() if "rclpy" in top and _layer(m) not in ros) == []


def test_no_import_cycle(graph):
    """Between modules (a package's ``__init__`` importing its own modules aside)."""
    edges = {m: {t for t in own if t != m and not m.startswith(t + ".")} for m, (own, _) in graph.items()}
    done: set[str] = set()

    def visit(m: str, path: list[str]) -> list[str] | None:
        if m in path:
            return path[path.index(m):] + [m]
        if m in done:
            return None
        for t in sorted(edges.get(m, ())):
            cycle = visit(t, path + [m])
            if cycle:
                return cycle
        done.add(m)
        return None

    for m in sorted(edges):
        cycle = visit(m, [])
        assert cycle is None, " -> ".join(cycle)


def test_the_checks_see_a_violation(tmp_path):
    """The parser finds an import inside a function, and a planted upward import is caught."""
    modules = {"crowdnav_dsrnn.sim.env": None, "crowdnav_dsrnn.policies": None}
    planted = tmp_path / "env.py"
    planted.write_text("import numpy\n\n\ndef f():\n    from crowdnav_dsrnn.policies import make_baseline\n",
                       encoding="utf-8")
    own, top = _imports(planted, modules)
    assert own == {"crowdnav_dsrnn.policies"} and top == {"numpy", "crowdnav_dsrnn"}
    assert _layer("crowdnav_dsrnn.policies") > _layer("crowdnav_dsrnn.sim.env")
    with pytest.raises(pytest.fail.Exception, match="no layer"):
        _layer("crowdnav_dsrnn.new_module")
