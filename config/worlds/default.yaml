# A cluttered 3 m x 3 m room for a Khepera III (R_R = 0.065 m): 13 obstacles
# of mixed elongation (boxes, chair legs, short wall pieces). The robot starts
# in one corner, the target is in the opposite one; the straight line between
# them is blocked several times.
name: default-room
arena: [0.0, 3.0, 0.0, 3.0]
robot: {x: 0.3, y: 0.3, theta: 0.785, radius: 0.065}
target: {x: 2.7, y: 2.7, radius: 0.05}
obstacles:
  - {x: 0.90, y: 0.70, A: 0.20, B: 0.08, omega: 0.3}
  - {x: 1.60, y: 0.40, A: 0.15, B: 0.15, omega: 0.0}
  - {x: 0.55, y: 1.45, A: 0.25, B: 0.06, omega: 1.2}
  - {x: 1.20, y: 1.30, A: 0.18, B: 0.12, omega: -0.5}
  - {x: 2.30, y: 0.85, A: 0.22, B: 0.10, omega: 0.9}
  - {x: 1.95, y: 1.65, A: 0.30, B: 0.05, omega: 2.4}
  - {x: 0.85, y: 2.35, A: 0.20, B: 0.10, omega: 0.0}
  - {x: 1.35, y: 2.15, A: 0.12, B: 0.12, omega: 0.0}
  - {x: 2.60, y: 1.70, A: 0.15, B: 0.08, omega: 1.57}
  - {x: 2.20, y: 2.35, A: 0.18, B: 0.07, omega: 0.6}
  - {x: 1.65, y: 2.75, A: 0.20, B: 0.06, omega: 0.1}
  - {x: 2.65, y: 0.30, A: 0.12, B: 0.10, omega: 0.0}
  - {x: 0.35, y: 2.60, A: 0.15, B: 0.15, omega: 0.0}
