"""ament_python package and plain pip package in one."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'gear_dyn_ros'

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/config', glob('config/*.yaml')),
        ('share/' + PACKAGE + '/launch', glob('launch/*.launch.py')),
    ],
    python_requires='>=3.10',
    install_requires=['numpy', 'scipy', 'numba', 'matplotlib', 'pyyaml', 'mcap'],
    zip_safe=False,
    maintainer='gear_dyn_ros maintainers',
    maintainer_email='maintainers@gear-dyn-ros.invalid',
    description='Nonlinear dynamics of a spiral bevel gear pair with backlash, for ROS 2',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'gear-dyn = gear_dyn_ros.app.cli:entry',
            'sim_node = gear_dyn_ros.ros.sim_node:main',
            'ramp_demo = gear_dyn_ros.ros.ramp_demo:main',
            'sweep_commander = gear_dyn_ros.ros.sweep_commander:main',
        ],
    },
)
