# fake_khepera: simulated Khepera III on a pty (real protocol, baud-paced), arena, overhead camera, ground truth.
# Firmware >= 3.0 units by default. Defaults equal the code (test/test_fake_khepera.py checks it).
fake_khepera:
  ros__parameters:
    world_file: ""  # world file (benchmark.md format); empty: the default room without obstacles (arena [0, 3] x [0, 3] m, start (0.3, 0.3), target (2.7, 2.7), as the other nodes' defaults assume), read-only
    obstacles_wait_for_robot: true  # moving obstacles stay still until the robot first moves, so a mission meets them in the same place however long the graph took to start, read-only
    device_path: "/tmp/fake_khepera"  # symlink to the pty slave; the default gets _<namespace> appended in a namespace, read-only
    baud: 115200  # simulated line rate (10 bits a byte) [bit/s], range [1200, 4000000], read-only
    reply_delay: 0.0001  # firmware processing delay before each reply [s], range [0.0, 1.0], read-only
    firmware_version: 3  # firmware major version (>= 3 selects the new units), range [1, 9], read-only
    firmware_revision: 0  # firmware revision, range [0, 255], read-only
    strip_width_prefix: true  # emulate the KoreBot 2 server: drop the first character of every D/I/L argument, read-only
    mm_per_pulse_legacy: 0.047  # encoder, firmware < 3 [mm], range [0.0001, 1.0], read-only
    speed_units_per_mm_s_legacy: 144.01  # speed units per mm/s, firmware < 3, range [1.0, 10000.0], read-only
    mm_per_pulse: 0.03068  # encoder, firmware >= 3 [mm], range [0.0001, 1.0], read-only
    speed_units_per_mm_s: 218.72  # speed units per mm/s, firmware >= 3, range [1.0, 10000.0], read-only
    wheel_base: 0.0885  # true axle length [m], range [0.05, 0.2], read-only
    max_speed: 43000  # regulated speed limit [speed units], range [1, 100000], read-only
    open_loop_max: 48000  # open-loop speed limit [speed units], range [1, 100000], read-only
    dead_band: 2000  # regulator dead band [speed units], range [0, 20000], read-only
    encoder_start: 0  # initial value of both 32-bit encoder counters (test the wrap: 2147480000) [pulses], range [-2147483648, 2147483647], read-only
    time_constant: 0.05  # first-order lag of the speed regulator [s], range [0.001, 2.0], read-only
    ir_table_distances: [0.01, 0.0225, 0.0405, 0.0585, 0.0855, 0.1035, 0.153, 0.25]  # IR calibration distances [m], read-only
    ir_table_readings: [3950.0, 1945.0, 653.0, 284.0, 101.0, 60.0, 23.0, 11.0]  # IR calibration readings, read-only
    ir_headings_deg: [128.0, 77.0, 43.0, 13.0, -13.0, -43.0, -77.0, -128.0, 180.0]  # headings of the 9 body IR sensors [deg], read-only
    ir_sensor_radius: 0.065  # IR sensor distance from the centre [m], range [0.0, 0.2], read-only
    ir_cone: 0.3490658503988659  # IR cone width (rays spread over it) [rad], range [0.0, 1.5], read-only
    ir_rays: 3  # rays cast per IR sensor (the nearest hit counts), range [1, 31], read-only
    ir_noise_relative: 0.02  # IR reading noise, relative sigma, range [0.0, 1.0]
    ir_noise_absolute: 1.0  # IR reading noise, absolute sigma [reading], range [0.0, 500.0]
    sim_rate_hz: 100.0  # arena integration and sim/pose rate [Hz], range [1.0, 1000.0], read-only
    camera_rate_hz: 30.0  # overhead camera rate [Hz], range [0.1, 200.0], read-only
    camera_noise_xy: 0.002  # camera position noise sigma [m], range [0.0, 1.0]
    camera_noise_yaw: 0.01  # camera yaw noise sigma [rad], range [0.0, 3.2]
    camera_latency: 0.04  # camera latency (age of a detection) [s], range [0.0, 2.0]
    camera_dropout: 0.02  # probability a camera frame is lost, range [0.0, 1.0]
    camera_frame: "camera"  # frame_id of camera detections, read-only
    world_frame: "world"  # frame_id of the ground truth, read-only
    garbage_probability: 0.0  # probability of random bytes before a reply, range [0.0, 1.0]
    drop_probability: 0.0  # probability a reply is never sent, range [0.0, 1.0]
    extra_latency: 0.0  # extra delay before every reply [s], range [0.0, 5.0]
    disconnect_after: 0.0  # close the pty this long after start (0: never) [s], range [0.0, 1000000.0], read-only
    disconnect_duration: 1.0  # how long the port stays away [s], range [0.0, 1000.0], read-only
    seed: 0  # seed of the noise and fault generators, range [0, 2147483647], read-only
    trace_file: ""  # if set, append every received line here (wall time, line), read-only
