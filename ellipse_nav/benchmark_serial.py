"""Serial-link benchmark: how fast can D + R + N cycle over the (fake) Khepera's pty?

Starts ``fake_khepera`` on a private device path, drives the bridge's serial
worker (:class:`ellipse_nav.serial_link.SerialLink`, the same code the
``khepera_bridge`` node runs) first with ``rate_hz`` set above the byte bound,
then at the default 50 Hz, and prints:

- the bound: (baud / 10 bits a byte) / (bytes of one D + R + N exchange,
  requests and replies, measured on the wire);
- the achieved cycle rate, and its ratio to the bound;
- p50 / p99 round trip of one request and of one whole D + R + N exchange.

Run: ``python -m ellipse_nav.benchmark_serial [--seconds 5] [--baud 115200]``.
It needs a ROS 2 environment for the fake robot process (set ROS_DOMAIN_ID to
keep it off other graphs). Numbers are printed, nothing is asserted.
"""
from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from ellipse_nav.serial_link import DriveConfig, LinkConfig, SerialLink


def _start_fake(device: str, baud: int, reply_delay: float | None, world: str
                ) -> subprocess.Popen:
    exe = Path(sys.executable).with_name('fake_khepera')
    cmd = [str(exe)] if exe.exists() else [sys.executable, '-m', 'ellipse_nav.fake_khepera']
    cmd += ['--ros-args',
           '-p', f'device_path:={device}', '-p', f'baud:={baud}',
           '-p', 'camera_rate_hz:=5.0', '-p', 'sim_rate_hz:=20.0']
    if world:
        cmd += ['-p', f'world_file:={world}']
    if reply_delay is not None:
        cmd += ['-p', f'reply_delay:={reply_delay}']
    env = dict(os.environ)
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    return subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True)


def _run(device: str, baud: int, rate_hz: float, seconds: float) -> dict:
    """Run the worker at ``rate_hz`` for ``seconds`` after it connects; return measurements."""
    messages = []
    link = SerialLink(LinkConfig(port=device, baud=baud, rate_hz=rate_hz),
                      DriveConfig(cmd_timeout=1e6), lambda level, msg: messages.append(msg))
    link.start()
    try:
        deadline = time.monotonic() + 15.0
        while link.stats().state != 'connected':
            if time.monotonic() > deadline:
                raise RuntimeError(f'could not connect to {device}: {messages}')
            time.sleep(0.05)
        link.set_twist(0.1, 0.3)   # realistic argument widths in D
        time.sleep(0.5)            # warm-up
        first, t0 = link.stats(), time.monotonic()
        time.sleep(seconds)
        last, t1 = link.stats(), time.monotonic()
    finally:
        link.stop()
    cycles = last.cycles - first.cycles
    n_new = max(0, len(last.latencies) - len(first.latencies)) or len(last.latencies)
    return {
        'rate': cycles / (t1 - t0),
        'bytes_per_cycle': ((last.bytes_sent + last.bytes_received)
                            - (first.bytes_sent + first.bytes_received)) / max(cycles, 1),
        'latencies': np.array(last.latencies[-n_new:]) * 1e3,
        'cycles': np.array(last.cycle_durations[-max(cycles, 1):]) * 1e3,
        'periods': np.diff([t for t in last.cycle_stamps if t > t0]) * 1e3,
        'errors': last.timeouts + last.protocol_errors - first.timeouts - first.protocol_errors,
    }


def _report(label: str, result: dict, bound: float) -> None:
    lat, cyc, per = result['latencies'], result['cycles'], result['periods']
    print(f'{label}: achieved {result["rate"]:.1f} Hz ({100 * result["rate"] / bound:.0f}% of '
          f'the bound); request round trip p50 {np.percentile(lat, 50):.2f} ms, '
          f'p99 {np.percentile(lat, 99):.2f} ms; D+R+N exchange p50 '
          f'{np.percentile(cyc, 50):.2f} ms, p99 {np.percentile(cyc, 99):.2f} ms; '
          f'cycle period p1/p50/p99 {np.percentile(per, 1):.2f}/{np.percentile(per, 50):.2f}/'
          f'{np.percentile(per, 99):.2f} ms; {result["bytes_per_cycle"]:.1f} bytes/cycle; '
          f'{result["errors"]} errors')


def _plot(path: str, runs: list, bound: float) -> None:
    """Histogram of cycle periods and request round trips for each run (PNG)."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for label, result in runs:
        axes[0].hist(result['periods'], bins=80, histtype='step', label=label)
        axes[1].hist(result['latencies'], bins=80, histtype='step', label=label)
    axes[0].axvline(1e3 / bound, color='k', linestyle='--', label=f'byte bound {bound:.0f} Hz')
    axes[0].set(xlabel='cycle period [ms]', ylabel='cycles', title='D + R + N cycle period')
    axes[1].set(xlabel='round trip [ms]', ylabel='requests', title='one request over the pty')
    for ax in axes:
        ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    print(f'plot: {path}')


def main(argv=None) -> int:
    """Run the benchmark and print the numbers."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--seconds', type=float, default=5.0, help='measurement per rate [s]')
    parser.add_argument('--baud', type=int, default=115200)
    parser.add_argument('--default-rate', type=float, default=50.0,
                        help="the bridge's default rate_hz [Hz]")
    parser.add_argument('--reply-delay', type=float, default=None,
                        help="fake firmware reply delay [s] (default: the fake's default)")
    parser.add_argument('--world', default='',
                        help='world file for the fake (obstacles near the robot lengthen the '
                             'N reply); default: an empty arena')
    parser.add_argument('--plot', default='', help='write a PNG histogram of the timings here')
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix='k3bench') as tmp:
        device = str(Path(tmp) / 'k3')
        fake = _start_fake(device, args.baud, args.reply_delay, args.world)
        try:
            deadline = time.monotonic() + 20.0
            while not Path(device).exists():
                if fake.poll() is not None or time.monotonic() > deadline:
                    print('fake_khepera did not start:', fake.stderr.read().decode()[-2000:])
                    return 1
                time.sleep(0.05)
            load = os.getloadavg()
            print(f'serial benchmark over a pty at {args.baud} baud (10 bits a byte), '
                  f'{args.seconds:.0f} s per rate; {os.cpu_count()} CPUs, load average '
                  f'{load[0]:.2f} (other processes compete for the CPU)')
            above = _run(device, args.baud, 1000.0, args.seconds)
            bound = args.baud / 10.0 / above['bytes_per_cycle']
            print(f'bound: {args.baud / 10:.0f} bytes/s / {above["bytes_per_cycle"]:.1f} bytes '
                  f'per D+R+N exchange (requests + replies, measured) = {bound:.1f} Hz')
            _report('rate_hz 1000 (above the bound)', above, bound)
            default = _run(device, args.baud, args.default_rate, args.seconds)
            _report(f'rate_hz {args.default_rate:.0f} (default)', default, bound)
            print(f'load average after: {os.getloadavg()[0]:.2f}')
            if args.plot:
                _plot(args.plot, [('rate_hz 1000', above),
                                  (f'rate_hz {args.default_rate:.0f}', default)], bound)
        finally:
            os.killpg(fake.pid, signal.SIGTERM)   # SIGINT may be ignored (a background job)
            try:
                fake.wait(5.0)
            except subprocess.TimeoutExpired:
                os.killpg(fake.pid, signal.SIGKILL)
    return 0


if __name__ == '__main__':
    sys.exit(main())
