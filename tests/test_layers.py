"""The layers of docs/design.md: a package never imports one above it, imports inside functions
included, and the light modules pull in none of the heavy packages a Raspberry Pi must not load."""

from __future__ import annotations

import ast
import pathlib
import subprocess
import sys

import pytest

from tests.helpers import ROOT

PACKAGE = ROOT / "curio"

# what each part of curio may import of curio itself (its own modules always); `cli`, the
# command line's glue, sits on top and may import every part, and no part may import it
ALLOWED = {
    "core": {"core"},
    "reference": {"reference"},
    "config": set(),
    "log": set(),
    "interrupts": set(),  # Ctrl-C and SIGTERM that a garbage collection cannot swallow
    "programs": set(),  # compiled programs kept whole on disk (the command turns it on)
    "memory": set(),  # glibc's malloc told to keep freed memory (opt-in, before JAX starts)
    "models": {"core", "config"},
    "envs": {"core", "config"},
    "agents": {"core", "models", "config"},
    "robot": {"core", "agents", "envs", "config", "log", "interrupts", "programs"},  # envs: fake
    "experiments": {"core", "models", "envs", "agents", "reference", "config", "log", "programs"},
}
ALLOWED["cli"] = set(ALLOWED) | {"compile_cache"}


def _part(path: pathlib.Path) -> str:
    rel = path.relative_to(PACKAGE).parts
    return rel[0].removesuffix(".py")


def _imports(path: pathlib.Path):
    """(line, curio sub-package) for every import of curio in `path`, at any depth."""
    tree = ast.parse(path.read_text(), str(path))
    here = path.relative_to(ROOT).with_suffix("").parts  # ("curio", "robot", "cli")
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: resolve against this module's package
                base = here[: len(here) - node.level]
                names = [".".join(base + ((node.module,) if node.module else ()))]
            else:
                names = [node.module or ""]
            if names[0] == "curio":  # `from curio import log`
                names = [f"curio.{a.name}" for a in node.names]
        else:
            continue
        for name in names:
            parts = name.split(".")
            if parts[0] == "curio" and len(parts) > 1:
                yield node.lineno, parts[1]


def _violations(root: pathlib.Path = PACKAGE) -> list[str]:
    out = []
    for path in sorted(root.rglob("*.py")):
        part = _part(path)
        if part not in ALLOWED:
            continue
        for line, target in _imports(path):
            if target != part and target not in ALLOWED[part]:
                out.append(f"{path.relative_to(ROOT)}:{line} imports curio.{target}")
    return out


def test_no_package_imports_a_layer_above_it():
    assert _violations() == []


def test_the_check_sees_an_import_hidden_inside_a_function(tmp_path):
    fake = tmp_path / "curio"
    (fake / "robot").mkdir(parents=True)
    (fake / "robot" / "shell.py").write_text(
        "def later():\n    from curio.experiments import rooms\n    return rooms\n"
    )
    global ROOT, PACKAGE
    saved = ROOT, PACKAGE
    ROOT, PACKAGE = tmp_path, fake
    try:
        assert _violations(fake) == ["curio/robot/shell.py:2 imports curio.experiments"]
    finally:
        ROOT, PACKAGE = saved


def test_nothing_imports_the_command_line_and_only_it_parses_arguments():
    assert all("cli" not in allowed for part, allowed in ALLOWED.items() if part != "cli")
    parsing = [
        str(path.relative_to(ROOT))
        for path in sorted(PACKAGE.rglob("*.py"))
        if _part(path) != "cli" and "argparse" in path.read_text()
    ]
    assert parsing == []  # robot/ and experiments/ hold library code; the commands, cli/


@pytest.mark.parametrize("module", ["curio.core", "curio.agents.surprise", "curio.log"])
def test_the_light_modules_load_no_heavy_package(module):
    code = (
        f"import sys, {module}\n"
        "heavy = [m for m in ('brax', 'cv2', 'matplotlib', 'flax', 'optax', 'orbax', 'serial')"
        " if m in sys.modules]\n"
        "print(','.join(heavy))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


def _raw_key_calls(path: pathlib.Path):
    """Lines of `path` that call `jax.random.PRNGKey` (or `random.PRNGKey`), at any depth."""
    tree = ast.parse(path.read_text(), str(path))
    return [
        node.lineno
        for node in ast.walk(tree)
        if isinstance(node, ast.Call)
        and isinstance(node.func, ast.Attribute)
        and node.func.attr == "PRNGKey"
    ]


def test_the_library_draws_typed_keys(tmp_path):
    # jax.random.key throughout (the house style): a raw uint32 [2] key is still taken where
    # one comes in (brax's wrappers pass them), but curio never makes one
    found = {
        str(p.relative_to(ROOT)): lines
        for p in sorted(PACKAGE.rglob("*.py"))
        if (lines := _raw_key_calls(p))
    }
    assert found == {}
    bad = tmp_path / "bad.py"
    bad.write_text("import jax\n\ndef f():\n    return jax.random.PRNGKey(0)\n")
    assert _raw_key_calls(bad) == [4]  # the check sees one
