"""What the GCS lets the controller believe about the fleet: the neighbour gate.

:class:`NeighbourGate` sits between a state bus and :class:`gcs.controller.SwarmController`
and speaks the controller's ``Bus`` protocol (``publish`` / ``neighbours``). It enforces
two rules, whatever the bus underneath (in-memory, zenoh with or without
authentication):

* **Our own vehicles are never taken from the bus.** A vehicle this GCS flies is
  perceived only at a state this GCS published for it (from its own telemetry; on a
  lossy bus possibly an older one), stale only when that state was published more than
  ``lease_s`` ago. A remote sample for it (a spoofer publishing on its key) is replaced
  by our latest, a presence change (a liveliness token withdrawn in its name) is
  ignored; both are counted. The bus still decides *whether* a vehicle is perceived at
  all: a bus that delivers nothing hides everyone, as a deaf radio would.
* **Everyone else is sanity-checked.** A remote neighbour is trusted only when its id
  belongs to the mission, every number is finite, it is within the map plus a margin
  and below a plausible altitude, its speed (and its intent's speed and step lengths)
  is plausible, its radius is in range, and its timestamps are neither in the future
  (beyond a small tolerance) nor too old. A bad sample is dropped and counted by
  reason (once per sample); the last good sample of that vehicle, if any, stays
  listed as *stale* (a stalled obstacle), so a real neighbour is not forgotten
  because someone sent garbage in its name.

"Now" for the time checks is the newest time this side has published (the control
loop's tick time), so the gate needs no clock of its own for them and works on
virtual time. The counters go into ``report.json`` and ``swarm sim``'s summary.
"""

from __future__ import annotations

import logging
import math
from collections import OrderedDict
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from gcs.controller_types import publish_all
from links.clock import Clock
from planner.errors import ConfigError
from planner.types import Grid, Intent, Neighbour, VehicleState

logger = logging.getLogger(__name__)

DROP_REASONS = (
    "unknown_id",
    "non_finite",
    "outside_map",
    "bad_altitude",
    "too_fast",
    "bad_radius",
    "bad_intent",
    "future_time",
    "too_old",
)
"""Why a remote sample was dropped (the keys of ``counters["dropped"]``)."""

OWN_REASONS = ("remote_state", "remote_presence", "not_published", "non_finite_publish")
"""What was ignored about this GCS's own vehicles (the keys of ``counters["own_ignored"]``)."""


class GatedBus(Protocol):
    """The bus the gate wraps: the controller's ``Bus`` protocol."""

    def publish(self, state: VehicleState, intent: Intent | None = None) -> None: ...

    def neighbours(self, own_id: int) -> list[Neighbour]: ...


@dataclass(frozen=True)
class PlausibilityLimits:
    """What a neighbour's state and intent must satisfy to be believed (map frame, SI).

    ``bounds_xy_m`` is ``(x_min, y_min, x_max, y_max)`` of the map (x = east, y = north);
    positions and intent points may lie up to ``margin_m`` outside it. Speeds (the state's
    3-D velocity, the intent's ``speed_m_s`` and each intent step over ``dt_s``) must not
    exceed ``max_speed_m_s``. Timestamps may be at most ``future_tolerance_s`` ahead of
    the gate's "now" and at most ``max_age_s`` behind it.
    """

    vehicle_ids: frozenset[int]
    bounds_xy_m: tuple[float, float, float, float]
    max_speed_m_s: float
    radius_range_m: tuple[float, float]
    margin_m: float = 5.0
    max_altitude_m: float = 150.0
    future_tolerance_s: float = 0.5
    max_age_s: float = 10.0
    intent_dt_range_s: tuple[float, float] = (1e-3, 5.0)
    max_intent_points: int = 1024

    def __post_init__(self) -> None:
        object.__setattr__(self, "vehicle_ids", frozenset(int(v) for v in self.vehicle_ids))
        x0, y0, x1, y1 = self.bounds_xy_m
        numbers = (x0, y0, x1, y1, self.max_speed_m_s, *self.radius_range_m, self.margin_m,
                   self.max_altitude_m, self.future_tolerance_s, self.max_age_s,
                   *self.intent_dt_range_s)
        if not all(math.isfinite(v) for v in numbers):
            raise ConfigError("plausibility limits must be finite numbers")
        if not (x0 < x1 and y0 < y1):
            raise ConfigError(f"plausibility bounds {self.bounds_xy_m} are empty")
        if not self.max_speed_m_s > 0:
            raise ConfigError("plausibility max_speed_m_s must be > 0")
        lo, hi = self.radius_range_m
        if not 0 < lo <= hi:
            raise ConfigError(f"plausibility radius range {self.radius_range_m} is invalid")
        dlo, dhi = self.intent_dt_range_s
        if not 0 < dlo <= dhi:
            raise ConfigError(f"plausibility intent dt range {self.intent_dt_range_s} is invalid")
        if self.margin_m < 0 or self.future_tolerance_s < 0 or not self.max_age_s > 0:
            raise ConfigError("plausibility margin_m and future_tolerance_s must be >= 0, "
                              "max_age_s > 0")
        if self.max_altitude_m <= 0 or self.max_intent_points < 2:
            raise ConfigError("plausibility max_altitude_m must be > 0, max_intent_points >= 2")

    @classmethod
    def for_fleet(cls, grid: Grid, vehicle_ids: Iterable[int], radii_m: Iterable[float],
                  altitudes_m: Iterable[float], max_speed_m_s: float, *,
                  speed_factor: float = 3.0, margin_m: float = 5.0) -> PlausibilityLimits:
        """Limits for a mission's fleet: its ids, its map plus ``margin_m``, up to
        ``speed_factor`` times its maximum speed, radii from a tenth to twice the largest
        (at least 2 m), altitudes up to 30 m above the highest cruise altitude."""
        radii = [float(r) for r in radii_m]
        alts = [float(a) for a in altitudes_m]
        if not radii or not alts:
            raise ConfigError("plausibility limits need at least one vehicle")
        w, h = grid.size_m
        ox, oy = grid.origin_m
        return cls(
            vehicle_ids=frozenset(int(v) for v in vehicle_ids),
            bounds_xy_m=(ox, oy, ox + w, oy + h),
            max_speed_m_s=speed_factor * max_speed_m_s,
            radius_range_m=(0.1 * min(radii), max(2.0, 2.0 * max(radii))),
            margin_m=margin_m,
            max_altitude_m=max(alts) + 30.0,
        )

    # -- the checks ---------------------------------------------------------------
    def _inside_xy(self, east_m: float, north_m: float) -> bool:
        x0, y0, x1, y1 = self.bounds_xy_m
        m = self.margin_m
        return x0 - m <= east_m <= x1 + m and y0 - m <= north_m <= y1 + m

    def check(self, state: VehicleState, intent: Intent | None, now_s: float | None,
              stale: bool = False) -> str | None:
        """Why ``state``/``intent`` is implausible (one of :data:`DROP_REASONS`), or None.

        ``now_s`` None skips the time checks (nothing published yet); ``stale`` skips
        the "too old" check (a stale neighbour is held still, its age is not used)."""
        if state.vehicle_id not in self.vehicle_ids:
            return "unknown_id"
        numbers = (state.time_s, *state.position_ned_m, *state.velocity_ned_m_s,
                   state.yaw_rad, state.yaw_rate_rad_s)
        if len(state.position_ned_m) != 3 or len(state.velocity_ned_m_s) != 3 \
                or not all(math.isfinite(v) for v in numbers):
            return "non_finite"
        north, east, down = state.position_ned_m
        if not self._inside_xy(east, north):
            return "outside_map"
        if not -self.margin_m <= -down <= self.max_altitude_m:
            return "bad_altitude"
        if math.hypot(*state.velocity_ned_m_s) > self.max_speed_m_s:
            return "too_fast"
        if now_s is not None:
            if state.time_s > now_s + self.future_tolerance_s:
                return "future_time"
            if not stale and state.time_s < now_s - self.max_age_s:
                return "too_old"
        if intent is not None:
            return self._check_intent(state, intent, now_s)
        return None

    def _check_intent(self, state: VehicleState, intent: Intent,
                      now_s: float | None) -> str | None:
        if intent.vehicle_id != state.vehicle_id:
            return "bad_intent"
        if not all(math.isfinite(v) for v in (intent.time_s, intent.dt_s, intent.speed_m_s,
                                                intent.radius_m)):
            return "non_finite"
        if not self.radius_range_m[0] <= intent.radius_m <= self.radius_range_m[1]:
            return "bad_radius"
        if not 0 <= intent.speed_m_s <= self.max_speed_m_s:
            return "too_fast"
        if now_s is not None and intent.time_s > now_s + self.future_tolerance_s:
            return "future_time"
        traj = np.asarray(intent.trajectory_ned_m, dtype=np.float64)
        if traj.size == 0:
            return None
        if traj.ndim != 2 or traj.shape[1] != 3 or len(traj) > self.max_intent_points:
            return "bad_intent"
        if not np.isfinite(traj).all():
            return "non_finite"
        if not self.intent_dt_range_s[0] <= intent.dt_s <= self.intent_dt_range_s[1]:
            return "bad_intent"
        x0, y0, x1, y1 = self.bounds_xy_m
        m = self.margin_m
        north, east, down = traj[:, 0], traj[:, 1], traj[:, 2]
        if (east.min() < x0 - m or east.max() > x1 + m or north.min() < y0 - m
                or north.max() > y1 + m):
            return "outside_map"
        if (-down).min() < -m or (-down).max() > self.max_altitude_m:
            return "bad_altitude"
        if len(traj) >= 2:
            step = float(np.max(np.linalg.norm(np.diff(traj, axis=0), axis=1)))
            if step > self.max_speed_m_s * intent.dt_s:
                return "too_fast"
        return None


@dataclass
class _Own:
    """What this side published for one of its vehicles: the latest state and intent,
    and when each recent state object was published (to recognise it on the bus)."""

    state: VehicleState
    intent: Intent | None
    published_s: float
    recent: OrderedDict[int, tuple[VehicleState, float]]


_RECENT_KEPT = 256  # own states remembered per vehicle: well over a lease at 20 Hz


def finite_state(state: VehicleState) -> bool:
    """Whether every number of ``state`` is finite (NaN/inf are never flown on nor shared)."""
    isfinite = math.isfinite
    return (isfinite(state.time_s) and all(map(isfinite, state.position_ned_m))
            and all(map(isfinite, state.velocity_ned_m_s)) and isfinite(state.yaw_rad)
            and isfinite(state.yaw_rate_rad_s))


class NeighbourGate:
    """The controller's bus, with the two rules of the module docstring applied.

    ``own_ids`` are the vehicles this side flies; ``clock`` and ``lease_s`` decide when
    one of them, no longer published, turns stale (the bus's own semantics).
    ``counters`` holds ``accepted`` (remote samples believed), ``dropped`` (by reason)
    and ``own_ignored`` (by reason); each remote sample is judged and counted once.
    """

    def __init__(self, bus: GatedBus, limits: PlausibilityLimits, own_ids: Iterable[int],
                 clock: Clock, lease_s: float = 1.0) -> None:
        if not lease_s > 0:
            raise ConfigError(f"gate lease_s must be > 0, got {lease_s}")
        self.bus = bus
        self.limits = limits
        self.own_ids = frozenset(int(v) for v in own_ids)
        self._clock = clock
        self._lease_s = lease_s
        self._own: dict[int, _Own] = {}
        self._now_s: float | None = None
        # per remote vehicle: the last sample judged (by identity) and its verdict
        self._judged: dict[int, tuple[VehicleState, Intent | None, str | None]] = {}
        self._last_good: dict[int, Neighbour] = {}
        self._own_seen: dict[int, tuple[VehicleState, bool]] = {}
        self._warned: set[str] = set()
        self.accepted = 0
        self.dropped: dict[str, int] = dict.fromkeys(DROP_REASONS, 0)
        self.own_ignored: dict[str, int] = dict.fromkeys(OWN_REASONS, 0)

    @classmethod
    def for_fleet(cls, bus: GatedBus, grid: Grid, vehicles: Mapping[int, tuple[float, float]],
                  max_speed_m_s: float, clock: Clock, lease_s: float = 1.0,
                  neighbour_ids: Iterable[int] = ()) -> NeighbourGate:
        """A gate for a fleet this side flies: ``vehicles`` maps id -> (radius_m,
        altitude_m); ``neighbour_ids`` are other vehicles of the mission flown elsewhere."""
        ids = [*vehicles, *neighbour_ids]
        limits = PlausibilityLimits.for_fleet(
            grid, ids, [r for r, _ in vehicles.values()], [a for _, a in vehicles.values()],
            max_speed_m_s)
        return cls(bus, limits, vehicles, clock, lease_s)

    @property
    def counters(self) -> dict[str, object]:
        """JSON-ready counters: accepted, dropped by reason, own_ignored by reason."""
        return {"accepted": self.accepted, "dropped": dict(self.dropped),
                "dropped_total": sum(self.dropped.values()),
                "own_ignored": dict(self.own_ignored),
                "own_ignored_total": sum(self.own_ignored.values())}

    def _warn_once(self, key: str, message: str, *args: object) -> None:
        if key not in self._warned:
            self._warned.add(key)
            logger.warning(message + " (counting further ones)", *args)

    def observe_time(self, time_s: float) -> None:
        """Advance "now" to the control loop's ``time_s`` when none of our vehicles is
        published (all landing or landed), so that the others' later samples are not
        judged to come from the future."""
        if math.isfinite(time_s):
            self._now_s = time_s if self._now_s is None else max(self._now_s, time_s)

    # -- the Bus protocol -----------------------------------------------------------
    def publish(self, state: VehicleState, intent: Intent | None = None) -> None:
        """Publish one of our vehicles (a non-finite state is dropped and counted: it
        would stop the bus's encoder, and nobody should believe it)."""
        self.publish_many(((state, intent),))

    def publish_many(self, items: Iterable[tuple[VehicleState, Intent | None]]) -> None:
        """:meth:`publish` for several vehicles, in one call to the bus (the
        controller's tick publishes its whole fleet at once)."""
        now_clock = self._clock.now()
        own_ids, own, isfinite = self.own_ids, self._own, math.isfinite
        passed = []
        for state, intent in items:
            if not finite_state(state):
                self.own_ignored["non_finite_publish"] += 1
                self._warn_once("own-nan", "vehicle %d: not publishing a non-finite state",
                                state.vehicle_id)
                continue
            newest = state.time_s
            if intent is not None and isfinite(intent.time_s):
                newest = max(newest, intent.time_s)
            self._now_s = newest if self._now_s is None else max(self._now_s, newest)
            vid = state.vehicle_id
            if vid in own_ids:
                mine = own.get(vid)
                if mine is None:
                    mine = own[vid] = _Own(state, intent, now_clock, OrderedDict())
                mine.state, mine.intent, mine.published_s = state, intent, now_clock
                recent = mine.recent
                recent[id(state)] = (state, now_clock)
                if len(recent) > _RECENT_KEPT:
                    recent.popitem(last=False)
            passed.append((state, intent))
        publish_all(self.bus, passed)

    def neighbours(self, own_id: int) -> list[Neighbour]:
        """What the controller may believe, sorted by id, without ``own_id``."""
        out: list[Neighbour] = []
        now_clock = self._clock.now()
        for nb in self.bus.neighbours(-1):
            vid = nb.state.vehicle_id
            if vid == own_id:
                continue
            if vid in self.own_ids:
                mine = self._own_entry(vid, nb, now_clock)
                if mine is not None:
                    out.append(mine)
                continue
            believed = self._remote(vid, nb)
            if believed is not None:
                out.append(believed)
        out.sort(key=lambda n: n.state.vehicle_id)
        return out

    def close(self) -> None:
        """Nothing of its own to release (the bus's owner closes the bus)."""

    # -- the rules ------------------------------------------------------------------
    def _own_entry(self, vid: int, nb: Neighbour, now_clock: float) -> Neighbour | None:
        """One of our vehicles as the bus lists it: kept when the bus holds a state we
        published (an older one on a lossy bus is fine), its staleness from when we
        published it; replaced by our latest when the bus holds anyone else's."""
        mine = self._own.get(vid)
        if mine is None:
            # the bus knows a vehicle we fly before we published it: someone else sent it
            if self._count_own_once(vid, nb.state, nb.stale, "not_published"):
                self._warn_once("own-unpub", "ignoring a remote state for vehicle %d, which "
                                "this GCS flies (not published yet)", vid)
            return None
        ours = mine.recent.get(id(nb.state))
        if ours is not None and ours[0] is nb.state:
            stale = now_clock - ours[1] > self._lease_s
            if nb.stale and not stale:
                # the bus believes our vehicle gone (its presence withdrawn by someone)
                if self._count_own_once(vid, nb.state, True, "remote_presence"):
                    self._warn_once("own-presence", "ignoring a presence change for "
                                    "vehicle %d, which this GCS flies", vid)
            return nb if nb.stale == stale else Neighbour(state=nb.state, intent=nb.intent,
                                                          stale=stale)
        if self._count_own_once(vid, nb.state, nb.stale, "remote_state"):
            self._warn_once("own-remote", "ignoring a remote state for vehicle %d, which "
                            "this GCS flies", vid)
        stale = now_clock - mine.published_s > self._lease_s
        return Neighbour(state=mine.state, intent=mine.intent, stale=stale)

    def _count_own_once(self, vid: int, state: VehicleState, stale: bool, reason: str) -> bool:
        seen = self._own_seen.get(vid)
        if seen is not None and seen[0] is state and seen[1] == stale:
            return False
        self._own_seen[vid] = (state, stale)
        self.own_ignored[reason] += 1
        return True

    def _remote(self, vid: int, nb: Neighbour) -> Neighbour | None:
        judged = self._judged.get(vid)
        if judged is not None and judged[0] is nb.state and judged[1] is nb.intent:
            reason = judged[2]
        else:
            reason = self.limits.check(nb.state, nb.intent, self._now_s, stale=nb.stale)
            self._judged[vid] = (nb.state, nb.intent, reason)
            if reason is None:
                self.accepted += 1
            else:
                self.dropped[reason] += 1
                self._warn_once(f"drop-{reason}", "dropping a neighbour state of vehicle %d: "
                                "%s", vid, reason.replace("_", " "))
        if reason is None:
            self._last_good[vid] = nb
            return nb
        last = self._last_good.get(vid)
        if last is None:
            return None
        # still there, but nothing new is believed: a stalled obstacle where it last was
        return Neighbour(state=last.state, intent=last.intent, stale=True)
