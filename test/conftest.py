"""Fixtures for every test module."""
import os

import pytest


@pytest.fixture(scope='module', autouse=True)
def _environment_restored():
    """Each module gets the environment as the run began, whatever the last one set.

    Modules with in-process nodes set ``ROS_DOMAIN_ID`` (their own) and the
    other ``ROS_*`` variables in ``os.environ`` before rclpy reads them; the
    next module must not inherit them.
    """
    before = dict(os.environ)
    yield
    os.environ.clear()
    os.environ.update(before)


def _ignored(_signum, _frame) -> None:
    """Stand-in for an inherited SIG_IGN: the run still ignores the signal."""


def pytest_configure(config) -> None:
    """Child processes start with SIGINT and SIGHUP at their defaults.

    The tests stop nodes with SIGINT (a user's Ctrl-C) and SIGHUP (a dropped
    ssh session). A shell running pytest in the background (``pytest &`` in a
    script) passes SIGINT down ignored, ``nohup`` SIGHUP, and an ignored
    signal stays ignored through ``exec``: the nodes would never see it (a
    node started under an ignored signal keeps it ignored, as it should).
    A handler that does nothing keeps this run ignoring them, and ``exec``
    resets a handled signal to its default in each child.
    """
    import signal
    for signum in (signal.SIGINT, signal.SIGHUP):
        if signal.getsignal(signum) is signal.SIG_IGN:
            signal.signal(signum, _ignored)
