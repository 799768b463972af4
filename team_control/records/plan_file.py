"""
``team-control plan -o PLAN``: the plan as a NumPy .npz archive.

Always: t (steps + 1), tube_q, tube_Q (the tube on the grid), r0; strings plan_id,
method, scenario, names, path (the planner path), and predicted_cost.

path ``dense``: K (steps, mn, mn), k (steps, mn), P0, p0 (value function at t0);
U_k = −(K[k] X_k + k[k]); member i's rows are i·n … i·n + n − 1.

Structured paths store the gains as what they are, ``gains_<name>`` entries (never the
dense (mn)² per step; docs/paper-notes.md §11):

* ``per_axis``: gains_R (n × n, the fixed principal axes), gains_K<l> (steps, m, m),
  gains_k<l> (steps, m), gains_P0<l>, gains_p0<l> per axis l, gains_r0 (n,);
* ``modal`` / ``per_axis_modal``: gains_U (m × m, L_κ = U Λ Uᵀ), gains_R, gains_K
  (steps, m, n, n) or, per axis, (steps, m, n), gains_k (steps, m, n), gains_P0, gains_p0;
* ``uniform``: gains_K0, gains_k0 (the mean mode), gains_Kd, gains_Ed (the deviation
  block), gains_deviation (m_i − m̄), gains_P00, gains_p00, gains_P0d, gains_F0.

:func:`read_gains` rebuilds the gains object of either form.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from team_control.numerics.lq.gains import TeamGains
from team_control.numerics.lq.structured import (AxisGains, gains_from_arrays, ModalGains,
                                                 UniformGains)
from team_control.numerics.plan import Plan


def write_plan(plan: Plan, path: str | Path) -> Path:
    """Write ``plan`` to ``path`` (``.npz`` appended when missing); returns the path."""
    path = Path(path)
    if path.suffix != '.npz':
        path = path.with_name(path.name + '.npz')
    path.parent.mkdir(parents=True, exist_ok=True)
    gains = plan.gains
    q, Q = plan.tube.evaluate(gains.t)
    arrays: dict[str, Any]     # np.savez's keyword arrays (Any: beside its own keywords)
    if isinstance(gains, TeamGains):
        arrays = {'K': gains.K, 'k': gains.k, 'P0': gains.P0, 'p0': gains.p0}
    else:
        assert isinstance(gains, (AxisGains, ModalGains, UniformGains))
        arrays = {f'gains_{key}': value for key, value in gains.arrays().items()}
    np.savez(path, t=gains.t, r0=np.float64(gains.r0), tube_q=q, tube_Q=Q,
             plan_id=plan.plan_id, method=gains.method, path=gains.path,
             scenario=plan.scenario.name, names=np.array(plan.scenario.names),
             predicted_cost=plan.predicted_cost, **arrays)
    return path


def read_gains(path: str | Path) -> TeamGains | AxisGains | ModalGains | UniformGains:
    """Return the team gains stored in a plan file (dense or structured, as written)."""
    with np.load(Path(path)) as data:
        t = data['t']
        m = len(data['names'])
        method = str(data['method'])
        kind = str(data['path']) if 'path' in data else 'dense'
        if kind == 'dense':
            K = data['K']
            return TeamGains(t=t, m=m, n=K.shape[1] // m, K=K, k=data['k'], P0=data['P0'],
                             p0=data['p0'], r0=float(data['r0']), method=method)
        arrays = {key[len('gains_'):]: data[key] for key in data.files
                  if key.startswith('gains_')}
        n = int(data['tube_q'].shape[1])
        return gains_from_arrays(kind, t, m, n, arrays, method)
