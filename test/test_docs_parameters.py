"""docs/usage.md's parameter tables say what each node declares, row for row.

A table written by hand drifts: a new parameter goes undocumented, a changed
range or default keeps its old value on the page users tune from. Each row
here is built from the node's ``SPECS`` (the declarations themselves) and
must appear in that node's section, and no other row may.
"""
from __future__ import annotations

import importlib
import re
from pathlib import Path

import pytest

from ellipse_nav.params import ParamSpec

USAGE = Path(__file__).resolve().parents[1] / 'docs' / 'usage.md'
NODES = ('navigation_controller', 'action_selector', 'camera_pose_adapter',
         'ellipse_estimator', 'khepera_bridge', 'fake_khepera')


def _default(value: object) -> str:
    """A default as the tables show it: lists in full, in brackets."""
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(str(x) for x in value) + ']'
    return str(value)


def _row(spec: ParamSpec) -> str:
    rng = f'[{spec.low}, {spec.high}]' if spec.low is not None else ''
    # a | in a Markdown table cell must be escaped, or it splits the cell
    meaning = spec.description.replace('|', '\\|') + (' (read-only)' if spec.read_only else '')
    return f'| `{spec.name}` | `{_default(spec.default)}` | {spec.unit} | {rng} | {meaning} |'


def _documented(node: str) -> list[str]:
    text = USAGE.read_text(encoding='utf-8')
    section = re.search(r'^### `' + node + r'`\n(.*?)(?=^#{1,3} |\Z)', text, re.S | re.M)
    assert section, f'docs/usage.md has no "### `{node}`" section'
    return [line for line in section.group(1).splitlines() if line.startswith('| `')]


def test_default_formatting_shows_every_item():
    assert _default([0.0, 3.0, 0.0, 3.0]) == '[0.0, 3.0, 0.0, 3.0]'
    assert _default(('a', 'b', 'c', 'd', 'e')) == '[a, b, c, d, e]'
    assert _default('') == ''


@pytest.mark.parametrize('node', NODES)
def test_the_parameter_table_matches_the_declarations(node):
    specs = importlib.import_module(f'ellipse_nav.{node}').SPECS
    declared = [_row(s) for s in specs]
    documented = _documented(node)
    missing = [r for r in declared if r not in documented]
    stale = [r for r in documented if r not in declared]
    assert not missing and not stale, (
        f'{node}: rows to add or correct in docs/usage.md:\n' + '\n'.join(missing)
        + '\nrows no declaration gives:\n' + '\n'.join(stale))
    assert len(documented) == len(set(documented)) == len(specs)
