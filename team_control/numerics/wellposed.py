"""
Ill-posedness: the Riccati solution escapes, the cost is unbounded below.

Because of the −κ term the running weight W(t) can be indefinite (interfaces.md §1);
then the Riccati solution may reach a conjugate point inside [t0, θ]. Such a scenario
has no optimal control and is never flown: the planner raises :class:`IllPosedError`
with the escape time in plan units.
"""

from __future__ import annotations


class IllPosedError(Exception):
    """
    The LQ problem has a conjugate point: the Riccati solution escapes at ``escape_time``.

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
