"""Live tuning over the real parameter services of a running navigation_controller.

A valid SetParameters call from this process changes the commands from the
next step on; an invalid one is refused with a reason and changes nothing
(neither the parameter nor the commands).
"""
from __future__ import annotations

import time

import numpy as np
import pytest
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.parameter import Parameter, parameter_value_to_python

from ellipse_nav.core.control import NavGains
from helpers_ros import CommandFeed, NodeProcess, Probe, ros_env, wait_until

DOMAIN = 41
ENV = ros_env(DOMAIN)
START = (0.3, 0.3, 0.785)          # heading straight at the default goal (2.7, 2.7)
OBSTACLE = (1.0, 1.0, 0.2, 0.1, 0.3)  # on the robot-goal line: avoidance


class Harness(CommandFeed):
    """Feeds pose and obstacles to the controller, records cmd_vel, calls its parameters."""

    def __init__(self, probe: Probe) -> None:
        super().__init__(probe, START)
        node = probe.node
        self.set_client = node.create_client(SetParameters, '/navigation_controller/set_parameters')
        self.get_client = node.create_client(GetParameters, '/navigation_controller/get_parameters')

    def settle(self, n: int = 5) -> tuple[float, float]:
        """Wait for ``n`` fresh commands and return the last one."""
        t = time.monotonic()
        assert wait_until(lambda: len(self.commands_after(t)) >= n, 10.0), 'no cmd_vel'
        return tuple(self.commands_after(t)[-1])

    def _call(self, client, request):
        assert client.wait_for_service(timeout_sec=10.0), f'{client.srv_name} not available'
        future = client.call_async(request)
        assert wait_until(future.done, 10.0), f'{client.srv_name} did not answer'
        return future.result()

    def set(self, name: str, value) -> tuple[bool, str, float]:
        req = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
        result = self._call(self.set_client, req).results[0]
        return result.successful, result.reason, time.monotonic()

    def get(self, name: str):
        res = self._call(self.get_client, GetParameters.Request(names=[name]))
        return parameter_value_to_python(res.values[0])


def _switched(commands: np.ndarray, is_new) -> np.ndarray:
    """The commands from the first one ``is_new`` accepts on, checked to never switch back.

    Commands computed before the change may still arrive after the service's
    answer; once a new one has come, every later one must be new too.
    """
    new = np.array([bool(is_new(c)) for c in commands])
    assert new.any(), commands[:5]
    first = int(np.argmax(new))
    assert new[first:].all(), commands[first:first + 10]
    return commands[first:]


@pytest.fixture(scope='module')
def harness(tmp_path_factory):
    # the harness's robot never moves: R12 would plan after replan_after and move the
    # navigator's target, so the commands would change with time, not with the parameters
    proc = NodeProcess(['navigation_controller', '--ros-args', '-p', 'replan:=false'], ENV,
                       tmp_path_factory.mktemp('logs'))
    probe = Probe('live_tuning_probe', DOMAIN)
    h = Harness(probe)
    assert probe.wait_matched(h.pose_pub, 15.0), proc.log()
    yield h
    try:
        assert proc.stop() == 0, proc.log()
    finally:
        probe.close()


def test_valid_change_takes_effect_on_the_next_steps(harness):
    harness.obstacles = np.zeros((0, 5))
    v, w = harness.settle()
    assert v == pytest.approx(0.2, abs=1e-6)   # capped at v_nominal far from the goal
    ok, reason, t = harness.set('v_nominal', 0.1)
    assert ok, reason
    # within a few steps of the answer every command has the new speed
    assert wait_until(lambda: len(harness.commands_after(t)) >= 10, 5.0)
    after = harness.commands_after(t)
    assert len(_switched(after, lambda c: abs(c[0] - 0.1) < 1e-6)) >= len(after) - 3, after
    assert harness.get('v_nominal') == pytest.approx(0.1)
    ok, reason, _ = harness.set('v_nominal', 0.2)
    assert ok, reason


def test_mu_changes_the_avoidance_command(harness):
    harness.obstacles = np.array([OBSTACLE])
    harness.settle(10)
    _, w_before = harness.settle()
    ok, reason, t = harness.set('mu', 0.5)     # far from the default 3
    assert ok, reason
    assert wait_until(lambda: len(harness.commands_after(t)) >= 10, 5.0)
    after = harness.commands_after(t)
    changed = _switched(after, lambda c: abs(c[1] - w_before) > 1e-3)
    assert len(changed) >= len(after) - 3, (w_before, after)
    ok, reason, _ = harness.set('mu', NavGains().mu)    # back to the default
    assert ok, reason
    harness.obstacles = np.zeros((0, 5))


@pytest.mark.parametrize('name, value, why', [
    ('mu', 0.0, 'mu'),
    ('mu', -1.0, 'mu'),
    ('margin', -0.01, 'margin'),
    ('kp', 0.0, 'kp'),
    ('k_att', -2.0, 'k_att'),
    ('l1', 0.06, 'l1'),              # > target_radius = 0.05
    ('xi', 0.2, 'xi'),               # >= margin + robot_radius = 0.145
    ('v_nominal', 0.5, 'v_nominal'),  # > max_wheel_speed = 0.298
    ('mu', float('nan'), 'mu'),
])
def test_invalid_value_is_refused_and_changes_nothing(harness, name, value, why):
    harness.obstacles = np.zeros((0, 5))
    before_value = harness.get(name)
    before_cmd = harness.settle()
    ok, reason, t = harness.set(name, value)
    assert not ok
    assert why in reason, reason
    assert harness.get(name) == before_value
    assert wait_until(lambda: len(harness.commands_after(t)) >= 5, 5.0)
    after = harness.commands_after(t)
    assert np.allclose(after, before_cmd, atol=1e-6), (before_cmd, after[:3])


def test_wrong_type_is_refused(harness):
    ok, reason, _ = harness.set('mu', 'fast')
    assert not ok and reason
    assert harness.get('mu') == pytest.approx(NavGains().mu)


def test_read_only_rate_is_refused(harness):
    ok, reason, _ = harness.set('control_rate', 10.0)
    assert not ok and reason
