"""The package builds both ways: colcon (ros2 run layout) and plain pip.

colcon-core, colcon-ros and ros-jazzy-ament-package come from the test extra
(setup.py); on a robot PC with ROS 2 Jazzy they are the system's.
"""
import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent


def _executables():
    tree = ast.parse((ROOT / 'setup.py').read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Assign) and getattr(node.targets[0], 'id', '') == 'EXECUTABLES':
            return ast.literal_eval(node.value)
    raise AssertionError('setup.py has no EXECUTABLES table')


EXECUTABLES = _executables()
CONFIGS = sorted(p.relative_to(ROOT) for p in (ROOT / 'config').rglob('*.yaml'))


def test_every_executable_of_the_contract_is_declared():
    contract = {'khepera_bridge', 'fake_khepera', 'camera_pose_adapter', 'ellipse_estimator',
                'action_selector', 'navigation_controller', 'bringup', 'benchmark'}
    assert contract <= set(EXECUTABLES)
    for name, target in EXECUTABLES.items():
        module, func = target.split(':')
        path = ROOT / (module.replace('.', '/') + '.py')
        assert path.is_file(), f'{name}: {path} missing'
        tree = ast.parse(path.read_text())
        assert any(isinstance(n, ast.FunctionDef) and n.name == func for n in tree.body), \
            f'{name}: {module} has no {func}()'


@pytest.fixture(scope='module')
def colcon_install(tmp_path_factory):
    colcon = BIN / 'colcon'
    assert colcon.exists(), 'colcon is not installed: pip install -e .[test]'
    work = tmp_path_factory.mktemp('colcon')
    result = subprocess.run(
        [str(colcon), '--log-base', str(work / 'log'), 'build', '--base-paths', str(ROOT),
         '--build-base', str(work / 'build'), '--install-base', str(work / 'install')],
        cwd=work, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    return work / 'install' / 'ellipse_nav'


def test_colcon_gives_the_ros2_run_layout(colcon_install):
    lib = colcon_install / 'lib' / 'ellipse_nav'
    for name in EXECUTABLES:
        exe = lib / name
        assert exe.is_file() and os.access(exe, os.X_OK), f'{exe} missing or not executable'
    share = colcon_install / 'share' / 'ellipse_nav'
    assert (share / 'package.xml').read_text() == (ROOT / 'package.xml').read_text()
    for cfg in CONFIGS:
        assert (share / cfg).is_file(), f'{cfg} not installed'
    assert (colcon_install / 'share' / 'ament_index' / 'resource_index' / 'packages'
            / 'ellipse_nav').is_file()


def test_ament_index_resolves_the_colcon_install(colcon_install):
    """What `ros2 run ellipse_nav <exe>` does: prefix from the ament index, then lib/<pkg>."""
    code = ('from ament_index_python.packages import get_package_prefix as p;'
            'from ellipse_nav.resources import share_dir as s;'
            'print(p("ellipse_nav")); print(s())')
    env = dict(os.environ, AMENT_PREFIX_PATH=str(colcon_install))
    out = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True,
                         text=True, timeout=60, check=True).stdout.split()
    assert Path(out[0]) == colcon_install
    assert Path(out[1]) == colcon_install / 'share' / 'ellipse_nav'


def test_bringup_in_the_colcon_install_finds_its_siblings(colcon_install, monkeypatch,
                                                         tmp_path):
    """``ros2 run ellipse_nav bringup``: the children are in lib/ellipse_nav, on no PATH.

    As on a robot PC: the interpreter's directory holds none of the
    package's executables and PATH does not include lib/ellipse_nav. (This
    checks the lookup; a whole mission from such an install was run by hand.)
    """
    from ellipse_nav.bringup_support import find_executable
    lib = colcon_install / 'lib' / 'ellipse_nav'
    monkeypatch.setattr(sys, 'argv', [str(lib / 'bringup'), '--sim'])
    monkeypatch.setattr(sys, 'executable', '/usr/bin/python3')
    monkeypatch.setenv('PATH', '/usr/bin:/bin')
    for name in EXECUTABLES:
        assert find_executable(name) == str(lib / name)
    link = tmp_path / 'bringup'                                 # e.g. ~/bin/bringup
    link.symlink_to(lib / 'bringup')
    monkeypatch.setattr(sys, 'argv', [str(link), '--sim'])
    assert find_executable('khepera_bridge') == str(lib / 'khepera_bridge')
    monkeypatch.setattr(sys, 'argv', ['-c'])                   # no script: not found, and why
    with pytest.raises(FileNotFoundError, match="'khepera_bridge' not found"):
        find_executable('khepera_bridge')


def test_plain_pip_install_layout(tmp_path):
    """A wheel installed by pip into a fresh venv: bin/<exe>, share/ellipse_nav/config.

    A throwaway venv, because pip uninstalls the package from the running
    environment before installing it anywhere else (even with --prefix).
    """
    wheels = tmp_path / 'wheels'
    subprocess.run([sys.executable, '-m', 'pip', 'wheel', '-q', '--no-deps', '-w', str(wheels),
                    str(ROOT)], capture_output=True, text=True, timeout=300, check=True)
    wheel = next(wheels.glob('ellipse_nav-*.whl'))
    venv = tmp_path / 'venv'
    subprocess.run([sys.executable, '-m', 'venv', '--without-pip', str(venv)], check=True,
                   timeout=120)
    subprocess.run([sys.executable, '-m', 'pip', '--python', str(venv / 'bin' / 'python'),
                    'install', '-q', '--no-deps', str(wheel)],
                   capture_output=True, text=True, timeout=300, check=True)
    for name in EXECUTABLES:
        assert (venv / 'bin' / name).is_file(), f'bin/{name} missing'
    for cfg in CONFIGS:
        assert (venv / 'share' / 'ellipse_nav' / cfg).is_file(), f'{cfg} not installed'
    site = next(venv.glob('lib/python*/site-packages'))
    assert (site / 'ellipse_nav' / 'core' / 'navigator.py').is_file()
    # resources.share_dir() finds <prefix>/share/ellipse_nav in that layout
    code = 'from ellipse_nav.resources import share_dir; print(share_dir())'
    out = subprocess.run([str(venv / 'bin' / 'python'), '-c', code], cwd=tmp_path,
                         capture_output=True, text=True, timeout=60, check=True).stdout
    assert Path(out.strip()) == venv / 'share' / 'ellipse_nav'


ROSDEP_KEYS = {'numpy': 'python3-numpy', 'serial': 'python3-serial', 'yaml': 'python3-yaml',
               'matplotlib': 'python3-matplotlib'}
"""Third-party modules the package imports, by their rosdep keys."""


def _imported_top_level_modules():
    for path in (ROOT / 'ellipse_nav').rglob('*.py'):
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, ast.Import):
                yield from ((a.name.split('.')[0], path) for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                yield node.module.split('.')[0], path


def test_package_xml_declares_every_package_the_code_imports():
    # on a robot PC rosdep installs what package.xml names, and nothing else
    import xml.etree.ElementTree as ET
    declared = {e.text for e in ET.parse(ROOT / 'package.xml').getroot().iter('exec_depend')}
    missing = {}
    for module, path in _imported_top_level_modules():
        if module in sys.stdlib_module_names or module == 'ellipse_nav':
            continue
        key = ROSDEP_KEYS.get(module, module)
        if key not in declared:
            missing.setdefault(key, path.relative_to(ROOT).as_posix())
    assert not missing, f'imported but not in package.xml: {missing}'
