"""Where the others will be: a perceived neighbour from its shared intent (or its state
at constant velocity), a moving obstacle at constant velocity; map frame, one row per
prediction step. Pure: numpy only.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from planner.types import Neighbour


def predict_constant_velocity(position_m: NDArray[np.float64], velocity_m_s: NDArray[np.float64],
                              steps: int, dt_s: float) -> NDArray[np.float64]:
    """Constant-velocity prediction: M x (steps + 1) x 2 from M positions and velocities."""
    t = np.arange(steps + 1, dtype=float) * dt_s
    p = np.asarray(position_m, dtype=float).reshape(-1, 2)
    v = np.asarray(velocity_m_s, dtype=float).reshape(-1, 2)
    return p[:, None, :] + v[:, None, :] * t[None, :, None]


def neighbour_prediction(nb: Neighbour, time_s: float, steps: int, dt_s: float,
                         use_intent: bool) -> NDArray[np.float64]:
    """Where a perceived neighbour will be at ``time_s + k dt_s`` (k = 0..steps), map frame.

    With ``use_intent`` and a shared intent, its trajectory is resampled (linear
    interpolation, constant-velocity extrapolation past its end); otherwise the
    perceived state is extrapolated at constant velocity. A stale neighbour is held
    still at its last known position (the bus semantics: a stalled obstacle).
    """
    st = nb.state
    pos = np.array([st.position_ned_m[1], st.position_ned_m[0]])
    vel = np.array([st.velocity_ned_m_s[1], st.velocity_ned_m_s[0]])
    if nb.stale:
        return np.repeat(pos[None, :], steps + 1, axis=0)
    t = time_s + np.arange(steps + 1) * dt_s
    intent = nb.intent if use_intent else None  # not even read without use_intent
    if intent is not None and len(intent.trajectory_ned_m) >= 2:
        traj = np.asarray(intent.trajectory_ned_m, dtype=float)
        tt = intent.time_s + np.arange(len(traj)) * intent.dt_s
        xs = np.interp(t, tt, traj[:, 1])
        ys = np.interp(t, tt, traj[:, 0])
        tail_v = (traj[-1] - traj[-2]) / intent.dt_s
        beyond = np.clip(t - tt[-1], 0.0, None)
        before = np.clip(tt[0] - t, 0.0, None)
        head_v = (traj[1] - traj[0]) / intent.dt_s
        xs = xs + beyond * tail_v[1] - before * head_v[1]
        ys = ys + beyond * tail_v[0] - before * head_v[0]
        return np.stack([xs, ys], axis=1)
    dt = t - st.time_s
    return pos[None, :] + vel[None, :] * dt[:, None]
