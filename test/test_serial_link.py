"""SerialLink's worker thread against a pty answered by the firmware model (no ROS).

The robot side is :class:`ellipse_nav.core.khepera.FirmwareModel` on the pty
master; muting it makes the link time out and reconnect, and a patched
``reset_input_buffer`` makes that reconnection fail as a hung-up port does.
"""
from __future__ import annotations

import os
import select
import termios
import threading
import time
import tty

import pytest
import serial

from ellipse_nav.core import khepera as k3
from ellipse_nav.serial_link import DriveConfig, LinkConfig, SerialLink
from helpers_ros import wait_until

STOP = k3.encode_set_speed(0, 0).strip()


class Robot:
    """Answers every request line on the pty master; ``mute`` drops them instead."""

    def __init__(self) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.port = os.ttyname(self.slave)
        self.model = k3.FirmwareModel(k3.FirmwareConfig(), time.monotonic())
        self.lines: list[bytes] = []
        self.mute = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        framer = k3.LineFramer()
        while not self._stop.is_set():
            if not select.select([self.master], [], [], 0.02)[0]:
                continue
            for line in framer.feed(os.read(self.master, 4096)):
                self.lines.append(line.strip())
                if not self.mute.is_set():
                    os.write(self.master, self.model.handle(line, time.monotonic()))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(1.0)
        os.close(self.master)
        os.close(self.slave)


@pytest.fixture()
def robot():
    r = Robot()
    yield r
    r.close()


def _failing_flush(monkeypatch, fails, error) -> list:
    """Patch the port's input flush to raise ``error`` on the calls ``fails(n)`` picks.

    Returns the list of call times (the n-th call is number ``len(calls)``).
    """
    flush = serial.Serial.reset_input_buffer
    calls: list[float] = []

    def reset_input_buffer(ser):
        calls.append(time.monotonic())
        if fails(len(calls)):
            raise error
        flush(ser)

    monkeypatch.setattr(serial.Serial, 'reset_input_buffer', reset_input_buffer)
    return calls


def _started_link(robot, messages, backoff_min, backoff_max) -> SerialLink:
    link = SerialLink(LinkConfig(port=robot.port, request_timeout=0.1, backoff_min=backoff_min,
                                 backoff_max=backoff_max, reconnect_after_timeouts=3),
                      DriveConfig(), lambda level, text: messages.append((level, text)))
    link.start()
    return link


@pytest.mark.parametrize('error', [termios.error(5, 'Input/output error'),
                                   RuntimeError('a bug in the driver')])
def test_a_failing_flush_on_reconnect_does_not_kill_the_worker(robot, monkeypatch, error):
    # the first reconnection (call 2) fails: the port just hung up
    calls = _failing_flush(monkeypatch, lambda n: n == 2, error)
    messages: list[tuple[str, str]] = []
    link = _started_link(robot, messages, 0.05, 0.2)
    try:
        assert wait_until(lambda: link.stats().connects >= 1, 5.0), messages
        robot.mute.set()                 # no answers: the link is lost and reopened
        assert wait_until(lambda: len(calls) >= 2, 5.0), messages
        n_before = len(robot.lines)
        robot.mute.clear()
        # a reconnection after the failed one stops the wheels first (waited for: an extra
        # reconnection during a stall may already have made connects 2)
        assert wait_until(lambda: link.stats().connects >= 2
                          and STOP in robot.lines[n_before:], 5.0), messages
        assert link._thread.is_alive()
        assert any(level in ('warn', 'error') and str(error) in text
                   for level, text in messages), messages       # said, not swallowed
    finally:
        link.stop()
    assert link.stats().state == 'closed'
    assert robot.lines[-1] == STOP               # and at shutdown


def test_an_error_at_every_reconnection_is_reported_once(robot, monkeypatch):
    # a bug (or a firmware no table knows) met on each try must not log at every backoff
    calls = _failing_flush(monkeypatch, lambda n: n >= 2, RuntimeError('a bug met at every connect'))
    messages: list[tuple[str, str]] = []
    link = _started_link(robot, messages, 0.02, 0.05)
    try:
        assert wait_until(lambda: link.stats().connects >= 1, 5.0), messages
        robot.mute.set()                 # the link is lost; every reconnection then fails
        assert wait_until(lambda: len(calls) >= 8, 5.0), messages
        assert link._thread.is_alive()
        said = [m for m in messages if 'a bug met at every connect' in m[1]]
        assert len(said) == 1, messages
        assert 'a bug met at every connect' in link.stats().last_error   # in the diagnostics
    finally:
        link.stop()


def test_a_new_reason_for_failing_to_connect_is_warned_too(tmp_path):
    # the port is missing first (warned), then opens but the connection fails otherwise
    messages: list[tuple[str, str]] = []
    link = SerialLink(LinkConfig(port=str(tmp_path / 'ttyK3'), request_timeout=0.02,
                                 backoff_min=0.02, backoff_max=0.05),
                      DriveConfig(), lambda level, text: messages.append((level, text)))
    calls: list[int] = []

    def connect():
        calls.append(1)
        return 'no such file' if len(calls) <= 3 else 'opened, but the robot did not answer B'

    link._connect = connect
    link.start()
    try:
        assert wait_until(lambda: len(calls) >= 10, 5.0), messages   # 7 tries of the new reason
        assert [text.split('(')[1].split(')')[0] for _, text in messages] == \
            ['no such file', 'opened, but the robot did not answer B'], messages
    finally:
        link.stop()



def test_the_connect_log_gives_the_wheel_cap_in_the_robots_units(robot):
    # 43000 speed units are 0.197 m/s with firmware 3 units (218.72 per mm/s)
    messages: list[tuple[str, str]] = []
    link = _started_link(robot, messages, 0.05, 0.2)
    try:
        assert wait_until(lambda: link.stats().connects >= 1, 5.0), messages
        assert link.stats().firmware == '3.0'              # the model's default firmware
        text = next(t for level, t in messages if 'connected to' in t)
        assert '43000 units = 0.197 m/s' in text, text     # 43000 / 218.72 mm/s (khepera3.md)
    finally:
        link.stop()


def test_the_cycle_rate_counts_from_the_last_connection(robot):
    # counted across the outage, the rate after a reconnection read low: the bridge warned of
    # a slow link for the next 2 s
    messages: list[tuple[str, str]] = []
    link = _started_link(robot, messages, 0.05, 0.2)
    try:
        assert wait_until(lambda: len(link.stats().cycle_stamps) >= 20, 5.0), messages
        t_lost = time.monotonic()
        robot.mute.set()
        assert wait_until(lambda: link.stats().state != 'connected', 5.0), messages
        robot.mute.clear()
        assert wait_until(lambda: link.stats().connects >= 2
                          and len(link.stats().cycle_stamps) >= 5, 5.0), messages
        assert min(link.stats().cycle_stamps) > t_lost
    finally:
        link.stop()
