"""The full mission, real processes on real topics: ``bringup --sim --until-goal``.

Each bringup drives its own fake Khepera III over its own serial pty and
must reach its target without touching an obstacle (the judge is the ground
truth of ``sim/pose`` against the world's true ellipses). The worlds run one
after the other: a graph takes well over half of this 2-core machine, and a
doubled load delays the control loop enough to eat the few centimetres of
clearance these worlds leave. Two robots in ONE ROS graph (same domain,
namespaces ``k3_*``) are proven on short trips through the free part of
the default room.
"""
from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ellipse_nav.resources import config_path
from helpers_ros import ros_env

BRINGUP = Path(sys.executable).parent / 'bringup'
MISSION_TIMEOUT = 90.0


def _run_pair(pair, domain, tmp_path):
    env = ros_env(domain)
    procs = {}
    for key, world, ns, extra in pair:
        log = open(tmp_path / f'{key}.log', 'wb')
        cmd = [str(BRINGUP), '--sim', '--world', str(config_path('worlds', f'{world}.yaml')),
               '--ns', ns, '--until-goal', '--timeout', str(MISSION_TIMEOUT),
               '--record', str(tmp_path / key), *extra]
        procs[key] = (subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT,
                                       start_new_session=True), log)
    results = {}
    for key, (proc, log) in procs.items():
        try:
            proc.wait(MISSION_TIMEOUT + 30.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        log.close()
        text = (tmp_path / f'{key}.log').read_text(errors='replace')
        lines = [line for line in text.splitlines() if line.startswith('{')]
        results[key] = (proc.returncode, json.loads(lines[-1]) if lines else None, text)
    return results


@pytest.fixture(scope='module')
def missions(tmp_path_factory):
    tmp = tmp_path_factory.mktemp('missions')
    results = {}
    # Two robots, one graph: both on a short trip of the default room.
    results.update(_run_pair([('first', 'default', 'k3_e', ['--goal', '1.2', '0.3']),
                              ('second', 'default', 'k3_f', ['--goal', '1.2', '0.3'])], 43, tmp))
    for world, ns in (('default', 'k3_a'), ('wall', 'k3_b'), ('u_trap', 'k3_c'),
                      ('moving', 'k3_d')):
        results.update(_run_pair([(world, world, ns, [])], 43, tmp))
    return results, tmp


@pytest.mark.parametrize('world', ['default', 'wall', 'u_trap', 'moving'])
def test_reaches_the_target_without_collision(missions, world):
    results, tmp = missions
    code, summary, text = results[world]
    assert summary is not None, f'no JSON line from bringup:\n{text[-3000:]}'
    assert summary['outcome'] == 'reached', f'{summary}\n{text[-3000:]}'
    assert code == 0, text[-3000:]
    assert summary['min_clearance'] is not None and summary['min_clearance'] > 0.003, summary
    assert summary['final_distance'] <= 0.05 + 0.01, summary
    assert 0.0 < summary['time'] < MISSION_TIMEOUT
    assert summary['path_length'] > 1.5, summary     # every start is >= 2.4 m from its target
    # --record wrote the CSV and both plots
    for name in ('trajectory.csv', 'modes.csv', 'trajectory.png', 'lyapunov.png'):
        assert (tmp / world / name).stat().st_size > 0, name


def test_step_times_reported(missions):
    """nav/step_time reaches the summary's step_ms and --record's steps.csv, in ms and s."""
    results, tmp = missions
    _, summary, text = results['default']
    stats = summary['step_ms']
    assert stats is not None, f'{summary}\n{text[-3000:]}'
    with open(tmp / 'default' / 'steps.csv', newline='', encoding='utf-8') as stream:
        rows = list(csv.DictReader(stream))
    seconds = np.array([float(r['step_time']) for r in rows])
    assert stats['n'] == len(rows)
    # every step of the mission is counted: none lost, none past the cap (the rate is
    # benchmark_graph's to measure, not a test's to bound)
    assert stats['n'] > 0 and stats['dropped'] == 0, summary
    assert stats['p50'] == pytest.approx(1e3 * np.median(seconds), abs=1e-3)
    assert stats['max'] == pytest.approx(1e3 * seconds.max(), abs=1e-3)
    assert 0.0 < stats['p50'] <= stats['p99'] <= stats['max'] < 1000.0, stats
    times = np.array([float(r['t']) for r in rows])
    assert np.all(np.diff(times) >= 0.0)


def test_two_robots_in_one_graph(missions):
    results, _ = missions
    for key, ns in (('first', 'k3_e'), ('second', 'k3_f')):
        code, summary, text = results[key]
        assert summary is not None and summary['outcome'] == 'reached', \
            f'{summary}\n{text[-3000:]}'
        assert code == 0
        assert summary['min_clearance'] > 0.003
        assert f'/tmp/fake_khepera_{ns}' in text         # its own serial pty
        assert f'[{ns}/navigation_controller]' in text  # its own namespace
