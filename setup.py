"""Build script for the ellipse_nav ament_python package.

Works both as a colcon/ament_python package (``colcon build`` installs the
executables in ``lib/ellipse_nav`` where ``ros2 run`` finds them, see
setup.cfg) and as a plain ``pip install`` into a virtual environment with the
ROS 2 Jazzy wheels from PyPI (executables then land in the venv's ``bin``).
"""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'ellipse_nav'

EXECUTABLES = {
    'khepera_bridge': 'ellipse_nav.khepera_bridge:main',
    'fake_khepera': 'ellipse_nav.fake_khepera:main',
    'camera_pose_adapter': 'ellipse_nav.camera_pose_adapter:main',
    'ellipse_estimator': 'ellipse_nav.ellipse_estimator:main',
    'action_selector': 'ellipse_nav.action_selector:main',
    'navigation_controller': 'ellipse_nav.navigation_controller:main',
    'bringup': 'ellipse_nav.bringup:main',
    'benchmark': 'ellipse_nav.benchmark.cli:main',
    'simulate': 'ellipse_nav.simulate:main',
}

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/config', glob('config/*.yaml')),
        ('share/' + PACKAGE + '/config/worlds', glob('config/worlds/*.yaml')),
    ],
    python_requires='>=3.10',
    # numpy, pyserial and PyYAML come from the ROS install on the robot PC
    # (python3-numpy, python3-serial, python3-yaml) and from PyPI in a venv.
    # rclpy and the message packages are not listed: on the robot PC they are
    # not pip packages; in a venv the README installs the ros-jazzy-* wheels.
    install_requires=['setuptools', 'numpy', 'pyserial', 'PyYAML'],
    extras_require={
        # matplotlib: trajectory, Lyapunov and benchmark plots (PNG).
        'plot': ['matplotlib'],
        # hypothesis: property tests of the geometry and fuzzing of the codec.
        # colcon-*/ament-package: the test that proves the colcon layout.
        'test': [
            'pytest', 'hypothesis', 'matplotlib',
            'colcon-core', 'colcon-ros', 'ros-jazzy-ament-package',
        ],
    },
    zip_safe=True,
    maintainer='ellipse_nav maintainers',
    maintainer_email='ellipse-nav@example.org',
    description='Reactive elliptic limit-cycle navigation for the Khepera III',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [f'{name} = {target}' for name, target in EXECUTABLES.items()],
    },
)
