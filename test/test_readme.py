"""The README's two commands are the ones CI and users run."""
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _commands():
    text = (ROOT / 'README.md').read_text()
    blocks = re.findall(r'```bash\n(.*?)\n```', text, flags=re.S)
    return [b for b in blocks if b.startswith('python3.11 -m venv .venv')]


def test_readme_has_the_two_commands():
    commands = _commands()
    assert len(commands) == 2, commands
    main_job, tests = commands
    assert 'bringup --sim --until-goal' in main_job
    assert 'pytest test' in tests


def test_ci_runs_the_readme_test_command_verbatim():
    ci = (ROOT / '.ci' / 'run').read_text()
    assert _commands()[1] in ci.splitlines()
    assert 'ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST' in ci


def test_commands_install_only_declared_extras():
    setup = (ROOT / 'setup.py').read_text()
    for command in _commands():
        for extra in re.findall(r"-e '\.\[(\w+)\]'", command):
            assert f"'{extra}':" in setup, f'extra [{extra}] is not declared in setup.py'
