"""The mission monitor's verdicts from ground-truth samples (no other process).

The monitor node runs in a private context; its samples are fed directly, so
each test knows exactly where the true disc was.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
import rclpy

from ellipse_nav.bringup_monitor import (COLLISION_TOLERANCE, CSV_FIELDS, SAMPLE_EVERY,
                                         MissionMonitor, MonitorNode, step_stats)
from ellipse_nav.core.world import world_from_dict
from helpers_ros import ros_env

DOMAIN = 49

WORLD = world_from_dict({
    'name': 'room', 'arena': [0.0, 2.0, 0.0, 1.0],
    'robot': {'x': 0.3, 'y': 0.5, 'theta': 0.0, 'radius': 0.065},
    'target': {'x': 1.7, 'y': 0.5, 'radius': 0.05},
    'obstacles': [{'x': 1.0, 'y': 0.5, 'A': 0.2, 'B': 0.1, 'omega': 0.0}]})


@pytest.fixture
def monitor():
    import os
    os.environ.update({k: v for k, v in ros_env(DOMAIN).items() if k.startswith('ROS_')})
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=DOMAIN, args=[])
    node = MonitorNode('', ctx, WORLD, sim=True)
    yield node
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)


def _drive(node, xy):
    for x, y in xy:
        for _ in range(SAMPLE_EVERY):          # every SAMPLE_EVERY-th sample is checked
            node._sample(np.array([x, y, 0.0]))


def test_a_disc_at_a_side_is_left_arena_not_a_collision(monitor):
    r = WORLD.robot_radius
    _drive(monitor, [(0.3, 0.5), (0.3, 0.3), (0.3, r + 0.01)])
    assert monitor.left_at is None                       # 1 cm from the bottom side
    _drive(monitor, [(0.3, r + 0.5 * COLLISION_TOLERANCE)])
    assert monitor.left_at is not None and monitor.collided_at is None
    # the clearance is the obstacles' only: closest at the start, 0.5 m from its tip
    assert monitor.min_clearance == pytest.approx(0.5 - r)


@pytest.mark.parametrize('xy', [(2.0 - 0.065, 0.5), (0.5, 1.0 - 0.066), (0.06, 0.5)])
def test_every_side_counts(monitor, xy):
    _drive(monitor, [xy])
    assert monitor.left_at is not None and monitor.collided_at is None   # a side, no obstacle


def test_a_disc_at_an_obstacle_is_a_collision(monitor):
    r = WORLD.robot_radius
    _drive(monitor, [(1.0 - 0.2 - r - 0.001, 0.5)])
    assert monitor.collided_at is not None and monitor.left_at is None


@pytest.mark.parametrize('events, outcome', [
    ({'reached_at': 1.0, 'left_at': 1.2}, 'reached'),       # touched the side after arriving
    ({'reached_at': 1.2, 'left_at': 1.0}, 'left_arena'),
    ({'collided_at': 2.0, 'left_at': 1.5}, 'left_arena'),
    ({'collided_at': 1.5, 'left_at': 2.0, 'reached_at': 3.0}, 'collision'),
    ({}, None),
])
def test_the_mission_outcome_is_its_first_event_and_times_it(monitor, events, outcome):
    # the fixture only sets the environment here; MissionMonitor makes its own context
    mission = MissionMonitor('', WORLD, sim=True, goal=None)
    mission.start()
    try:
        mission.node.moving_since = 0.25
        for name, t in events.items():
            setattr(mission.node, name, t)
        assert mission.outcome == outcome
        if outcome is not None:
            assert mission.summary(outcome)['time'] == pytest.approx(min(events.values()) - 0.25)
    finally:
        mission.shutdown()


def test_step_stats_in_milliseconds():
    assert step_stats([]) is None
    # 1 .. 100 ms: numpy's linear percentiles are 50.5 and 99.01 ms
    stats = step_stats([k * 1e-3 for k in range(100, 0, -1)])
    assert stats == {'p50': 50.5, 'p99': 99.01, 'max': 100.0, 'n': 100, 'dropped': 0}
    assert step_stats([0.001], dropped=3)['dropped'] == 3


def test_step_times_refuse_what_no_step_takes(monitor):
    from std_msgs.msg import Float64
    for value in (0.002, -1.0, float('nan'), float('inf'), 0.004):
        monitor._on_step(Float64(data=value))
    assert list(monitor.step_s) == [0.002, 0.004] and len(monitor.step_t) == 2
    monitor.steps_closed = True                       # the summary is out
    monitor._on_step(Float64(data=0.003))
    assert list(monitor.step_s) == [0.002, 0.004]


def test_step_times_past_the_cap_are_counted_not_kept(monitor, monkeypatch):
    from std_msgs.msg import Float64
    from ellipse_nav import bringup_monitor
    monkeypatch.setattr(bringup_monitor, 'MAX_STEP_SAMPLES', 2)
    for value in (0.001, 0.002, 0.003, 0.004):
        monitor._on_step(Float64(data=value))
    assert list(monitor.step_s) == [0.001, 0.002] and monitor.steps_dropped == 2


def test_v2_is_recorded_while_avoiding_only(monitor):
    # the controller publishes V2 in avoidance only: a held value must not draw a flat line
    monitor.v1, monitor.v2 = 0.5, 0.1
    for mode in ('avoidance', 'attraction', 'stopped', 'avoidance'):
        monitor.mode = mode
        _drive(monitor, [(0.3, 0.5)])
    v2 = [row[CSV_FIELDS.index('v2')] for row in monitor.rows]
    modes = [row[CSV_FIELDS.index('mode')] for row in monitor.rows]
    assert modes == ['avoidance', 'attraction', 'stopped', 'avoidance']
    assert v2[0] == v2[3] == 0.1 and np.isnan(v2[1]) and np.isnan(v2[2])
    assert [row[CSV_FIELDS.index('v1')] for row in monitor.rows] == [0.5] * 4


def test_the_record_is_appended_as_it_grows_and_finished_on_close(monitor, tmp_path):
    import csv
    from std_msgs.msg import Float64
    monitor.record_to(tmp_path)
    _drive(monitor, [(0.3, 0.5), (0.35, 0.5)])
    monitor._on_step(Float64(data=0.002))
    monitor.flush()
    path = tmp_path / 'trajectory.csv'
    assert len(path.read_text().splitlines()) == 1 + 2          # header and the two samples
    _drive(monitor, [(0.4, 0.5)])
    monitor._on_step(Float64(data=0.003))
    monitor.flush()
    monitor.flush()                                              # nothing new: nothing twice
    monitor.close_record(tmp_path)
    with open(path, newline='', encoding='utf-8') as stream:
        rows = list(csv.DictReader(stream))
    assert [float(r['x']) for r in rows] == [0.3, 0.35, 0.4]
    with open(tmp_path / 'steps.csv', newline='', encoding='utf-8') as stream:
        assert [float(r['step_time']) for r in csv.DictReader(stream)] == [0.002, 0.003]


def test_a_new_avoidance_phase_does_not_start_with_the_last_phase_s_v2(monitor):
    from std_msgs.msg import Float64, String
    monitor._on_mode(String(data='avoidance'))
    monitor._on_v2(Float64(data=0.3))
    _drive(monitor, [(0.3, 0.5)])
    monitor._on_mode(String(data='attraction'))
    monitor._on_mode(String(data='avoidance'))       # no V2 of this phase yet
    _drive(monitor, [(0.3, 0.5)])
    v2 = [row[CSV_FIELDS.index('v2')] for row in monitor.rows]
    assert v2[0] == 0.3 and np.isnan(v2[1])


def test_a_real_robot_s_record_is_plotted_with_the_obstacles_it_perceived_last(monitor,
                                                                               tmp_path,
                                                                               monkeypatch):
    # no world on the robot: the plot draws the estimated path and the last `obstacles`
    from rclpy.serialization import serialize_message
    from ellipse_nav import conversions
    from ellipse_nav.bringup_plots import perceived_world
    mission = MissionMonitor('', None, sim=False, goal=(1.5, 0.5), influence=0.145,
                             robot=(0.065, 0.05))
    mission.start()
    try:
        seen = np.array([[1.0, 0.6, 0.2, 0.05, 0.3], [1.0, -3.0, 4.0, 0.01, 0.0]])
        from builtin_interfaces.msg import Time
        msg = conversions.ellipses_to_marker_array(seen, [0, 1], 'ir', 'world', Time(),
                                                   delete_first=False)
        msg.markers[1].ns = 'walls'                     # a room's side: not drawn as one
        mission.node.perceived_raw = bytes(serialize_message(msg))
        mission.node.rows = [(0.1 * i, 0.2 + 0.1 * i, 0.3, 0.0, 0.2 + 0.1 * i, 0.3, 0.0,
                              'attraction', 0.2, 0.0, 0.5, math.nan, math.nan)
                             for i in range(12)]
        world = mission._perceived_world(mission.node.rows)
        np.testing.assert_allclose(world.obstacles, seen[:1])
        assert world.arena[0] <= 0.2 - 0.3 and world.arena[1] >= 1.5 + 0.3   # path and goal
        assert list(world.target) == [1.5, 0.5] and list(world.robot) == [0.2, 0.3, 0.0]
        from ellipse_nav import plotting
        titles = []
        real = plotting.plot_trajectory

        def keep_title(*a, **kw):
            titles.append(kw.get('title'))
            return real(*a, **kw)
        monkeypatch.setattr(plotting, 'plot_trajectory', keep_title)
        mission._plot(tmp_path)
        assert 'no ground truth' in titles[0] and 'estimated path' in titles[0]
        for name in ('trajectory.png', 'lyapunov.png'):
            assert (tmp_path / name).stat().st_size > 0
        # nothing perceived, no goal: still a plot of the path
        empty = perceived_world(mission.node.rows, np.zeros((0, 5)), [],
                                np.array([np.nan, np.nan]), 0.065, 0.05)
        assert empty.n_obstacles == 0 and empty.arena[1] > empty.arena[0]
    finally:
        mission.shutdown()


def test_a_failing_disk_or_a_removed_directory_does_not_lose_or_double_the_record(monitor,
                                                                                   tmp_path):
    import csv
    import os
    import shutil
    record = tmp_path / 'record'
    monitor.record_to(record)
    _drive(monitor, [(0.3, 0.5), (0.35, 0.5)])
    monitor.flush()
    os.close(monitor.streams['rows']._fd)                 # the next write fails (EBADF)
    monitor.streams['rows']._fd = os.open(os.devnull, os.O_RDONLY)
    _drive(monitor, [(0.4, 0.5)])
    monitor.flush()                                       # logged, not raised; streaming ends
    assert monitor.stream_error is not None
    shutil.rmtree(record)                                 # and the directory goes too
    _drive(monitor, [(0.45, 0.5)])
    monitor.flush()
    monitor.close_record(record)                          # written whole from memory
    with open(record / 'trajectory.csv', newline='', encoding='utf-8') as stream:
        assert [float(r['x']) for r in csv.DictReader(stream)] == [0.3, 0.35, 0.4, 0.45]
    assert not list(record.glob('*.tmp'))


def test_a_v2_arriving_after_the_avoidance_phase_is_not_kept(monitor):
    from std_msgs.msg import Float64, String
    monitor._on_mode(String(data='avoidance'))
    monitor._on_v2(Float64(data=0.3))
    monitor._on_mode(String(data='attraction'))
    monitor._on_v2(Float64(data=0.4))                     # the last phase's, late
    monitor._on_mode(String(data='avoidance'))
    _drive(monitor, [(0.3, 0.5)])
    assert np.isnan(monitor.rows[-1][CSV_FIELDS.index('v2')])


def test_a_record_directory_whose_files_cannot_be_made_is_a_usage_error(tmp_path, capsys):
    from ellipse_nav import bringup
    (tmp_path / 'trajectory.csv').mkdir()                 # in the way of the file
    assert bringup.run(['--sim', '--record', str(tmp_path)]) == bringup.EXIT_USAGE
    assert '--record' in capsys.readouterr().err


def test_a_record_file_removed_during_the_run_is_written_again_whole(monitor, tmp_path):
    import csv
    monitor.record_to(tmp_path)
    _drive(monitor, [(0.3, 0.5)])
    monitor.flush()
    (tmp_path / 'trajectory.csv').unlink()          # someone tidied up: no write error follows
    _drive(monitor, [(0.35, 0.5)])
    monitor.flush()
    assert monitor.stream_error is None
    monitor.close_record(tmp_path)
    with open(tmp_path / 'trajectory.csv', newline='', encoding='utf-8') as stream:
        assert [float(r['x']) for r in csv.DictReader(stream)] == [0.3, 0.35]
