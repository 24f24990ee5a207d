"""World files on disk: YAML in, validated :class:`~ellipse_nav.core.world.World` out.

The core (numpy + stdlib) validates and formats worlds
(:func:`~ellipse_nav.core.world.world_from_dict`,
:func:`~ellipse_nav.core.world.dump_world`); reading YAML needs a real YAML
parser, so it lives here, outside the core. Any valid YAML spelling of the
format in ../shared/benchmark.md is accepted (flow or block style, comments,
anchors); every refusal names the file, the field or line, and the reason.
"""
from __future__ import annotations

import re
from collections.abc import Hashable
from pathlib import Path

import yaml

from ellipse_nav.core.world import World, WorldError, save_world, world_from_dict

__all__ = ['load_world', 'save_world', 'WorldError']


_SAFE_LOADER = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)
"""libyaml's parser where PyYAML was built with it: 200 survey worlds load in
0.9 s instead of 4.8-5.1 s (``benchmark run --worlds`` may read 1000 of them).
The constructor and the resolver stay PyYAML's Python ones. The two parsers
differ on tabs between tokens (libyaml accepts them), so a file with a tab
anywhere but in its indentation (refused first) goes to PyYAML's own parser,
on every build alike."""

# YAML 1.2 floats: PyYAML follows YAML 1.1, where 1e-1, NaN and inf are strings,
# so a world with B: 1e-1 would be refused as "not a number".
_FLOAT_12 = re.compile(r"""^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?(?:[eE][-+]?[0-9]+)?
                  |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
                  |\.?(?:inf|Inf|INF)
                  |\.?(?:nan|NaN|NAN))$""", re.X)


def _mapping_without_duplicates(loader: yaml.constructor.SafeConstructor,
                                node: yaml.MappingNode) -> dict:
    seen = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=True)
        if not isinstance(key, Hashable):      # a complex key such as ``? [a, b]``
            raise yaml.constructor.ConstructorError(
                None, None, f'a key must be a plain value, got {type(key).__name__} {key!r}',
                key_node.start_mark)
        if key in seen:
            raise yaml.constructor.ConstructorError(
                None, None, f'duplicate key {key!r}', key_node.start_mark)
        seen.add(key)
    return loader.construct_mapping(node, deep=True)


def strict_loader(base: type = _SAFE_LOADER) -> type:
    """A ``base`` loader that refuses duplicate keys and reads YAML 1.2 floats.

    PyYAML silently keeps the last of two equal keys.

    Parameters
    ----------
    base : type
        ``yaml.CSafeLoader`` (the default where PyYAML has it) or ``yaml.SafeLoader``.

    Returns
    -------
    type
        A subclass of ``base``, for ``yaml.load(text, Loader=...)``.
    """
    loader = type('StrictLoader', (base,), {})
    loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG,
                           _mapping_without_duplicates)
    loader.add_implicit_resolver('tag:yaml.org,2002:float', _FLOAT_12,
                                 list('-+0123456789.iInN'))
    return loader


_StrictLoader = strict_loader()
_PURE_LOADER = strict_loader(yaml.SafeLoader)


def load_world(path: str | Path) -> World:
    """Read and validate a world file.

    Parameters
    ----------
    path : str or pathlib.Path

    Returns
    -------
    World

    Raises
    ------
    WorldError
        The file cannot be read, is not YAML (the line is named), is empty,
        or fails :func:`~ellipse_nav.core.world.world_from_dict` (the field
        is named).
    """
    src = str(path)
    try:
        text = Path(path).read_text(encoding='utf-8')
    except (OSError, UnicodeDecodeError) as exc:
        raise WorldError(src, '', f'cannot read the file: {exc}') from exc
    for number, line in enumerate(text.splitlines(), start=1):
        if line[:len(line) - len(line.lstrip())].count('\t'):
            raise WorldError(src, f'line {number}', 'a tab in the indentation (YAML indents '
                             'with spaces)')
    try:
        loader = _PURE_LOADER if '\t' in text else _StrictLoader
        data = yaml.load(text, Loader=loader)  # noqa: S506 - SafeConstructor only
    except yaml.composer.ComposerError as exc:
        if 'single document' in str(exc):
            raise WorldError(src, '', 'one world per file: found a second YAML document') from exc
        raise WorldError(src, '', f'not valid YAML: {exc}') from exc
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        where = f'line {mark.line + 1}' if mark is not None else ''
        problem = getattr(exc, 'problem', None) or str(exc)
        raise WorldError(src, where, f'not valid YAML: {problem}') from exc
    except RecursionError as exc:
        raise WorldError(src, '', 'not a world: nesting too deep') from exc
    except ValueError as exc:          # e.g. an integer of more digits than Python converts
        raise WorldError(src, "", f"cannot read a value: {str(exc).split(';')[0]}") from exc
    if data is None:
        raise WorldError(src, '', 'the file is empty')
    return world_from_dict(data, src)
