"""Pure numpy/stdlib navigation core: no ROS, no logging, no printing.

Geometry, ellipse fitting, limit cycles, controllers, action selection,
kinematics and simulation. Everything is vectorised over leading batch axes;
see docs/design.md for the shapes and conventions.
"""
