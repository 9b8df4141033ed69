"""The package's layers, read from the source: imports point down only and never close a circle.

errors, files and presets (the group options' YAML files read onto their schemas: the ground floor) < physics (what would be hardware) < learning (the MBNN and its training) <
deploy (the exported step: C99, ONNX) and report (tables, figures), which import neither each other nor anything
above < experiments (the script bodies) < bench (the speed figures, which time the experiments) < cli (the config
store, run-directory guards, sweep callbacks: what the scripts call); ``lugre_torch/__init__.py`` (the public
API) above them all. Every import counts, also one inside a function.
"""
from __future__ import annotations

import ast
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "lugre_torch"
RANK = {"errors": 0, "files": 0, "presets": 0, "physics": 1, "learning": 2, "deploy": 3, "report": 3, "experiments": 4,
        "bench": 5, "cli": 6}


def module_name(path: Path) -> str:
    parts = path.relative_to(PKG.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports(path: Path) -> set[str]:
    """The lugre_torch modules a file imports (resolved relative imports; 'from X import name' counts X)."""
    tree = ast.parse(path.read_text())
    pkg = module_name(path) if path.name == "__init__.py" else module_name(path).rsplit(".", 1)[0]
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.startswith("lugre_torch")}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if not mod.startswith("lugre_torch"):
                continue
            found.add(mod)
            for alias in node.names:  # 'from lugre_torch.physics import _kernels' imports a module
                if (PKG.parent / (mod.replace(".", "/") + f"/{alias.name}.py")).exists():
                    found.add(f"{mod}.{alias.name}")
    return found


def graph() -> dict[str, set[str]]:
    return {module_name(p): imports(p) for p in PKG.rglob("*.py")}


def layer(mod: str) -> str | None:
    parts = mod.split(".")
    return parts[1] if len(parts) > 1 else None  # None: the package itself (the public API)


def test_the_layers_exist_as_subpackages():
    for sub in [name for name, rank in RANK.items() if rank > 0]:
        assert (PKG / sub / "__init__.py").is_file()
    flat = sorted(p.name for p in PKG.glob("*.py"))
    assert flat == ["__init__.py", "errors.py", "files.py", "presets.py"], flat


def test_imports_point_down_only():
    bad = []
    for mod, deps in graph().items():
        here = layer(mod)
        if here is None:
            continue
        for dep in deps:
            there = layer(dep)
            # up, or sideways into another package of the same rank (deploy <-> report)
            if there is None or RANK[there] > RANK[here] or (RANK[there] == RANK[here] > 0 and there != here):
                bad.append(f"{mod} -> {dep}")
    assert not bad, "imports that point up: " + ", ".join(sorted(bad))


def test_no_import_cycles():
    g = graph()
    # a module's package __init__ is imported with it; treat 'a.b' and 'a.b.__init__' as one node
    state: dict[str, int] = {}
    cycle: list[str] = []

    def visit(node: str, path: list[str]) -> bool:
        state[node] = 1
        for dep in sorted(g.get(node, ())):
            if dep == node:
                continue
            if state.get(dep) == 1:
                cycle.extend(path[path.index(dep):] + [dep] if dep in path else [node, dep])
                return True
            if state.get(dep) is None and visit(dep, path + [dep]):
                return True
        state[node] = 2
        return False

    for node in sorted(g):
        if state.get(node) is None and visit(node, [node]):
            break
    assert not cycle, " -> ".join(cycle)


def test_the_rule_catches_an_upward_import(tmp_path):
    """The checker itself: an import of learning from physics is found as one."""
    f = tmp_path / "lugre_torch" / "physics" / "x.py"
    f.parent.mkdir(parents=True)
    f.write_text("from ..learning.mbnn import LuGreMBNN\n")
    global PKG
    saved, PKG = PKG, tmp_path / "lugre_torch"
    try:
        assert imports(f) == {"lugre_torch.learning.mbnn"}
    finally:
        PKG = saved


def test_the_library_does_not_import_the_tests_references():
    """Code used only as a test reference lives in tests/references/; no lugre_torch module imports it."""
    bad = []
    for path in PKG.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) and not node.level else [])
            bad += [f"{module_name(path)} -> {n}" for n in names if n.split(".")[0] in ("references", "tests", "conftest")]
    assert not bad, bad
    assert (Path(__file__).parent / "references" / "plant_torch.py").is_file()


def index_names() -> set[str]:
    """The names ``physics.layout`` declares: the vectors' offsets and sizes, the compensator codes."""
    from lugre_torch.physics import layout

    names = {name for lay in layout.LAYOUTS for name in lay.constants()}
    return names | {n for n in vars(layout) if n.startswith("COMP_")} | {"N_RIPPLE", "COMPENSATOR_KINDS",
                                                                        "MBNN_KIND_CODES"}


def private_constants(path: Path) -> list[str]:
    """Index constants (``index_names``) a file takes from the private ``_kernels`` module: ``from ._kernels import
    P_J`` or ``K.P_J`` on a name bound to that module."""
    index = index_names()
    tree = ast.parse(path.read_text())
    aliases, found = set(), []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if (node.module or "").endswith("_kernels"):
                found += [a.name for a in node.names if a.name in index]
            for a in node.names:
                if a.name == "_kernels":
                    aliases.add(a.asname or a.name)
        elif isinstance(node, ast.Import):
            aliases |= {a.asname for a in node.names if a.name.endswith("._kernels") and a.asname}
    for node in ast.walk(tree):
        if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in aliases
                and node.attr in index):
            found.append(f"{node.value.id}.{node.attr}")
    return found


def test_no_module_takes_index_constants_from_the_private_kernels():
    """The vectors' offsets come from ``physics.layout`` (declared once); ``_kernels`` is imported for its functions."""
    paths = [p for p in PKG.rglob("*.py") if p.name != "_kernels.py"]
    paths += list((Path(__file__).parent).rglob("*.py"))
    bad = {str(p.relative_to(PKG.parent)): c for p in paths if (c := private_constants(p))}
    assert not bad, bad


def test_the_private_constants_rule_catches_both_forms(tmp_path):
    f = tmp_path / "x.py"
    f.write_text("from . import _kernels as K\nfrom ._kernels import P_J, closed_loop\nx = K.C_KP + K.closed_loop + K.GAMMA\n")
    assert sorted(private_constants(f)) == ["K.C_KP", "P_J"]
