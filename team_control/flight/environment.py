"""
Where the executables are and the environment the flight's processes get.

The executables are the ones ``ros2 run team_control <exe>`` starts
(``<prefix of team_control in AMENT_PREFIX_PATH>/lib/team_control/<exe>``). The children
get the parent's environment plus ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and a free
``ROS_DOMAIN_ID`` (reserved with domain_coordinator for as long as the flight runs)
unless the environment sets them, ``AMENT_PREFIX_PATH`` including ``sys.prefix``,
``ROS_LOG_DIR=DIR/logs/ros`` (unless set), the default console log format, and the
package's Fast DDS profile (``share/team_control/config/fastdds.xml``: reliable writers send
a heartbeat every 100 ms instead of 3 s, so that a plan message a late reader lost a
fragment of is repaired at once) unless the environment names a profile file.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path
import sys
from typing import Any

from team_control.errors import FlightFailed
from team_control.flight.processes import LOG_FORMAT

PROFILE_VARIABLES = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')
"""The environment variables by which Fast DDS 2.x (and 3.x) finds a default XML profile."""

EXECUTABLES = ('flight_recorder', 'ellipsoid_planner', 'uav_controller', 'kinematic_simulator')


def executable_dir() -> Path:
    """Return ``<prefix>/lib/team_control``, resolved as ``ros2 run`` does, or fail in one line."""
    from ament_index_python.packages import get_package_prefix, PackageNotFoundError

    hint = ('build the package with colcon (scripts/setup-env does it) and put '
            'install/team_control on AMENT_PREFIX_PATH (source .venv/team_control.env or '
            'install/setup.bash)')
    try:
        prefix = Path(get_package_prefix('team_control'))
    except (PackageNotFoundError, ValueError, OSError):  # OSError: AMENT_PREFIX_PATH unset
        raise FlightFailed(f'the team_control executables are not installed: {hint}') from None
    lib = prefix / 'lib' / 'team_control'
    missing = [exe for exe in EXECUTABLES if not os.access(lib / exe, os.X_OK)]
    if missing:
        raise FlightFailed(f'{lib} has no executable {", ".join(missing)}: {hint}')
    return lib


def child_environment(domain_id: int | None, log_dir: Path) -> dict[str, str]:
    """Return the children's environment (see the module docstring)."""
    env = dict(os.environ)
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    if domain_id is not None:
        env['ROS_DOMAIN_ID'] = str(domain_id)
    prefixes = [p for p in env.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    if sys.prefix not in prefixes:
        prefixes.append(sys.prefix)
    env['AMENT_PREFIX_PATH'] = os.pathsep.join(prefixes)
    env.setdefault('ROS_LOG_DIR', str(log_dir / 'ros'))
    env['RCUTILS_CONSOLE_OUTPUT_FORMAT'] = LOG_FORMAT
    env['RCUTILS_COLORIZED_OUTPUT'] = '0'
    env['RCUTILS_LOGGING_BUFFERED_STREAM'] = '1'
    env['PYTHONUNBUFFERED'] = '1'
    profile = fastdds_profile()
    if profile is not None and not any(env.get(name) for name in PROFILE_VARIABLES):
        env[PROFILE_VARIABLES[0]] = str(profile)
    return env


def fastdds_profile() -> Path | None:
    """Return the installed ``share/team_control/config/fastdds.xml``, or None."""
    from ament_index_python.packages import get_package_share_directory, PackageNotFoundError

    try:
        path = Path(get_package_share_directory('team_control')) / 'config' / 'fastdds.xml'
    except (PackageNotFoundError, ValueError, OSError):
        return None
    return path if path.is_file() else None


@contextlib.contextmanager
def free_domain() -> Any:
    """Yield a ROS domain id no other process of this machine uses, reserved meanwhile."""
    try:
        from domain_coordinator import domain_id
    except ImportError:
        yield 1 + os.getpid() % 100
        return
    with domain_id() as reserved:
        yield reserved


@contextlib.contextmanager
def reserved_domain() -> Any:
    """Yield the user's ROS_DOMAIN_ID (None: keep it) or a free one, reserved meanwhile."""
    if os.environ.get('ROS_DOMAIN_ID', '').strip():
        yield None
        return
    with free_domain() as reserved:
        yield reserved
