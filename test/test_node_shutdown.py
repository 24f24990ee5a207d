"""How a node process ends: the controller's last zero command, one line for bad parameters.

Real processes: rclpy's own signal handlers would shut the context down
inside the signal, before ``destroy_node`` could publish anything, so these
tests send the signals a user (Ctrl-C), ``bringup`` (SIGTERM) and a dropped ssh
session (SIGHUP) send.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from helpers_ros import BIN, REPO, CommandFeed, NodeProcess, Probe, ros_env, wait_until

DOMAIN = 51
ENV = ros_env(DOMAIN)
START = (0.3, 0.3, 0.785)          # heading at the default goal (2.7, 2.7): full speed ahead


@pytest.fixture
def probe():
    p = Probe('shutdown_probe', DOMAIN)
    yield p
    p.close()


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM, signal.SIGHUP])
def test_the_controller_sends_zero_when_stopped_by_a_signal(probe, tmp_path, sig):
    proc = NodeProcess(['navigation_controller', '--ros-args', '-p', 'replan:=false'], ENV,
                       tmp_path)
    try:
        feeder = CommandFeed(probe, START)
        assert probe.wait_matched(feeder.cmd_sub, 15.0), proc.log()
        t0 = time.monotonic()
        assert wait_until(lambda: len(feeder.commands_after(t0)) >= 5, 10.0), proc.log()
        assert feeder.commands_after(t0)[-1, 0] == pytest.approx(0.2, abs=1e-6)   # driving
        sent = time.monotonic()
        rc = proc.stop(sig)
        # the last command leaves before the process ends; give DDS time to deliver it
        assert wait_until(lambda: len(feeder.commands_after(sent)) > 0
                          and np.all(feeder.commands_after(sent)[-1] == 0.0), 3.0), \
            (feeder.commands_after(sent), proc.log())
        assert rc == 0, proc.log()
    finally:
        proc.stop(signal.SIGKILL)


def test_a_node_started_under_nohup_keeps_running_on_sighup(probe, tmp_path):
    # nohup passes SIGHUP down ignored: a stop on SIGHUP must not undo that
    saved = signal.signal(signal.SIGHUP, signal.SIG_IGN)      # the child inherits it
    try:
        proc = NodeProcess(['navigation_controller', '--ros-args', '-p', 'replan:=false'], ENV,
                           tmp_path)
    finally:
        signal.signal(signal.SIGHUP, saved)
    try:
        feeder = CommandFeed(probe, START)
        assert probe.wait_matched(feeder.cmd_sub, 15.0), proc.log()
        t0 = time.monotonic()
        assert wait_until(lambda: len(feeder.commands_after(t0)) >= 5, 10.0), proc.log()
        os.killpg(proc.proc.pid, signal.SIGHUP)
        sent = time.monotonic()
        # still driving well after the hang-up: it was not stopped
        assert wait_until(lambda: len(feeder.commands_after(sent)) >= 25, 10.0), proc.log()
        assert proc.alive and feeder.commands_after(sent)[-1, 0] == pytest.approx(0.2, abs=1e-6)
        assert proc.stop(signal.SIGINT) == 0, proc.log()
    finally:
        proc.stop(signal.SIGKILL)


def _controller_exe() -> list[str]:
    exe = BIN / 'navigation_controller'
    return [str(exe)] if exe.exists() else [sys.executable, '-m',
                                            'ellipse_nav.navigation_controller']


@pytest.mark.parametrize('value, why', [('200.0', 'out of range'), ('3', 'INTEGER')])
def test_a_parameter_rclpy_refuses_at_start_is_one_fatal_line(value, why):
    res = subprocess.run([*_controller_exe(), '--ros-args', '-p', f'mu:={value}'], env=ENV,
                         cwd=REPO, capture_output=True, text=True, timeout=60)
    assert res.returncode == 1, res.stderr
    assert 'Traceback' not in res.stderr, res.stderr
    fatal = [line for line in res.stderr.splitlines() if line.startswith('[FATAL]')]
    assert len(fatal) == 1 and why in fatal[0] and 'mu' in fatal[0], res.stderr
