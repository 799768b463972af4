"""
Each folder has one job, and the imports say so (README "Layout").

| package  | may import (of team_control)                     | never                   |
|----------|--------------------------------------------------|-------------------------|
| numerics | numerics, scenario, errors                       | rclpy, contract, ros, … |
| contract | contract, numerics, scenario, errors             | rclpy, ros, records, …  |
| records  | records, contract, numerics, scenario(_loader), … | rclpy, ros, flight      |
| control  | control, contract, numerics, scenario, errors     | rclpy, ros, records, …  |
| rig      | rig, contract, numerics, scenario, errors         | rclpy, ros, records, …  |
| ros      | ros, control, rig, contract, numerics, scenario(_loader), … | records, flight |
| flight   | flight, records, contract, ros.topics, …         | the node modules of ros |
| sweep    | sweep, cli, flight.environment, numerics, …      | rclpy, ros, records     |

Every module of ``ros`` imports rclpy or a ROS message package (it is the ROS side);
no module outside ``ros`` and ``flight`` loads rclpy (checked by importing them).
"""

from __future__ import annotations

import ast
from pathlib import Path
import pkgutil
import shutil
import subprocess
import sys

import pytest
from support.imports import circles, import_edges, private_imports, upward
from support.layout import listed_modules
import team_control

PACKAGE = Path(team_control.__file__).parent
ROS_MESSAGES = ('rclpy', 'builtin_interfaces', 'std_msgs', 'geometry_msgs', 'std_srvs',
                'diagnostic_msgs', 'visualization_msgs', 'rosgraph_msgs', 'rcl_interfaces')
TOP = {'scenario', 'scenario_loader', 'errors', 'cli', 'testing'}

ALLOWED = {
    'numerics': {'numerics', 'scenario', 'errors'},
    'contract': {'contract', 'numerics', 'scenario', 'errors'},
    'records': {'records', 'contract', 'numerics', 'scenario', 'scenario_loader', 'errors'},
    'control': {'control', 'contract', 'numerics', 'scenario', 'errors'},
    'rig': {'rig', 'contract', 'numerics', 'scenario', 'errors'},
    'ros': {'ros', 'control', 'rig', 'contract', 'numerics', 'scenario', 'scenario_loader',
            'errors'},
    'flight': {'flight', 'records', 'contract', 'numerics', 'scenario', 'scenario_loader',
               'errors', 'ros.topics'},
    # a run is the command line's simulate (in the worker) or fly (a child process)
    'sweep': {'sweep', 'cli', 'flight.environment', 'numerics', 'scenario', 'scenario_loader',
              'errors'},
}


def modules() -> dict[str, Path]:
    """Return every module of the package: dotted name below team_control → file."""
    out = {}
    for path in PACKAGE.rglob('*.py'):
        parts = path.relative_to(PACKAGE).with_suffix('').parts
        out['.'.join(p for p in parts if p != '__init__') or '__init__'] = path
    return out


def imports(path: Path) -> tuple[set[str], set[str]]:
    """
    Return (team_control modules, other top-level packages) that ``path`` imports.

    ``from team_control.x import y`` counts as x.y (y a module or a name of x); the
    package's own ``__version__`` is everybody's.
    """
    ours, others = set(), set()
    for node in ast.walk(ast.parse(path.read_text())):
        names = []
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [f'{node.module}.{alias.name}' for alias in node.names]
        for name in names:
            if name.startswith('team_control.'):
                if name != 'team_control.__version__':
                    ours.add(name[len('team_control.'):])
            elif name != 'team_control':
                others.add(name.split('.')[0])
    return ours, others


def allowed(package: str, target: str) -> bool:
    """Return whether a module of ``package`` may import team_control.``target``."""
    for rule in ALLOWED[package]:
        if target == rule or target.startswith(rule + '.'):
            return True
    return False


@pytest.mark.parametrize('package', sorted(ALLOWED))
def test_each_package_imports_only_what_its_job_allows(package):
    """The table of the module docstring, on every import statement (also inside functions)."""
    found = [(name, path) for name, path in modules().items()
             if name == package or name.startswith(package + '.')]
    assert found, package
    wrong = []
    for name, path in found:
        ours, others = imports(path)
        wrong += [f'{name} imports team_control.{target}' for target in sorted(ours)
                  if not allowed(package, target)]
        if package in ('numerics', 'contract', 'control', 'rig', 'records', 'sweep'):
            wrong += [f'{name} imports {other}' for other in sorted(others & set(ROS_MESSAGES))]
    assert not wrong, '\n'.join(wrong)


def test_the_flight_outputs_do_not_import_the_flight_launcher():
    """flight.outputs reads the bag fly recorded without importing flight.fly (no cycle)."""
    ours, _ = imports(modules()['flight.outputs'])
    assert not {name for name in ours if name == 'flight.fly' or name.startswith('flight.fly.')}


def test_the_run_directory_names_are_defined_once():
    """The name of a run's bag (``BAG``) is assigned in records.run_dir and nowhere else."""
    where = []
    for name, path in modules().items():
        for node in ast.walk(ast.parse(path.read_text())):
            targets = (node.targets if isinstance(node, ast.Assign)
                       else [node.target] if isinstance(node, ast.AnnAssign) else [])
            if any(isinstance(t, ast.Name) and t.id == 'BAG' for t in targets):
                where.append(name)
    assert where == ['records.run_dir'], where


def test_ros_holds_only_the_ros_side():
    """Every module of ros/ imports rclpy or a ROS message package."""
    plain = [name for name, path in modules().items()
             if name.startswith('ros.') and not (imports(path)[1] & set(ROS_MESSAGES))]
    assert plain == [], f'rclpy-free modules in ros/: {plain} (they belong in contract/)'


def test_every_exception_the_cli_maps_lives_in_errors():
    """No module but errors.py defines an Exception subclass the command line maps."""
    mapped = {'TeamControlError', 'InputError', 'NoSolution', 'BadInput', 'ScenarioError',
              'ScenarioConflict', 'IllPosedError', 'TubeInfeasible', 'TubeBlocked',
              'FlightBagError', 'IdentifyError', 'PlanMessageError', 'FlightFailed',
              'Interrupted'}
    defined = {}
    for name, path in modules().items():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ClassDef) and node.name in mapped:
                defined.setdefault(node.name, []).append(name)
    assert defined == {cls: ['errors'] for cls in mapped}


def test_numerics_contract_control_rig_records_sweep_and_offline_cli_do_not_import_rclpy():
    """Import them all in a fresh interpreter; rclpy and the message packages stay unloaded."""
    names = [f'team_control.{name}' for name in modules()
             if name.split('.')[0] in ('numerics', 'contract', 'control', 'rig', 'records',
                                       'sweep')
             or name in ('cli', 'scenario_loader')]
    code = ('import sys\n' + ''.join(f'import {m}\n' for m in names)
            + f'print(sorted(k for k in sys.modules if k.split(".")[0] in {ROS_MESSAGES!r}))')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert len(names) > 25
    assert out == '[]', out


def test_the_per_step_nodes_start_without_scipy():
    """
    The controllers (one or many per process), the simulator and the recorder load no scipy.

    scipy (~0.3–0.5 s of imports here) is the planner's: a node that only applies gains,
    integrates held commands or writes a bag imports it where a rare path needs it (the
    filter's conic fallback, a wind field's ODE, the k-d tree of a large team's watch).
    Sixteen controller processes start ~5 CPU-seconds sooner without it.
    """
    code = ('import sys\n'
            'import team_control.ros.controller_node, team_control.ros.controller_group\n'
            'import team_control.ros.simulator_node, team_control.ros.recorder_node\n'
            'print(sorted(k for k in sys.modules if k.split(".")[0] == "scipy")[:5])')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == '[]', out


def test_the_package_list_of_setup_finds_every_folder():
    """setup.py packages every folder with modules (a moved module must still install)."""
    found = {m.name for m in pkgutil.walk_packages([str(PACKAGE)], prefix='')
             if m.ispkg}
    assert {'numerics', 'contract', 'control', 'rig', 'records', 'ros', 'flight',
            'sweep'} <= found
    assert TOP <= {name for name in modules() if '.' not in name}


def test_the_readme_layout_matches_the_tree():
    """Every module of the package is named in README "Layout", and every name there exists."""
    listed, _ = listed_modules(PACKAGE.parent / 'README.md')
    tree = {str(path.relative_to(PACKAGE)) for path in PACKAGE.rglob('*.py')
            if path.name != '__init__.py'}
    assert sorted(tree - listed) == [], 'modules missing from README "Layout"'
    assert sorted(listed - tree) == [], 'README "Layout" names modules that do not exist'


# --------------------------------------------------------------------------- numerics' layers

def numerics_layers() -> list[str]:
    """Return the sub-packages of numerics in README "Layout"'s order (the lowest first)."""
    _, folders = listed_modules(PACKAGE.parent / 'README.md')
    return [f.split('/')[1] for f in folders if f.startswith('numerics/') and f.count('/') == 2]


def check_numerics(root: Path) -> list[str]:
    """Return what is wrong with the numerics under ``root``: arrows up, circles, privates."""
    edges = import_edges(root)
    wrong = [f'upward: {arrow}' for arrow in upward(edges, numerics_layers())]
    wrong += [f'circle: {" <-> ".join(circle)}' for circle in circles(edges)]
    return wrong + [f'private: {line}' for line in private_imports(root)]


def test_the_numerics_layers_are_its_sub_packages_in_the_readme_order():
    """README lists every sub-package of numerics once, in the order the imports obey."""
    layers = numerics_layers()
    found = sorted(p.parent.name for p in (PACKAGE / 'numerics').glob('*/__init__.py'))
    assert sorted(layers) == found
    assert layers[0] == 'core' and len(set(layers)) == len(layers)


def test_no_numerics_import_runs_up_or_round_and_none_takes_a_private_name():
    """
    Each module imports only its own layer or lower ones, with no circle, and no ``_name``.

    Computed from every import statement of the source (inside functions and under
    TYPE_CHECKING too): a module of numerics/tube may import numerics/core, geometry,
    world and tube, never lq, safety, evaluation or the top (plan, closed_loop, ...).
    """
    assert check_numerics(PACKAGE / 'numerics') == []


def test_no_module_of_the_package_is_in_an_import_circle():
    """The same circle check over the whole package (numerics, contract, control, ros, ...)."""
    assert circles(import_edges(PACKAGE)) == []
    assert private_imports(PACKAGE) == []


@pytest.mark.parametrize('plant', ['upward', 'circle', 'private'])
def test_the_layer_check_fails_on_a_planted_fault(tmp_path, plant):
    """A copy of numerics with one planted import: an arrow up, a circle, a private name."""
    root = tmp_path / 'numerics'
    shutil.copytree(PACKAGE / 'numerics', root, ignore=shutil.ignore_patterns('__pycache__'))
    assert check_numerics(root) == []
    if plant == 'upward':           # the tube layer reaching up to the safety layer
        (root / 'tube' / 'planted.py').write_text(
            'def f():\n    from team_control.numerics.safety.filter import SafetyFilter\n'
            '    return SafetyFilter\n')
        expected = 'upward: numerics.tube.planted -> numerics.safety.filter'
    elif plant == 'circle':         # two modules of one layer, each importing the other
        (root / 'geometry' / 'planted_a.py').write_text(
            'from team_control.numerics.geometry import planted_b\n')
        (root / 'geometry' / 'planted_b.py').write_text(
            'from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n'
            '    from team_control.numerics.geometry.planted_a import X\n')
        expected = 'circle: numerics.geometry.planted_a <-> numerics.geometry.planted_b'
    else:
        (root / 'core' / 'planted.py').write_text(
            'from team_control.numerics.core.quadrature import _private\n')
        expected = ('private: numerics.core.planted imports '
                    'team_control.numerics.core.quadrature._private')
    assert check_numerics(root) == [expected]
