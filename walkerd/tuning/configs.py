"""Configs as data: flatten to dotted keys, override by dotted key, diff, dump as YAML.

Every changed config goes back through :func:`walkerd.config.build` and
:func:`walkerd.config.validate`, so a written file is one ``walkerd`` accepts.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import yaml

from walkerd.config import ConfigError, WalkerConfig, build, validate


def as_dict(cfg: WalkerConfig) -> dict[str, Any]:
    """Plain nested mapping (tuples as lists), as a YAML file holds it."""
    def plain(v: Any) -> Any:
        if isinstance(v, dict):
            return {k: plain(x) for k, x in v.items()}
        if isinstance(v, list | tuple):
            return [plain(x) for x in v]
        return v
    return plain(dataclasses.asdict(cfg))


def flatten(d: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}.{k}" if prefix else k
        if isinstance(v, Mapping):
            out.update(flatten(v, key))
        else:
            out[key] = v
    return out


def from_dict(data: Mapping[str, Any], source: str) -> WalkerConfig:
    return validate(build(WalkerConfig, data, source), source)


def override(cfg: WalkerConfig, changes: Mapping[str, Any], source: str = "<overrides>"
             ) -> WalkerConfig:
    """``cfg`` with dotted keys (``controller.v_bar``) set; validated. Raises ConfigError."""
    data = as_dict(cfg)
    for key, value in changes.items():
        parts = key.split(".")
        node: Any = data
        for p in parts[:-1]:
            if not isinstance(node, dict) or p not in node:
                raise ConfigError(source, key, "unknown key")
            node = node[p]
        if not isinstance(node, dict) or parts[-1] not in node:
            raise ConfigError(source, key, "unknown key")
        node[parts[-1]] = value
    return from_dict(data, source)


def diff(a: WalkerConfig, b: WalkerConfig) -> list[tuple[str, Any, Any]]:
    """``(dotted key, value in a, value in b)`` for every key that differs."""
    fa, fb = flatten(as_dict(a)), flatten(as_dict(b))
    return [(k, fa[k], fb[k]) for k in fa if fa[k] != fb[k]]


def to_yaml(cfg: WalkerConfig, header: str = "") -> str:
    """The whole config as YAML, every key explicit."""
    text = yaml.safe_dump(as_dict(cfg), sort_keys=False, default_flow_style=None)
    lines = "".join(f"# {h}\n" if h else "#\n" for h in header.splitlines())
    return lines + text


def parse_value(text: str) -> Any:
    """A command-line value as YAML (``0.25``, ``[0.1, 0.1]``, ``null``, ``vcan0``)."""
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError:
        return text
