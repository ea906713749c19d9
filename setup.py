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
        ('share/' + PACKAGE + '/config', glob('config/*.yaml') + glob('config/*.xml')
         + glob('config/*.json')),
        ('share/' + PACKAGE + '/config/targets', glob('config/targets/*.yaml')),
        ('share/' + PACKAGE + '/launch', glob('launch/*.launch.py')),
    ],
    python_requires='>=3.10',
    # Everything but ROS itself (rclpy and the message packages come from a ROS 2 install or
    # the ros-jazzy-* wheels in requirements.txt): a pip-only install imports every non-ROS
    # module (test/test_packaging.py).
    install_requires=['numpy>=1.24', 'scipy>=1.10', 'numba>=0.59', 'matplotlib>=3.7',
                      'pyyaml>=6.0', 'mcap>=1.1', 'mcap-ros2-support>=0.5', 'zstandard',
                      'lz4', 'xarray>=2023.1', 'tqdm>=4.60', 'dask>=2023.1',
                      'distributed>=2023.1'],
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
