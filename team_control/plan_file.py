"""
``team-control plan -o PLAN``: the plan as a NumPy .npz archive.

Arrays: t (steps + 1), K (steps, mn, mn), k (steps, mn), P0, p0, r0 (value function at
t0), tube_q, tube_Q (the tube on the grid); strings: plan_id, method, scenario, names.
U_k = −(K[k] X_k + k[k]); member i's rows are i·n … i·n + n − 1.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from team_control.numerics.plan import Plan


def write_plan(plan: Plan, path: str | Path) -> Path:
    """Write ``plan`` to ``path`` (``.npz`` appended when missing); returns the path."""
    path = Path(path)
    if path.suffix != '.npz':
        path = path.with_name(path.name + '.npz')
    path.parent.mkdir(parents=True, exist_ok=True)
    gains = plan.gains
    q, Q = plan.tube.evaluate(gains.t)
    np.savez(path, t=gains.t, K=gains.K, k=gains.k, P0=gains.P0, p0=gains.p0,
             r0=np.float64(gains.r0), tube_q=q, tube_Q=Q, plan_id=plan.plan_id,
             method=gains.method, scenario=plan.scenario.name,
             names=np.array(plan.scenario.names), predicted_cost=plan.predicted_cost)
    return path
