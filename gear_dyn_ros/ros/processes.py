"""
Start this package's nodes as separate processes, the way ``ros2 run`` finds them.

ROS-free helpers (no rclpy import) shared by the demo driver, the benchmarks and the tests.
"""

import os
from pathlib import Path
import signal
import subprocess

PACKAGE = 'gear_dyn_ros'


def ros2_run_resolve(package, executable, ament_prefix_path):
    """
    Find an executable the way ``ros2 run`` (ros2cli, Jazzy) does.

    The first prefix in AMENT_PREFIX_PATH with the package's ament index marker; below its
    ``lib/<package>`` (dot-folders skipped) exactly one executable file named as asked.
    """
    for prefix in ament_prefix_path.split(os.pathsep):
        marker = Path(prefix) / 'share' / 'ament_index' / 'resource_index' / 'packages'
        if (marker / package).is_file():
            break
    else:
        raise LookupError(f'Package {package!r} not found')
    hits = []
    for dirpath, dirnames, filenames in os.walk(Path(prefix) / 'lib' / package):
        dirnames[:] = [d for d in dirnames if not d.startswith('.')]
        for f in filenames:
            path = Path(dirpath) / f
            if f == executable and os.access(path, os.X_OK):
                hits.append(path)
    if len(hits) != 1:
        raise LookupError(f'{len(hits)} executables named {executable!r} in {prefix}')
    return hits[0]


def ros_env(prefix, extra=None):
    """
    Environment of a child ROS process, as after sourcing the workspace's setup script.

    Localhost-only DDS and this test run's domain; the install prefix first on
    AMENT_PREFIX_PATH and its site-packages first on PYTHONPATH.
    """
    env = dict(os.environ)
    site = sorted(Path(prefix).glob('lib/python3*/site-packages'))
    env['PYTHONPATH'] = os.pathsep.join([str(p) for p in site]
                                        + [env.get('PYTHONPATH', '')]).rstrip(os.pathsep)
    env.update({'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
                'AMENT_PREFIX_PATH': os.pathsep.join([str(prefix),
                                                      env.get('AMENT_PREFIX_PATH', '')]),
                'HOME': env.get('HOME', str(Path.cwd())), 'PYTHONUNBUFFERED': '1'})
    env.pop('RMW_IMPLEMENTATION', None)
    env.update(extra or {})
    return env


class NodeProcess:
    """A node started as a separate process through its colcon-installed executable."""

    def __init__(self, prefix, executable, params=(), params_file=True, log_path=None):
        exe = ros2_run_resolve(PACKAGE, executable, str(prefix))
        args = [str(exe), '--ros-args']
        if params_file:
            args += ['--params-file', str(prefix / 'share' / PACKAGE / 'config'
                                          / 'sim_node.yaml')]
        for p in params:
            args += ['-p', p]
        self.log_path = log_path
        self._log = open(log_path, 'w') if log_path else subprocess.DEVNULL
        self.proc = subprocess.Popen(args, env=ros_env(prefix), stdout=self._log,
                                     stderr=subprocess.STDOUT)

    def log(self):
        return Path(self.log_path).read_text() if self.log_path else ''

    def alive(self):
        return self.proc.poll() is None

    def stop(self, sig=signal.SIGINT, timeout=20):
        """Send ``sig`` and wait; returns the exit status."""
        if self.alive():
            self.proc.send_signal(sig)
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            return self.proc.wait(timeout)
        finally:
            if self._log is not subprocess.DEVNULL:
                self._log.close()
