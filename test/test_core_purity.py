"""ellipse_nav.core must import only numpy and the standard library."""
import ast
import subprocess
import sys
from pathlib import Path

import pytest

CORE = Path(__file__).resolve().parents[1] / 'ellipse_nav' / 'core'
ALLOWED_THIRD_PARTY = {'numpy'}
FORBIDDEN_CALLS = {'print'}
FORBIDDEN_MODULES = {'logging'}


def _imports(tree):
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name.split('.')[0], node.lineno
        elif isinstance(node, ast.ImportFrom) and node.level == 0:
            yield node.module.split('.')[0], node.lineno


def _core_files():
    files = sorted(CORE.glob('*.py'))
    assert files, f'no core modules under {CORE}'
    return files


@pytest.mark.parametrize('path', _core_files(), ids=lambda p: p.name)
def test_core_imports_only_numpy_and_stdlib(path):
    tree = ast.parse(path.read_text(), filename=str(path))
    for module, line in _imports(tree):
        if module == 'ellipse_nav':
            continue
        ok = (module in sys.stdlib_module_names and module not in FORBIDDEN_MODULES) \
            or module in ALLOWED_THIRD_PARTY
        assert ok, f'{path.name}:{line} imports {module!r}; core is numpy + stdlib only'


@pytest.mark.parametrize('path', _core_files(), ids=lambda p: p.name)
def test_core_never_prints(path):
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name):
            assert node.func.id not in FORBIDDEN_CALLS, \
                f'{path.name}:{node.lineno} calls {node.func.id}(); core returns values or raises'


def test_core_imports_ellipse_nav_only_from_core():
    for path in _core_files():
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0 \
                    and node.module.startswith('ellipse_nav'):
                assert node.module.startswith('ellipse_nav.core'), \
                    f'{path.name}:{node.lineno} imports {node.module} from outside core'
            if isinstance(node, ast.ImportFrom) and node.level == 2:
                raise AssertionError(f'{path.name}:{node.lineno} relative import leaves core')


def test_importing_all_of_core_loads_no_ros_module():
    """What the checks of import statements above do not see.

    They skip ``ellipse_nav`` imports (``import ellipse_nav.params`` would
    bring rclpy in) and calls such as ``importlib.import_module``. A fresh
    interpreter imports every core module; no ROS module (rclpy, messages,
    rcl_interfaces, rosidl, rmw, ament) and no ``logging`` may then be
    loaded. (Imports inside functions that no import runs are the AST
    checks' to see.)
    """
    names = [f'ellipse_nav.core.{p.stem}' for p in _core_files() if p.stem != '__init__']
    code = ('import importlib, sys\n'
            f'for name in {names!r}:\n'
            '    importlib.import_module(name)\n'
            'print("\\n".join(sorted(sys.modules)))')
    loaded = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                            timeout=60, check=True).stdout.split()
    assert set(names) <= set(loaded)
    ros = [m for m in loaded if m.split('.')[0] in ('rclpy', 'rcl_interfaces',
                                                     'builtin_interfaces', 'logging')
           or m.startswith(('rosidl', 'rmw', 'ament')) or m.split('.')[0].endswith('_msgs')]
    assert not ros, ros
