"""Loading run configs: YAML files, ``--set a.b=value`` overrides, one-line validation errors.

``--set`` values are parsed as YAML, so ``--set agent.double=false`` gives a bool.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel, ValidationError

from pixelpilot.config.schema import RunConfig
from pixelpilot.core.errors import ConfigError
from pixelpilot.core.io import read_text
from pixelpilot.core.trust import trust_modules

# --------------------------------------------------------------------------------------------
# YAML loading. PyYAML follows YAML 1.1, where "1e-3" is a string; accept it as a float, as users
# expect.


class _Loader(yaml.SafeLoader):
    def construct_mapping(self, node, deep=False):
        # PyYAML keeps the last of two equal keys; a key (or section) written twice is a mistake whose
        # first value would be dropped silently
        if isinstance(node, yaml.MappingNode):
            seen: dict[Any, int] = {}
            for key_node, _ in node.value:
                if isinstance(key_node, yaml.ScalarNode) and key_node.tag != "tag:yaml.org,2002:merge":
                    key = self.construct_object(key_node)
                    if key in seen:
                        raise _DuplicateKey(key, seen[key], key_node.start_mark.line + 1)
                    try:
                        seen[key] = key_node.start_mark.line + 1
                    except TypeError:
                        pass
        return super().construct_mapping(node, deep)


class _DuplicateKey(Exception):
    def __init__(self, key: Any, first: int, again: int):
        super().__init__(key, first, again)
        self.key, self.first, self.again = key, first, again


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(
        r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
        |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
        |\.[0-9_]+(?:[eE][-+][0-9]+)?
        |[-+]?\.(?:inf|Inf|INF)
        |\.(?:nan|NaN|NAN))$""",
        re.VERBOSE,
    ),
    list("-+0123456789."),
)


# A config is a few hundred nodes. Aliases can make a small file expand to millions of them on
# traversal ("billion laughs"); the expanded size is counted on the composed graph (each shared node
# once per reference, memoised, so counting is cheap) and refused beyond this bound.
MAX_NODES = 100_000
MAX_BYTES = 1 * 2**20


def _expanded_size(node: yaml.Node, memo: dict[int, int]) -> int:
    key = id(node)
    if key in memo:
        return memo[key]
    memo[key] = MAX_NODES + 1  # a cycle (recursive alias) counts as too big
    if isinstance(node, yaml.SequenceNode):
        size = 1 + sum(_expanded_size(n, memo) for n in node.value)
    elif isinstance(node, yaml.MappingNode):
        size = 1 + sum(_expanded_size(k, memo) + _expanded_size(v, memo) for k, v in node.value)
    else:
        size = 1
    memo[key] = min(size, MAX_NODES + 1)
    return memo[key]


def parse_yaml(text: str, source: str = "<string>") -> Any:
    if len(text) > MAX_BYTES:
        raise ConfigError(f"{source}: {len(text):,} characters is too long for a config (at most {MAX_BYTES:,}); "
                          "shorten it")
    try:
        loader = _Loader(text)
        try:
            node = loader.get_single_node()
            if node is None:
                return None
            if _expanded_size(node, {}) > MAX_NODES:
                raise ConfigError(f"{source}: expands to more than {MAX_NODES:,} values (YAML aliases); "
                                  "write the values out instead of nesting aliases")
            return loader.construct_document(node)
        finally:
            loader.dispose()
    except _DuplicateKey as exc:
        raise ConfigError(f"{source}: key {exc.key!r} is given twice (lines {exc.first} and {exc.again}); keep "
                          "one of them") from None
    except RecursionError:
        raise ConfigError(f"{source}: nested too deeply to be a config; flatten it") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" line {mark.line + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ConfigError(f"{source}:{where} malformed YAML ({problem}); fix the file's syntax") from None


def _short(value: Any, limit: int = 80) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[:limit] + "..."


def _format_error(exc: ValidationError, prefix: str, source: str) -> str:
    err = exc.errors()[0]
    loc = ".".join(str(p) for p in (prefix, *err["loc"]) if p != "")
    if err["type"] == "extra_forbidden":
        return f"{source}: unknown key '{loc}'; remove it or check its spelling"
    value = err.get("input")
    shown = "" if isinstance(value, dict) else f" (got {_short(value)})"
    msg = err["msg"].removeprefix("Value error, ")
    where = f"'{loc}': " if loc else ""
    return f"{source}: {where}{msg}{shown}; fix it in the file or with --set {loc or 'KEY'}=VALUE"


def apply_overrides(data: dict, overrides: list[str]) -> dict:
    """Apply ``a.b=value`` overrides (value parsed as YAML) to a nested dict, in place."""
    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"override {item!r} is not KEY=VALUE; write it as --set agent.gamma=0.99")
        key, raw = item.split("=", 1)
        parts = key.strip().split(".")
        if not key.strip():
            raise ConfigError(f"override {item!r} has an empty key; write it as --set agent.gamma=0.99")
        if not all(re.fullmatch(r"[A-Za-z0-9_][\w-]*", p) for p in parts):
            raise ConfigError(f"override {item!r}: the key {key.strip()!r} is not SECTION.KEY (no empty parts, "
                              "spaces or odd characters); write it as --set agent.gamma=0.99")
        node = data
        for p in parts[:-1]:
            child = node.get(p)
            if child is None:
                child = node[p] = {}
            if not isinstance(child, dict):
                raise ConfigError(f"override {item!r}: '{p}' is not a section")
            node = child
        node[parts[-1]] = parse_yaml(raw, source=f"--set {key}")
    return data


def _top_level(data: Any, source: str) -> dict:
    if data is None:
        return {}
    if not isinstance(data, dict) or not all(isinstance(k, str) for k in data):
        raise ConfigError(f"{source}: top level must be a mapping of sections (env, agent, ...)")
    return data


def config_from_dict(data: Any, source: str = "config") -> RunConfig:
    data = _top_level(data, source)
    try:
        return RunConfig.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(_format_error(exc, "", source)) from None
    except (RecursionError, OverflowError) as exc:
        raise ConfigError(f"{source}: a value cannot be read ({type(exc).__name__}); fix the file") from None


def load_config(path: str | Path | None = None, overrides: list[str] | None = None,
                base: dict | None = None) -> RunConfig:
    """Load a YAML config (or start from ``base``), apply overrides, validate."""
    data: Any = dict(base or {})
    source = "config"
    if path is not None:
        path = Path(path)
        source = str(path)
        if not path.exists() or path.is_dir():
            what = "is a folder, not a file" if path.is_dir() else "not found"
            raise ConfigError(f"config file {path} {what}; pass an existing YAML file")
        # a FIFO or a device (/dev/zero) is refused by read_text, which never blocks on one
        data = parse_yaml(read_text(path, "config file", "save it as UTF-8 YAML", MAX_BYTES), source=source)
        data = _top_level(data, source)
    data = apply_overrides(data, list(overrides or []))
    cfg = config_from_dict(data, source=source)
    if base is None:  # the user's own file and --set: the code they name is theirs (pixelpilot.core.trust)
        trust_modules([module for _, module in code_modules(cfg)])
    return cfg


def code_modules(cfg: RunConfig) -> list[tuple[str, str]]:
    """(key, module) for every key of ``cfg`` that names code to import: ``network.name`` and
    ``network.encoders.KEY`` as "module:callable", ``env.id`` as "module:Env-v0", ``env.wrappers[i].name``
    as "module:Class"."""
    found = []
    if ":" in cfg.network.name:
        found.append(("network.name", cfg.network.name.partition(":")[0]))
    for key, enc in cfg.network.encoders.items():
        name = enc if isinstance(enc, str) else enc.name
        if ":" in name:
            found.append((f"network.encoders.{key}", name.partition(":")[0]))
    if ":" in cfg.env.id:
        found.append(("env.id", cfg.env.id.partition(":")[0]))
    found += [(f"env.wrappers[{i}].name", w.name.partition(":")[0]) for i, w in enumerate(cfg.env.wrappers)]
    return found


def config_to_yaml(cfg: RunConfig) -> str:
    return yaml.safe_dump(cfg.model_dump(mode="json"), sort_keys=False)


def validate_section(model: type[BaseModel], data: Any, prefix: str, source: str = "config") -> Any:
    """Validate a task's own section (``task:``) with its pydantic model, one-line errors."""
    try:
        return model.model_validate(data or {})
    except ValidationError as exc:
        raise ConfigError(_format_error(exc, prefix, source)) from None
