"""bringup's own life: signals during start-up, a death during start-up, bringup killed
or hung up, and a stale pty link left by a killed run.

Real ``bringup --sim`` processes (no probe node: everything is read off bringup's
output and /proc). Each test has its own namespace, so its pty link is its own.
"""
from __future__ import annotations

import json
import os
import re
import select
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from ellipse_nav import bringup, parent_death
from helpers_ros import ros_env, wait_until

DOMAIN = 96
BRINGUP = Path(sys.executable).parent / 'bringup'
N_NODES = 6


def _ns(name: str) -> str:
    return f'lc_{name}_{os.getpid()}'


def _alive(pid: int) -> bool:
    """True while ``pid`` runs (a zombie does not count)."""
    try:
        return Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()[0] != 'Z'
    except (FileNotFoundError, IndexError):
        return False


class Bringup:
    """One ``bringup --sim`` process; its output in a file, or on a pty (``terminal=True``)."""

    def __init__(self, tmp: Path, ns: str, *extra: str, terminal: bool = False) -> None:
        self.ns = ns
        self._text = b''
        self._log: Path | None = None
        self._stop_reading = threading.Event()
        cmd = [str(BRINGUP), '--sim', '--ns', ns, *extra]
        self.tmpdir = tmp / f'{ns}.tmp'     # bringup's TMPDIR: a SIGKILL leaves its files here
        self.tmpdir.mkdir()
        if terminal:
            self._master, slave = os.openpty()
            out = slave
        else:
            self._master = None
            self._log = tmp / f'{ns}.log'
            out = open(self._log, 'wb')
        env = ros_env(DOMAIN, TMPDIR=str(self.tmpdir))
        self.proc = subprocess.Popen(cmd, env=env, stdout=out,
                                     stderr=subprocess.STDOUT, start_new_session=True)
        if terminal:
            os.close(slave)
            self._reader = threading.Thread(target=self._read_terminal, daemon=True)
            self._reader.start()
        else:
            out.close()
        self._pids: dict[str, int] = {}

    def _read_terminal(self) -> None:
        while not self._stop_reading.is_set():
            if select.select([self._master], [], [], 0.05)[0]:
                try:
                    self._text += os.read(self._master, 65536)
                except OSError:
                    return

    def hang_up_terminal(self) -> None:
        """Close the terminal's master side: bringup's writes then fail with EIO."""
        self._stop_reading.set()
        self._reader.join(2.0)
        os.close(self._master)
        self._master = None

    def params_dirs(self) -> list[Path]:
        """bringup's folders of parameter files (in its TMPDIR)."""
        return list(self.tmpdir.glob('ellipse_nav_bringup_*'))

    def log(self) -> str:
        data = self._text if self._log is None else self._log.read_bytes()
        return data.decode(errors='replace')

    def wait_log(self, pattern: str, timeout: float) -> None:
        assert wait_until(lambda: re.search(pattern, self.log()), timeout, 0.05), \
            self.log()[-3000:]

    def child_pids(self) -> dict[str, int]:
        """Every child bringup said it started (kept after the output is gone)."""
        self._pids.update({name: int(pid) for name, pid in re.findall(
            r'\[bringup\] started (\w+) \(pid (\d+)\)', self.log())})
        return dict(self._pids)

    def finish(self, timeout: float) -> int | None:
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            return None

    def close(self) -> None:
        """Kill whatever is left: bringup's group and every child's own group."""
        for pgid in [self.proc.pid, *self.child_pids().values()]:
            if pgid == self.proc.pid or _alive(pgid):
                try:
                    os.killpg(pgid, signal.SIGKILL)
                except (ProcessLookupError, PermissionError):
                    pass
        self.proc.wait(10.0)
        if self._master is not None:
            self.hang_up_terminal()
        Path(bringup.fake_device_path(self.ns)).unlink(missing_ok=True)


def _summary(text: str) -> dict | None:
    lines = [line for line in text.splitlines() if line.startswith('{')]
    return json.loads(lines[-1]) if lines else None


def _all_gone(pids: dict[str, int], timeout: float) -> dict[str, int]:
    """Wait up to ``timeout`` s for every pid to end; return those still running."""
    wait_until(lambda: not any(_alive(p) for p in pids.values()), timeout, 0.05)
    return {name: pid for name, pid in pids.items() if _alive(pid)}


def test_a_stale_link_to_the_same_pty_does_not_count_as_the_fake_ready(tmp_path):
    args = bringup.build_parser().parse_args(['--sim', '--ns', _ns('stale_unit')])
    device = Path(bringup.fake_device_path(args.ns))
    master, slave = os.openpty()
    try:
        pts = os.ttyname(slave)
        device.unlink(missing_ok=True)
        device.symlink_to(pts)           # left by a killed run, to a pty that exists
        fake = bringup.child_specs(args, None)[0]
        assert fake.name == 'fake_khepera' and not fake.ready()
        tmp = device.with_name(device.name + '.tmp')   # what fake_khepera does: the same
        tmp.symlink_to(pts)                            # /dev/pts/N, a new link renamed over
        tmp.replace(device)
        assert fake.ready()
    finally:
        device.unlink(missing_ok=True)
        os.close(master)
        os.close(slave)


def test_bringup_starts_over_a_stale_link_to_the_next_pty(tmp_path):
    ns = _ns('stale')
    device = Path(bringup.fake_device_path(ns))
    master, slave = os.openpty()
    pts = os.ttyname(slave)              # freed now: the fake's openpty() gets it again
    os.close(master)
    os.close(slave)
    device.unlink(missing_ok=True)
    device.symlink_to(pts)
    b = Bringup(tmp_path, ns)
    try:
        b.wait_log(rf'all {N_NODES} nodes started|not ready after', 60.0)
        assert 'not ready after' not in b.log(), b.log()[-3000:]
        assert b.proc.poll() is None
    finally:
        if b.proc.poll() is None:
            os.killpg(b.proc.pid, signal.SIGTERM)
            b.finish(10.0)
        b.close()


@pytest.fixture()
def started(tmp_path, request):
    """A bringup whose six nodes have all been started."""
    b = Bringup(tmp_path, _ns(request.node.originalname[5:20]), **getattr(request, 'param', {}))
    try:
        b.wait_log(rf'all {N_NODES} nodes started', 60.0)
        assert len(b.child_pids()) == N_NODES
        assert len(b.params_dirs()) == 1
        yield b
    finally:
        b.close()


def test_sigkill_of_bringup_stops_every_node(started):
    pids = started.child_pids()
    os.kill(started.proc.pid, signal.SIGKILL)
    assert started.finish(5.0) == -signal.SIGKILL
    # each node gets SIGTERM from the kernel and takes its normal shutdown path
    assert _all_gone(pids, 10.0) == {}


def test_a_record_is_streamed_so_a_killed_bringup_keeps_it(tmp_path):
    # --record appends its samples every second: a SIGKILL (or a power cut) loses at most that
    import csv
    record = tmp_path / 'record'
    b = Bringup(tmp_path, _ns('rec_kill'), '--record', str(record))
    try:
        b.wait_log(rf'all {N_NODES} nodes started', 60.0)
        pids = b.child_pids()
        trajectory = record / 'trajectory.csv'

        def lines() -> int:
            return len(trajectory.read_text().splitlines()) if trajectory.exists() else 0
        assert wait_until(lambda: lines() > 50, 30.0), b.log()[-3000:]
        os.kill(b.proc.pid, signal.SIGKILL)
        assert b.finish(5.0) == -signal.SIGKILL
        with open(trajectory, newline='', encoding='utf-8') as stream:
            rows = list(csv.DictReader(stream))
        assert len(rows) >= 50
        times = [float(r['t']) for r in rows]
        assert times == sorted(times) and all(float(r['x']) == float(r['x']) for r in rows)
        assert (record / 'modes.csv').read_text().startswith('t,mode')
        assert _all_gone(pids, 10.0) == {}
    finally:
        b.close()


@pytest.mark.parametrize('started', [{'terminal': True}], indirect=True)
def test_sighup_from_a_vanished_terminal_is_a_clean_stop(started):
    pids = started.child_pids()
    started.hang_up_terminal()           # the ssh session dropped: output now fails (EIO)
    os.kill(started.proc.pid, signal.SIGHUP)
    assert started.finish(10.0) == bringup.EXIT_OK
    assert _all_gone(pids, 2.0) == {}
    assert started.params_dirs() == []                  # a clean stop removes its files


def test_sighup_during_a_mission_ends_it_as_interrupted_without_a_terminal(tmp_path):
    # --until-goal prints its JSON line at the end: on a hung-up terminal that write fails
    b = Bringup(tmp_path, _ns('hup_goal'), '--until-goal', '--timeout', '120', terminal=True)
    try:
        b.wait_log(rf'all {N_NODES} nodes started', 60.0)
        pids = b.child_pids()
        b.hang_up_terminal()
        os.kill(b.proc.pid, signal.SIGHUP)
        assert b.finish(10.0) == bringup.EXIT_INTERRUPTED
        assert _all_gone(pids, 2.0) == {}
    finally:
        b.close()


GET_PDEATHSIG = ('import ctypes; sig = ctypes.c_int(); '
                 'ctypes.CDLL(None).prctl(2, ctypes.byref(sig), 0, 0, 0); print(sig.value)')


@pytest.mark.skipif(not sys.platform.startswith('linux'), reason='PR_SET_PDEATHSIG is Linux')
def test_the_parent_death_signal_survives_the_exec_of_the_node():
    out = subprocess.run(parent_death.wrap([sys.executable, '-c', GET_PDEATHSIG]),
                         capture_output=True, text=True, timeout=30)
    assert out.returncode == 0, out.stderr
    assert int(out.stdout) == signal.SIGTERM


def test_a_parent_gone_before_the_prctl_means_no_node_at_all(tmp_path):
    marker = tmp_path / 'started'
    # parent pid 1: not ours, as after bringup died and the child was reparented
    out = subprocess.run(parent_death.wrap(['/usr/bin/touch', str(marker)], parent=1),
                         capture_output=True, text=True, timeout=30)
    assert out.returncode == parent_death.EXIT_PARENT_GONE, out.stderr
    assert not marker.exists()


@pytest.mark.parametrize('extra, code, outcome', [
    ((), bringup.EXIT_OK, None),
    (('--until-goal', '--timeout', '60'), bringup.EXIT_INTERRUPTED, 'interrupted')])
def test_sigint_during_start_up_gives_the_interrupted_exit(tmp_path, extra, code, outcome):
    # the fake's pty elsewhere: bringup waits for it, still in start-up, when SIGINT comes
    b = Bringup(tmp_path, _ns('sigint'), '--param',
                f'fake_khepera:device_path={tmp_path / "elsewhere"}', *extra)
    try:
        b.wait_log(r'started fake_khepera', 30.0)
        os.kill(b.proc.pid, signal.SIGINT)
        assert b.finish(10.0) == code, b.log()[-3000:]
        summary = _summary(b.log())
        assert (summary and summary['outcome']) == outcome, b.log()[-3000:]
        assert _all_gone(b.child_pids(), 2.0) == {}
    finally:
        b.close()


def test_a_node_dying_during_start_up_prints_the_json_line(tmp_path):
    b = Bringup(tmp_path, _ns('death'), '--param', 'fake_khepera:baud=5',
                '--until-goal', '--timeout', '60')
    try:
        assert b.finish(30.0) == bringup.EXIT_NODE_DIED, b.log()[-3000:]
        summary = _summary(b.log())
        assert summary is not None, b.log()[-3000:]
        assert summary['outcome'] == 'node_died' and summary['culprit'] == 'fake_khepera'
        assert 'fake_khepera died during start-up' in b.log()
    finally:
        b.close()
