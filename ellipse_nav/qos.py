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
"""
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile,
                       ReliabilityPolicy, qos_profile_sensor_data)

SENSOR = qos_profile_sensor_data

COMMAND = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE)

LATCHED = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL)

TELEMETRY = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE)

RECORD = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=100,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE)
