"""Plots are real PNG figures, and the ``simulate`` CLI runs end to end."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from matplotlib.image import imread

from ellipse_nav import plotting
from ellipse_nav.core import simulation as S
from ellipse_nav.core.world import World
from ellipse_nav.world_files import load_world
from ellipse_nav.resources import config_path

AVOID_RGB = np.array([0xd6, 0x27, 0x28]) / 255.0
ATTRACT_RGB = np.array([0x1f, 0x77, 0xb4]) / 255.0


class Scripted:
    """Avoidance (mode 1) for the first second, then attraction, with made-up V1/V2."""

    name = 'elliptic'

    def reset(self, n):
        self.t = 0.0

    def step(self, pose, target, obstacles, valid, dt):
        self.t += dt
        n = pose.shape[0]
        mode = np.full(n, S.MODE_AVOIDANCE if self.t <= 1.0 else S.MODE_ATTRACTION)
        d = np.hypot(*(pose[:, :2] - target).T)
        return S.MethodOutput(v=np.full(n, 0.2), w=np.full(n, 0.3 if self.t <= 1.0 else 0.0),
                              mode=mode, active=np.where(mode == 1, 0, -1), v1=0.5 * d ** 2,
                              v2=np.full(n, 0.01 * self.t))


@pytest.fixture(scope='module')
def run():
    w = World('plot-test', np.array([0.0, 2.0, -1.0, 1.0]), np.array([0.2, 0.0, 0.0]), 0.065,
              np.array([1.8, 0.0]), 0.05, np.array([[1.0, 0.5, 0.3, 0.05, 0.3]]), np.zeros((1, 2)))
    return w, S.simulate([w], Scripted(), noise=(0, 0), t_max=4.0, record=True)


def _has_colour(img, rgb, tol=0.08, min_pixels=20):
    diff = np.abs(img[..., :3] - rgb).max(axis=-1)
    return int(np.sum(diff < tol)) >= min_pixels


def _check_png(path):
    assert path.is_file() and path.stat().st_size > 5000
    img = imread(path)
    assert img.shape[0] > 300 and img.shape[1] > 300
    assert img[..., :3].std() > 0.02          # not a blank canvas
    return img


def test_trajectory_png_shows_both_modes(tmp_path, run):
    w, res = run
    img = _check_png(plotting.plot_trajectory(w, res, tmp_path / 'traj.png'))
    assert _has_colour(img, AVOID_RGB) and _has_colour(img, ATTRACT_RGB)


def test_lyapunov_png(tmp_path, run):
    _, res = run
    img = _check_png(plotting.plot_lyapunov(res, tmp_path / 'sub' / 'lyap.png'))
    assert _has_colour(img, ATTRACT_RGB)       # the V1 curve


def test_wall_comparison_png_has_two_panels(tmp_path, run):
    w, res = run
    single = _check_png(plotting.plot_trajectory(w, res, tmp_path / 'one.png'))
    img = _check_png(plotting.plot_wall_comparison(w, {'circular': res, 'elliptic': res},
                                                   tmp_path / 'cmp.png'))
    assert img.shape[1] / img.shape[0] > 1.4 * single.shape[1] / single.shape[0]


def test_plot_needs_a_trace(tmp_path, run):
    w, _ = run
    res = S.simulate([w], Scripted(), noise=(0, 0), t_max=0.1)
    with pytest.raises(ValueError, match='record=True'):
        plotting.plot_trajectory(w, res, tmp_path / 'x.png')


def _simulate_cmd():
    exe = Path(sys.executable).with_name('simulate')
    return [str(exe)] if exe.exists() else [sys.executable, '-m', 'ellipse_nav.simulate']


def test_simulate_cli_end_to_end(tmp_path):
    out = tmp_path / 'out'
    argv = ['--out', str(out), '--seed', '3', '--stuck-time', '45']
    proc = subprocess.run(_simulate_cmd() + argv,
                          capture_output=True, text=True, timeout=240,
                          env={**os.environ, 'MPLBACKEND': 'Agg'})
    assert proc.returncode == 0, proc.stderr
    lines = [ln for ln in proc.stdout.splitlines() if ln.strip()]
    assert len(lines) == 1
    result = json.loads(lines[0])
    assert result['outcome'] == 'reached'
    assert (result['stuck_time'], result['stuck_roam']) == (45.0, S.STUCK_ROAM)
    assert result['world'] == load_world(config_path('worlds', 'default.yaml')).name
    assert result['min_clearance'] > 0 and result['path_length'] > 3.39   # > straight line
    for name in ('trajectory.png', 'lyapunov.png'):
        _check_png(out / name)
    rows = (out / 'trajectory.csv').read_text().splitlines()
    assert rows[0].startswith('t,x,y,theta')
    assert len(rows) - 1 == result['steps'] + 1


@pytest.mark.parametrize('argv', [['--stuck-time', 'inf'], ['--stuck-time', '-1'],
                                  ['--stuck-roam', '0'], ['--stuck-roam', 'nan']])
def test_simulate_cli_refuses_a_stuck_rule_that_cannot_end_a_run(argv, capsys):
    from ellipse_nav import simulate
    with pytest.raises(SystemExit) as exc:
        simulate.build_parser().parse_args(argv)
    assert exc.value.code == 2 and argv[0] in capsys.readouterr().err


def test_simulate_cli_runs_a_robot_smaller_than_the_hand_over_distance(tmp_path):
    # R_R + Margin = 0.09 < NavGains' hand-over distance 0.115: the CLI must fit R3 to it
    small = tmp_path / 'small.yaml'
    small.write_text('name: small\narena: [0, 1.5, 0, 1.5]\n'
                     'robot: {x: 0.3, y: 0.3, theta: 0, radius: 0.04}\n'
                     'target: {x: 1.2, y: 1.2, radius: 0.05}\n')
    proc = subprocess.run(_simulate_cmd() + ['--world', str(small), '--out', str(tmp_path / 'o')],
                          capture_output=True, text=True, timeout=240,
                          env={**os.environ, 'MPLBACKEND': 'Agg'})
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout.splitlines()[-1])['outcome'] == 'reached'


def test_simulate_cli_bad_world_exits_2(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('name: x\narena: [0, 1, 0, 1]\nrobot: {x: 0.5, y: 0.5, theta: 0, radius: -1}\n'
                   'target: {x: 0.8, y: 0.8, radius: 0.05}\n')
    proc = subprocess.run(_simulate_cmd() + ['--world', str(bad), '--out', str(tmp_path / 'o')],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert str(bad) in proc.stderr and 'robot.radius' in proc.stderr
    assert proc.stdout == ''


def _monitor_row(t, mode, x=0.0):
    # bringup_monitor.CSV_FIELDS: t, x, y, theta, est_x, est_y, est_theta, mode, v, w, v1, v2, clr
    return (t, x, 0.0, 0.0, x, 0.0, 0.0, mode, 0.1, 0.0, 0.5, float('nan'), 0.2)


def test_mission_plot_time_matches_the_json_clock():
    """The plotted mission time starts at the first driving mode and ends at 'reached'."""
    from ellipse_nav.bringup_plots import rows_to_result
    world = load_world(config_path('worlds/default.yaml'))
    rows = ([_monitor_row(0.0, 'stopped'), _monitor_row(4.0, 'stopped')]          # start-up
            + [_monitor_row(4.5 + k, 'attraction', 0.1 * k) for k in range(10)]     # 4.5..13.5
            + [_monitor_row(14.0, 'reached', 1.0), _monitor_row(15.0, 'reached', 1.0)])
    assert rows_to_result(rows, world, 'reached').time[0] == pytest.approx(14.0 - 4.5)
    assert rows_to_result(rows, world, 'timeout').time[0] == pytest.approx(15.0 - 4.5)
    assert rows_to_result(rows[:2], world, 'timeout').time[0] == pytest.approx(4.0)
