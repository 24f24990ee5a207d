"""bringup's supervision without ROS: parameter files, argument parsing, staged stop.

The children here are tiny shell scripts that write down when they get
SIGTERM, so the stop order and the SIGKILL of a child that ignores SIGTERM
are observed, not assumed.
"""
from __future__ import annotations

import io
import os
import stat
import time
from pathlib import Path

import pytest
import yaml

from ellipse_nav import bringup
from ellipse_nav.bringup_support import (ChildSpec, Supervisor, describe_exit, normalise_ns,
                                         qualified_name, write_params_file)
from helpers_ros import wait_until


def test_params_file_is_keyed_by_the_fully_qualified_name(tmp_path):
    path = write_params_file(tmp_path, 'k3_1', 'navigation_controller', {'mu': 2.5})
    data = yaml.safe_load(path.read_text())
    assert list(data) == ['/k3_1/navigation_controller']
    params = data['/k3_1/navigation_controller']['ros__parameters']
    assert params['mu'] == 2.5
    assert params['kp'] == 5.0     # the rest comes from config/navigation_controller.yaml


@pytest.mark.parametrize('ns, fqn', [('', '/x'), ('/', '/x'), ('k3', '/k3/x'),
                                     ('/k3/', '/k3/x'), ('a/b', '/a/b/x')])
def test_namespaces(ns, fqn):
    assert qualified_name(ns, 'x') == fqn
    assert normalise_ns(ns) == (fqn[:-2] or '/')


def test_whole_numbers_for_double_parameters_are_written_as_doubles(tmp_path):
    # `--param navigation_controller:goal_x=1` reads as an int, which the node would refuse
    path = write_params_file(tmp_path, '', 'navigation_controller',
                             {'goal_x': 1, 'mu': 2.5, 'ir_headings_deg': [0, 45.0, -90]})
    params = yaml.safe_load(path.read_text())['/navigation_controller']['ros__parameters']
    assert params['goal_x'] == 1.0 and isinstance(params['goal_x'], float)
    assert params['ir_headings_deg'] == [0.0, 45.0, -90.0]
    assert all(isinstance(x, float) for x in params['ir_headings_deg'])
    path = write_params_file(tmp_path, '', 'khepera_bridge',
                             {'baud': 57600, 'max_speed': 40000, 'ir_enabled': ['back']})
    params = yaml.safe_load(path.read_text())['/khepera_bridge']['ros__parameters']
    assert isinstance(params['baud'], int) and params['max_speed'] == 40000   # ints stay
    assert params['ir_enabled'] == ['back']
    path = write_params_file(tmp_path, '', 'navigation_controller', {'use_goal_parameters': True})
    params = yaml.safe_load(path.read_text())['/navigation_controller']['ros__parameters']
    assert params['use_goal_parameters'] is True                       # a bool is no int


def test_overrides_parse_yaml_values():
    out = bringup.parse_overrides(['navigation_controller:mu=2.0',
                                   'fake_khepera:world_file=/tmp/a.yaml',
                                   'camera_pose_adapter:use_odometry=false'])
    assert out == {'navigation_controller': {'mu': 2.0},
                   'fake_khepera': {'world_file': '/tmp/a.yaml'},
                   'camera_pose_adapter': {'use_odometry': False}}
    with pytest.raises(ValueError, match='NODE:NAME=VALUE'):
        bringup.parse_overrides(['mu=2.0'])


def test_unknown_node_in_param_is_a_usage_error(capsys):
    code = bringup.run(['--sim', '--param', 'no_such_node:mu=1.0'])
    assert code == bringup.EXIT_USAGE
    assert 'no_such_node' in capsys.readouterr().err


def test_a_misspelt_parameter_in_param_is_a_usage_error(capsys):
    # rclpy would ignore it without a word, and the mission run on the default
    code = bringup.run(['--sim', '--param', 'navigation_controller:Mu=2.0'])
    assert code == bringup.EXIT_USAGE
    err = capsys.readouterr().err
    assert "no parameter 'Mu'" in err and 'did you mean mu' in err, err
    # every name in the node's config is taken, and rclpy's own
    args = bringup.build_parser().parse_args(
        ['--sim', '--param', 'navigation_controller:mu=2.0',
         '--param', 'navigation_controller:use_sim_time=false',
         '--param', 'fake_khepera:trace_file=/tmp/t.log'])
    by = {s.name: s.params for s in bringup.child_specs(args, None)}
    assert by['navigation_controller']['mu'] == 2.0


def test_bad_world_is_a_usage_error(tmp_path, capsys):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('name: x\narena: [0, 1, 0, 1]\n')
    assert bringup.run(['--sim', '--world', str(bad)]) == bringup.EXIT_USAGE
    assert 'bad.yaml' in capsys.readouterr().err


def test_sim_children_in_start_order_with_world_values():
    from ellipse_nav.world_files import load_world
    from ellipse_nav.resources import config_path
    args = bringup.build_parser().parse_args(['--sim', '--ns', 'k3_9'])
    args.world = config_path('worlds', 'wall.yaml')
    world = load_world(args.world)
    specs = bringup.child_specs(args, world)
    assert [s.name for s in specs] == ['fake_khepera', 'khepera_bridge', 'camera_pose_adapter',
                                       'ellipse_estimator', 'action_selector',
                                       'navigation_controller']
    by = {s.name: s.params for s in specs}
    assert by['fake_khepera']['device_path'] == '/tmp/fake_khepera_k3_9'
    assert by['khepera_bridge']['port'] == '/tmp/fake_khepera_k3_9'
    for node in ('action_selector', 'navigation_controller'):
        assert (by[node]['goal_x'], by[node]['goal_y']) == (2.7, 0.0)
        assert by[node]['target_radius'] == 0.05
    assert by['camera_pose_adapter']['obstacle_sizes'] == [0.6, 0.04]
    assert by['ellipse_estimator']['walls'] is True          # fake_khepera's sides are walls
    assert by['ellipse_estimator']['arena'] == [float(v) for v in world.arena]


def test_gains_a_small_world_makes_invalid_are_lowered_to_fit_it(tmp_path):
    # l1 <= R_T and handover_distance <= R_R + Margin: with the config's 0.04 and 0.115 the
    # nodes would refuse to start on a 3 cm target and a 2 cm robot
    from ellipse_nav.core.control import NavGains
    from ellipse_nav.nav_common import GAIN_NAMES
    from ellipse_nav.world_files import load_world
    path = tmp_path / 'small.yaml'
    path.write_text('name: small\narena: [0.0, 1.0, 0.0, 1.0]\n'
                    'robot: {x: 0.2, y: 0.2, theta: 0.0, radius: 0.02}\n'
                    'target: {x: 0.8, y: 0.8, radius: 0.03}\nobstacles: []\n')
    args = bringup.build_parser().parse_args(['--sim', '--world', str(path)])
    by = {s.name: s.params for s in bringup.child_specs(args, load_world(path))}
    ctl, sel = by['navigation_controller'], by['action_selector']
    assert ctl['l1'] == 0.03 and ctl['handover_distance'] == pytest.approx(0.10)
    assert sel['handover_distance'] == ctl['handover_distance']        # both run Algorithm 1
    assert 'xi' not in ctl                          # 0.01 fits: only what must change is set
    values = {**bringup.load_config('navigation_controller'), **ctl}
    NavGains(**{k: values[k] for k in GAIN_NAMES})  # the node's own check passes
    # a value given with --param is the user's: kept (the node then says why it refuses it)
    args = bringup.build_parser().parse_args(['--sim', '--world', str(path), '--param',
                                              'navigation_controller:l1=0.035'])
    by = {s.name: s.params for s in bringup.child_specs(args, load_world(path))}
    assert by['navigation_controller']['l1'] == 0.035
    # values that are no numbers, or out of range, are left for the node to refuse
    for bad in ({'margin': None}, {'l1': [0.1]}, {'robot_radius': 'abc'},
                {'target_radius': -0.01}):
        values = {**bringup.load_config('navigation_controller'), **bad}
        fit = bringup.world_fit(values)
        assert 'l1' not in fit or fit['l1'] > 0.0, (bad, fit)
    assert bringup.world_fit({'robot_radius': 0.02, 'target_radius': -0.01, 'margin': 0.08,
                              'l1': 0.04}) == {}


ON_PARAMS = ['--param', 'action_selector:goal_x=1.5', '--param', 'action_selector:goal_y=1.0',
             '--param', 'navigation_controller:goal_x=1.5',
             '--param', 'navigation_controller:goal_y=1.0']


@pytest.mark.parametrize('goal, waits', [([], True), (['--goal', '1.5', '1.0'], False),
                                         (ON_PARAMS, False), (ON_PARAMS[:4], False),
                                         (ON_PARAMS[4:], False)])
def test_a_real_robot_without_a_goal_waits_for_one(goal, waits):
    # the config's goal is for the simulated default world: a real robot must not head there
    args = bringup.build_parser().parse_args(['--robot', '--port', '/dev/ttyUSB7'] + goal)
    by = {s.name: s.params for s in bringup.child_specs(args, None)}
    for node in ('action_selector', 'navigation_controller'):
        assert by[node].get('use_goal_parameters', True) is not waits
        if not waits:
            assert (by[node]['goal_x'], by[node]['goal_y']) == (1.5, 1.0)


def test_a_value_both_algorithm_1_nodes_declare_goes_to_both_unless_each_has_its_own():
    args = bringup.build_parser().parse_args(
        ['--sim', '--param', 'navigation_controller:margin=0.1',
         '--param', 'action_selector:target_radius=0.06',
         '--param', 'navigation_controller:target_radius=0.07',
         '--param', 'navigation_controller:mu=2.0'])
    by = {s.name: s.params for s in bringup.child_specs(args, None)}
    sel, ctl = by['action_selector'], by['navigation_controller']
    assert sel['margin'] == ctl['margin'] == 0.1
    assert (sel['target_radius'], ctl['target_radius']) == (0.06, 0.07)
    assert 'mu' not in sel                    # the selector does not declare it


def test_describe_exit():
    assert describe_exit(3) == 'exit code 3'
    assert describe_exit(-9) == 'signal SIGKILL'


SCRIPT = """#!/bin/sh
# $1: log file, $2: 'ignore' to ignore SIGTERM
log="$1"
if [ "$2" = ignore ]; then
  trap 'echo "$(date +%s.%N) {name} TERM-ignored" >> "$log"' TERM
else
  trap 'echo "$(date +%s.%N) {name} TERM" >> "$log"; exit 0' TERM
fi
echo "{name} up"
while true; do sleep 0.02; done
"""


@pytest.fixture()
def scripts(tmp_path, monkeypatch):
    bindir = tmp_path / 'bin'
    bindir.mkdir()
    for name in ('sup_a', 'sup_b', 'sup_c', 'sup_d'):
        path = bindir / name
        path.write_text(SCRIPT.replace('{name}', name))
        path.chmod(path.stat().st_mode | stat.S_IEXEC)
    monkeypatch.setenv('PATH', f'{bindir}{os.pathsep}{os.environ["PATH"]}')
    return tmp_path


class _Sup(Supervisor):
    """A supervisor whose children take the log file (and 'ignore') as arguments."""

    def __init__(self, *args, log: Path, ignore: set, **kwargs):
        super().__init__(*args, **kwargs)
        self._log_file, self._ignore = log, ignore

    def command(self, spec):
        cmd = [str(Path(os.environ['PATH'].split(os.pathsep)[0]) / spec.executable),
               str(self._log_file)]
        return cmd + (['ignore'] if spec.name in self._ignore else [])


def _events(log: Path) -> list[tuple[float, str, str]]:
    rows = [line.split() for line in log.read_text().splitlines()]
    return [(float(t), name, what) for t, name, what in rows]


def _all_up(out: io.StringIO, names, timeout: float = 10.0) -> bool:
    """Wait until each script said "up", which it does after installing its trap."""
    return wait_until(lambda: all(f'[{n}] {n} up' in out.getvalue() for n in names), timeout)


def test_stop_goes_stage_by_stage_and_kills_the_stubborn(scripts):
    log = scripts / 'events.log'
    log.touch()
    out = io.StringIO()
    sup = _Sup('/', [('sup_d',), ('sup_c',), ('sup_a', 'sup_b')], grace=0.5,
               total_budget=3.0, out=out, log=log, ignore={'sup_c'})
    for name in ('sup_a', 'sup_b', 'sup_c', 'sup_d'):
        sup.start(ChildSpec(name, name), should_abort=lambda: False)
    assert sup.first_dead() is None
    assert _all_up(out, ('sup_a', 'sup_b', 'sup_c', 'sup_d'))   # traps installed
    t0 = time.monotonic()
    sup.stop()
    elapsed = time.monotonic() - t0
    events = _events(log)
    order = [name for _, name, _ in events]
    assert order[0] == 'sup_d'
    assert order[1] == 'sup_c' and events[1][2] == 'TERM-ignored'
    assert set(order[2:4]) == {'sup_a', 'sup_b'}
    assert 'sup_c did not stop in time after SIGTERM: SIGKILL' in out.getvalue()
    assert all(c.poll() is not None for c in sup.children)
    assert elapsed < 3.0 + 1.5
    text = out.getvalue()
    assert '[sup_a] sup_a up' in text          # child output is prefixed by its name


def test_first_dead_names_the_culprit(scripts):
    log = scripts / 'events.log'
    log.touch()
    out = io.StringIO()
    sup = _Sup('/', [('sup_a', 'sup_b')], grace=0.5, total_budget=2.0, out=out,
               log=log, ignore=set())
    for name in ('sup_a', 'sup_b'):
        sup.start(ChildSpec(name, name), should_abort=lambda: False)
    assert _all_up(out, ('sup_a', 'sup_b'))
    sup.children[1].signal(9)
    deadline = time.monotonic() + 5.0
    while sup.first_dead() is None and time.monotonic() < deadline:
        sup.wait_any(0.05)
    assert sup.first_dead() == ('sup_b', -9)
    sup.stop()


@pytest.mark.parametrize('outcome, code', [('reached', bringup.EXIT_OK),
                                           ('collision', bringup.EXIT_COLLISION),
                                           ('left_arena', bringup.EXIT_COLLISION)])
def test_until_goal_exit_code_and_json_outcome(outcome, code):
    class Sup:                      # every child alive
        def first_dead(self):
            return None

        def wait_any(self, _timeout):
            pass

    class Monitor:
        printed: list = []

        @property
        def outcome(self):
            return outcome

        def print_summary(self, name, culprit=None):
            self.printed.append(name)

    monitor = Monitor()
    args = bringup.build_parser().parse_args(['--sim', '--until-goal', '--timeout', '60'])
    assert bringup.supervise(Sup(), bringup._Stop(), monitor, args) == code
    assert monitor.printed == [outcome]


@pytest.mark.parametrize('mode', [['--sim'], ['--robot', '--port', '/dev/ttyUSB7']])
def test_every_parameter_bringup_sets_is_declared_by_its_node(mode):
    # rclpy ignores an undeclared override silently: a wrong name would change nothing
    import importlib
    from ellipse_nav.world_files import load_world
    from ellipse_nav.resources import config_path
    args = bringup.build_parser().parse_args(mode)
    world = load_world(config_path('worlds', 'default.yaml')) if '--sim' in mode else None
    if world is not None:
        args.world = config_path('worlds', 'default.yaml')
    for spec in bringup.child_specs(args, world):
        declared = {s.name for s in importlib.import_module(f'ellipse_nav.{spec.name}').SPECS}
        assert set(spec.params) <= declared, (spec.name, set(spec.params) - declared)


def test_the_graph_talks_over_udp_unless_the_user_chose_the_transports():
    env = {'PATH': '/usr/bin'}
    note = bringup.transport_environment(env)
    assert env[bringup.DDS_TRANSPORTS] == 'UDPv4' and bringup.DDS_TRANSPORTS in note
    mine = {bringup.DDS_TRANSPORTS: 'DEFAULT'}
    assert bringup.transport_environment(mine) is None
    assert mine == {bringup.DDS_TRANSPORTS: 'DEFAULT'}       # the user's choice stands


@pytest.mark.parametrize('user_value', [None, 'DEFAULT'])
def test_the_bringup_command_sets_the_transports_before_anything_else(user_value):
    # main(), the console script's entry, not run(): the nodes inherit its environment
    import subprocess
    import sys
    env = {k: v for k, v in os.environ.items() if k != bringup.DDS_TRANSPORTS}
    if user_value is not None:
        env[bringup.DDS_TRANSPORTS] = user_value
    script = Path(sys.executable).parent / 'bringup'
    out = subprocess.run([str(script), '--help'], env=env, capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    said = f'{bringup.DDS_TRANSPORTS}=UDPv4 for this graph' in out.stdout
    assert said == (user_value is None), out.stdout[:300]


def test_the_plots_draw_the_ellipses_of_influence_the_controller_uses(tmp_path):
    # R_R + Margin: the world's robot radius and the controller's margin, --param included
    from ellipse_nav.resources import config_path
    from ellipse_nav.world_files import load_world
    path = tmp_path / 'small.yaml'
    path.write_text('name: small\narena: [0.0, 1.0, 0.0, 1.0]\n'
                    'robot: {x: 0.2, y: 0.2, theta: 0.0, radius: 0.02}\n'
                    'target: {x: 0.8, y: 0.8, radius: 0.05}\nobstacles: []\n')
    shipped = yaml.safe_load(open(config_path('navigation_controller.yaml')))
    margin = shipped['navigation_controller']['ros__parameters']['margin']
    args = bringup.build_parser().parse_args(['--sim', '--world', str(path)])
    assert bringup.influence_growth(bringup.child_specs(args, load_world(path))) == \
        pytest.approx(0.02 + margin)
    args = bringup.build_parser().parse_args(['--sim', '--world', str(path), '--param',
                                              'navigation_controller:margin=0.1'])
    assert bringup.influence_growth(bringup.child_specs(args, load_world(path))) == \
        pytest.approx(0.12)
    args = bringup.build_parser().parse_args(['--sim', '--world', str(path), '--param',
                                              'navigation_controller:margin=abc'])
    assert bringup.influence_growth(bringup.child_specs(args, load_world(path))) is None


def test_world_names_a_shipped_world_from_any_directory(tmp_path, monkeypatch, capsys):
    from ellipse_nav.resources import config_path
    monkeypatch.chdir(tmp_path)                    # not the source tree
    shipped = config_path('worlds', 'wall.yaml').resolve()
    assert bringup.world_path(Path('wall')) == bringup.world_path(Path('wall.yaml')) == shipped
    assert bringup.world_path(None) == config_path('worlds', 'default.yaml').resolve()
    own = tmp_path / 'wall.yaml'                   # a file of that name here wins
    own.write_text('x')
    assert bringup.world_path(Path('wall.yaml')) == own.resolve()
    with pytest.raises(FileNotFoundError, match='shipped: default, moving, u_trap, wall'):
        bringup.world_path(Path('wal'))
    with pytest.raises(FileNotFoundError, match='no such file'):
        bringup.world_path(Path('sub/wall.yaml'))
    assert bringup.run(['--robot', '--world', 'wall']) == bringup.EXIT_USAGE
    assert '--world is for --sim' in capsys.readouterr().err


def test_goal_on_a_world_keeps_the_world_s_target_radius(tmp_path):
    from ellipse_nav.world_files import load_world
    path = tmp_path / 'small.yaml'
    path.write_text('name: small\narena: [0.0, 1.0, 0.0, 1.0]\n'
                    'robot: {x: 0.2, y: 0.2, theta: 0.0, radius: 0.05}\n'
                    'target: {x: 0.8, y: 0.8, radius: 0.07}\nobstacles: []\n')
    args = bringup.build_parser().parse_args(['--sim', '--world', str(path),
                                              '--goal', '0.5', '0.6'])
    by = {s.name: s.params for s in bringup.child_specs(args, load_world(path))}
    for node in ('action_selector', 'navigation_controller'):
        assert (by[node]['goal_x'], by[node]['goal_y'], by[node]['target_radius']) == \
            (0.5, 0.6, 0.07)


def test_fake_khepera_s_empty_world_is_where_the_other_nodes_defaults_drive():
    # nodes started one by one with ros2 run (no world file) must agree on the room and goal
    from ellipse_nav import fake_khepera
    from ellipse_nav.core.world import world_from_dict
    empty = world_from_dict(fake_khepera._EMPTY_WORLD, 'empty')
    assert list(empty.arena) == bringup.load_config('ellipse_estimator')['arena']
    for node in ('action_selector', 'navigation_controller'):
        cfg = bringup.load_config(node)
        assert list(empty.target) == [cfg['goal_x'], cfg['goal_y']]
        assert (empty.target_radius, empty.robot_radius) == (cfg['target_radius'],
                                                            cfg['robot_radius'])
    assert len(empty.obstacles) == 0


def test_a_params_file_of_one_s_own_overlays_the_config_and_param_wins(tmp_path, capsys):
    mine = tmp_path / 'room.yaml'
    mine.write_text('ellipse_estimator:\n  ros__parameters:\n    walls: true\n'
                    '    arena: [0.0, 4.0, 0.0, 3.0]\n'
                    '/navigation_controller:\n  ros__parameters:\n    mu: 2.5\n    margin: 0.1\n')
    args = bringup.build_parser().parse_args(
        ['--robot', '--params-file', str(mine), '--param', 'navigation_controller:mu=1.5'])
    by = {s.name: s.params for s in bringup.child_specs(args, None)}
    assert by['ellipse_estimator']['walls'] is True
    assert by['ellipse_estimator']['arena'] == [0.0, 4.0, 0.0, 3.0]
    assert by['navigation_controller']['mu'] == 1.5                 # --param wins
    assert by['navigation_controller']['margin'] == by['action_selector']['margin'] == 0.1
    assert 'max_speed' not in by['khepera_bridge']                  # the rest: shipped config
    # a misspelt name, an unknown node or a file of the wrong shape: refused, file named
    for text, words in (('navigation_controller:\n  ros__parameters:\n    muu: 2.0\n',
                         "--params-file navigation_controller:muu"),
                        ('no_node:\n  ros__parameters:\n    mu: 2.0\n',
                         "--params-file: unknown node 'no_node'"),
                        ('navigation_controller:\n  mu: 2.0\n', 'ros__parameters'),
                        ('- 1\n', 'mappings')):
        mine.write_text(text)
        assert bringup.run(['--robot', '--params-file', str(mine)]) == bringup.EXIT_USAGE
        assert words in capsys.readouterr().err, text
    assert bringup.run(['--robot', '--params-file', str(tmp_path / 'nope.yaml')]) == \
        bringup.EXIT_USAGE
    assert 'nope.yaml' in capsys.readouterr().err


def test_bringup_s_own_options_win_over_a_params_file_and_param_wins_over_both(tmp_path):
    mine = tmp_path / 'robot.yaml'
    mine.write_text('khepera_bridge:\n  ros__parameters:\n    port: /dev/ttyUSB0\n'
                    '    rate_hz: 40.0\n'
                    'navigation_controller:\n  ros__parameters:\n    goal_x: 2.0\n    goal_y: 2.0\n'
                    '    margin: 0.1\n')
    args = bringup.build_parser().parse_args(
        ['--robot', '--port', '/dev/ttyUSB1', '--goal', '1.0', '1.0', '--params-file', str(mine),
         '--param', 'action_selector:margin=0.2'])
    by = {s.name: s.params for s in bringup.child_specs(args, None)}
    assert by['khepera_bridge']['port'] == '/dev/ttyUSB1'        # --port, not the file's
    assert by['khepera_bridge']['rate_hz'] == 40.0                # the file's, nothing else set it
    for node in ('action_selector', 'navigation_controller'):
        assert (by[node]['goal_x'], by[node]['goal_y']) == (1.0, 1.0)   # --goal
        assert by[node]['margin'] == 0.2        # --param for one node beats the file for both
    # without --goal, the file's goal is the goal (the robot does not wait for one)
    args = bringup.build_parser().parse_args(['--robot', '--params-file', str(mine)])
    by = {s.name: s.params for s in bringup.child_specs(args, None)}
    for node in ('action_selector', 'navigation_controller'):
        assert (by[node]['goal_x'], by[node]['goal_y']) == (2.0, 2.0)
        assert by[node]['use_goal_parameters'] is True


def test_half_a_goal_is_refused(capsys):
    # goal_x alone would send a real robot towards the simulated room's goal_y
    assert bringup.run(['--robot', '--param', 'navigation_controller:goal_x=1.0']) == \
        bringup.EXIT_USAGE
    assert '--param navigation_controller:goal_x without goal_y' in capsys.readouterr().err


def test_a_directory_of_a_shipped_world_s_name_does_not_hide_it(tmp_path, monkeypatch):
    from ellipse_nav.resources import config_path
    monkeypatch.chdir(tmp_path)
    (tmp_path / 'wall').mkdir()
    assert bringup.world_path(Path('wall')) == config_path('worlds', 'wall.yaml').resolve()
    for bad in ('.', ''):
        with pytest.raises(FileNotFoundError, match='no such file'):
            bringup.world_path(Path(bad))


def test_a_params_file_gives_the_port_and_the_goal_and_may_keep_the_robot_waiting(tmp_path):
    from ellipse_nav.bringup import ROBOT_PORT, mission_goal
    mine = tmp_path / 'robot.yaml'
    mine.write_text('khepera_bridge:\n  ros__parameters:\n    port: /dev/ttyACM0\n'
                    'navigation_controller:\n  ros__parameters:\n    goal_x: 1.5\n'
                    '    goal_y: 0.5\n')
    args = bringup.build_parser().parse_args(['--robot', '--params-file', str(mine)])
    specs = bringup.child_specs(args, None)
    by = {s.name: s.params for s in specs}
    assert by['khepera_bridge']['port'] == '/dev/ttyACM0'          # no --port: the file's
    assert mission_goal(specs) == (1.5, 0.5)                        # the monitor judges it
    args = bringup.build_parser().parse_args(['--robot'])
    specs = bringup.child_specs(args, None)
    assert {s.name: s.params for s in specs}['khepera_bridge']['port'] == ROBOT_PORT
    assert mission_goal(specs) is None
    # a file that keeps the robot waiting for a goal message, goal parameters or not
    mine.write_text('navigation_controller:\n  ros__parameters:\n    goal_x: 1.5\n'
                    '    goal_y: 0.5\n    use_goal_parameters: false\n')
    args = bringup.build_parser().parse_args(['--robot', '--params-file', str(mine)])
    specs = bringup.child_specs(args, None)
    assert mission_goal(specs) is None
    for node in ('action_selector', 'navigation_controller'):
        assert {s.name: s.params for s in specs}[node]['use_goal_parameters'] is False


def test_a_file_that_waits_does_not_undo_a_goal_given_and_cannot_send_the_robot_nowhere(
        tmp_path, capsys):
    from ellipse_nav.bringup import mission_goal
    wait = tmp_path / 'wait.yaml'
    wait.write_text('navigation_controller:\n  ros__parameters:\n    use_goal_parameters: false\n')
    for goal in (['--goal', '1', '2'], ['--param', 'navigation_controller:goal_x=1',
                                        '--param', 'navigation_controller:goal_y=2']):
        args = bringup.build_parser().parse_args(['--robot', '--params-file', str(wait), *goal])
        assert mission_goal(bringup.child_specs(args, None)) == (1.0, 2.0), goal
    go = tmp_path / 'go.yaml'          # "use the goal parameters", but none given: refused
    go.write_text('navigation_controller:\n  ros__parameters:\n    use_goal_parameters: true\n')
    assert bringup.run(['--robot', '--params-file', str(go)]) == bringup.EXIT_USAGE
    assert "shipped config's goal" in capsys.readouterr().err
