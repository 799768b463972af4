"""The numerics never import rclpy; the offline command line does not need ROS."""

import pkgutil
import subprocess
import sys

import team_control.numerics


def test_numerics_and_offline_cli_do_not_import_rclpy():
    """Import every numerics module and the offline CLI path; rclpy must stay unloaded."""
    modules = [f'team_control.numerics.{m.name}'
               for m in pkgutil.iter_modules(team_control.numerics.__path__)]
    modules += ['team_control.cli', 'team_control.scenario_loader', 'team_control.run_dir',
                'team_control.bag',
                'team_control.figures', 'team_control.trajectory_csv', 'team_control.plan_file']
    code = ('import sys\n' + ''.join(f'import {m}\n' for m in modules)
            + "print(sorted(k for k in sys.modules if k.split('.')[0] in "
              "('rclpy', 'rosidl_runtime_py', 'std_msgs', 'geometry_msgs')))")
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert len(modules) > 15
    assert out == '[]', out
