"""Presets without Hydra: ``configs/<group>/<name>.yaml`` merged onto its dataclass schema.

The values of the group options (``configs/plant/``, ``configs/region/``, ``configs/optim/``) live in
their YAML files; the dataclasses hold the types, the defaults of what no preset sets, and ``validate()``.
Hydra composes the same files for the scripts (``plant=realistic``); Python code reads them here::

    RegionConfig.preset("reverse", n_train=4)   # configs/region/reverse.yaml, then the changes
    OptimConfig.preset("adam")
    PlantConfig.preset("realistic")

A file may start with a defaults list of other options of its group (``defaults: [table1, _self_]``), merged
in that order, as Hydra does. A key the schema lacks, or a value of the wrong type, in the file or in the
changes is a ``ConfigError`` naming the key (``region.duraton: ...``).
"""
from __future__ import annotations

import copy
from functools import lru_cache
from pathlib import Path
from typing import Any, TypeVar

from .errors import ConfigError

# the repository's configs/ (the scripts' config directory, found the same way: beside the package)
CONFIGS = Path(__file__).resolve().parents[1] / "configs"

T = TypeVar("T")


def options(group: str, config_dir: Path | None = None) -> list[str]:
    """The names of a group's preset files (``configs/<group>/*.yaml``)."""
    folder = (config_dir or CONFIGS) / group
    return sorted(p.stem for p in folder.glob("*.yaml")) if folder.is_dir() else []


@lru_cache(maxsize=64)
def _read(path: str, mtime_ns: int):
    from omegaconf import OmegaConf

    return OmegaConf.load(path)


def _parts(group: str, name: str, config_dir: Path, seen: tuple[str, ...]) -> list:
    """(node, file) of the preset in merge order: its defaults list's options of the same group, then itself."""
    from omegaconf import OmegaConf

    path = config_dir / group / f"{name}.yaml"
    if not path.is_file():
        choices = options(group, config_dir)
        raise ConfigError(f"{group}: must be one of {', '.join(choices) or '(no files in ' + str(path.parent) + ')'} "
                          f"(got {name!r})")
    if name in seen:
        raise ConfigError(f"{group}.defaults: {path} includes itself ({' -> '.join(seen + (name,))})")
    node = OmegaConf.create(OmegaConf.to_container(_read(str(path), path.stat().st_mtime_ns)))
    defaults = node.pop("defaults", None)
    if defaults is None:
        return [(node, path)]
    parts, own = [], False
    for entry in defaults:
        if entry == "_self_":
            parts.append((node, path))
            own = True
        elif isinstance(entry, str):
            parts += _parts(group, entry, config_dir, seen + (name,))
        else:
            raise ConfigError(f"{group}.defaults: a preset's defaults list names options of its own group "
                              f"(e.g. [table1, _self_]) (got {entry!r} in {path})")
    return parts if own else parts + [(node, path)]


def load(schema: type[T], group: str, name: str, changes: dict[str, Any] | None = None,
         config_dir: Path | None = None) -> T:
    """The ``schema`` object of ``configs/<group>/<name>.yaml`` with ``changes`` (field values) on top.

    Not validated (call ``.validate()``, as the scripts do). Raises ConfigError for an unknown option, a key the
    schema lacks or a value of the wrong type, naming it (``<group>.<key>: ... (in <file>)``).
    """
    parts = _parts(group, name, config_dir or CONFIGS, ())
    if not changes:  # the preset itself (TrainConfig() builds two): merged once per version of its files
        stamp = tuple((str(path), path.stat().st_mtime_ns) for _, path in parts)
        return copy.deepcopy(_merged(schema, group, stamp, tuple(parts)))
    from omegaconf import OmegaConf

    return _merge(schema, group, parts + [(OmegaConf.create(_plain(changes)), None)])


_CACHE: dict = {}


def _merged(schema, group, stamp, parts):
    key = (schema, group, stamp)
    if key not in _CACHE:
        _CACHE[key] = _merge(schema, group, list(parts))
    return _CACHE[key]


def _merge(schema, group, parts):
    from omegaconf import OmegaConf
    from omegaconf.errors import OmegaConfBaseException

    merged = OmegaConf.structured(schema)
    for node, path in parts:
        try:
            merged = OmegaConf.merge(merged, node)
        except OmegaConfBaseException as exc:
            key = getattr(exc, "full_key", None)
            where = f" (in {path})" if path else ""
            raise ConfigError(f"{group}.{key}: {str(exc).splitlines()[0]}{where}" if key else
                              f"{group}: {str(exc).splitlines()[0]}{where}") from None
    return OmegaConf.to_object(merged)


def _plain(value):
    """Changes as OmegaConf takes them: tuples as lists, numpy scalars as Python numbers."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (tuple, list)):
        return [_plain(v) for v in value]
    if type(value).__module__ == "numpy" and hasattr(value, "item") and getattr(value, "ndim", 1) == 0:
        return value.item()
    return value
