# One long thin wall across the straight path (the paper's Figs 2 and 8):
# an ellipse of influence hugs it, a circle of influence forces a long detour.
# The wall is shifted 0.1 m to +y so the short way round is unambiguous.
name: wall
arena: [0.0, 3.0, -1.25, 1.25]
robot: {x: 0.3, y: 0.0, theta: 0.0, radius: 0.065}
target: {x: 2.7, y: 0.0, radius: 0.05}
obstacles:
  - {x: 1.5, y: 0.1, A: 0.6, B: 0.04, omega: 1.5708}
