# khepera_bridge: the Khepera III serial driver (cmd_vel -> D, R -> odom, N -> ir/*, /diagnostics).
# Hardware facts from shared/khepera3.md. Defaults equal the code (test/test_khepera_bridge.py checks it).
khepera_bridge:
  ros__parameters:
    port: "/tmp/fake_khepera"  # serial device of the robot; the default gets _<namespace> appended in a namespace (as fake_khepera does), read-only
    baud: 115200  # serial line rate [bit/s], range [1200, 4000000], read-only
    rate_hz: 50.0  # D + R + N cycle rate [Hz], range [1.0, 1000.0], read-only
    request_timeout: 0.05  # time allowed for each reply, on top of the time the longest reply takes at the baud rate [s], range [0.001, 2.0], read-only
    reconnect_backoff_min: 0.1  # first retry delay when the port is missing [s], range [0.01, 10.0], read-only
    reconnect_backoff_max: 2.0  # longest retry delay [s], range [0.01, 60.0], read-only
    reconnect_after_timeouts: 10  # unanswered requests in a row before the port is reopened, range [1, 1000], read-only
    mm_per_pulse: 0.0  # encoder resolution; 0: from the firmware version (B) [mm], range [0.0, 1.0], read-only
    speed_units_per_mm_s: 0.0  # speed units per mm/s; 0: from the firmware version (B), range [0.0, 10000.0], read-only
    mm_per_pulse_legacy: 0.047  # encoder, firmware < 3 [mm], range [0.0001, 1.0], read-only
    speed_units_per_mm_s_legacy: 144.01  # speed units per mm/s, firmware < 3, range [1.0, 10000.0], read-only
    mm_per_pulse_modern: 0.03068  # encoder, firmware >= 3 [mm], range [0.0001, 1.0], read-only
    speed_units_per_mm_s_modern: 218.72  # speed units per mm/s, firmware >= 3, range [1.0, 10000.0], read-only
    wheel_base: 0.0885  # axle length (calibrate: 88.4 to 89.6 mm) [m], range [0.05, 0.2], read-only
    wheel_diameter: 0.041  # wheel diameter (reported in /diagnostics; the encoder scale is mm_per_pulse) [m], range [0.01, 0.2], read-only
    max_speed: 43000  # regulated speed limit [speed units], range [1, 100000], read-only
    dead_band: 2000  # speeds the regulator cannot hold [speed units], range [0, 20000], read-only
    ir_table_distances: [0.01, 0.0225, 0.0405, 0.0585, 0.0855, 0.1035, 0.153, 0.25]  # IR calibration distances (increasing) [m], read-only
    ir_table_readings: [3950.0, 1945.0, 653.0, 284.0, 101.0, 60.0, 23.0, 11.0]  # IR calibration readings (decreasing), read-only
    ir_max_range: 0.12  # farther readings are reported as +inf [m], range [0.01, 1.0]
    ir_field_of_view: 0.3490658503988659  # IR cone [rad], range [0.01, 3.0]
    ir_enabled: ["back_left", "left_90", "left_45", "front_left", "front_right", "right_45", "right_90", "back_right", "back"]  # body IR sensors published on ir/<name>
    cmd_timeout: 0.5  # stop the wheels when cmd_vel is older [s], range [0.01, 10.0]
    cmd_limit_linear: 2.0  # larger |linear.x| is refused, not clamped [m/s], range [0.01, 100.0]
    cmd_limit_angular: 30.0  # larger |angular.z| is refused, not clamped [rad/s], range [0.01, 1000.0]
    odom_frame: "odom"  # odometry frame, read-only
    base_frame: "base_link"  # robot frame, read-only
    ir_frame_prefix: "ir_"  # IR frames are <prefix><name>, read-only
    odom_pose_variance: [0.0001, 0.0001, 0.001]  # x, y, yaw variance [m^2, rad^2]
    odom_twist_variance: [0.0001, 0.001]  # v, w variance [m^2/s^2, rad^2/s^2]
    diagnostics_period: 1.0  # /diagnostics period [s], range [0.05, 60.0], read-only
