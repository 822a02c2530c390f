"""Typed loading of configuration mappings into frozen dataclasses.

Unknown keys, wrong types and missing required keys are refused by their dotted path, e.g.
``plant.motor_inertia: expected a list of numbers, got 'heavy'``. Physical checks live in each
dataclass's ``__post_init__`` and raise :class:`~hvsa_control.errors.ConfigError` too.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from typing import Any, Mapping, TypeVar

from hvsa_control.errors import ConfigError

T = TypeVar('T')


def _describe(value: object) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + '...'


def _convert(tp: Any, value: Any, path: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if tp is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for option in args:
            if option is type(None):
                continue
            try:
                return _convert(option, value, path)
            except ConfigError as exc:
                errors.append(exc.problem)
        raise ConfigError(path, ' or '.join(errors))
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, Mapping):
            raise ConfigError(path, f'expected a mapping, got {_describe(value)}')
        return load_dataclass(typing.cast(type, tp), value, path)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(path, f'expected a number, got {_describe(value)}')
        if not math.isfinite(value):
            raise ConfigError(path, f'must be finite, got {value!r}')
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(path, f'expected a whole number, got {_describe(value)}')
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(path, f'expected true or false, got {_describe(value)}')
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(path, f'expected a string, got {_describe(value)}')
        return value
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            kind = 'a list' if args and args[-1] is Ellipsis else f'a list of {len(args)}'
            raise ConfigError(path, f'expected {kind}, got {_describe(value)}')
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], item, f'{path}[{i}]') for i, item in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(path, f'expected exactly {len(args)} entries, got {len(value)}')
        return tuple(_convert(a, item, f'{path}[{i}]') for i, (a, item) in
                     enumerate(zip(args, value)))
    if origin is dict:
        if not isinstance(value, Mapping):
            raise ConfigError(path, f'expected a mapping, got {_describe(value)}')
        key_type, value_type = args
        return {str(k): _convert(value_type, v, f'{path}.{k}') for k, v in value.items()}
    raise TypeError(f'unsupported schema type {tp!r} at {path}')


def load_dataclass(cls: type[T], data: Mapping[str, Any], path: str = '') -> T:
    """Build dataclass ``cls`` from a mapping, checking keys and types by name.

    Args:
        cls: a dataclass whose field annotations use float, int, bool, str, tuples, dicts,
            unions and nested dataclasses.
        data: the mapping (e.g. from YAML).
        path: dotted prefix for error messages.

    Raises:
        ConfigError: naming the first offending key.
    """
    prefix = f'{path}.' if path else ''
    if not isinstance(data, Mapping):
        raise ConfigError(path or '<top level>', f'expected a mapping, got {_describe(data)}')
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(typing.cast(Any, cls)) if f.init}
    unknown = [k for k in data if k not in fields]
    if unknown:
        raise ConfigError(f'{prefix}{unknown[0]}', f'unknown key; allowed here: '
                          f'{", ".join(sorted(fields))}')
    kwargs = {}
    for name, field in fields.items():
        if name in data:
            kwargs[name] = _convert(hints[name], data[name], f'{prefix}{name}')
        elif (field.default is dataclasses.MISSING
              and field.default_factory is dataclasses.MISSING):
            raise ConfigError(f'{prefix}{name}', 'required key is missing')
    try:
        return cls(**kwargs)
    except ConfigError as exc:
        if path and not exc.key.startswith(path):
            raise ConfigError(f'{prefix}{exc.key}', exc.problem) from None
        raise
