"""The QoS profiles of ellipse_nav: the only module that makes them.

- Sensor streams (IR ranges, odometry, camera detections, pose): best-effort,
  keep-last 5 (``qos_profile_sensor_data``): a late sample is worth nothing.
- Commands (``cmd_vel``, ``goal``): reliable, keep-last 10.
- Latched state (``nav/mode``, ``obstacles``, ``nav/active_obstacle``,
  ``nav/limit_cycle``): reliable, transient-local, keep-last 1, so a late
  subscriber (RViz, ``ros2 topic echo``) gets the current value at once.
- Telemetry (``nav/lyapunov/*``): reliable, keep-last 10; a record every
  sample of which counts (``nav/step_time``, summed up by bringup): reliable,
  keep-last 100, so a subscriber held up for over a second loses none.
- Listeners of bringup's mission monitor: best-effort keep-last 10 (``PROBE``),
  which matches reliable and best-effort publishers alike; reliable,
  volatile, keep-last 10 for the mode changes (``EVENTS``).
"""
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile,
                       ReliabilityPolicy, qos_profile_sensor_data)

SENSOR = qos_profile_sensor_data


def _keep_last(depth: int, reliability: ReliabilityPolicy,
               durability: DurabilityPolicy = DurabilityPolicy.VOLATILE) -> QoSProfile:
    """A keep-last ``depth`` profile with the given reliability and durability."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=reliability,
                      durability=durability)


COMMAND = _keep_last(10, ReliabilityPolicy.RELIABLE)
LATCHED = _keep_last(1, ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL)
TELEMETRY = _keep_last(10, ReliabilityPolicy.RELIABLE)
RECORD = _keep_last(100, ReliabilityPolicy.RELIABLE)
PROBE = _keep_last(10, ReliabilityPolicy.BEST_EFFORT)
EVENTS = _keep_last(10, ReliabilityPolicy.RELIABLE)
