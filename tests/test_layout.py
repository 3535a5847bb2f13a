"""The house rules: which package may import what, the size of modules and of the control
core's functions, and a repository that explains itself.

Read from the source (the ast of every module, imports inside functions included), so a rule
broken anywhere fails here, whatever the tests happen to import.
"""

from __future__ import annotations

import ast
import pathlib
import re

import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent
PACKAGES = ("airship", "autopilot", "sitl", "gcs_tools", "params")

# What the pure floors never import: no I/O, no clock, no randomness.
IMPURE = ("socket", "select", "selectors", "time", "random", "threading", "subprocess",
          "pymavlink", "zenoh", "airship.io")
# module prefix -> imports it must not make (prefixes of dotted module names)
RULES = {
    "airship": ("autopilot", "sitl", "gcs_tools", "params"),
    "airship.physics": IMPURE + ("airship.mission", "airship.analysis"),
    "airship.analysis": IMPURE + ("airship.mission",),
    "airship.mission": IMPURE,
    "airship.topics": IMPURE,
    "sitl": ("autopilot", "gcs_tools"),
    "autopilot": ("sitl", "gcs_tools"),
    "autopilot.control": IMPURE + ("autopilot.flight", "autopilot.link"),
    "autopilot.flight": IMPURE + ("autopilot.link",),
    "params": ("airship", "autopilot", "sitl", "gcs_tools"),
}
# The only modules that import pymavlink or zenoh.
EDGES = {"pymavlink": "airship.io.mavlink", "zenoh": "airship.io.zenoh_link"}

MAX_MODULE_LINES = 500
MAX_CORE_FUNCTION_LINES = 60
REASON = "Why one module:"


def modules():
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            rel = path.relative_to(ROOT).with_suffix("")
            parts = list(rel.parts)
            if parts[-1] == "__init__":
                parts.pop()
            yield ".".join(parts), path


def imports(path: pathlib.Path, name: str) -> list[str]:
    """Every module ``path`` imports (absolute, dotted), wherever the import stands."""
    tree = ast.parse(path.read_text(), str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[:len(package.split(".")) - node.level + 1]
                base = ".".join(up + ([base] if base else []))
            out.append(base)
            out += [f"{base}.{a.name}" for a in node.names]
    return out


def _under(name: str, prefix: str) -> bool:
    return name == prefix or name.startswith(prefix + ".")


def broken_rules(mods) -> list[str]:
    """Every import that breaks a rule, as ``module imports target (rule)``."""
    bad = []
    for name, path in mods:
        targets = imports(path, name)
        for prefix, banned in RULES.items():
            if not _under(name, prefix):
                continue
            for t in targets:
                for b in banned:
                    if _under(t, b):
                        bad.append(f"{name} imports {t} ({prefix} never imports {b})")
        for lib, owner in EDGES.items():
            if name != owner and any(_under(t, lib) for t in targets):
                bad.append(f"{name} imports {lib} (only {owner} does)")
    return sorted(set(bad))


def test_the_import_rules_hold():
    assert broken_rules(modules()) == []


def test_a_broken_rule_is_found(tmp_path):
    # The checker itself: a pure module that reads the clock, a core that imports the SITL.
    (tmp_path / "a.py").write_text("import time\n")
    (tmp_path / "b.py").write_text("def f():\n    from sitl.plant import Plant\n")
    (tmp_path / "c.py").write_text("from pymavlink import mavutil\n")
    bad = broken_rules([("airship.physics.a", tmp_path / "a.py"),
                        ("autopilot.control.b", tmp_path / "b.py"),
                        ("gcs_tools.c", tmp_path / "c.py")])
    assert any("airship.physics.a imports time" in b for b in bad)
    assert any("autopilot.control.b imports sitl.plant" in b for b in bad)
    assert any("gcs_tools.c imports pymavlink" in b for b in bad)


def test_long_modules_say_why():
    long = []
    for path in [p for _, p in modules()] + sorted((ROOT / "tests").glob("*.py")):
        text = path.read_text()
        n = text.count("\n")
        if n > MAX_MODULE_LINES and REASON not in (ast.get_docstring(ast.parse(text)) or ""):
            long.append(f"{path.relative_to(ROOT)}: {n} lines")
    assert long == []


def test_the_control_core_has_short_functions():
    long = []
    for name, path in modules():
        if not _under(name, "autopilot.control"):
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                body = node.body
                if ast.get_docstring(node) is not None:
                    body = body[1:]
                if body and body[-1].end_lineno - body[0].lineno + 1 > MAX_CORE_FUNCTION_LINES:
                    long.append(f"{name}.{node.name}: line {node.lineno}")
    assert long == []


# Written in pieces so that this file does not match itself.
OUTSIDE = re.compile("|".join(("sh" "ared/", r"interop\.md", "spec" " section")))


@pytest.mark.parametrize("suffix", ["py", "md"])
def test_nothing_points_outside_the_repository(suffix):
    found = []
    for path in sorted(ROOT.rglob(f"*.{suffix}")):
        rel = path.relative_to(ROOT)
        if rel.parts[0] in (".venv", ".git", "out", "build") or ".egg-info" in rel.parts[0]:
            continue
        for k, line in enumerate(path.read_text().splitlines(), 1):
            if OUTSIDE.search(line):
                found.append(f"{rel}:{k}: {line.strip()}")
    assert found == []
