"""The layout's rules, checked on the source: imports run one way, no cycles, no upward names.

Layers, lowest first: ``perception`` (the detector; nothing of the project) -> ``planning`` ->
``station``, and inside the station ``runtime`` | ``objects`` -> ``sim`` -> ``labels`` -> ``data`` | ``loop``
-> ``trials`` -> ``commands``. A module may import its own package and any lower layer; two
packages on the same rank (``data``, ``loop``) may not import each other. Lazy imports inside
functions count, and so do dotted or slashed module names in strings (a registry entry naming a
higher layer is an upward dependency too).

Also: no module imports another only for its side effects (a name imported and never used, with
an allow-list of real needs), and only perception/__init__.py and perception/weights.py spell the
models folder or a shipped weights file (everyone else resolves a name through them).
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("perception", "planning", "station")
RANK = {"perception": 0, "planning": 1, "station.runtime": 2, "station.objects": 2, "station.sim": 3,
        "station.labels": 4, "station.data": 5, "station.loop": 5, "station.trials": 6,
        "station.commands": 7, "station.cli": 8, "station": 9}
NAME = re.compile(r"\b(perception|planning|station)((?:[./][a-z_]+)+)")


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            out[name] = path
    return out


def _layer(module: str) -> str:
    """The layer a dotted module name belongs to (the longest RANK key that prefixes it)."""
    best = ""
    for key in RANK:
        if (module == key or module.startswith(key + ".")) and len(key) > len(best):
            best = key
    return best


def _imports(path: Path, known: set[str]) -> tuple[set[str], set[str]]:
    """(modules imported anywhere in the file, project module names mentioned in strings)."""
    tree = ast.parse(path.read_text(), str(path))
    imported: set[str] = set()
    named: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            imported |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            imported.add(node.module)
            imported |= {f"{node.module}.{a.name}" for a in node.names
                         if f"{node.module}.{a.name}" in known}
        elif isinstance(node, ast.Constant) and isinstance(node.value, str):
            for m in NAME.finditer(node.value):
                named.add((m.group(1) + m.group(2)).replace("/", ".").removesuffix(".py"))
    project = {m for m in imported if m.split(".")[0] in PACKAGES}
    return project, named


def _edges():
    mods = _modules()
    known = set(mods)
    return mods, {name: _imports(path, known) for name, path in mods.items()}


def _allowed(src: str, dst: str) -> bool:
    a, b = _layer(src), _layer(dst)
    if not b or a == b:                            # not ours; own package
        return True
    if dst == "station":                           # the package root (it only imports torchvision)
        return a.startswith("station")
    return RANK[b] < RANK[a]


def test_every_module_belongs_to_a_layer():
    mods, _ = _edges()
    assert len(mods) > 40
    assert all(_layer(m) for m in mods), [m for m in mods if not _layer(m)]


def test_imports_run_one_way():
    _, edges = _edges()
    bad = [f"{src} imports {dst}" for src, (imported, _) in edges.items() for dst in imported
           if not _allowed(src, dst)]
    assert not bad, "\n".join(bad)


def test_no_lower_layer_names_a_higher_one_in_a_string():
    _, edges = _edges()
    bad = [f"{src} names {dst!r}" for src, (_, named) in edges.items() for dst in named
           if _layer(dst) and not _allowed(src, dst)]
    assert not bad, "\n".join(bad)


def test_no_import_cycles():
    mods, edges = _edges()

    def target(dst: str) -> str | None:     # the module a dotted import resolves to
        while dst and dst not in mods:
            dst = dst.rpartition(".")[0]
        return dst or None

    graph = {src: {t for d in imported if (t := target(d)) and t != src
                   and not src.startswith(t + ".")}          # a package's own __init__
             for src, (imported, _) in edges.items()}
    state: dict[str, int] = {}
    stack: list[str] = []
    cycles: list[str] = []

    def visit(node: str) -> None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                cycles.append(" -> ".join(stack[stack.index(nxt):] + [nxt]))
            elif nxt not in state:
                visit(nxt)
        stack.pop()
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node)
    assert not cycles, "\n".join(cycles)


def test_the_rules_catch_violations():
    assert not _allowed("planning.grasp_source", "station.labels.oracle")
    assert not _allowed("station.data.generate", "station.loop.environment")
    assert not _allowed("perception.detector", "planning.motion")
    assert _allowed("station.trials.driver", "station.loop.pick_fsm")
    assert _allowed("station.loop.selector", "station.loop.detector_system")
    assert not _allowed("planning.geometric", "station.labeller")   # a name nothing defines


# ---- no import for its side effects ------------------------------------------------------------
# (module, imported name) pairs that stay although the module never uses the name, and why. Every
# entry must still be needed (a stale one fails too).
SIDE_EFFECT_IMPORTS = {
    ("station", "torchvision"): "import order: torchvision before Drake's VTK renderer (segfault)",
    ("station.loop.detector_system", "perception.detector"): "import order: torch._dynamo before "
                                                              "any render (segfault)",
    ("perception.onnx_backend", "onnxruntime"): "is the optional dependency installed?",
    ("perception.onnx_backend", "onnx"): "is the optional dependency installed?",
    ("perception.onnx_backend", "onnxscript"): "is the optional dependency installed?",
    ("station.commands.export_onnx", "onnxruntime"): "is the optional dependency installed?",
    ("station.data.files", "perception.reporting.write_text"): "re-exported (files.write_text)",
}


def _dotted(node: ast.AST) -> str | None:
    parts = []
    while isinstance(node, ast.Attribute):
        parts.append(node.attr)
        node = node.value
    if not isinstance(node, ast.Name):
        return None
    return ".".join([node.id, *reversed(parts)])


def _used_names(scope: ast.AST) -> set[str]:
    """Every name and dotted prefix read in ``scope`` (``a.b.c`` -> a, a.b, a.b.c), and the strings
    of an ``__all__`` list."""
    used: set[str] = set()
    for node in ast.walk(scope):
        if isinstance(node, (ast.Name, ast.Attribute)) and (d := _dotted(node)):
            parts = d.split(".")
            used |= {".".join(parts[:i]) for i in range(1, len(parts) + 1)}
        elif isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id == "__all__"
                                                  for t in node.targets):
            used |= {c.value for c in ast.walk(node.value) if isinstance(c, ast.Constant)}
    return used


def _unused_imports(path: Path) -> set[str]:
    """The names a module imports and never uses: a module-level import anywhere in the module, one
    inside a function in that function (``import a.b`` must use ``a.b``, not only ``a``). A
    ``# noqa: F401`` does not hide one; names in ``__all__`` are used."""
    tree = ast.parse(path.read_text(), str(path))
    scopes: dict[ast.AST, ast.AST] = {}              # import node -> its innermost function (or module)

    def visit(node: ast.AST, scope: ast.AST) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.Import, ast.ImportFrom)):
                scopes[child] = scope
            visit(child, child if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)) else scope)

    visit(tree, tree)
    used = {scope: _used_names(scope) for scope in set(scopes.values())}
    out: set[str] = set()
    for node, scope in scopes.items():
        if isinstance(node, ast.Import):
            pairs = [(a.asname or a.name, a.name) for a in node.names]
        elif node.module != "__future__":
            pairs = [(a.asname or a.name, f"{node.module}.{a.name}") for a in node.names]
        else:
            continue
        out |= {full for bound, full in pairs if bound not in used[scope]}
    return out


def test_no_module_imports_another_only_for_its_side_effects():
    mods, _ = _edges()
    found = {(name, imp) for name, path in mods.items() for imp in _unused_imports(path)}
    bad = sorted(found - set(SIDE_EFFECT_IMPORTS))
    assert not bad, "imported and never used (build it explicitly, or use the name):\n" + "\n".join(
        f"{m}: {i}" for m, i in bad)
    stale = sorted(set(SIDE_EFFECT_IMPORTS) - found)
    assert not stale, f"allow-list entries no longer needed: {stale}"


def test_the_side_effect_check_catches_one(tmp_path):
    p = tmp_path / "m.py"
    p.write_text("import station.loop.sources\nimport os  # noqa: F401\nfrom station import cli\n"
                 "import planning.motion\nx = planning.motion.IIWA_SDF\n__all__ = ['cli']\n"
                 "import sys\ndef f():\n    import sys, json\n    return sys.argv\n"
                 "def g():\n    import numpy as np  # noqa: F401\n    return sys.path\n")
    assert _unused_imports(p) == {"station.loop.sources", "os", "json", "numpy"}


# ---- one resolver for the shipped weights, one models folder -----------------------------------
# The only modules that may spell the models folder or a shipped weights file: perception/__init__.py
# (MODELS_DIR) and perception/weights.py (WEIGHTS_DIR, the SHIPPED table, resolve_weights).
PATH_OWNERS = {"perception", "perception.weights"}


def _path_spelling(path: Path) -> list[str]:
    """Path joins that build the models folder or a weights file by name: ``X / "models"``,
    ``X / "detector"``, ``X / f"{name}.pt"``, ``X / "<shipped name>.pt"``."""
    from perception.weights import SHIPPED

    def tail(node: ast.AST) -> str | None:
        if isinstance(node, ast.Constant) and isinstance(node.value, str):
            return node.value
        if isinstance(node, ast.JoinedStr):
            last = node.values[-1] if node.values else None
            return "{}" + last.value if isinstance(last, ast.Constant) else "{}"
        return None

    shipped = {f"{n}.pt" for n in SHIPPED}
    bad = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Div):
            for side in (node.left, node.right):
                s = tail(side)
                if s is not None and (s in ("models", "detector") or s in shipped
                                      or (s.startswith("{}") and s.endswith(".pt"))):
                    bad.append(f"line {node.lineno}: {ast.unparse(node)}")
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "Path":
            s = tail(node.args[0]) if node.args else None
            if s is not None and ("models/" in s or s.split("/")[-1] in shipped):
                bad.append(f"line {node.lineno}: {ast.unparse(node)}")
    return bad


def test_each_shipped_weights_name_resolves_in_one_place():
    mods, _ = _edges()
    bad = [f"{name} {b}" for name, path in mods.items() if name not in PATH_OWNERS
           for b in _path_spelling(path)]
    assert not bad, ("the models folder or a weights file built by hand (use perception.MODELS_DIR, "
                     "perception.weights.resolve_weights / SHIPPED):\n" + "\n".join(bad))


def test_the_path_check_catches_one(tmp_path):
    p = tmp_path / "m.py"
    p.write_text("from pathlib import Path\nA = Path(__file__).parents[1] / 'models'\n"
                 "B = A / 'detector' / f'{x}.pt'\nC = Path('models/detector/ggcnn.pt')\n"
                 "D = out / 'model.pt'\n")
    assert len(_path_spelling(p)) == 4
