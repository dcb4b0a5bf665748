"""The dependency arrows point one way (docs/design.md, "Layout and layering").

The imports of every project module (module-level and inside functions: a lazy import is
still a dependency) are read from the source with ``ast``, without importing anything, and
checked for:

* no import cycle among project modules;
* the layers aircraft/actuators → aero → dynamics → env → (rollout, recording, analysis,
  sysid) → agents → entry points: no module imports a module of a later layer, and no module
  of ``highalpha_env`` (its CLI modules included) imports ``agents``: the ``highalpha`` command
  reaches the controllers through the registry :mod:`highalpha_env.policy`, which ``agents``
  fills through an entry point;
* no private cross-module import (``from m import _name`` of another module's private name);
* nothing imports the entry points ``eval.py`` and ``train.py``.

Each rule is also run on a small synthetic tree that breaks it, so a checker that finds
nothing cannot pass unnoticed.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("highalpha_env", "agents")
ENTRY_POINTS = ("eval", "train")

#: Layer of a module (by name prefix, longest match wins); a module may import only modules
#: of its own or an earlier layer.
LAYERS = {
    "highalpha_env.aircraft": 0, "highalpha_env.actuators": 0, "highalpha_env.delay": 0,
    "highalpha_env.turbulence": 0, "highalpha_env.policy": 0, "highalpha_env.paper": 0,
    "highalpha_env.aero": 1, "highalpha_env.param_scale": 1,
    "highalpha_env.dynamics": 2, "highalpha_env.nonlinear_rhs": 2, "highalpha_env.stepper_kernel": 2,
    "highalpha_env.env": 3, "highalpha_env.task": 3, "highalpha_env.components": 3,
    "highalpha_env.vector_env": 4, "highalpha_env.rollout": 4, "highalpha_env.recording": 4,
    "highalpha_env.analysis": 5,
    "highalpha_env.sysid": 5,
    "highalpha_env": 6,  # the package itself (its __init__ and the dispatcher cli.py)
    "agents": 7,
    "eval": 8, "train": 8,
}


def module_files(root: Path) -> dict[str, Path]:
    """Project module name -> file, for the packages and the entry points under ``root``."""
    mods = {}
    for pkg in PACKAGES:
        for f in sorted((root / pkg).rglob("*.py")):
            parts = list(f.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            mods[".".join(parts)] = f
    for e in ENTRY_POINTS:
        if (root / f"{e}.py").is_file():
            mods[e] = root / f"{e}.py"
    return mods


def is_package(name: str, mods: dict) -> bool:
    return mods[name].name == "__init__.py"


def imports_of(name: str, mods: dict) -> list[tuple[str, list[str], int]]:
    """(imported project module, names taken from it, line) for every import in ``name``."""
    tree = ast.parse(mods[name].read_text(), str(mods[name]))
    base = name.split(".") if is_package(name, mods) else name.split(".")[:-1]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                target = a.name
                while target and target not in mods:
                    target = target.rpartition(".")[0]
                if target:
                    out.append((target, [], node.lineno))
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                pkg = base[:len(base) - node.level + 1]
                src = ".".join(pkg + ([node.module] if node.module else []))
            else:
                src = node.module or ""
            if src not in mods:
                continue
            taken = []
            for a in node.names:
                sub = f"{src}.{a.name}"
                if sub in mods:  # `from pkg import submodule`
                    out.append((sub, [], node.lineno))
                else:
                    taken.append(a.name)
            if taken:
                out.append((src, taken, node.lineno))
    return out


def graph(mods: dict) -> dict[str, set[str]]:
    """Module -> the project modules its import statements execute (targets and their packages,
    except the importer's own ancestors, which are already executing)."""
    g = {}
    for name in mods:
        own = {".".join(name.split(".")[:i]) for i in range(1, name.count(".") + 1)}
        edges = set()
        for target, _, _ in imports_of(name, mods):
            parts = target.split(".")
            for i in range(1, len(parts) + 1):
                t = ".".join(parts[:i])
                if t in mods and t not in own and t != name:
                    edges.add(t)
        g[name] = edges
    return g


def find_cycle(g: dict[str, set[str]]) -> list[str] | None:
    """One import cycle as a list of modules (first == last), or None."""
    state, stack = {}, []

    def visit(u):
        state[u] = 1
        stack.append(u)
        for v in sorted(g.get(u, ())):
            if state.get(v) == 1:
                return stack[stack.index(v):] + [v]
            if v not in state:
                c = visit(v)
                if c:
                    return c
        stack.pop()
        state[u] = 2
        return None

    for u in sorted(g):
        if u not in state:
            c = visit(u)
            if c:
                return c
    return None


def layer(name: str) -> int | None:
    best = None
    for prefix, rank in LAYERS.items():
        if name == prefix or name.startswith(prefix + "."):
            if best is None or len(prefix) > len(best[0]):
                best = (prefix, rank)
    return None if best is None else best[1]


def violations(root: Path) -> dict[str, list[str]]:
    """Every rule of the module docstring, checked on the tree under ``root``."""
    mods = module_files(root)
    g = graph(mods)
    out = {"cycle": [], "layer": [], "library imports agents": [], "private": [], "entry point imported": []}
    cyc = find_cycle(g)
    if cyc:
        out["cycle"].append(" -> ".join(cyc))
    for name in mods:
        for target, taken, line in imports_of(name, mods):
            where = f"{mods[name].relative_to(root)}:{line}"
            lu, lt = layer(name), layer(target)
            if lu is not None and lt is not None and lt > lu:
                out["layer"].append(f"{where}: {name} (layer {lu}) imports {target} (layer {lt})")
            if name.startswith("highalpha_env") and target.startswith("agents"):
                out["library imports agents"].append(f"{where}: {name} imports {target}")
            if target in ENTRY_POINTS:
                out["entry point imported"].append(f"{where}: {name} imports the entry point {target}")
            private = [t for t in taken if t.startswith("_") and not t.startswith("__")]
            if private and target != name:
                out["private"].append(f"{where}: {name} takes {', '.join(private)} from {target}")
    return out


@pytest.fixture(scope="module")
def found():
    return violations(ROOT)


@pytest.mark.parametrize("rule", ["cycle", "layer", "library imports agents", "private", "entry point imported"])
def test_project_obeys_the_rule(found, rule):
    assert not found[rule], f"{rule}:\n" + "\n".join(found[rule])


def test_the_checker_reads_the_project():
    """The walk sees the modules and the arrows it is meant to judge (a broken walk finds nothing)."""
    mods = module_files(ROOT)
    g = graph(mods)
    assert {"highalpha_env.env", "highalpha_env.rollout", "agents.registry", "agents.rl.policy", "eval"} <= set(mods)
    assert "highalpha_env.env" in g["highalpha_env.rollout"]
    assert "agents.registry" in g["eval"]  # a lazy import inside main() counts
    assert "agents.linear" in g["agents.registry"]


def _tree(tmp_path, files: dict) -> Path:
    for rel, text in files.items():
        p = tmp_path / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    for pkg in PACKAGES:
        (tmp_path / pkg).mkdir(exist_ok=True)
        (tmp_path / pkg / "__init__.py").touch()
    return tmp_path


@pytest.mark.parametrize("files, rule", [
    ({"highalpha_env/aero.py": "from .dynamics import x\n", "highalpha_env/dynamics.py": "from .aero import y\n"},
     "cycle"),
    ({"highalpha_env/aero.py": "def f():\n    from highalpha_env import env\n", "highalpha_env/env.py": ""},
     "layer"),
    ({"highalpha_env/analysis/__init__.py": "", "highalpha_env/analysis/regions.py":
      "def f():\n    from agents.linear import LQRPolicy\n", "agents/linear.py": ""}, "library imports agents"),
    ({"highalpha_env/aero.py": "", "highalpha_env/env.py": "from .aero import _smooth\n"}, "private"),
    ({"agents/linear.py": "import eval\n", "eval.py": ""}, "entry point imported"),
])
def test_each_rule_catches_its_violation(tmp_path, files, rule):
    found = violations(_tree(tmp_path, files))
    assert found[rule], f"the {rule!r} check missed a planted violation"


def test_a_cli_module_may_not_import_agents(tmp_path):
    """No carve-out: a ``highalpha`` subcommand that imports ``agents`` (even lazily) is caught."""
    found = violations(_tree(tmp_path, {"highalpha_env/analysis/__init__.py": "",
                                        "highalpha_env/analysis/regions_cli.py":
                                            "def f():\n    from agents.registry import f\n",
                                        "agents/registry.py": ""}))
    assert found["library imports agents"] and found["layer"], found
