"""The import graph, read statically (every import anywhere in a file, relative ones resolved):

- layers point down only: common/ -> services/ -> sim/ -> orchestration/ -> record/ -> cli/
  (a module imports its own layer or lower ones), and the robot bridge imports nothing above
  common/;
- no two modules import each other in a circle, directly or through others;
- ROS 2 stays in one folder: rclpy and the ROS message packages are imported only under
  common/ros2/ (the 'ros2' extra);
- transport stays out of the algorithms: zenoh is imported only under common/runtime/, and the
  algorithm cores (every module of services/<name>/ but its node.py) reach neither zenoh nor
  msgpack, directly or through the modules they import."""
from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
# the layers, bottom first: a module may import from its own layer and the ones before it
LAYERS = ("common", "services", "sim", "orchestration", "record", "cli")
PACKAGES = LAYERS
TRANSPORT = ("zenoh", "msgpack")


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imports_of(path: Path) -> set[str]:
    """Absolute names of every module `path` imports (anywhere in the file, relative resolved)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = module_name(path) if path.name == "__init__.py" else module_name(path).rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                prefix = ".".join(base + ([node.module] if node.module else []))
            else:
                prefix = node.module or ""
            out.add(prefix)
            out.update(f"{prefix}.{alias.name}" for alias in node.names)  # `from pkg import mod`
    return out


def graph() -> dict[str, set[str]]:
    files = [p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py")]
    return {module_name(p): imports_of(p) for p in files}


def test_zenoh_only_in_common_runtime():
    offenders = sorted(name for name, imps in graph().items()
                       if not name.startswith("common.runtime")
                       and any(i == "zenoh" or i.startswith("zenoh.") for i in imps))
    assert not offenders, f"zenoh imported outside common/runtime/: {offenders}"


ROS2 = ("rclpy", "geometry_msgs", "nav_msgs", "visualization_msgs", "diagnostic_msgs",
        "std_msgs", "builtin_interfaces")


def test_rclpy_only_in_common_ros2():
    offenders = sorted(f"{name} imports {i}" for name, imps in graph().items()
                       if not name.startswith("common.ros2") for i in imps
                       if i.split(".")[0] in ROS2)
    assert not offenders, f"ROS 2 imported outside common/ros2/: {offenders}"
    assert reaches(graph(), "common.ros2.base", ("rclpy",))   # the scan sees it


def reaches(g: dict[str, set[str]], start: str, targets=TRANSPORT) -> list[str] | None:
    """An import chain from `start` to one of `targets`, or None."""
    stack, seen = [(start, [start])], {start}
    while stack:
        mod, chain = stack.pop()
        for imp in g.get(mod, ()):
            top = imp.split(".")[0]
            if top in targets:
                return chain + [imp]
            cand = internal(g, imp)
            if cand is not None and cand not in seen:
                seen.add(cand)
                stack.append((cand, chain + [cand]))
    return None


def cores(g: dict[str, set[str]]) -> list[str]:
    return sorted(name for name in g if name.startswith("services.") and name.count(".") == 2
                  and not name.endswith(".node"))


def test_cores_import_neither_zenoh_nor_msgpack():
    g = graph()
    assert cores(g), "no algorithm core found under services/"
    chains = {core: reaches(g, core) for core in cores(g)}
    bad = {core: " -> ".join(chain) for core, chain in chains.items() if chain}
    assert not bad, f"algorithm cores reach transport: {bad}"


def test_the_scan_sees_an_import():
    """The scan is not blind: the codec reaches msgpack and the runner zenoh."""
    g = graph()
    assert reaches(g, "common.codec", ("msgpack",))
    assert reaches(g, "common.runtime.zenoh_runner", ("zenoh",))
    assert reaches(g, "cli.monitor", ("zenoh",))  # through common.runtime


def internal(g: dict[str, set[str]], imp: str) -> str | None:
    """The module of the tree that an imported name is (or whose attribute it is), or None."""
    for cand in (imp, imp.rpartition(".")[0]):
        if cand in g:
            return cand
    return None


def layer_violations(g: dict[str, set[str]]) -> list[str]:
    rank = {name: i for i, name in enumerate(LAYERS)}
    out = []
    for mod, imps in g.items():
        for imp in imps:
            top = imp.split(".")[0]
            if top in rank and rank[top] > rank[mod.split(".")[0]]:
                out.append(f"{mod} imports {imp} (layer {top} is above {mod.split('.')[0]})")
    return sorted(out)


def cycles(g: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan), each a circle."""
    edges = {m: sorted({t for i in imps if (t := internal(g, i)) and t != m}) for m, imps in g.items()}
    index, low, on_stack, stack, out = {}, {}, set(), [], []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in edges[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return out


def test_layers_point_down():
    bad = layer_violations(graph())
    assert not bad, "imports pointing up the layers:\n" + "\n".join(bad)


def test_robot_bridge_imports_nothing_above_common():
    g = graph()
    bridge = [m for m in g if m.startswith("services.robot_bridge")]
    assert bridge
    bad = sorted(f"{m} imports {i}" for m in bridge for i in g[m]
                 if i.split(".")[0] in LAYERS and i.split(".")[0] != "common"
                 and not i.startswith("services.robot_bridge"))
    assert not bad, bad


def test_no_import_circles():
    found = cycles(graph())
    assert not found, f"modules that import each other in a circle: {found}"


def test_the_layer_checks_see_a_violation():
    """The checks are not blind: an upward import and a circle planted in a copy of the graph
    are found."""
    g = {m: set(i) for m, i in graph().items()}
    g["common.geometry"].add("sim.scenarios")
    assert layer_violations(g) == ["common.geometry imports sim.scenarios "
                                   "(layer sim is above common)"]
    g = {m: set(i) for m, i in graph().items()}
    g["common.geometry"].add("common.config")
    g["common.config"].add("common.geometry")
    assert ["common.config", "common.geometry"] in cycles(g)
