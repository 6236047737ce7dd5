"""Pages generated from the code when the site is built (a mkdocs hook: ``hooks:`` in mkdocs.yml), so
the reference cannot drift from what the code does: the CLI from the argparse parser of
``pixelpilot.cli``, the config schema from the pydantic models of ``pixelpilot.config.schema`` (and
the sections other layers and the tasks add). Nothing is written into docs/: each page is a file
mkdocs builds (and ``mkdocs serve`` serves) from memory.

Another generated page is one function::

    @page("results/headline.md")
    def headline() -> str:
        return "# Headline figures\\n\\n" + markdown_table(["task", "figure"], rows_from_a_data_file())

and a line for it in mkdocs.yml's ``nav``.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import importlib.util
import inspect
import os
import pkgutil
import re
import sys
from collections.abc import Callable
from pathlib import Path
from types import UnionType
from typing import Any, Union, get_args, get_origin

ROOT = Path(__file__).resolve().parents[2]
# the checkout's code, not whatever pixelpilot the environment has installed
if str(ROOT / "src") not in sys.path:
    sys.path.insert(0, str(ROOT / "src"))

from pydantic import BaseModel  # noqa: E402
from pydantic.fields import FieldInfo  # noqa: E402

PAGES: dict[str, Callable[[], str]] = {}


def page(path: str) -> Callable[[Callable[[], str]], Callable[[], str]]:
    """Register ``fn() -> markdown`` as the generated page ``path`` (relative to docs/)."""
    def register(fn: Callable[[], str]) -> Callable[[], str]:
        PAGES[path] = fn
        return fn
    return register


def markdown_table(header: list[str], rows: list[list[Any]]) -> str:
    """A markdown table; ``|`` and line breaks inside cells are escaped. Pure."""
    def cell(v: Any) -> str:
        return str(v).replace("|", "\\|").replace("\n", " ")
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in rows]
    return "\n".join(lines)


def on_files(files, config):
    """mkdocs hook: add every registered page to the build."""
    from mkdocs.structure.files import File

    for path, render in PAGES.items():
        files.append(File.generated(config, path, content=render()))
    return files


# --------------------------------------------------------------------------- the CLI
def _subcommands(parser: argparse.ArgumentParser) -> list[tuple[str, str, argparse.ArgumentParser]]:
    """(name, one-line help, parser) of each subcommand, in the parser's order."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            helps = {a.dest: a.help or "" for a in action._choices_actions}
            return [(name, helps.get(name, ""), p) for name, p in action.choices.items()]
    return []


def cli_markdown(parser: argparse.ArgumentParser) -> str:
    """The reference of a parser with subcommands: a table of the commands, then each one's
    ``--help`` as argparse prints it. Pure (but for the terminal width it pins)."""
    old = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = "100"  # argparse wraps help at the terminal's width: one width for the page
    try:
        subs = _subcommands(parser)
        out = [f"# `{parser.prog}` command line", "",
               "Generated from the argparse parser in `pixelpilot.cli` when this site is built.", "",
               markdown_table(["command", "what it does"],
                              [[f"[`{parser.prog} {n}`](#{parser.prog}-{n})", h.replace("%%", "%")]
                               for n, h, _ in subs]), ""]
        for name, _, sub in subs:
            out += [f"## `{parser.prog} {name}`", "", "```text", sub.format_help().rstrip(), "```", ""]
        return "\n".join(out)
    finally:
        if old is None:
            os.environ.pop("COLUMNS", None)
        else:
            os.environ["COLUMNS"] = old


@page("reference/cli.md")
def cli_page() -> str:
    cli = importlib.import_module("pixelpilot.cli")
    return cli_markdown(cli.build_parser())


# --------------------------------------------------------------------------- the config schema
FIELD_LINE = re.compile(r"^    (\w+)\s*:\s*(.+?)(?:\s*=\s*(.*?))?\s*(?:#\s*(.*))?$")


def field_notes(model: type) -> dict[str, tuple[str, str]]:
    """field -> (its type as written in the source, the comment above or beside it), over the class's
    bases too; for pydantic models and dataclasses alike. The comments are the schema's documentation
    (config/schema.py and the worlds' settings write them as comments, not descriptions). Pure."""
    names = set(_field_names(model))
    out: dict[str, tuple[str, str]] = {}
    for cls in reversed(model.__mro__):
        if cls not in (object, BaseModel):
            out.update(_own_field_notes(cls, names))
    return out


def _field_names(cls: type) -> list[str]:
    if isinstance(cls, type) and issubclass(cls, BaseModel):
        return list(cls.model_fields)
    return [f.name for f in dataclasses.fields(cls)]


def _own_field_notes(cls: type, names: set[str]) -> dict[str, tuple[str, str]]:
    try:
        lines = inspect.getsource(cls).splitlines()
    except (OSError, TypeError):
        return {}
    out: dict[str, tuple[str, str]] = {}
    above: list[str] = []
    last: str | None = None
    for line in lines[1:]:
        stripped = line.strip()
        if stripped.startswith("#") and len(line) - len(line.lstrip()) > 4 and last:
            typ, note = out[last]  # a comment continued under the one beside a field
            out[last] = (typ, f"{note} {stripped.lstrip('#').strip()}".strip())
            continue
        if line.startswith("    #"):
            above.append(stripped.lstrip("#").strip())
            last = None
            continue
        m = FIELD_LINE.match(line)
        if m and m.group(1) in names and not stripped.startswith(("def ", "@")):
            name, typ, _default, beside = m.groups()
            out[name] = (typ.strip(), " ".join([*above, beside or ""]).strip())
            last = name if beside else None
        else:
            last = None
        above = []
    return out


def _models_in(annotation: Any) -> list[type[BaseModel]]:
    """The pydantic models an annotation holds (``X``, ``X | None``, ``dict[str, str | X]``)."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    out: list[type[BaseModel]] = []
    if get_origin(annotation) in (Union, UnionType) or get_args(annotation):
        for arg in get_args(annotation):
            out += [m for m in _models_in(arg) if m not in out]
    return out


def _type_name(annotation: Any) -> str:
    """A readable type where the source line could not be read."""
    if isinstance(annotation, type):
        return annotation.__name__
    return str(annotation).replace("typing.", "")


def _default(info: FieldInfo) -> str:
    if info.default_factory is not None:
        value = info.default_factory()
    elif info.is_required():
        return "required"
    else:
        value = info.default
    if isinstance(value, BaseModel):
        return "(its defaults)"
    return f"`{value!r}`" if value is not None else "`None`"


def _bounds(info: FieldInfo) -> str:
    marks = {"ge": ">=", "gt": ">", "le": "<=", "lt": "<",
             "min_length": "length >=", "max_length": "length <="}
    out = []
    for meta in info.metadata:
        for attr, mark in marks.items():
            value = getattr(meta, attr, None)
            if value is not None:
                out.append(f"{mark} {value:,}" if isinstance(value, int) else f"{mark} {value}")
    return ", ".join(out)


def model_markdown(model: type[BaseModel], key: str, level: int = 2, seen: set | None = None) -> list[str]:
    """A section of the schema: its docstring, a table of its keys, then its nested sections."""
    seen = set() if seen is None else seen
    seen.add(model)
    notes = field_notes(model)
    doc = inspect.cleandoc(model.__doc__) if model.__doc__ and model.__doc__ != BaseModel.__doc__ else ""
    rows, nested = [], []
    for name, info in model.model_fields.items():
        typ, note = notes.get(name, (_type_name(info.annotation), ""))
        rows.append([f"`{name}`", f"`{typ}`", _default(info), _bounds(info), note])
        # a section under a dict (network.encoders: {KEY: {...}}) is named with its KEY
        key_of = f"{name}.KEY" if get_origin(info.annotation) is dict else name
        nested += [(key_of, m) for m in _models_in(info.annotation) if m not in seen]
    out = [f"{'#' * level} `{key}`", "", *([doc.replace("\n", " "), ""] if doc else []),
           f"_`{model.__module__}.{model.__qualname__}`_", "",
           markdown_table(["key", "type", "default", "bounds", "what"], rows), ""]
    for name, m in nested:
        if m not in seen:
            out += model_markdown(m, f"{key}.{name}", min(level + 1, 6), seen)
    return out


def task_models() -> dict[str, type[BaseModel]]:
    """Task name -> the model of its ``task:`` section: the ``*TaskConfig`` models found in
    ``pixelpilot.tasks``'s modules (found by name, so that a task that moves or is added needs no
    change here); the task is the package under tasks/ (``active_shooting`` -> ``active-shooting``)."""
    tasks = importlib.import_module("pixelpilot.tasks")
    found: dict[str, type[BaseModel]] = {}
    for mod in pkgutil.walk_packages(tasks.__path__, "pixelpilot.tasks."):
        module = importlib.import_module(mod.name)
        for name, obj in vars(module).items():
            if (isinstance(obj, type) and issubclass(obj, BaseModel) and name.endswith("TaskConfig")
                    and obj.__module__ == module.__name__):
                task = module.__name__.removeprefix("pixelpilot.tasks.").split(".")[0]
                found[task.replace("_", "-")] = obj
    return dict(sorted(found.items()))


@page("reference/config.md")
def config_page() -> str:
    schema = importlib.import_module("pixelpilot.config.schema")
    importlib.import_module("pixelpilot.robustness.defenses")  # registers the defense: section
    importlib.import_module("pixelpilot.dreams.learned")  # registers the dream: section
    sweep = importlib.import_module("pixelpilot.sweeps.spec")
    run = schema.RunConfig
    out = ["# Config reference", "",
           "Generated from the pydantic models when this site is built: every key a run config takes, its "
           "type, default and bounds, and the comment the schema gives it. Unknown keys, wrong types and "
           "values out of bounds are refused with one line naming the key "
           "([Configs](../concepts/configs.md)).",
           "", "## Top level", "",
           markdown_table(["key", "type", "default", "what"],
                          [[f"`{n}`", f"`{field_notes(run).get(n, (str(i.annotation), ''))[0]}`", _default(i),
                            field_notes(run).get(n, ("", ""))[1]] for n, i in run.model_fields.items()]), ""]
    seen: set = set()
    for name, info in run.model_fields.items():
        for model in _models_in(info.annotation):
            out += model_markdown(model, name, 2, seen)
    for name, model in sorted(schema.SECTIONS.items()):
        out += model_markdown(model, name, 2, seen)
    out += model_markdown(sweep.SweepSection, "sweep", 2, seen)
    out += ["## `task` (one per task)", "",
            "Each task validates its own `task:` section (`pixelpilot run TASK`; `pixelpilot train` "
            "refuses one).", ""]
    for name, model in task_models().items():
        out += [f"### `pixelpilot run {name}`", ""]
        out += model_markdown(model, "task", 4, seen)
    return "\n".join(out)


# --------------------------------------------------------------------------- the worlds' settings
def world_settings() -> list[type]:
    """The settings class of each world: a frozen dataclass with ``from_kwargs`` (what its env's
    kwargs are validated into) found in ``pixelpilot.worlds``'s modules, so that a world that adds one
    needs no change here."""
    worlds = importlib.import_module("pixelpilot.worlds")
    found: dict[str, type] = {}
    for mod in pkgutil.walk_packages(worlds.__path__, "pixelpilot.worlds."):
        module = importlib.import_module(mod.name)
        for obj in vars(module).values():
            if (isinstance(obj, type) and dataclasses.is_dataclass(obj) and hasattr(obj, "from_kwargs")
                    and obj.__module__ == module.__name__):
                found[f"{obj.__module__}.{obj.__qualname__}"] = obj
    return [found[k] for k in sorted(found)]


def dataclass_markdown(cls: type, level: int = 2) -> list[str]:
    """A settings dataclass: its docstring, then a table of its fields (type, default, comment)."""
    notes = field_notes(cls)
    rows = []
    for f in dataclasses.fields(cls):
        if f.default is not dataclasses.MISSING:
            default = f"`{f.default!r}`"
        elif f.default_factory is not dataclasses.MISSING:
            default = f"`{f.default_factory()!r}`"
        else:
            default = "required"
        typ, note = notes.get(f.name, (_type_name(f.type), ""))
        rows.append([f"`{f.name}`", f"`{typ}`", default, note])
    doc = inspect.cleandoc(cls.__doc__) if cls.__doc__ else ""
    package = cls.__module__.removeprefix("pixelpilot.worlds.").split(".")[0]
    return [f"{'#' * level} `worlds/{package}`: `{cls.__qualname__}`", "",
            *([doc.replace("\n", " "), ""] if doc else []), f"_`{cls.__module__}.{cls.__qualname__}`_", "",
            markdown_table(["key", "type", "default", "what"], rows), ""]


@page("reference/worlds.md")
def worlds_page() -> str:
    out = ["# World settings (`env.kwargs`)", "",
           "Generated from the worlds' settings classes when this site is built: the keyword arguments each "
           "world's env takes (`env.kwargs` and `env.eval_kwargs` in a config, or `gym.make(id, **kwargs)`), "
           "with their defaults and the comment the code gives them. A key a world does not know, or a value "
           "it refuses, is one line naming it.", ""]
    for cls in world_settings():
        out += dataclass_markdown(cls)
    return "\n".join(out)


def _figures_module():
    """docs/figures.py (the headline figures' data and stale check; build code beside the pages)."""
    spec = importlib.util.spec_from_file_location("pixelpilot_docs_figures", ROOT / "docs" / "figures.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@page("figures.md")
def figures_page() -> str:
    fig = _figures_module()
    figs = fig.load()
    why = fig.stale(figs, ROOT)
    return ("# Headline figures\n\n"
            "Each headline figure the README and the task pages show, from `docs/figures.yaml`: the mean over "
            "seeds with its 95 % interval (Student's t), each seed's figure, the command (SEED: each seed), the "
            "machine and the commit it was measured at. A figure is **stale** when the code it depends on (its "
            "world, task, learner, config) has changed since that commit: it belongs to other code until it is "
            f"measured again. `make figures` lists them. Now: **{len(why)} of {len(figs)} stale**.\n\n"
            + fig.markdown(figs, why))
