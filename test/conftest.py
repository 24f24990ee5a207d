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
