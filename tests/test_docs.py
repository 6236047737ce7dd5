"""The documentation: `mkdocs build --strict` passes with no warning (a broken link, a page left out of
the nav, a nav entry with no page), the generated reference covers every command and config key the
code has, and the README stays a five-minute read (<= 250 lines of <= 110 characters)."""

from __future__ import annotations

import dataclasses
import importlib.util
import os
import subprocess
import sys
from pathlib import Path

from pixelpilot.cli import build_parser
from pixelpilot.config.schema import RunConfig

ROOT = Path(__file__).resolve().parent.parent


def _hook():
    spec = importlib.util.spec_from_file_location("docs_generated", ROOT / "docs" / "hooks" / "generated.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _build(tmp_path: Path, config: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src"), "NO_MKDOCS_2_WARNING": "1"}
    return subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-f", str(config),
                           "-d", str(tmp_path / "site")], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=300)


def test_the_site_builds_strict_with_no_warning(tmp_path):
    proc = _build(tmp_path, ROOT / "mkdocs.yml")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "WARNING" not in proc.stderr, proc.stderr[-3000:]
    site = tmp_path / "site"
    for page in ("reference/cli/index.html", "reference/config/index.html", "reference/worlds/index.html",
                 "tasks/active-shooting/index.html",
                 "experiments/driving/index.html"):
        assert (site / page).is_file(), page
    assert not (site / "hooks").exists()  # the hook is build code, not a page


def test_a_broken_link_fails_the_build(tmp_path):
    # the site's own settings, without the generated pages (their hook is tested above)
    docs = tmp_path / "docs"
    docs.mkdir()
    (docs / "index.md").write_text("# x\n\nSee [the missing page](missing.md).\n")
    text = (ROOT / "mkdocs.yml").read_text().split("\nnav:\n")[0]
    text = text.replace("hooks:\n  - docs/hooks/generated.py\n", "") + "\nnav:\n  - Home: index.md\n"
    config = tmp_path / "mkdocs.yml"
    config.write_text(text)
    proc = _build(tmp_path, config)
    assert proc.returncode != 0 and "missing.md" in proc.stderr


def test_the_cli_reference_has_every_command_and_option():
    page = _hook().cli_page()
    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    for name, p in sub.choices.items():
        assert f"## `pixelpilot {name}`" in page, name
        for action in p._actions:
            for flag in action.option_strings:
                assert flag in page, (name, flag)


def test_the_config_reference_has_every_key_with_its_default():
    hook = _hook()
    page = hook.config_page()
    for section, info in RunConfig.model_fields.items():
        assert f"| `{section}` |" in page, section
        model = info.annotation if isinstance(info.annotation, type) else None
        if model is not None and hasattr(model, "model_fields"):
            assert f"## `{section}`" in page, section
            for key in model.model_fields:
                assert f"| `{key}` |" in page, (section, key)
    assert "| `learning_starts` | `int` | `1000` | >= 0 |" in page  # type, default, bound as the schema says
    assert "### `pixelpilot run illumination`" in page and "## `defense`" in page and "## `sweep`" in page


def test_the_world_settings_reference_has_every_world_and_key():
    hook = _hook()
    page = hook.worlds_page()
    found = hook.world_settings()
    assert {c.__module__.split(".")[2] for c in found} >= {"active_shooting", "driving", "robot"}
    for cls in found:
        assert f": `{cls.__qualname__}`" in page
        for f in dataclasses.fields(cls):
            assert f"| `{f.name}` |" in page, (cls, f.name)
    assert "| `lidar_azimuth` | `int` | `180` | rays per channel and turn" in page   # the comment beside it


def test_another_generated_page_is_one_function():
    hook = _hook()

    @hook.page("extra/figures.md")
    def figures() -> str:
        return "# Figures\n\n" + hook.markdown_table(["task", "figure"], [["a|b", 1]])

    assert hook.PAGES["extra/figures.md"]() == "# Figures\n\n| task | figure |\n|---|---|\n| a\\|b | 1 |"


def test_the_readme_is_short():
    lines = (ROOT / "README.md").read_text().splitlines()
    assert len(lines) <= 250, len(lines)
    long = [n for n, line in enumerate(lines, 1) if len(line) > 110]
    assert not long, f"README.md lines over 110 characters: {long}"
