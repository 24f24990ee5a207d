# A 3 m x 3 m room with two static and three slowly moving obstacles
# (vx, vy in m/s, well below the robot's 0.2 m/s); moving obstacles bounce
# off the arena walls in the simulator. The navigator sees only where they
# are, not how they move. The lanes of the moving obstacles never cross a
# static one, so no gap closes on the robot between a static and a moving
# obstacle.
name: moving
arena: [0.0, 3.0, 0.0, 3.0]
robot: {x: 0.3, y: 1.5, theta: 0.0, radius: 0.065}
target: {x: 2.7, y: 1.5, radius: 0.05}
obstacles:
  - {x: 1.00, y: 1.45, A: 0.20, B: 0.10, omega: 1.2}
  - {x: 2.00, y: 2.40, A: 0.25, B: 0.06, omega: 1.9}
  - {x: 1.50, y: 0.80, A: 0.15, B: 0.10, omega: 0.0, vx: 0.0, vy: 0.04}
  - {x: 2.30, y: 0.60, A: 0.12, B: 0.12, omega: 0.0, vx: 0.0, vy: 0.03}
  - {x: 0.70, y: 0.35, A: 0.15, B: 0.06, omega: 0.0, vx: 0.05, vy: 0.0}
