"""The pairs' barrier: no command closes the gap to a neighbour faster than the gap allows.

Every branch of the controller (the DWA, a slide out of a lane, a straight move through
a passage, making way) checks the neighbours' predictions with some margin. Below that
margin, under perception noise, all of them are ratchets: a vehicle held a few
centimetres from a neighbour may not move in while the perceived gap is small, but
every noisy sample that shows the gap a little wider lets a small move in pass, and
nothing moves it out again. Two vehicles waiting side by side then creep into contact
(pillars-5 and bottleneck-3 of ``swarm stress`` with 0.05 m noise and 10 % bus loss).

The barrier is the pairs' counterpart of the static shield's floor, a discrete control
barrier function on the gap ``h`` (centre distance less both radii and ``buffer_m``,
the room kept beyond them): a vehicle's command may close in on a neighbour at no more
than ``rate * share * h`` (``share`` is half for a neighbour that runs this planner,
which does the same, and all of it for one that holds still), plus what the neighbour
itself opens by moving away, beyond the velocity noise. The gap then shrinks at most
exponentially and never reaches zero. The gap is judged by a conservative estimate: it
follows each new sample down at once, but rises only as fast as the pair's perceived
velocities open it (beyond the noise) plus ``rise_m_s``, so the noise's low samples set
it, not its high ones. A gap the estimate puts at ``buffer_m`` or below allows no
closing in at all; the barrier never pushes (a push turned vehicles at a passage's
mouth into the wall, and under noise, along a noisy line of centres, it only stirred
the pair).

The limit is on the velocity the vehicle flies: the controller's commands carry a
feed-forward for the autopilot's first-order velocity response, so a vehicle still
slower than the limit may be commanded more by the same feed-forward (without it, every
vehicle accelerating near a neighbour had its boosted command cut, and crowds slowed).

A command that closes in too fast is projected onto the allowed half-planes (its
component towards the neighbour is cut back), in a few passes over its neighbours; if
that does not satisfy all of them, the vehicle brakes (zero satisfies every one). Static
safety is the shield's (:mod:`planner.safety`), which every command passes afterwards.

Pure: numpy only; the estimates are the barrier's only state.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from planner.errors import ConfigError

_KEY = np.int64(1) << np.int64(32)  # pair key: own id * 2^32 + neighbour id
_PASSES = 4


class PairBarrier:
    """The barrier for one fleet: ``apply`` once per control period."""

    def __init__(self, rate_1_s: float = 4.0, rise_m_s: float = 0.02,
                 buffer_m: float = 0.0, credit_drop_m_s: float = 0.0) -> None:
        if not (rate_1_s > 0 and rise_m_s > 0 and 0 <= buffer_m <= 2
                and 0 <= credit_drop_m_s < math.inf):
            raise ConfigError("the pairs' barrier needs rate_1_s > 0, rise_m_s > 0, "
                              "buffer_m in [0, 2] and a finite credit_drop_m_s >= 0")
        self.rate_1_s = float(rate_1_s)
        self.rise_m_s = float(rise_m_s)
        self.buffer_m = float(buffer_m)
        """kept beyond both radii: the gap the barrier closes in on is the discs' less it"""
        self.credit_drop_m_s = float(credit_drop_m_s)
        """how much a neighbour's speed away may drop before the vehicle has reacted to it
        (its braking over the command period and the response): only what is left of that
        speed is room (a leader that braked while the one behind still flew into the room
        its speed had made: bottleneck-15 of swarm stress, 0.1 m apart at 0.6 m/s)"""
        self._keys = np.zeros(0, dtype=np.int64)
        self._gap = np.zeros(0)

    def gap_estimates(self, keys: NDArray[np.int64], gap_m: NDArray[np.float64],
                      opening_m_s: NDArray[np.float64], dt_s: float) -> NDArray[np.float64]:
        """Each pair's conservative gap: the new sample, or the last estimate moved on by
        the pair's opening speed (beyond the noise) plus ``rise_m_s``, over ``dt_s``,
        when that is lower. Pairs not seen this time are forgotten."""
        est = np.asarray(gap_m, dtype=float).copy()
        if len(self._keys) and len(keys):
            pos = np.minimum(np.searchsorted(self._keys, keys), len(self._keys) - 1)
            seen = self._keys[pos] == keys
            rise = (np.maximum(opening_m_s[seen], 0.0) + self.rise_m_s) * dt_s
            est[seen] = np.minimum(est[seen], self._gap[pos[seen]] + rise)
        order = np.argsort(keys, kind="stable")
        self._keys, self._gap = np.asarray(keys, dtype=np.int64)[order], est[order]
        return est

    def apply(self, own_ids: NDArray[np.int64], xy_m: NDArray[np.float64],
              velocity_m_s: NDArray[np.float64], command_m_s: NDArray[np.float64],
              radius_m: NDArray[np.float64],
              nb_ids: NDArray[np.int64], nb_xy_m: NDArray[np.float64],
              nb_velocity_m_s: NDArray[np.float64], nb_radius_m: NDArray[np.float64],
              nb_cooperative: NDArray[np.bool_], ptr: NDArray[np.int64],
              index: NDArray[np.int64], dt_s: float, deadband_m_s: float = 0.0,
              lag_gain: float | NDArray[np.float64] = 0.0,
              ) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        """Commands (N x 2, map frame) that close in on no neighbour too fast, and the
        vehicles whose command changed; ``velocity_m_s``: the vehicles' own (perceived).

        Vehicle ``i``'s neighbours are ``index[ptr[i]:ptr[i + 1]]`` into the ``nb_*``
        arrays (M of them); those with a negative id (dynamic obstacles, which do not
        brake for anyone) are left to the local planner. ``deadband_m_s``: a speed
        apart within it counts as noise, not as room.

        ``lag_gain`` (one, or one per vehicle): the feed-forward each command carries for
        the vehicle's first-order velocity response (``velocity_lag_s / control_dt_s``;
        0 for a command that carries none). The limit is on the velocity the vehicle
        flies; one still slower than it may be commanded more by the same feed-forward
        (beyond the dead band), as the controller asks more than its plan."""
        n = len(own_ids)
        rows = np.repeat(np.arange(n), np.diff(ptr))
        cols = np.asarray(index, dtype=np.int64)
        vehicle = nb_ids[cols] >= 0
        rows, cols = rows[vehicle], cols[vehicle]
        out = np.array(command_m_s, dtype=float, copy=True)
        if len(rows) == 0:
            self.gap_estimates(np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros(0), dt_s)
            return out, np.zeros(0, dtype=np.int64)
        e = xy_m[rows] - nb_xy_m[cols]
        d = np.maximum(np.hypot(e[:, 0], e[:, 1]), 1e-9)
        nx, ny = e[:, 0] / d, e[:, 1] / d  # from the neighbour to the vehicle
        keys = np.asarray(own_ids, dtype=np.int64)[rows] * _KEY + nb_ids[cols]
        away = -(nx * nb_velocity_m_s[cols, 0] + ny * nb_velocity_m_s[cols, 1])
        opening = nx * velocity_m_s[rows, 0] + ny * velocity_m_s[rows, 1] + away
        # (two velocities' noise in the opening: the dead band times sqrt 2)
        gap = self.gap_estimates(keys, d - radius_m[rows] - nb_radius_m[cols],
                                 opening - math.sqrt(2.0) * deadband_m_s, dt_s)
        share = np.where(nb_cooperative[cols], 0.5, 1.0)
        allowed = (np.maximum(away - deadband_m_s - self.credit_drop_m_s, 0.0)
                   + self.rate_1_s * share * np.maximum(gap - self.buffer_m, 0.0))
        gain = np.broadcast_to(np.asarray(lag_gain, dtype=float), (n,))[rows]
        if np.any(gain > 0.0):
            flying = -(nx * velocity_m_s[rows, 0] + ny * velocity_m_s[rows, 1])
            allowed += gain * np.maximum(allowed - flying - deadband_m_s, 0.0)
        closing = -(nx * out[rows, 0] + ny * out[rows, 1])
        too_fast = np.unique(rows[closing > allowed + 1e-9])
        for i in too_fast.tolist():
            q = np.nonzero(rows == i)[0]
            ux, uy = float(out[i, 0]), float(out[i, 1])
            for _ in range(_PASSES):
                for j in q.tolist():
                    excess = -(nx[j] * ux + ny[j] * uy) - allowed[j]
                    if excess > 0.0:
                        ux, uy = ux + excess * nx[j], uy + excess * ny[j]
            if np.any(-(nx[q] * ux + ny[q] * uy) > allowed[q] + 1e-9):
                ux, uy = 0.0, 0.0  # braking satisfies every one
            out[i] = (ux, uy)
        return out, too_fast.astype(np.int64)
