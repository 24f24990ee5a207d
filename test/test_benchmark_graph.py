"""``benchmark_graph``: the navigator-only timing table (``--rules``, no ROS graph) and the floor."""
import os
import re
import time

import pytest

from ellipse_nav import benchmark_graph
from helpers_ros import ros_env

DOMAIN = 50          # this module's ROS domain (the floor test's client and echo node)


@pytest.fixture(scope='module', autouse=True)
def _localhost():
    """This host's graph only, for the in-process client and the processes it starts."""
    os.environ.update({k: v for k, v in ros_env(DOMAIN).items() if k.startswith('ROS_')})


def test_rules_prints_every_rule_set_computed_and_cached(capsys):
    assert benchmark_graph.main(['--rules', '--obstacles', '3', '12', '--samples', '5']) == 0
    lines = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith('navigation_step')]
    assert len(lines) == 2 * 2 * (len(benchmark_graph.RULE_SETS) + 1)
    for name in list(benchmark_graph.RULE_SETS) + [benchmark_graph.ATTRACTION_CASE]:
        for n in (3, 12):
            for label in ('every step computed', 'with the obstacle cache'):
                line = next(ln for ln in lines if f' {n} obstacles, {name}, {label}:' in ln)
                p50, p99 = (float(x) for x in re.findall(r'p(?:50|99) ([0-9.]+) ms', line))
                assert 0.0 < p50 <= p99
                assert '(n=5)' in line


def test_the_timed_robot_avoids_on_its_way_and_not_on_the_short_one():
    import numpy as np
    from ellipse_nav.core import control, navigator
    for n in (10, 40, 160):
        obstacles = benchmark_graph.random_obstacles(n)[None]
        for target, mode in (([2.7, 2.7], navigator.MODE_AVOIDANCE),
                             (benchmark_graph.NEAR_TARGET, navigator.MODE_ATTRACTION)):
            for dx in (0.0, 0.049):                   # the ends of the timed poses
                out = navigator.navigation_step(
                    (benchmark_graph.START + [dx, 0.0, 0.0])[None], np.array([target]),
                    obstacles, np.ones((1, n), bool), control.NavGains(),
                    navigator.NavMemory.empty(1), dt=0.02)
                assert out.mode[0] == mode, (n, target, dx)


def test_the_navigator_timing_uses_every_sample_after_the_warm_up():
    times = benchmark_graph.navigator_step_times(4, 7, {}, cached=True)
    assert len(times) == 7


def test_plan_times_are_one_sample_per_plan_after_the_warm_up():
    times = benchmark_graph.plan_times(12, samples=3)
    assert len(times) == 3


def test_percentiles_says_so_when_every_ping_was_lost():
    assert benchmark_graph.percentiles([]) == 'no samples'


def test_the_floor_is_a_round_trip_through_a_separate_echo_process():
    # ROS: the client on its own Context and this module's domain; the echo node is a
    # child process, found by waiting for matched endpoints (never a fixed sleep).
    client = benchmark_graph._Client(DOMAIN)
    try:
        result = benchmark_graph.floor(client, 30)
        assert result is not None, 'the echo node never matched the client'
        latencies, lost = result
        assert len(latencies) + lost == 30 and latencies   # the echo answered
        assert all(0.0 < t < 1.0 for t in latencies)        # seconds, each within its wait
        # floor stops the echo process: its publisher is gone afterwards
        assert benchmark_graph._wait(lambda: client.cmd_publishers() == 0, 10.0)
    finally:
        client.close()


def test_ping_pong_counts_a_ping_with_no_answer_as_lost():
    client = benchmark_graph._Client(DOMAIN)
    try:                                      # nobody echoes on this domain
        latencies, lost = benchmark_graph.ping_pong(client, 2)
        assert latencies == [] and lost == 2
    finally:
        client.close()


def test_the_whole_benchmark_prints_every_measure(capsys):
    # the controller, the obstacle and IR streams and the echo node are real processes on
    # DOMAIN; the latency would raise if the IR stream never reached the controller
    assert benchmark_graph.main(['--domain', str(DOMAIN), '--obstacles', '3',
                                 '--samples', '10', '--no-replan']) == 0
    out = capsys.readouterr().out
    for kind in ('step', 'plan', 'encode', 'decode', 'latency', 'floor'):
        line = next(ln for ln in out.splitlines() if ln.startswith(kind))
        assert re.search(r'p50 [0-9.]+ ms', line), line
    step = next(ln for ln in out.splitlines() if ln.startswith('step'))
    assert re.search(r'back to back p50 [0-9.]+ ms', step), step
    kinds = next(ln for ln in out.splitlines() if ln.startswith('  by kind, every 20 ms: '))
    assert re.search(r'back to back: (avoidance|attraction)\S* p50 [0-9.]+ ms', kinds), kinds
    latency = next(ln for ln in out.splitlines() if ln.startswith('latency'))
    assert '(n=' in latency and re.search(r'lost \d+', latency), latency
    # the rates are the benchmark's to measure, not a test's to bound
    rate = next(ln for ln in out.splitlines() if ln.startswith('rate'))
    assert re.search(r'cmd_vel at [0-9.]+ Hz', rate), rate


def test_the_codec_times_cover_both_ways_both_codecs():
    times = benchmark_graph.codec_times(5, samples=3)
    assert sorted(times) == ['decode raw', 'decode rclpy', 'encode raw', 'encode rclpy']
    assert all(len(t) == 3 for t in times.values())


def test_paced_steps_wait_for_their_period():
    start = time.monotonic()
    times, kinds = benchmark_graph.step_times(3, 5, DOMAIN, replan=False, period=0.05)
    assert len(times) == 5 and len(kinds) == 5
    assert set(kinds) <= {'avoidance', 'attraction'}          # R12 off: never on a plan
    # 20 warm-up steps and 5 samples, the first at once and each next one 50 ms later
    assert time.monotonic() - start >= 24 * 0.05 * 0.99

def test_back_to_back_steps_never_sleep(monkeypatch):
    slept = []
    monkeypatch.setattr(benchmark_graph.time, 'sleep', slept.append)
    times, _ = benchmark_graph.step_times(3, 5, DOMAIN, replan=False, period=0.5, pause=0.0)
    assert len(times) == 5 and slept == []


def test_a_late_step_skips_the_ticks_it_missed_instead_of_catching_up():
    period = 0.02
    assert benchmark_graph._next_tick(1.0, period, 1.005) == 1.0 + period     # on time
    # 2.5 periods late: the next tick is the first one of the grid after now
    nxt = benchmark_graph._next_tick(1.0, period, 1.0 + 3.5 * period)
    assert abs(nxt - (1.0 + 4 * period)) < 1e-12
    assert nxt >= 1.0 + 3.5 * period


def test_both_ways_run_the_same_steps_r12_plans_included():
    # R12's clock is the steps' intervals: 2 s without progress (the robot never moves)
    # come after 100 steps 20 ms apart on the step's clock, paced or not
    paced, paced_kinds = benchmark_graph.step_times(40, 120, DOMAIN, replan=True, period=0.02)
    warm, warm_kinds = benchmark_graph.step_times(40, 120, DOMAIN, replan=True, period=0.02,
                                                  pause=0.0)
    first_plan = []
    for kinds in (paced_kinds, warm_kinds):
        assert kinds[:70] == ['avoidance'] * 70        # no plan before 2 s of the step's clock
        first_plan.append(next(i for i, k in enumerate(kinds) if 'on an R12 plan' in k))
    # back to back a step waits for the grid it asked for; paced, the grid comes a period
    # or more later (R12's thread), never sooner
    assert first_plan[0] >= first_plan[1], first_plan
    line = benchmark_graph.by_kind(paced, paced_kinds)
    for kind in set(paced_kinds):
        n = paced_kinds.count(kind)
        assert re.search(rf'{re.escape(kind)} p50 [0-9.]+ ms \(n={n}\)', line), line


def test_by_kind_gives_each_kind_its_own_median():
    line = benchmark_graph.by_kind([1e-3, 5e-3, 3e-3, 2e-3], ['b', 'a', 'b', 'a'])
    assert line == 'a p50 3.500 ms (n=2); b p50 2.000 ms (n=2)'
    assert benchmark_graph.by_kind([], []) == 'no samples'
