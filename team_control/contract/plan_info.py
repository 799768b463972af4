"""
The identity of a plan on the wire: the label of dim[0] of /team/tube and /<member>/gains.

    'plan id=<16 hex> scenario=<name> method=exact t0=<t0> theta=<θ> steps=<N>
     time_scale=<s/unit> length_scale=<m/unit> altitude=<m> members=uav1,uav2,...
     predicted_cost=<V(t0, X0)>
     safety=<barrier|none> gamma=<γ> rate=<α>
     deadlock=<on_time|roundabout|catch_up|right_hand|none>
     max_speeds=<r_1>,<r_2>,... [vehicles=<v_1>,<v_2>,...] [member=<name>]'

Floats are written with ``repr`` (round-trip exact; an unbounded speed is ``inf``). The
safety fields are what every controller's filter needs of the team (docs/safety.md §1):
γ of eq 13 (``min_separation``), α (``safety.rate``), the deadlock rule and every
member's P_j radius r_j, in plan units; :func:`filter_settings` builds the filter's
settings from them. A label without them (written before they existed) reads as
``safety=none``. ``vehicles`` (only when some member's vehicle is not kinematic) is every
member's ``vehicle`` block in SI units, ``τ:a_max:ℓ:a:w_max:e_max`` in the order of
docs/interface.md §2.1 (``-`` for an absent a_max or e_max): a controller derives its lead
point bounds (numerics/safety/vehicle_bound.py) from it as ``simulate`` does from the scenario.
Pure Python: the bag reader uses it without ROS message packages.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any, TYPE_CHECKING

from team_control.errors import PlanMessageError
from team_control.scenario import DEADLOCK_RULES, Horizon, SAFETY_FILTERS, Vehicle

if TYPE_CHECKING:   # annotations only: bag readers need no filter, controllers no planner
    from team_control.numerics.plan import Plan
    from team_control.numerics.safety.filter import FilterSettings


@dataclass(frozen=True)
class PlanInfo:
    """What identifies a plan and its time grid (the label of dim[0]), and its safety settings."""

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
    safety: str = 'none'
    """``barrier``: every controller filters its command (docs/safety.md); ``none``: the LQ."""
    gamma: float | None = None
    """γ of eq 13 (None in a label written before the safety fields existed)."""
    rate: float = 1.0
    """α of the separation rows, in (0, 1]."""
    deadlock: str = 'on_time'
    max_speeds: tuple[float, ...] | None = None
    """r_j of every member's P_j, in ``members`` order (plan units per unit plan time)."""
    vehicles: tuple[Vehicle, ...] | None = None
    """Every member's vehicle (SI), in ``members`` order; None: every one kinematic."""
    tracked: tuple[tuple[float, ...], ...] | None = None
    """A mujoco team's tracked vehicles: every member's lead-point constants in plan units,
    (τ, r, w, a, ℓ, ρ, E, k, β) as numerics/safety/lead_team.py's LeadTeam holds them (None: not
    a mujoco team with the filter). Derived once by the planner
    (numerics/safety/quadrotor_vehicle.py characterises the quadrotor on MuJoCo), so a
    controller needs no MuJoCo."""

    @property
    def horizon(self) -> Horizon:
        """Return the plan's time grid as a Horizon."""
        return Horizon(self.t0, self.theta, self.steps)

    @property
    def filtered(self) -> bool:
        """Return True when the controllers filter their commands (``safety=barrier``)."""
        return self.safety == 'barrier'

    @classmethod
    def of(cls, plan: Plan) -> PlanInfo:
        """Return the identity of ``plan``."""
        sc = plan.scenario
        hz = sc.horizon
        return cls(plan_id=plan.plan_id, scenario=sc.name, method=plan.method, t0=hz.t0,
                   theta=hz.theta, steps=hz.steps, time_scale=sc.flight.time_scale,
                   length_scale=sc.flight.length_scale, altitude=sc.flight.altitude,
                   members=sc.names, predicted_cost=plan.predicted_cost,
                   safety=sc.safety.filter, gamma=float(sc.min_separation),
                   rate=float(sc.safety.rate), deadlock=sc.safety.deadlock,
                   max_speeds=tuple(float(r) for r in sc.max_speeds),
                   # mujoco's derived vehicles travel as the constants they give
                   # (tracked): the controllers run its reference tracker (lead_tick)
                   vehicles=(None if sc.kinematic_vehicles or sc.flight.backend == 'mujoco'
                             else sc.vehicles),
                   tracked=_tracked_of(sc))

    def label(self, member: str | None = None) -> str:
        """Encode as the dim[0] label."""
        text = (f'plan id={self.plan_id} scenario={self.scenario} method={self.method} '
                f't0={self.t0!r} theta={self.theta!r} steps={self.steps} '
                f'time_scale={self.time_scale!r} length_scale={self.length_scale!r} '
                f'altitude={self.altitude!r} members={",".join(self.members)}')
        if self.predicted_cost is not None:
            text += f' predicted_cost={self.predicted_cost!r}'
        if self.gamma is not None and self.max_speeds is not None:
            text += (f' safety={self.safety} gamma={self.gamma!r} rate={self.rate!r} '
                     f'deadlock={self.deadlock} '
                     f'max_speeds={",".join(repr(float(r)) for r in self.max_speeds)}')
        if self.vehicles is not None:
            text += f' vehicles={",".join(_vehicle_word(v) for v in self.vehicles)}'
        if self.tracked is not None:
            text += ' tracked=' + ','.join(':'.join(repr(float(v)) for v in row)
                                           for row in self.tracked)
        return text if member is None else f'{text} member={member}'

    @classmethod
    def parse(cls, label: str) -> tuple[PlanInfo, str | None]:
        """Decode a dim[0] label; returns the info and the ``member=`` value (or None)."""
        words = label.split()
        if not words or words[0] != 'plan':
            raise PlanMessageError(f'dim[0] label does not start with "plan": {label[:40]!r}')
        try:
            fields = dict(word.split('=', 1) for word in words[1:])
            members = tuple(fields['members'].split(','))
            info = cls(plan_id=fields['id'], scenario=fields['scenario'], method=fields['method'],
                       t0=float(fields['t0']), theta=float(fields['theta']),
                       steps=int(fields['steps']), time_scale=float(fields['time_scale']),
                       length_scale=float(fields['length_scale']),
                       altitude=float(fields['altitude']),
                       members=members,
                       predicted_cost=(float(fields['predicted_cost'])
                                       if 'predicted_cost' in fields else None),
                       vehicles=(_vehicles(fields['vehicles'], len(members))
                                 if 'vehicles' in fields else None),
                       tracked=(_tracked(fields['tracked'], len(members))
                                if 'tracked' in fields else None),
                       **_safety_fields(fields, len(members)))
        except (KeyError, ValueError) as error:
            raise PlanMessageError(f'bad plan label ({error}): {label[:80]!r}') from None
        return info, fields.get('member')


TRACKED_FIELDS = ('tau', 'speed', 'push', 'age', 'latency', 'rho', 'stray', 'gain', 'ball',
                  'frame', 'top')
"""The LeadTeam constants a ``tracked=`` word holds per member, in this order."""


def _tracked_of(scenario: Any) -> tuple[tuple[float, ...], ...] | None:
    """Return a mujoco team's lead-point constants per member (plan units), else None."""
    if scenario.flight.backend != 'mujoco' or not scenario.safety.enabled:
        return None
    from team_control.numerics.safety.vehicle_bound import team_bounds

    return tuple((b.tau, b.speed, b.disturbance, b.pose_age, b.latency, b.rho, b.stray,
                  b.gain, b.ball, b.frame, b.top) for b in team_bounds(scenario))


def _tracked(text: str, m: int) -> tuple[tuple[float, ...], ...]:
    """Return the rows of a label's ``tracked=`` value; ValueError if malformed."""
    rows = []
    for word in text.split(','):
        row = tuple(float(v) for v in word.split(':'))
        if len(row) != len(TRACKED_FIELDS):
            raise ValueError(f'a tracked block has {len(row)} values, expected '
                             f'{len(TRACKED_FIELDS)}: {word!r}')
        if not all(v >= 0.0 and (math.isfinite(v) or name in ('ball', 'top'))
                   for v, name in zip(row, TRACKED_FIELDS)):
            raise ValueError(f'a tracked block holds a negative or non-finite value: {word!r}')
        rows.append(row)
    if len(rows) != m:
        raise ValueError(f'tracked has {len(rows)} blocks for {m} members')
    return tuple(rows)


def _vehicle_word(vehicle: Vehicle) -> str:
    """Return a vehicle block as ``τ:a_max:ℓ:a:w_max:e_max`` (SI, ``repr``; ``-``: None)."""
    values = (vehicle.velocity_time_constant, vehicle.max_acceleration, vehicle.command_latency,
              vehicle.pose_latency, vehicle.max_disturbance, vehicle.max_tracking_error)
    return ':'.join('-' if v is None else repr(float(v)) for v in values)


def _vehicles(text: str, m: int) -> tuple[Vehicle, ...]:
    """Return the vehicles of a label's ``vehicles=`` value; ValueError if malformed."""
    words = text.split(',')
    if len(words) != m:
        raise ValueError(f'vehicles has {len(words)} blocks for {m} members')
    out = []
    for word in words:
        parts = word.split(':')
        if len(parts) != 6:
            raise ValueError(f'a vehicle block has {len(parts)} values, expected 6: {word!r}')
        tau, accel, command, pose, push, track = (None if p == '-' else float(p) for p in parts)
        if tau is None or command is None or pose is None or push is None:
            raise ValueError(f'only max_acceleration and max_tracking_error may be "-": {word!r}')
        if not all(math.isfinite(v) and v >= 0.0 for v in (tau, command, pose, push)) or \
                not all(v is None or (math.isfinite(v) and v > 0.0) for v in (accel, track)):
            raise ValueError(f'a vehicle block holds a negative or non-finite value: {word!r}')
        out.append(Vehicle(velocity_time_constant=tau, max_acceleration=accel,
                           command_latency=command, pose_latency=pose, max_disturbance=push,
                           max_tracking_error=track))
    return tuple(out)


def _safety_fields(fields: dict[str, str], m: int) -> dict[str, Any]:
    """Return the safety fields of a label (none of them: ``safety=none``); ValueError if bad."""
    if 'safety' not in fields:
        return {}
    # a label without deadlock= was written when right_hand was the only rule
    safety, deadlock = fields['safety'], fields.get('deadlock', 'right_hand')
    if safety not in SAFETY_FILTERS:
        raise ValueError(f'safety={safety!r} is not one of {SAFETY_FILTERS}')
    if deadlock not in DEADLOCK_RULES:
        raise ValueError(f'deadlock={deadlock!r} is not one of {DEADLOCK_RULES}')
    gamma, rate = float(fields['gamma']), float(fields['rate'])
    speeds = tuple(float(r) for r in fields['max_speeds'].split(','))
    if len(speeds) != m:
        raise ValueError(f'max_speeds has {len(speeds)} values for {m} members')
    if not (math.isfinite(gamma) and gamma >= 0.0 and 0.0 < rate <= 1.0
            and all(r > 0.0 for r in speeds)):
        raise ValueError('gamma must be finite and >= 0, 0 < rate <= 1, every max_speed > 0')
    return {'safety': safety, 'gamma': gamma, 'rate': rate, 'deadlock': deadlock,
            'max_speeds': speeds}


def filter_settings(info: PlanInfo) -> FilterSettings | None:
    """
    Return the safety filter's settings of a plan (None when the plan flies without one).

    The same :class:`~team_control.numerics.safety.filter.FilterSettings` that
    ``FilterSettings.of_scenario`` gives for the plan's scenario (``simulate``), built
    from the label alone, so a controller needs nothing but the plan messages.
    """
    if not info.filtered:
        return None
    import numpy as np
    from team_control.numerics.safety.filter import FilterSettings

    if info.gamma is None or info.max_speeds is None:
        raise PlanMessageError('plan label says safety=barrier without gamma and max_speeds')
    return FilterSettings(gamma=info.gamma, rate=info.rate,
                          max_speeds=np.array(info.max_speeds, dtype=float),
                          deadlock=info.deadlock)
