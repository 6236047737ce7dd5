"""The layers point one way (import-linter contract in pyproject.toml), and no pixelpilot import hides
inside a function unless it defers a heavy library and says so."""

import ast
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
LINT = Path(sys.executable).parent / "lint-imports"


def lint(src: Path) -> subprocess.CompletedProcess:
    env = {"PYTHONPATH": str(src), "PATH": "/usr/bin:/bin"}
    return subprocess.run([str(LINT), "--config", str(ROOT / "pyproject.toml"), "--no-cache"], cwd=src, env=env,
                          capture_output=True, text=True, timeout=300)


def test_the_layer_contract_holds_on_the_tree():
    r = lint(ROOT / "src")
    assert r.returncode == 0, r.stdout[-3000:]
    assert "1 kept, 0 broken" in r.stdout


def test_a_forbidden_import_breaks_the_contract_even_inside_a_function(tmp_path):
    shutil.copytree(ROOT / "src" / "pixelpilot", tmp_path / "pixelpilot",
                    ignore=shutil.ignore_patterns("__pycache__", "*.yaml"))
    dqn = tmp_path / "pixelpilot" / "agents" / "dqn.py"
    dqn.write_text(dqn.read_text() + "\n\ndef _sneaky():\n    from pixelpilot.training import loop  # noqa\n")
    r = lint(tmp_path)
    assert r.returncode != 0
    assert "pixelpilot.agents.dqn -> pixelpilot.training.loop" in r.stdout


def function_local_imports(src: Path) -> list[str]:
    """pixelpilot imports inside functions without a 'deferred:' comment on the line above."""
    bad = []
    for f in sorted((src / "pixelpilot").rglob("*.py")):
        lines = f.read_text().splitlines()
        for node in ast.walk(ast.parse("\n".join(lines))):
            if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            for inner in ast.walk(node):
                mods = []
                if isinstance(inner, ast.Import):
                    mods = [a.name for a in inner.names]
                elif isinstance(inner, ast.ImportFrom) and inner.module:
                    mods = [inner.module]
                if any(m.split(".")[0] == "pixelpilot" for m in mods):
                    above = lines[inner.lineno - 2].strip() if inner.lineno > 1 else ""
                    if not above.startswith("# deferred:"):
                        bad.append(f"{f.relative_to(src)}:{inner.lineno}")
    return bad


def test_no_pixelpilot_import_hides_in_a_function():
    assert function_local_imports(ROOT / "src") == []


def test_the_counter_finds_a_hidden_import(tmp_path):
    pkg = tmp_path / "pixelpilot"
    pkg.mkdir()
    (pkg / "m.py").write_text("def f():\n    from pixelpilot.core import io\n    return io\n\n"
                              "def g():\n    # deferred: heavy\n    import pixelpilot.worlds\n")
    assert function_local_imports(tmp_path) == ["pixelpilot/m.py:2"]
