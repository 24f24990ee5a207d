"""``nav_common.run_node``: how a node's process ends (no ROS graph: rclpy's calls are stubbed)."""
import pytest

import rclpy
from ellipse_nav import nav_common


class _Node:
    destroyed = False

    def destroy_node(self):
        self.destroyed = True


@pytest.fixture
def fake_rclpy(monkeypatch):
    state = {'ok': True, 'shut': 0}
    monkeypatch.setattr(rclpy, 'init', lambda args=None, **_: None)
    monkeypatch.setattr(rclpy, 'ok', lambda: state['ok'])
    monkeypatch.setattr(rclpy, 'try_shutdown',
                        lambda: state.__setitem__('shut', state['shut'] + 1))
    return state


def _spin_raising(state, exc, shut_down_first):
    def spin(node):
        if shut_down_first:
            state['ok'] = False           # the SIGINT handler shut the context down
        raise exc
    return spin


@pytest.mark.parametrize('exc', [RuntimeError("Unable to convert call argument '0' to Python "
                                              "object"), KeyboardInterrupt()])
def test_an_error_of_a_take_racing_with_shutdown_is_a_normal_end(fake_rclpy, monkeypatch, exc):
    node = _Node()
    monkeypatch.setattr(nav_common, '_spin', _spin_raising(fake_rclpy, exc, shut_down_first=True))
    nav_common.run_node(lambda: node)                      # returns: exit code 0
    assert node.destroyed and fake_rclpy['shut'] == 1


def test_a_runtime_error_while_the_context_is_up_is_a_crash(fake_rclpy, monkeypatch):
    node = _Node()
    monkeypatch.setattr(nav_common, '_spin', _spin_raising(fake_rclpy, RuntimeError('bug'),
                                                     shut_down_first=False))
    with pytest.raises(RuntimeError, match='bug'):
        nav_common.run_node(lambda: node)
    assert node.destroyed and fake_rclpy['shut'] == 1


def test_after_the_first_signal_either_signal_ends_the_process():
    # a SIGINT after a SIGTERM (or the reverse) must not raise again inside the clean-up
    import signal
    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    try:
        signal.signal(signal.SIGHUP, nav_common._interrupt)
        with pytest.raises(KeyboardInterrupt, match='SIGTERM'):
            nav_common._interrupt(signal.SIGTERM, None)
        assert signal.getsignal(signal.SIGINT) == signal.SIG_DFL
        assert signal.getsignal(signal.SIGTERM) == signal.SIG_DFL
        # a dropped session sends more than one SIGHUP: the next must not kill the clean-up
        assert signal.getsignal(signal.SIGHUP) == signal.SIG_IGN
    finally:
        for s, handler in saved.items():
            signal.signal(s, handler)
