"""
The package's exceptions: one base class, two families the command line maps to exit statuses.

Every exception here is a :class:`TeamControlError`. The code that finds the problem
raises what the problem is (the numerics a :class:`ScenarioConflict` or a
:class:`NoSolution`, the loader a :class:`ScenarioError`, the bag reader a
:class:`FlightBagError`), never an exit status; ``team_control.cli.main`` alone turns them
into exit statuses (docs/interface.md, "Exit status"), and the planner process, which
has no command line of its own, uses the same families for its own exit status.

| exception | raised by | family | exit |
|---|---|---|---|
| BadInput | the command line: an unusable argument or file | InputError | 2 |
| ScenarioError | the loader: a scenario field that is invalid | InputError | 2 |
| ScenarioConflict | the numerics: a valid scenario they cannot do as asked | InputError | 2 |
| FlightBagError | the bag reader: not a readable team_control flight | InputError | 2 |
| IdentifyError | ``identify``: a member without commands, or too short a flight | InputError | 2 |
| IllPosedError | a Riccati escape (no optimal control) | NoSolution | 3 |
| TubeInfeasible | IPOPT finds no constrained tube | NoSolution | 3 |
| TubeBlocked | no constrained tube exists (proved before solving) | NoSolution | 3 |
| PlanMessageError | a plan message that breaks its layout (nodes: logged, dropped) | | 1 |
| FlightFailed | ``fly``: a process failed (its ``status``, 2 and 3 passed on) | | status |
| Interrupted | ``fly``: SIGINT/SIGTERM | | 128 + signal |
"""

from __future__ import annotations

import signal


class TeamControlError(Exception):
    """The base class of every exception team_control raises on purpose."""


class InputError(TeamControlError):
    """The input cannot be used as given (the command line: exit status 2, one line)."""


class NoSolution(TeamControlError):
    """The problem is well-formed but has no solution (the command line: exit status 3)."""


class BadInput(InputError):
    """An argument or input file of the command line is unusable, one line."""


class ScenarioConflict(InputError):
    """
    A valid scenario that the numerics cannot plan or fly as it asks, one line.

    The message starts with the field at fault (``planner_path: ...``, ``method: ...``,
    ``min_separation: ...``): a forced planner path the structure does not allow, the
    Euler method with dynamics, a tube whose shape leaves the positive definite cone, an
    obstacle over the start or the target set, a team that cannot be a team motion in its
    tube.
    """


class ScenarioError(InputError):
    """
    A scenario file is invalid: ``field`` says where, ``message`` what is wrong.

    ``str(error)`` is the single line ``f'{field}: {message}'``.
    """

    def __init__(self, field: str, message: str) -> None:
        """Record the field path and the (one-line) message."""
        self.field = field
        self.message = ' '.join(str(message).split())
        super().__init__(f'{self.field}: {self.message}')

    def __str__(self) -> str:
        """``<field>: <message>``, one line."""
        return f'{self.field}: {self.message}'


class IllPosedError(NoSolution):
    """
    The LQ problem has a conjugate point: the Riccati solution escapes at ``escape_time``.

    Because of the −κ term the running weight W(t) can be indefinite (docs/interface.md
    §1); then the Riccati solution may reach a conjugate point inside [t0, θ]. Such a
    scenario has no optimal control and is never flown: the planner raises this with the
    escape time in plan units.

    ``problem`` names which LQ escaped (``team gains`` or ``tube``).
    """

    def __init__(self, escape_time: float, problem: str = 'team gains', detail: str = '') -> None:
        """Record the escape time (plan units) and which problem escaped."""
        self.escape_time = float(escape_time)
        self.problem = problem
        self.detail = detail
        text = (f'ill-posed: the {problem} Riccati solution escapes at t = {self.escape_time:.6g} '
                '(conjugate point; the cost is unbounded below)')
        if detail:
            text += f'; {detail}'
        super().__init__(text)


class TubeInfeasible(NoSolution):
    """
    IPOPT found no constrained tube, one line.

    ``status`` is IPOPT's return status, ``constraint`` the label of the constraint most
    violated at the last iterate (the most likely infeasible one), ``time`` where.
    """

    def __init__(self, status: str, constraint: str, violation: float, when: float | None,
                 iterations: int, seconds: float) -> None:
        """Record what IPOPT said and which constraint is the likely culprit."""
        self.status = status
        self.constraint = constraint
        self.violation = violation
        where = '' if when is None else f' at t = {when:.6g}'
        culprit = (f'most likely infeasible: {constraint} (violated by {violation:.3g} of its '
                   f'scale{where})' if violation > 0 else
                   'the last iterate violates no constraint (IPOPT did not converge)')
        self.text = (f'ellipsoid: mode constrained: no tube found: IPOPT {status} after '
                     f'{iterations} iterations ({seconds:.2f} s); {culprit}')
        super().__init__(self.text)

    def __str__(self) -> str:
        """Return the one-line message."""
        return self.text


class FlightBagError(InputError):
    """A bag that is not a readable team_control flight, one line."""


class IdentifyError(InputError):
    """A recorded member whose vehicle cannot be identified, one line."""


class PlanMessageError(TeamControlError, ValueError):
    """A plan or gains message that does not follow the layout above."""


class FlightFailed(TeamControlError):
    """The flight could not be flown: one line for the user and the exit status."""

    def __init__(self, message: str, status: int = 1) -> None:
        """Record the message and the exit status."""
        super().__init__(message)
        self.status = status


class Interrupted(TeamControlError):
    """SIGINT or SIGTERM reached ``fly`` while flying."""

    def __init__(self, signum: int) -> None:
        """Record which signal it was."""
        super().__init__(signal.Signals(signum).name)
        self.signum = signum

    @property
    def status(self) -> int:
        """Exit status: 128 + the signal number (130 for SIGINT)."""
        return 128 + self.signum


class TubeBlocked(NoSolution):
    """
    No constrained tube exists, proved before solving (numerics/tube/blocking.py), one line.

    ``field`` names the culprit (the obstacles that close the way, or the bound), ``reason``
    the numbers.
    """

    def __init__(self, field: str, reason: str) -> None:
        """Record the culprit and the reason."""
        self.field = field
        self.reason = reason
        self.text = f'ellipsoid: mode constrained: no tube exists: {field}: {reason}'
        super().__init__(self.text)

    def __str__(self) -> str:
        """Return the one-line message."""
        return self.text
