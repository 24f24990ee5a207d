# A U-shaped trap of three elongated ellipses, open towards the robot, with
# the target behind its closed end: the classic local minimum of potential
# fields. The way out is around either arm.
name: u_trap
arena: [0.0, 3.2, 0.0, 3.0]
robot: {x: 0.4, y: 1.5, theta: 0.0, radius: 0.065}
target: {x: 2.7, y: 1.5, radius: 0.05}
obstacles:
  - {x: 1.80, y: 1.50, A: 0.50, B: 0.04, omega: 1.5708}   # closed end (back wall)
  - {x: 1.45, y: 1.96, A: 0.38, B: 0.04, omega: 0.0}      # upper arm
  - {x: 1.45, y: 1.04, A: 0.38, B: 0.04, omega: 0.0}      # lower arm
