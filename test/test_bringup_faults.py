"""Faults under ``bringup --sim``: camera dropout, camera lost for good, a node killed, SIGTERM.

Real processes and topics. The probe watches the ground truth ``sim/pose``
and ``cmd_vel``; the fake robot's ``trace_file`` records every serial line
it received, so "wheels at zero" is read off the wire (the last ``D``
command), not inferred.
"""
from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
from geometry_msgs.msg import PoseStamped, Twist
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from std_msgs.msg import String

from ellipse_nav import conversions, qos
from ellipse_nav.resources import config_path
from helpers_ros import Probe, ros_env, wait_until

DOMAIN = 45
BRINGUP = Path(sys.executable).parent / 'bringup'
WALL = config_path('worlds', 'wall.yaml')
DEFAULT = config_path('worlds', 'default.yaml')


class Mission:
    """One bringup process plus a probe on its namespace."""

    def __init__(self, ns: str, world: Path, tmp: Path, *extra: str) -> None:
        self.ns = ns
        self.trace = tmp / f'{ns}.trace'
        self.log_path = tmp / f'{ns}.log'
        self._log = open(self.log_path, 'wb')
        cmd = [str(BRINGUP), '--sim', '--world', str(world), '--ns', ns,
               '--param', f'fake_khepera:trace_file={self.trace}', *extra]
        self.proc = subprocess.Popen(cmd, env=ros_env(DOMAIN), stdout=self._log,
                                     stderr=subprocess.STDOUT, start_new_session=True)
        self.probe = Probe(f'probe_{ns}', DOMAIN)
        node = self.probe.node
        self.lock = threading.Lock()
        self.truth: list[tuple[float, np.ndarray]] = []
        self.cmds: list[tuple[float, float, float]] = []
        self.modes: list[tuple[float, str]] = []
        self.subscriptions = [
            node.create_subscription(PoseStamped, f'/{ns}/sim/pose', self._on_truth, qos.SENSOR),
            node.create_subscription(Twist, f'/{ns}/cmd_vel', self._on_cmd, qos.COMMAND),
            node.create_subscription(String, f'/{ns}/nav/mode', self._on_mode, qos.LATCHED)]
        self.fake_params = node.create_client(SetParameters, f'/{ns}/fake_khepera/set_parameters')

    def _on_truth(self, msg):
        with self.lock:
            self.truth.append((time.monotonic(), conversions.pose_stamped_to_array(msg)))

    def _on_cmd(self, msg):
        with self.lock:
            self.cmds.append((time.monotonic(), msg.linear.x, msg.angular.z))

    def _on_mode(self, msg):
        with self.lock:
            self.modes.append((time.monotonic(), msg.data))

    def log(self) -> str:
        self._log.flush()
        return self.log_path.read_text(errors='replace')

    def moved(self) -> float:
        """Distance [m] from the first to the latest truth sample."""
        with self.lock:
            if len(self.truth) < 2:
                return 0.0
            return float(np.hypot(*(self.truth[-1][1][:2] - self.truth[0][1][:2])))

    def wait_moving(self, distance: float = 0.2, timeout: float = 40.0) -> None:
        """Wait until the robot has moved ``distance`` [m] with every probe topic matched."""
        assert wait_until(lambda: self.moved() > distance, timeout), self.log()[-3000:]
        assert wait_until(lambda: all(s.get_publisher_count() > 0 for s in self.subscriptions),
                          10.0), [s.topic_name for s in self.subscriptions]

    def set_fake(self, name: str, value) -> None:
        assert self.fake_params.wait_for_service(timeout_sec=10.0)
        future = self.fake_params.call_async(SetParameters.Request(
            parameters=[Parameter(name, value=value).to_parameter_msg()]))
        assert wait_until(future.done, 10.0)
        assert future.result().results[0].successful, future.result().results[0].reason

    def truth_since(self, t: float) -> np.ndarray:
        with self.lock:
            return np.array([(tt, *p) for tt, p in self.truth if tt >= t]).reshape(-1, 4)

    def child_pids(self) -> dict[str, int]:
        return {name: int(pid) for name, pid in
                re.findall(r'\[bringup\] started (\w+) \(pid (\d+)\)', self.log())}

    def wheel_commands(self) -> list[tuple[int, int]]:
        """Every ``D,l<left>,l<right>`` the fake robot received, in order."""
        lines = [line.split(None, 1)[1] for line in self.trace.read_text().splitlines()
                 if ' D,' in line]
        return [tuple(int(g) for g in re.match(r'D,l?(-?\d+),l?(-?\d+)', line).groups())
                for line in lines]

    def last_wheel_command(self) -> tuple[int, int]:
        """The last ``D,l<left>,l<right>`` the fake robot received."""
        return self.wheel_commands()[-1]

    def finish(self, timeout: float = 15.0) -> int | None:
        try:
            self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            pass
        return self.proc.poll()

    def close(self) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(10.0)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
        self._log.close()
        self.probe.close()


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie still answers kill(0): check its state
    try:
        return Path(f'/proc/{pid}/stat').read_text().split()[2] != 'Z'
    except FileNotFoundError:
        return False


def _summary(text: str) -> dict | None:
    lines = [line for line in text.splitlines() if line.startswith('{')]
    return json.loads(lines[-1]) if lines else None


def test_camera_dropout_of_one_second_mid_run(tmp_path):
    m = Mission('k3_drop', WALL, tmp_path, '--until-goal', '--timeout', '80')
    try:
        m.wait_moving(0.3)
        t_drop = time.monotonic()
        logged_before = len(m.log())
        m.set_fake('camera_dropout', 1.0)
        time.sleep(1.0)      # the fault lasts 1 s by design (not a wait for a result)
        m.set_fake('camera_dropout', 0.0)
        code = m.finish(90.0)
        text = m.log()
        summary = _summary(text)
        assert summary is not None, text[-3000:]
        assert summary['outcome'] == 'reached', f'{summary}\n{text[-3000:]}'
        assert code == 0
        assert summary['min_clearance'] > 0.003, summary
        # during the dropout the robot either dead-reckoned (kept a fused pose) or stopped
        assert 'dead-reckoning' in text[logged_before:] or \
            'stopped' in [mode for t, mode in m.modes if t >= t_drop]
    finally:
        m.close()


def test_camera_lost_for_good_stops_the_wheels_then_sigterm_is_clean(tmp_path):
    m = Mission('k3_lost', DEFAULT, tmp_path)
    try:
        m.wait_moving(0.2)
        t_lost = time.monotonic()
        m.set_fake('camera_dropout', 1.0)
        # dead-reckoning (2.0 s) + pose timeout (0.3 s) + transport
        limit = 2.0 + 0.3 + 1.0

        def zero_since():
            """Start of the current run of zero commands (None if the last is not zero)."""
            with m.lock:
                cmds = list(m.cmds)
            start = None
            for t, v, w in reversed(cmds):
                if v != 0.0 or w != 0.0:
                    break
                start = t
            return start

        assert wait_until(lambda: zero_since() is not None
                          and time.monotonic() - zero_since() > 1.0, limit + 3.0), \
            m.log()[-3000:]
        t_stop = zero_since()
        assert t_stop - t_lost < limit, (t_stop - t_lost)
        with m.lock:
            assert m.modes[-1][1] == 'stopped', m.modes[-5:]
        still = m.truth_since(t_stop + 0.5)
        assert len(still) > 10
        assert np.ptp(still[:, 1]) < 1e-3 and np.ptp(still[:, 2]) < 1e-3
        assert m.last_wheel_command() == (0, 0)
        assert m.proc.poll() is None     # a lost camera is not a node death
        pids = m.child_pids()
        assert len(pids) == 6
        t0 = time.monotonic()
        os.killpg(m.proc.pid, signal.SIGTERM)
        code = m.finish(10.0)
        elapsed = time.monotonic() - t0
        assert code == 0, m.log()[-3000:]
        assert elapsed < 5.0, elapsed
        assert wait_until(lambda: not any(_alive(p) for p in pids.values()), 2.0), \
            {n: p for n, p in pids.items() if _alive(p)}
    finally:
        m.close()


def test_killing_one_node_stops_everything_with_wheels_at_zero(tmp_path):
    m = Mission('k3_kill', DEFAULT, tmp_path, '--until-goal', '--timeout', '80')
    try:
        m.wait_moving(0.2)
        pids = m.child_pids()
        # it was really driving: the wheels got speeds (read at the serial port,
        # which does not depend on this probe's discovery of cmd_vel)
        assert any(left != 0 and right != 0 for left, right in m.wheel_commands())
        os.kill(pids['ellipse_estimator'], signal.SIGKILL)
        code = m.finish(15.0)
        text = m.log()
        assert code == 1, text[-3000:]
        assert 'ellipse_estimator died (signal SIGKILL)' in text
        summary = _summary(text)
        assert summary['outcome'] == 'node_died' and summary['culprit'] == 'ellipse_estimator'
        # the bridge was stopped before the fake robot, and its last word was "stop"
        # the bridge ended before the fake robot ("stopped X", or "X did not stop in
        # time after SIGTERM: SIGKILL" when the grace ran out under load)
        ends = {name: re.search(rf'stopped {name}\b|{name} did not stop in time', text)
                for name in ('khepera_bridge', 'fake_khepera')}
        assert all(ends.values()), text[-3000:]
        assert ends['khepera_bridge'].start() < ends['fake_khepera'].start(), text[-3000:]
        assert m.last_wheel_command() == (0, 0)
        assert wait_until(lambda: not any(_alive(p) for p in pids.values()), 2.0), \
            {n: p for n, p in pids.items() if _alive(p)}
    finally:
        m.close()
