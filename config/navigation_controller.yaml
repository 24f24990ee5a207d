# navigation_controller: Algorithm 2 and the control laws -> cmd_vel. Every gain can be changed live.
# Defaults equal the code (test/test_nodes_config.py checks it).
navigation_controller:
  ros__parameters:
    mu: 3.0  # limit-cycle convergence rate mu (eqs 6-7) [1/s], range [0.001, 100.0]
    margin: 0.08  # Margin of the ellipse of influence (A_lc = A + R_R + Margin): perception, latency and motor-lag tolerance of the camera/odometry graph [m], range [0.0, 1.0]
    xi: 0.01  # xi: orbit shrink/grow in the attractive/repulsive phase (Algorithm 2), must be < margin + robot_radius [m], range [0.0, 1.0]
    k_att: 1.0  # attraction gain K (eq 4) [1/s], range [0.001, 100.0]
    kp: 5.0  # orientation gain Kp (eq 12) [1/s], range [0.001, 100.0]
    l1: 0.04  # abscissa l1 of the controlled point P_t (eq 3), <= target_radius [m], range [0.0001, 1.0]
    v_nominal: 0.2  # nominal forward speed (constant in avoidance), <= max_wheel_speed [m/s], range [0.001, 1.0]
    robot_radius: 0.065  # R_R, radius of the robot enclosing circle [m], range [0.001, 1.0]
    target_radius: 0.05  # R_T, radius of the target circle [m], range [0.001, 10.0]
    max_wheel_speed: 0.298  # largest wheel ground speed (Khepera III regulated limit 0.298) [m/s], range [0.001, 1.0]
    wheel_base: 0.0885  # axle length between the wheels [m], range [0.01, 1.0]
    switch_direction: true  # R1: remember the avoidance direction per obstacle and keep the sense of rotation when switching (false: the paper)
    merge_conflicts: true  # R2: avoid an obstacle together with the neighbours that leave less than 2 (R_R + Margin) (false: the paper)
    merge_max_axis: 1.0  # obstacles with a longer semi-major axis are walls: never merged (R2) and followed towards their middle (R4) [m], range [0.001, 100.0]
    handover: true  # R3: an obstacle closer than handover_distance competes in Algorithm 1 even if unconstrained (false: the paper)
    handover_distance: 0.115  # R3 distance, <= robot_radius + margin with handover on [m], range [0.001, 1.0]
    wall_direction: true  # R4: round a wall, run towards its middle (false: the paper)
    true_clearance: true  # R5: the orbit keeps a true distance R_R + Margin from the obstacle (false: the paper's grown semi-axes)
    conflict_direction: false  # R6: keep the rotation sense between two obstacles with an impassable gap (measured worse; off)
    slow_turns: true  # R7: in avoidance v = v_nominal max(cos theta_e, slow_turn_floor) (false: constant v, the paper)
    slow_turn_floor: 0.3  # R7 smallest speed fraction, range [0.01, 1.0]
    wall_side: false  # R8: round an obstacle jammed against a wall on the free side (measured worse; off)
    guard: true  # R9: speed barrier, close on no obstacle faster than guard_rate (clearance - guard_clearance)
    guard_clearance: 0.03  # R9 smallest clearance of the robot disc to a perceived obstacle [m], range [0.001, 0.5]
    guard_rate: 2.0  # R9 barrier rate (larger: later braking), <= control_rate and, with range_guard, <= 1 / range_timeout [1/s], range [0.01, 100.0]
    escape: true  # R10: reverse the orbit direction when the R9 barrier has held the robot for escape_time (false: never)
    escape_time: 1.0  # R10 holding time before the reversal, and how long the avoided obstacle is then kept [s], range [0.05, 60.0]
    escape_scale: 0.25  # R10: held when the barrier lets through less than this fraction of the commanded speed, range [0.01, 1.0]
    range_guard: true  # R11 (with guard): the R9 barrier on the raw ir/* ranges too (an obstacle the estimator misplaces or has not fitted still stops the robot)
    path_direction: true  # R13 (with replan): on an R12 plan, orbit the avoided obstacle in the sense that follows the plan (false: the sense chosen as without a plan)
    path_direction_hysteresis: 1.0  # R13: replace the sense in use only when the other leads closer to the plan by more than this (difference of the cosines of their angles to the plan's way; 2: never), range [0.0, 2.0]
    close_target: true  # R14: with the target within robot_radius + margin of an obstacle, go straight to it once that way keeps guard_clearance + 1 cm from such obstacles (false: the paper; the orbit keeps the robot out of reach of such a target)
    replan: true  # R12: plan a grid path on the obstacles after a stall and move the target along it (false: the reactive rules alone)
    replan_after: 2.0  # R12: time without progress before a plan [s], range [0.5, 600.0]
    replan_progress: 0.02  # R12: gain towards the goal that counts as progress [m], range [0.0, 1.0]
    replan_lookahead: 0.4  # R12: the target runs this far ahead along the path [m], range [0.05, 5.0]
    replan_pitch: 0.04  # R12: grid pitch of the plan [m], range [0.01, 0.5]
    replan_clearance: 0.05  # R12: clearance a path keeps beyond R_R [m], range [0.0, 1.0]
    replan_mid_clearance: 0.045  # R12: the clearance of the second try (guard_clearance with room for the perception noise), between replan_min_clearance and replan_clearance [m], range [0.0, 1.0]
    replan_min_clearance: 0.01  # R12: the clearance of the last try and near the robot, <= replan_mid_clearance [m], range [0.0, 1.0]
    replan_reuse: 30.0  # R12: a stall off the path reuses grid distances younger than this (0: always plan afresh) [s], range [0.0, 600.0]
    use_goal_parameters: true  # take the target from goal_x/goal_y until a goal message arrives (false: wait for a goal on the goal topic)
    goal_x: 2.7  # target centre x in frame_id [m], range [-1000.0, 1000.0]
    goal_y: 2.7  # target centre y in frame_id [m], range [-1000.0, 1000.0]
    reached_hysteresis: 0.02  # once reached, the robot stays "reached" until it is this far outside R_T (pose noise must not restart it) [m], range [0.0, 1.0]
    pose_timeout: 0.3  # pose older than this: stop (mode stopped) [s], range [0.01, 10.0]
    obstacles_timeout: 1.0  # obstacles older than this: stop (mode stopped) [s], range [0.01, 60.0]
    frame_id: "world"  # fixed frame of pose, obstacles and goal, read-only
    ir_sensors: ["back_left", "left_90", "left_45", "front_left", "front_right", "right_45", "right_90", "back_right", "back"]  # body IR sensors subscribed as ir/<name>, read-only
    ir_headings_deg: [128.0, 77.0, 43.0, 13.0, -13.0, -43.0, -77.0, -128.0, 180.0]  # heading of each sensor of ir_sensors in the robot frame [deg], read-only
    ir_mount_radius: 0.065  # sensor distance from the robot centre [m], range [0.0, 1.0]
    range_timeout: 0.3  # older IR ranges are ignored [s], range [0.01, 10.0]
    control_rate: 50.0  # control rate (a step also runs on every pose) [Hz], range [1.0, 500.0], read-only
    limit_cycle_period: 0.2  # nav/limit_cycle is re-published at most this often [s], range [0.0, 10.0]
