"""Reading a config: the YAML file (duplicate keys refused), the shipped configs by name, the
overrides, the conversion and the rules; and the way back, a config as plain data or YAML."""

from __future__ import annotations

import dataclasses
from collections.abc import Hashable, Mapping
from pathlib import Path
from typing import Any

import yaml

from automata.config.convert import Context, build
from automata.config.overrides import merge_overrides
from automata.config.problems import ConfigError, Problem
from automata.config.rules import check
from automata.config.schema import Config

SHIPPED_DIR = Path(__file__).resolve().parent.parent / "configs"
"""Where the shipped configs live (``ut_automata.yaml``, ``bench.yaml``)."""


def shipped(name: str) -> Path:
    """The path of a shipped config by name: ``shipped("bench")`` -> .../configs/bench.yaml."""
    return SHIPPED_DIR / (name if name.endswith(".yaml") else f"{name}.yaml")


def locate(name: str | Path) -> Path:
    """A config path as given, or a shipped config when the name matches one and no file does."""
    path = Path(name)
    if not path.exists() and "/" not in str(name) and shipped(str(name)).is_file():
        return shipped(str(name))
    return path


def load(path: str | Path, overrides: Mapping[str, object] | None = None) -> Config:
    """Read, validate and resolve a config file, then apply ``overrides`` (dotted keys)."""
    path = Path(path).expanduser()
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise ConfigError([Problem("", f"cannot read: {e.strerror}")], path) from e
    try:
        raw = yaml.load(text, Loader=_StrictLoader)
    except yaml.YAMLError as e:
        raise ConfigError([Problem("", f"not valid YAML: {e}")], path) from e
    source = path.resolve()
    try:
        cfg = from_dict({} if raw is None else raw, source.parent, overrides)
    except ConfigError as e:
        raise ConfigError(e.problems, path) from None
    return dataclasses.replace(cfg, source=source)


def from_dict(
    raw: object, base_dir: Path | None = None, overrides: Mapping[str, object] | None = None
) -> Config:
    """Build a Config from plain data (as YAML gives it); paths resolve against ``base_dir``."""
    ctx = Context(base_dir or Path.cwd())
    if overrides:
        raw = merge_overrides(raw, overrides, ctx)
    cfg: Config = build(Config, raw, "", ctx)
    if not ctx.problems:
        check(cfg, ctx.report)
    if ctx.problems:
        raise ConfigError(ctx.problems)
    return cfg


def to_dict(cfg: object) -> dict[str, Any]:
    """Plain data of a config (for printing and for the recording's metadata)."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(cfg):  # type: ignore[arg-type]
        if f.metadata.get("internal"):
            continue
        value = getattr(cfg, f.name)
        if dataclasses.is_dataclass(value):
            out[f.name] = to_dict(value)
        elif isinstance(value, Path):
            out[f.name] = str(value)
        elif isinstance(value, tuple):
            out[f.name] = [list(v) if isinstance(v, tuple) else v for v in value]
        else:
            out[f.name] = value
    return out


def to_yaml(cfg: Config) -> str:
    """The resolved config as YAML, in schema order."""
    return yaml.safe_dump(to_dict(cfg), sort_keys=False, default_flow_style=False)


class _StrictLoader(yaml.SafeLoader):
    """SafeLoader that refuses duplicate keys (PyYAML silently keeps the last one)."""


def _construct_mapping(loader: yaml.SafeLoader, node: yaml.MappingNode) -> dict[Any, Any]:
    # Only the mapping's own keys: a key that overrides one merged in with `<<` is fine.
    seen: set[object] = set()
    for key_node, _ in node.value:
        if key_node.tag == "tag:yaml.org,2002:merge":
            continue
        key = loader.construct_object(key_node)
        if isinstance(key, Hashable):
            if key in seen:
                raise yaml.constructor.ConstructorError(
                    None, None, f"duplicate key {key!r}", key_node.start_mark
                )
            seen.add(key)
    loader.flatten_mapping(node)
    return loader.construct_mapping(node)


_StrictLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)
