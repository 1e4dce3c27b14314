"""The package's import structure, read from its source (nothing is imported or run).

    python tools/imports.py            # each folder and the folders it imports; circles
    python tools/imports.py --check    # exit 1 if two modules (or folders) import each other

Every ``import`` counts, also one inside a function (a lazy import is still a dependency).
docs/architecture.md's table of layers is this command's output; CI runs ``--check``
through the test suite (tests/test_imports.py).
"""

from __future__ import annotations

import argparse
import ast
import sys
from pathlib import Path

PACKAGE = "sb3_corridor"


def module_graph(root: Path) -> dict[str, set[str]]:
    """``{module: modules of the package it imports}`` for every ``.py`` under ``root``
    (the package folder; a folder's ``__init__`` is the folder's own name)."""
    files = {}
    for path in sorted(root.rglob("*.py")):
        parts = path.relative_to(root.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        files[name] = path
    package = root.name

    def known(name: str) -> str | None:
        while name:
            if name in files:
                return name
            name = name.rpartition(".")[0]
        return None

    graph: dict[str, set[str]] = {name: set() for name in files}
    for name, path in files.items():
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            targets: list[str] = []
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith(package):
                targets = [f"{node.module}.{alias.name}" for alias in node.names]
            elif isinstance(node, ast.Import):
                targets = [a.name for a in node.names if a.name.startswith(package)]
            for target in targets:
                found = known(target)
                if found and found != name:
                    graph[name].add(found)
    return graph


def folder_of(module: str) -> str:
    """The package folder (``sb3_corridor.envs``) or top-level module a module lies in."""
    return ".".join(module.split(".")[:2])


def folder_graph(graph: dict[str, set[str]]) -> dict[str, set[str]]:
    """The module graph at the scale of folders (a folder's own edges left out)."""
    out: dict[str, set[str]] = {}
    for module, targets in graph.items():
        if module == PACKAGE:
            continue
        here = folder_of(module)
        out.setdefault(here, set())
        out[here] |= {folder_of(t) for t in targets if folder_of(t) not in (here, PACKAGE)}
    return out


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one node (Tarjan; iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    counter = 0
    for start in graph:
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = counter
        counter += 1
        stack.append(start)
        on_stack.add(start)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = counter
                    counter += 1
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph.get(child, ())))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    top = stack.pop()
                    on_stack.discard(top)
                    component.append(top)
                    if top == node:
                        break
                if len(component) > 1:
                    found.append(sorted(component))
    return found


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python tools/imports.py",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--root", default=str(Path(__file__).resolve().parents[1] / PACKAGE),
                        help="the package folder (default: this checkout's)")  # fmt: skip
    parser.add_argument("--check", action="store_true", help="only check for circles")
    args = parser.parse_args(argv)
    graph = module_graph(Path(args.root))
    folders = folder_graph(graph)
    found = circles(graph) + circles(folders)
    if not args.check:
        short = PACKAGE + "."
        print("| folder or module | imports |\n|---|---|")
        for name in sorted(folders, key=lambda n: (len(folders[n]), n)):
            uses = ", ".join(sorted(t.removeprefix(short) for t in folders[name])) or "-"
            print(f"| {name.removeprefix(short)} | {uses} |")
    for component in found:
        print("import circle: " + " <-> ".join(component), file=sys.stderr)
    if args.check and not found:
        print(f"no import circle among {len(graph)} modules and {len(folders)} folders")
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())
