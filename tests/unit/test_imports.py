"""Transport stays out of the algorithms: zenoh is imported only under common/runtime/, and the
algorithm cores (every module of services/<name>/ but its node.py) reach neither zenoh nor
msgpack, directly or through the modules they import (a static scan of the import graph)."""
from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("common", "services")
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


def reaches(g: dict[str, set[str]], start: str, targets=TRANSPORT) -> list[str] | None:
    """An import chain from `start` to one of `targets`, or None."""
    stack, seen = [(start, [start])], {start}
    while stack:
        mod, chain = stack.pop()
        for imp in g.get(mod, ()):
            top = imp.split(".")[0]
            if top in targets:
                return chain + [imp]
            # an internal module (or the package whose __init__ it is)
            for cand in (imp, imp.rpartition(".")[0]):
                if cand in g and cand not in seen:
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
    assert reaches(g, "common.commands.monitor", ("zenoh",))  # through common.runtime
