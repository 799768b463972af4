"""
The identity of a plan on the wire: the label of dim[0] of /team/tube and /<member>/gains.

    'plan id=<16 hex> scenario=<name> method=exact t0=<t0> theta=<θ> steps=<N>
     time_scale=<s/unit> length_scale=<m/unit> altitude=<m> members=uav1,uav2,...
     predicted_cost=<V(t0, X0)> [member=<name>]'

Floats are written with ``repr`` (round-trip exact). Pure Python: the bag reader uses it
without ROS message packages.
"""

from __future__ import annotations

from dataclasses import dataclass

from team_control.numerics.plan import Plan
from team_control.scenario import Horizon


class PlanMessageError(ValueError):
    """A plan or gains message that does not follow the layout above."""


@dataclass(frozen=True)
class PlanInfo:
    """What identifies a plan and its time grid (the label of dim[0])."""

    plan_id: str
    scenario: str
    method: str
    t0: float
    theta: float
    steps: int
    time_scale: float
    length_scale: float
    altitude: float
    members: tuple[str, ...]
    predicted_cost: float | None = None

    @property
    def horizon(self) -> Horizon:
        """Return the plan's time grid as a Horizon."""
        return Horizon(self.t0, self.theta, self.steps)

    @classmethod
    def of(cls, plan: Plan) -> PlanInfo:
        """Return the identity of ``plan``."""
        sc = plan.scenario
        hz = sc.horizon
        return cls(plan_id=plan.plan_id, scenario=sc.name, method=plan.method, t0=hz.t0,
                   theta=hz.theta, steps=hz.steps, time_scale=sc.flight.time_scale,
                   length_scale=sc.flight.length_scale, altitude=sc.flight.altitude,
                   members=sc.names, predicted_cost=plan.predicted_cost)

    def label(self, member: str | None = None) -> str:
        """Encode as the dim[0] label."""
        text = (f'plan id={self.plan_id} scenario={self.scenario} method={self.method} '
                f't0={self.t0!r} theta={self.theta!r} steps={self.steps} '
                f'time_scale={self.time_scale!r} length_scale={self.length_scale!r} '
                f'altitude={self.altitude!r} members={",".join(self.members)}')
        if self.predicted_cost is not None:
            text += f' predicted_cost={self.predicted_cost!r}'
        return text if member is None else f'{text} member={member}'

    @classmethod
    def parse(cls, label: str) -> tuple[PlanInfo, str | None]:
        """Decode a dim[0] label; returns the info and the ``member=`` value (or None)."""
        words = label.split()
        if not words or words[0] != 'plan':
            raise PlanMessageError(f'dim[0] label does not start with "plan": {label[:40]!r}')
        try:
            fields = dict(word.split('=', 1) for word in words[1:])
            info = cls(plan_id=fields['id'], scenario=fields['scenario'], method=fields['method'],
                       t0=float(fields['t0']), theta=float(fields['theta']),
                       steps=int(fields['steps']), time_scale=float(fields['time_scale']),
                       length_scale=float(fields['length_scale']),
                       altitude=float(fields['altitude']),
                       members=tuple(fields['members'].split(',')),
                       predicted_cost=(float(fields['predicted_cost'])
                                       if 'predicted_cost' in fields else None))
        except (KeyError, ValueError) as error:
            raise PlanMessageError(f'bad plan label ({error}): {label[:80]!r}') from None
        return info, fields.get('member')
