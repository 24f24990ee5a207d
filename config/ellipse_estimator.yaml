# ellipse_estimator: IR ranges + pose -> tracked obstacle ellipses, merged with camera and map obstacles.
# Defaults equal the code (test/test_nodes_config.py checks it).
ellipse_estimator:
  ros__parameters:
    rate: 20.0  # estimation and publication rate of obstacles [Hz], range [0.5, 200.0], read-only
    frame_id: "world"  # fixed frame of pose and obstacles, read-only
    ir_sensors: ["back_left", "left_90", "left_45", "front_left", "front_right", "right_45", "right_90", "back_right", "back"]  # body IR sensors subscribed as ir/<name>, read-only
    ir_headings_deg: [128.0, 77.0, 43.0, 13.0, -13.0, -43.0, -77.0, -128.0, 180.0]  # heading of each sensor of ir_sensors in the robot frame [deg], read-only
    ir_mount_radius: 0.065  # sensor distance from the robot centre [m], range [0.0, 1.0]
    ir_max_range: 0.12  # farther ranges are ignored (outside the useful range) [m], range [0.01, 2.0]
    range_timeout: 0.3  # older IR ranges are ignored [s], range [0.01, 10.0]
    pose_timeout: 0.3  # older pose: IR points are not placed in the world [s], range [0.01, 10.0]
    camera_timeout: 10.0  # camera obstacles are kept at their last seen place this long after the camera went silent, then dropped [s], range [0.01, 3600.0]
    known_distance: 0.06  # IR points this close to a known (camera, map or wall) obstacle are explained by it [m], range [0.0, 1.0]
    map_file: ""  # world file whose obstacles are a static map (empty: none), read-only
    walls: false  # publish the sides of arena as wall obstacles (ns walls), read-only
    arena: [0.0, 3.0, 0.0, 3.0]  # xmin, xmax, ymin, ymax of the room whose sides are the walls [m], read-only
    use_ir: true  # build obstacles from the IR sensors
    use_camera: true  # merge camera-seen obstacles
    obstacle_height: 0.1  # marker height [m], range [0.0, 10.0]
    track_gap: 0.06  # IR points closer than this belong to one obstacle [m], range [0.001, 1.0], read-only
    track_timeout: 30.0  # an IR obstacle not seen for this long is forgotten [s], range [0.1, 3600.0], read-only
    track_min_points: 5  # IR points needed before an obstacle is fitted (>= 5), range [5, 1000], read-only
    track_memory: 120  # latest IR points kept per obstacle, range [5, 10000], read-only
    track_carve_range: 0.12  # IR rays erase the stored points they see through (of IR obstacles not seen for 1 s), up to 2 cm short of their range or of this; nothing seen reads as ir_max_range; 0: IR obstacles are forgotten by track_timeout only [m], range [0.0, 1.0], read-only
    weight_scale: 0.1  # sensor-point distance at which a point weight halves (distance-weighted least squares) [m], range [0.001, 10.0], read-only
