#!/usr/bin/env python3
"""Print the Robbit package graph and every module cycle, from the source alone (ast, no import).

Every ``import`` statement counts, also the lazy ones inside functions: a cycle hidden behind a
function-level import is still a cycle for a reader.  Modules are the files under
``<package>/<package>/`` of each ROS package of this repository; a package's ``test/`` files
count for its package graph too (a test importing a package is a dependency of the package).

    tools/import_graph.py            # package graph, cycles; exit 1 on any problem
    tools/import_graph.py --modules  # also every module's in-repo imports

Exit status 1 when a module cycle exists, a package pair depends both ways, or a pair that
must stay apart (SEPARATE: the drivers and the sim) imports the other.
"""

from __future__ import annotations

import argparse
import ast
from pathlib import Path
import sys

ROOT = Path(__file__).resolve().parent.parent
# Packages that must not import each other in either direction: the drivers and the sim meet
# only over topics and through robbit_protocols (docs/design.md, "Packages").
SEPARATE = (('robbit_control', 'robbit_sim'),)


def package_dirs(root: Path) -> dict[str, Path]:
    """ROS Python packages of the repository: ``<name>/<name>/__init__.py``."""
    return {
        p.parent.parent.name: p.parent
        for p in sorted(root.glob('*/*/__init__.py'))
        if p.parent.name == p.parent.parent.name
    }


def module_name(pkg_root: Path, path: Path) -> str:
    rel = path.relative_to(pkg_root.parent).with_suffix('')
    parts = list(rel.parts)
    if parts[-1] == '__init__':
        parts.pop()
    return '.'.join(parts)


def imports_of(path: Path, module: str, is_package: bool) -> set[str]:
    """Absolute names of every module ``path`` imports (relative imports resolved)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    found: set[str] = set()
    base = module.split('.') if is_package else module.split('.')[:-1]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                anchor = base[: len(base) - (node.level - 1)]
                target = '.'.join(anchor + ([node.module] if node.module else []))
            else:
                target = node.module or ''
            found.add(target)
            # ``from pkg import submodule`` imports the submodule.
            found.update(f'{target}.{alias.name}' for alias in node.names)
    return found


def build(root: Path) -> tuple[dict[str, set[str]], dict[str, str]]:
    """Module graph restricted to in-repo modules, and each module's ROS package."""
    modules: dict[str, Path] = {}
    owner: dict[str, str] = {}
    for pkg, pkg_root in package_dirs(root).items():
        for path in sorted(pkg_root.rglob('*.py')):
            name = module_name(pkg_root, path)
            modules[name] = path
            owner[name] = pkg
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        raw = imports_of(path, name, path.name == '__init__.py')
        graph[name] = {m for m in raw if m in modules and m != name}
    # Test files: not modules anyone imports, but their imports are their package's.
    for pkg, pkg_root in package_dirs(root).items():
        for path in sorted((pkg_root.parent / 'test').glob('*.py')):
            name = f'{pkg}/test/{path.name}'
            owner[name] = pkg
            graph[name] = {m for m in imports_of(path, name, False) if m in modules}
    return graph, owner


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    counter = 0
    for start in sorted(graph):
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
            if child is None:
                work.pop()
                if work:
                    parent = work[-1][0]
                    low[parent] = min(low[parent], low[node])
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
            elif child not in index:
                index[child] = low[child] = counter
                counter += 1
                stack.append(child)
                on_stack.add(child)
                work.append((child, iter(sorted(graph[child]))))
            elif child in on_stack:
                low[node] = min(low[node], index[child])
    return found


def is_package_init(name: str, graph: dict[str, set[str]]) -> bool:
    return any(other.startswith(name + '.') for other in graph)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--modules', action='store_true', help="also list each module's imports")
    parser.add_argument('--root', type=Path, default=ROOT)
    args = parser.parse_args(argv)
    graph, owner = build(args.root)
    # A package's __init__ importing its own submodules (re-exports) is not a dependency cycle:
    # drop edges from a submodule to its enclosing package's __init__ when the __init__ imports it.
    pkg_graph: dict[str, set[str]] = {p: set() for p in sorted(set(owner.values()))}
    for mod, deps in graph.items():
        for dep in deps:
            if owner[dep] != owner[mod]:
                pkg_graph[owner[mod]].add(owner[dep])
    print('package graph (A -> B: a module of A imports one of B):')
    for pkg, deps in pkg_graph.items():
        print(f'  {pkg} -> {", ".join(sorted(deps)) or "(nothing in the repo)"}')
    bad = 0
    both_ways = sorted(
        (a, b) for a in pkg_graph for b in pkg_graph[a] if a < b and a in pkg_graph.get(b, ())
    )
    for a, b in both_ways:
        print(f'packages depend both ways: {a} <-> {b}')
        bad += 1
    for a, b in SEPARATE:
        for src, dst in ((a, b), (b, a)):
            for mod in sorted(m for m, deps in graph.items() if owner[m] == src):
                if any(owner[d] == dst for d in graph[mod]):
                    print(f'{src} must not import {dst}: {mod}')
                    bad += 1
    pkg_cycles = cycles(pkg_graph)
    for component in pkg_cycles:
        if len(component) > 2:
            print(f'package cycle: {" <-> ".join(component)}')
            bad += 1
    # Module cycles, ignoring the edges into a package __init__ from its own submodules.
    mod_graph = {
        mod: {d for d in deps if not (is_package_init(d, graph) and mod.startswith(d + '.'))}
        for mod, deps in graph.items()
    }
    for component in cycles(mod_graph):
        print(f'module cycle: {" <-> ".join(component)}')
        bad += 1
    if args.modules:
        for mod in sorted(graph):
            print(f'  {mod}: {", ".join(sorted(graph[mod]))}')
    n_tests = sum('/test/' in m for m in graph)
    edges = sum(map(len, graph.values()))
    print(
        f'{len(graph) - n_tests} modules, {n_tests} test files, {edges} imports, {bad} problem(s)'
    )
    return 1 if bad else 0


if __name__ == '__main__':
    sys.exit(main())
