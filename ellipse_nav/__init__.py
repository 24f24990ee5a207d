"""Reactive elliptic limit-cycle navigation for the K-Team Khepera III.

The method is Adouane, Benzerrouk and Martinet, "Mobile Robot Navigation in
Cluttered Environment using Reactive Elliptic Trajectories", 18th IFAC World
Congress, 2011 (hal-01714859). ``ellipse_nav.core`` is the algorithm as a
pure numpy library; the other modules are the ROS 2 nodes around it.
"""

__version__ = '0.1.0'
