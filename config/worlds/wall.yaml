# One long thin wall (A = 0.6 m, B = 0.04 m) set obliquely across the
# straight path, as in the paper's Figs 2 and 8: its ellipse of influence
# hugs the wall, while its bounding circle (radius A + R_R + Margin) forces a
# much deeper detour. (For a wall exactly perpendicular to the path the
# circle's lowest point coincides with the wall's end, and the circle is no
# longer a handicap: the oblique wall is the case the paper argues about.)
name: wall
arena: [0.0, 3.0, -1.25, 1.25]
robot: {x: 0.3, y: 0.0, theta: 0.0, radius: 0.065}
target: {x: 2.7, y: 0.0, radius: 0.05}
obstacles:
  - {x: 1.5, y: 0.15, A: 0.6, B: 0.04, omega: 0.5}
