# action_selector: Algorithm 1 (hierarchical action selection): nav/mode and nav/active_obstacle.
# Defaults equal the code (test/test_nodes_config.py checks it).
action_selector:
  ros__parameters:
    margin: 0.08  # Margin of the ellipse of influence (A_lc = A + R_R + Margin): perception, latency and motor-lag tolerance of the camera/odometry graph [m], range [0.0, 1.0]
    xi: 0.01  # xi: orbit shrink/grow in the attractive/repulsive phase (Algorithm 2), must be < margin + robot_radius [m], range [0.0, 1.0]
    l1: 0.04  # abscissa l1 of the controlled point P_t (eq 3), <= target_radius [m], range [0.0001, 1.0]
    robot_radius: 0.065  # R_R, radius of the robot enclosing circle [m], range [0.001, 1.0]
    target_radius: 0.05  # R_T, radius of the target circle [m], range [0.001, 10.0]
    handover: true  # R3: an obstacle closer than handover_distance competes in Algorithm 1 even if unconstrained (false: the paper)
    handover_distance: 0.115  # R3 distance, <= robot_radius + margin with handover on [m], range [0.001, 1.0]
    guard_clearance: 0.03  # R9 smallest clearance of the robot disc to a perceived obstacle [m], range [0.001, 0.5]
    close_target: true  # R14: with the target within robot_radius + margin of an obstacle, go straight to it once that way keeps guard_clearance + 1 cm from such obstacles (false: the paper; the orbit keeps the robot out of reach of such a target)
    use_goal_parameters: true  # take the target from goal_x/goal_y until a goal message arrives (false: wait for a goal on the goal topic)
    goal_x: 2.7  # target centre x in frame_id [m], range [-1000.0, 1000.0]
    goal_y: 2.7  # target centre y in frame_id [m], range [-1000.0, 1000.0]
    reached_hysteresis: 0.02  # once reached, the robot stays "reached" until it is this far outside R_T (pose noise must not restart it) [m], range [0.0, 1.0]
    pose_timeout: 0.3  # pose older than this: stop (mode stopped) [s], range [0.01, 10.0]
    obstacles_timeout: 1.0  # obstacles older than this: stop (mode stopped) [s], range [0.01, 60.0]
    frame_id: "world"  # fixed frame of pose, obstacles and goal, read-only
    rate: 20.0  # selection rate [Hz], range [1.0, 200.0], read-only
    heartbeat_period: 1.0  # nav/mode is re-published at least this often [s], range [0.05, 60.0]
