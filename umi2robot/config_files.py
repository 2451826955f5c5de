"""Typed configuration files: one strict pydantic base and one YAML loader for every config the
toolkit reads (a pipeline's, a training run's, an embodiment's, a session's).

A wrong key or a wrong type is one error naming it; `--set key.path=value` overrides (values parsed
as YAML, list items by index) apply before validation, so they are checked like the file.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import TypeVar

import yaml
from pydantic import BaseModel, ConfigDict, ValidationError


class StrictModel(BaseModel):
    """Unknown keys are errors, values are frozen once read, NaN and infinity are refused."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class ConfigError(ValueError):
    pass


Model = TypeVar("Model", bound=BaseModel)


def set_dotted(tree: dict, dotted: str, value) -> None:
    keys = dotted.split(".")
    node = tree
    for k in keys[:-1]:
        if k.isdigit() and isinstance(node, list):
            node = node[int(k)]
        else:
            node = node.setdefault(k, {})
    last = keys[-1]
    if last.isdigit() and isinstance(node, list):
        node[int(last)] = value
    else:
        node[last] = value


def validation_problems(e: ValidationError) -> str:
    return "; ".join(f"{'.'.join(str(p) for p in err['loc']) or '(top)'}: {err['msg']}" for err in e.errors())


def load_config(model: type[Model], path: str | Path | None, overrides: list[str] = (), data: dict | None = None) -> Model:
    """YAML file (or a dict, or neither: the defaults) + `key.path=value` overrides → `model`."""
    where = str(path) if path else "settings"
    if data is None:
        try:
            data = (yaml.safe_load(Path(path).read_text()) or {}) if path else {}
        except (OSError, yaml.YAMLError) as e:
            raise ConfigError(f"{where}: {e}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a mapping of settings, found {type(data).__name__}")
    for item in overrides:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ConfigError(f"--set {item!r}: write key.path=value, e.g. --set steps=200")
        try:
            set_dotted(data, key, yaml.safe_load(value))
        except (IndexError, AttributeError, TypeError) as e:
            raise ConfigError(f"--set {item!r}: {e}") from None
    try:
        return model.model_validate(data)
    except ValidationError as e:
        raise ConfigError(f"{where}: {validation_problems(e)}") from None


def config_hash(config: BaseModel | dict) -> str:
    """SHA-256 of the settings' canonical JSON: equal for equal settings, whatever file they came from."""
    settings = config.model_dump(mode="json") if isinstance(config, BaseModel) else config
    canonical = json.dumps(settings, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(canonical.encode()).hexdigest()
