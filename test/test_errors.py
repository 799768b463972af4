"""
The exceptions: one base class, domain errors where the problem is found, exit statuses in the CLI.

* Every exception class of the package derives from ``TeamControlError`` (found by
  walking the source, not from a list).
* The numerics never raise the command line's ``BadInput``: they raise what the problem
  is (``ScenarioConflict``, ``IllPosedError``, ``TubeInfeasible``, ``TubeBlocked``).
* ``team_control.cli.main`` turns each exception into the exit status of
  docs/interface.md, "Exit status", with one line on stderr.
"""

from __future__ import annotations

import ast
import builtins
import inspect
from pathlib import Path

import pytest
from team_control import cli
from team_control import errors
from team_control.errors import (BadInput, FlightBagError, IdentifyError, IllPosedError,
                                 InputError, NoSolution, PlanMessageError, ScenarioConflict,
                                 ScenarioError, TeamControlError, TubeBlocked, TubeInfeasible)

PACKAGE = Path(cli.__file__).parent


def _classes() -> dict[str, list[str]]:
    """Return every class of the package that names a base: class name → its bases' names."""
    found = {}
    for path in sorted(PACKAGE.rglob('*.py')):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ClassDef):
                found[f'{path.relative_to(PACKAGE)}:{node.name}'] = [
                    base.id if isinstance(base, ast.Name) else ast.unparse(base)
                    for base in node.bases]
    return found


def test_every_exception_of_the_package_is_a_team_control_error():
    """Check every class deriving from a built-in exception is one of errors.py's tree."""
    builtin = {name for name, value in vars(builtins).items()
               if inspect.isclass(value) and issubclass(value, BaseException)}
    classes = _classes()
    ours = {key.split(':')[1] for key in classes if key.startswith('errors.py:')}
    exceptions = {key: bases for key, bases in classes.items()
                  if set(bases) & (builtin | ours)}
    assert len(exceptions) >= 15, exceptions      # errors.py's and node_main's NodeExit
    for key, bases in exceptions.items():
        name = key.split(':')[1]
        if name == 'TeamControlError':
            assert bases == ['Exception']
            continue
        # a class derives from the base directly or through errors.py's tree
        assert set(bases) & ours, f'{key} derives from {bases}, not from TeamControlError'
    for name in ours:
        assert issubclass(getattr(errors, name), TeamControlError), name


def test_the_numerics_raise_domain_errors_not_the_command_lines():
    """Check no module of numerics/ imports BadInput (the CLI's) or the command line."""
    offenders = []
    for path in sorted((PACKAGE / 'numerics').rglob('*.py')):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module in (
                    'team_control.errors', 'team_control.cli'):
                names = {alias.name for alias in node.names}
                if node.module == 'team_control.cli' or 'BadInput' in names:
                    offenders.append(f'{path.name}: from {node.module} import {names}')
    assert offenders == []


def test_the_two_families():
    """Check what the CLI maps to 2 is an InputError and what it maps to 3 a NoSolution."""
    for cls in (BadInput, ScenarioError, ScenarioConflict, FlightBagError, IdentifyError):
        assert issubclass(cls, InputError) and not issubclass(cls, NoSolution), cls
    for cls in (IllPosedError, TubeInfeasible, TubeBlocked):
        assert issubclass(cls, NoSolution) and not issubclass(cls, InputError), cls
    # TubeInfeasible and TubeBlocked are not Riccati escapes
    assert not issubclass(TubeInfeasible, IllPosedError)
    assert not issubclass(TubeBlocked, IllPosedError)
    assert issubclass(PlanMessageError, ValueError)


CASES = [
    (BadInput('--window: -1 s is not positive'), 2, 'team-control: error: --window'),
    (ScenarioError('horizon.steps', 'expected an integer'), 2,
     'team-control: error: s.yaml: horizon.steps: expected an integer'),
    (ScenarioConflict('method: euler does not model dynamics'), 2,
     'team-control: error: method: euler'),
    (FlightBagError('bag: not a flight'), 2, 'team-control: error: bag: not a flight'),
    (IdentifyError('uav1: no commands'), 2, 'team-control: error: uav1: no commands'),
    (IllPosedError(0.5), 3, 'team-control: s.yaml: ill-posed: the team gains Riccati'),
    (TubeInfeasible('Infeasible_Problem_Detected', 'target set M_sigma (15)', 0.3, 1.0, 12,
                    0.5), 3, 'team-control: s.yaml: ellipsoid: mode constrained: no tube found'),
    (TubeBlocked('obstacles[0]', 'closes the way'), 3,
     'team-control: s.yaml: ellipsoid: mode constrained: no tube exists: obstacles[0]'),
    (PlanMessageError('bad layout'), 1, 'team-control: error: PlanMessageError: bad layout'),
    (RuntimeError('boom'), 1, 'team-control: error: RuntimeError: boom'),
]


@pytest.mark.parametrize('error, status, line', CASES,
                         ids=[type(case[0]).__name__ for case in CASES])
def test_the_command_line_maps_each_error_to_its_exit_status(monkeypatch, capsys, error,
                                                             status, line):
    """Check ``main`` returns the documented status and says one line (the error's)."""
    def fails(args: object) -> int:
        raise error

    monkeypatch.setattr(cli, 'cmd_plan', fails)
    assert cli.main(['plan', 's.yaml']) == status
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and err.startswith(line), err
