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

Pure: numpy and one compiled loop; the estimates are the barrier's only state.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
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
        gain = np.array(np.broadcast_to(np.asarray(lag_gain, dtype=float), (n,)))  # writeable
        f64 = np.float64
        out, too_fast, self._keys, self._gap = _barrier(
            np.asarray(own_ids, dtype=np.int64), np.ascontiguousarray(xy_m, dtype=f64),
            np.ascontiguousarray(velocity_m_s, dtype=f64),
            np.array(command_m_s, dtype=f64).reshape(n, 2),
            np.ascontiguousarray(radius_m, dtype=f64), np.asarray(nb_ids, dtype=np.int64),
            np.ascontiguousarray(nb_xy_m, dtype=f64),
            np.ascontiguousarray(nb_velocity_m_s, dtype=f64),
            np.ascontiguousarray(nb_radius_m, dtype=f64),
            np.ascontiguousarray(nb_cooperative, dtype=np.bool_),
            np.asarray(ptr, dtype=np.int64), np.asarray(index, dtype=np.int64),
            float(dt_s), float(deadband_m_s), gain, bool(np.any(gain > 0.0)),
            self.rate_1_s, self.rise_m_s, self.buffer_m, self.credit_drop_m_s,
            self._keys, self._gap)
        return out, too_fast


@njit(cache=True)
def _max(a: float, b: float) -> float:
    """numpy's maximum of two floats (a NaN wins)."""
    return a if (a >= b or a != a) else b


@njit(cache=True)
def _min(a: float, b: float) -> float:
    """numpy's minimum of two floats (a NaN wins)."""
    return a if (a <= b or a != a) else b



@njit(cache=True)
def _barrier(own_ids: NDArray[np.int64], xy: NDArray[np.float64], vel: NDArray[np.float64],
             cmd: NDArray[np.float64], radius: NDArray[np.float64], nb_ids: NDArray[np.int64],
             nb_xy: NDArray[np.float64], nb_vel: NDArray[np.float64],
             nb_r: NDArray[np.float64], nb_coop: NDArray[np.bool_], ptr: NDArray[np.int64],
             index: NDArray[np.int64], dt: float, deadband: float, gain: NDArray[np.float64],
             any_gain: bool, rate: float, rise: float, buffer: float, credit: float,
             old_keys: NDArray[np.int64], old_gap: NDArray[np.float64],
             ) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.int64],
                        NDArray[np.float64]]:
    """:meth:`PairBarrier.apply` in one pass: the commands, the vehicles cut, and the
    pairs' new estimates (keys sorted). Each pair's gap estimate is the new sample, or
    the last estimate (``old_keys``, ``old_gap``) moved on by the pair's opening speed
    (beyond the noise) plus ``rise`` over ``dt``, when that is lower; pairs not seen this
    time are forgotten."""
    n = len(own_ids)
    m = 0
    for i in range(n):
        for e in range(ptr[i], ptr[i + 1]):
            if nb_ids[index[e]] >= 0:
                m += 1
    out = cmd.copy()
    keys = np.empty(m, dtype=np.int64)
    est = np.empty(m)
    nx, ny, allowed = np.empty(m), np.empty(m), np.empty(m)
    noise = math.sqrt(2.0) * deadband  # two velocities' noise in the opening
    j = 0
    for i in range(n):
        for e in range(ptr[i], ptr[i + 1]):
            c = index[e]
            if nb_ids[c] < 0:
                continue
            ex, ey = xy[i, 0] - nb_xy[c, 0], xy[i, 1] - nb_xy[c, 1]
            d = _max(math.hypot(ex, ey), 1e-9)
            ux, uy = ex / d, ey / d  # from the neighbour to the vehicle
            nx[j], ny[j] = ux, uy
            keys[j] = own_ids[i] * _KEY + nb_ids[c]
            away = -(ux * nb_vel[c, 0] + uy * nb_vel[c, 1])
            opening = ux * vel[i, 0] + uy * vel[i, 1] + away - noise
            gap = d - radius[i] - nb_r[c]
            if len(old_keys):
                pos = min(np.searchsorted(old_keys, keys[j]), len(old_keys) - 1)
                if old_keys[pos] == keys[j]:
                    gap = _min(gap, old_gap[pos] + (_max(opening, 0.0) + rise) * dt)
            est[j] = gap
            share = 0.5 if nb_coop[c] else 1.0
            a = (_max(away - deadband - credit, 0.0)
                 + rate * share * _max(gap - buffer, 0.0))
            if any_gain:
                flying = -(ux * vel[i, 0] + uy * vel[i, 1])
                a += gain[i] * _max(a - flying - deadband, 0.0)
            allowed[j] = a
            j += 1
    cut = np.zeros(n, dtype=np.bool_)
    j = 0
    for i in range(n):
        lo = j
        for e in range(ptr[i], ptr[i + 1]):
            if nb_ids[index[e]] >= 0:
                j += 1
        fast = False
        for q in range(lo, j):
            if -(nx[q] * out[i, 0] + ny[q] * out[i, 1]) > allowed[q] + 1e-9:
                fast = True
        if not fast:
            continue
        cut[i] = True
        ux, uy = out[i, 0], out[i, 1]
        for _ in range(_PASSES):
            for q in range(lo, j):
                excess = -(nx[q] * ux + ny[q] * uy) - allowed[q]
                if excess > 0.0:
                    ux, uy = ux + excess * nx[q], uy + excess * ny[q]
        for q in range(lo, j):
            if -(nx[q] * ux + ny[q] * uy) > allowed[q] + 1e-9:
                ux, uy = 0.0, 0.0  # braking satisfies every one
                break
        out[i, 0], out[i, 1] = ux, uy
    order = np.argsort(keys)  # (the keys are one per pair)
    return out, np.nonzero(cut)[0].astype(np.int64), keys[order], est[order]
