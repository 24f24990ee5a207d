# camera_pose_adapter: Overhead camera -> robot pose in world (calibration, jump filter, odometry bridge).
# Defaults equal the code (test/test_nodes_config.py checks it).
camera_pose_adapter:
  ros__parameters:
    calibration: "rigid"  # camera -> world model: "rigid" or "homography"
    rigid_x: 0.0  # rigid transform: x of the camera origin in world [m], range [-1000.0, 1000.0]
    rigid_y: 0.0  # rigid transform: y of the camera origin in world [m], range [-1000.0, 1000.0]
    rigid_yaw: 0.0  # rigid transform: yaw of the camera axes in world [rad], range [-3.141592653589793, 3.141592653589793]
    rigid_scale: 1.0  # rigid transform: metres per camera unit [m/unit], range [1e-06, 1000.0]
    homography: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]  # homography pixels -> world metres, 9 values row-major
    max_speed: 0.6  # faster apparent motion is a jump (rejected) [m/s], range [0.01, 100.0]
    max_yaw_rate: 12.0  # faster apparent turn is a jump (rejected) [rad/s], range [0.1, 1000.0]
    jump_tolerance: 0.03  # position slack added to max_speed * dt [m], range [0.0, 10.0]
    relock_time: 0.5  # consistent rejected detections this long: re-lock on them [s], range [0.0, 60.0]
    max_detection_age: 0.5  # older detections are ignored [s], range [0.01, 60.0]
    camera_timeout: 0.15  # camera silent this long: dead-reckon with odometry [s], range [0.01, 10.0]
    use_odometry: true  # bring detections forward and bridge dropouts with odom
    odom_timeout: 0.5  # odometry older than this is not used [s], range [0.01, 10.0]
    odom_gap: 0.1  # odometry silent this long (keep it above the odometry period, at most odom_timeout): detections are published as they come [s], range [0.01, 10.0]
    dead_reckoning_timeout: 2.0  # longest dropout bridged by odometry; then the pose goes stale (0: none, each detection goes out once, fused with odometry) [s], range [0.0, 60.0]
    rate: 10.0  # rate of the stale-pose watchdog [Hz], range [1.0, 500.0], read-only
    frame_id: "world"  # frame of the published pose and obstacles, read-only
    camera_frame: "camera"  # frame_id the camera detections must carry (the one the calibration is for); others are refused; empty: any
    obstacle_sizes: [0.0, 0.0]  # known obstacle semi-axes [A0, B0, A1, B1, ...] by detection index; A <= 0: unknown [m]
    default_obstacle_size: [0.1, 0.1]  # semi-axes [A, B] of an obstacle not in the table [m]
    obstacle_height: 0.1  # marker height of camera obstacles [m], range [0.0, 10.0]
    obstacles_period: 0.1  # obstacles/camera is published at most this often (the latest detection wins) [s], range [0.0, 10.0]
