"""Multi-UAV conflict detection and right-of-way rules (the paper's collision field, Eq. 13-16).

Detection
---------
Every vehicle shares its state and intent (predicted trajectory over ``t_i``) on the
state bus. For a pair ``(g, c)`` the *collision field* has an inner radius
``r1 + r2`` and a detection radius ``r_rule = r1 + r2 + (v1 + v2) t_i``, where the
fleet's maximum speed is used for every vehicle (so both vehicles of a pair always
agree on whether they are inside it). Outside ``r_rule`` a pair is low-risk and
nothing is done. Inside it the pair is *in conflict* when their shared predicted
trajectories come closer than ``r1 + r2 + safety_margin_m`` at some future step of
the horizon (the closest approach lies ahead, so they are closing) and they are not
vertically separated.

Azimuth classes
---------------
``a`` is the azimuth of the other vehicle ``c`` in ``g``'s body frame, positive to
the left (counter-clockwise). The paper's sectors, with their shared boundaries
assigned so that every angle has exactly one class:

* FRONT ``|a| < pi/36``;
* RIGHT ``-5pi/8 <= a <= -pi/36``;
* LEFT  ``pi/36 <= a < 5pi/8``;
* REAR  ``a >= 5pi/8`` or ``a < -5pi/8``.

Rule table (who manoeuvres)
---------------------------
Each vehicle evaluates the pair from both sides (it knows ``c``'s view of it from the
bus), so both vehicles reach the same verdict. In precedence order:

1. head-on (each sees the other in FRONT): both AVOID (turn); with ``climb_m > 0``
   (the upward option) the higher id instead climbs ``climb_m`` over the lower one and
   neither turns. That agreement holds until their horizontal paths no longer meet
   and they are no longer above each other, however far apart the climb has made them
   vertically (the DWA ignores vehicles ``vertical_separation_m`` or more apart);
2. ``c`` in ``g``'s FRONT: ``c`` keeps its state, ``g`` AVOIDs (and vice versa);
3. REAR: the front vehicle keeps its state, the rear one AVOIDs (both rear: the
   higher id avoids);
4. RIGHT: ``c`` has priority, ``g`` GIVES WAY (slows to ``give_way_speed_factor``
   of the maximum speed, 0.8 by default, and turns); LEFT: ``g`` has priority and
   keeps its state. Both RIGHT: both give way; both LEFT: the higher id gives way.

Every one of the 16 sector combinations leaves at least one vehicle manoeuvring.
A vehicle that is stalled (arrived, or stale on the bus) never manoeuvres; the other
always avoids it.

Side convention (never mirror manoeuvres)
-----------------------------------------
The paper's text gives "left" in one rule and "right" in its mirror image, which
contradicts itself for the same pair, so the side is decided here, per pair, by one
*deciding* vehicle: the lone avoider, or the lower id when both manoeuvre.

* The deciding vehicle turns RIGHT (starboard), as in COLREGs and the paper's "turn
  right" (``side_policy = "starboard"``, the default). One exception: when each sees
  the other on its RIGHT and the other is predicted to pass on its starboard side by
  more than ``starboard_band_m`` (lateral miss ``m = p_c - p_g`` at closest approach),
  it turns LEFT, which widens that miss instead of crossing over it: two vehicles
  passing starboard to starboard keep doing so rather than swapping sides in front of
  each other. (Applying that exception to every pair was measured to slow dense
  crowds down by half: the uniform starboard turn is what makes them circulate.)
  With ``"widen"`` it always turns away from the side the other passes on, starboard
  when ``|lateral miss| <= tie_offset_m``.
* When both manoeuvre, the deciding turn fixes a separation direction ``n`` (the
  lower id's left when it turns right) and the higher id turns whichever way moves it
  along ``n`` (:func:`partner_side`). Both moves push the pair apart along the same
  ``n``, so they can never cancel (the mirror case), whatever the headings; in a
  head-on encounter both turn starboard and pass port to port.

Uniform starboard turns also make dense symmetric encounters (the antipodal circle)
circulate like a roundabout instead of jamming; ``"widen"`` was measured to jam
there (see the experiment report).
Once agreed, a pair's roles are kept (``memory``) until the conflict ends (turning
changes the sectors, and the roles must not chatter), and its sides flip only when the
predicted lateral miss clearly says so (more than ``flip_offset_m`` the other way), so
perception noise cannot flip them.

Agreements decided elsewhere (``imposed``)
------------------------------------------
When a pair's two vehicles are flown by different ground stations, each computes the
pair from its own snapshot and memory, and the two could disagree. One of them, the
station flying the lower id, is the pair's authority and shares its agreement; the other
passes it to :func:`detect` as ``imposed``: such a pair is in conflict while it is within
the detection radius, with the authority's roles, sides and climb verbatim (a vehicle
that stalled since still keeps its state, as above). Without an imposed agreement a pair
is computed here, as always.

The rules only constrain the DWA; they never move or freeze a vehicle. A vehicle that
must manoeuvre gets its turn side (turns to the other side are removed from its
window), its DWA heading target rotated by ``avoid_angle_rad`` towards that side (so
it actually turns rather than merely not turning the wrong way), a speed cap when it
gives way, and a climb in the head-on case when enabled.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from enum import IntEnum
from typing import NamedTuple

import numpy as np
from numba import njit
from numpy.typing import NDArray

from planner.errors import ConfigError

FRONT_HALF_ANGLE_RAD = math.pi / 36.0
SIDE_LIMIT_RAD = 5.0 * math.pi / 8.0

TURN_RIGHT = -1
TURN_LEFT = 1
SIDE_POLICIES = ("starboard", "widen")


class Sector(IntEnum):
    FRONT = 0
    RIGHT = 1
    LEFT = 2
    REAR = 3


class Role(IntEnum):
    KEEP = 0
    AVOID = 1
    GIVE_WAY = 2


SECTORS = tuple(Sector)  # by value, without the enum constructor
ROLES = tuple(Role)


@dataclass(frozen=True)
class ConflictParams:
    """Collision-field and rule parameters (TOML table ``[conflict]``)."""

    horizon_s: float = 4.0
    fleet_max_speed_m_s: float = 1.5
    safety_margin_m: float = 0.3
    give_way_speed_factor: float = 0.8
    climb_m: float = 0.0
    vertical_separation_m: float = 1.0
    tie_offset_m: float = 0.05
    starboard_band_m: float = 0.5
    flip_offset_m: float = 1.0
    side_policy: str = "starboard"
    avoid_angle_rad: float = math.pi / 4.0

    def __post_init__(self) -> None:
        if self.side_policy not in SIDE_POLICIES:
            raise ConfigError(f"[conflict] side_policy must be one of {SIDE_POLICIES}, "
                              f"got {self.side_policy!r}")
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "side_policy":
                continue
            if not (isinstance(value, (int, float)) and math.isfinite(value)):
                raise ConfigError(f"[conflict] {f.name} must be a finite number, got {value!r}")
        for name in ("horizon_s", "fleet_max_speed_m_s", "vertical_separation_m"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"[conflict] {name} must be > 0")
        for name in ("safety_margin_m", "climb_m", "tie_offset_m", "starboard_band_m",
                     "flip_offset_m"):
            if getattr(self, name) < 0:
                raise ConfigError(f"[conflict] {name} must be >= 0")
        if not 0 <= self.avoid_angle_rad <= math.pi / 2:
            raise ConfigError("[conflict] avoid_angle_rad must be in [0, pi/2]")
        if not 0 < self.give_way_speed_factor <= 1:
            raise ConfigError("[conflict] give_way_speed_factor must be in (0, 1]")


def detection_radius_m(r1_m: float, r2_m: float, v1_m_s: float, v2_m_s: float,
                       horizon_s: float) -> float:
    """``r_rule = r1 + r2 + (v1 + v2) t_i``."""
    return r1_m + r2_m + (v1_m_s + v2_m_s) * horizon_s


def azimuth_rad(own_xy: NDArray[np.float64], own_theta_rad: NDArray[np.float64] | float,
                other_xy: NDArray[np.float64]) -> NDArray[np.float64]:
    """Bearing of ``other`` in ``own``'s body frame, wrapped to ``[-pi, pi)``, left positive."""
    d = np.asarray(other_xy, dtype=float) - np.asarray(own_xy, dtype=float)
    a = np.arctan2(d[..., 1], d[..., 0]) - np.asarray(own_theta_rad, dtype=float)
    return np.asarray((a + np.pi) % (2.0 * np.pi) - np.pi)


def classify(azimuth: float) -> Sector:
    """The sector of one azimuth (see the module docstring for the exact partition)."""
    a = azimuth
    if not -math.pi <= a < math.pi:  # wrap only when needed: exact boundaries stay exact
        a = (a + math.pi) % (2.0 * math.pi) - math.pi
    if abs(a) < FRONT_HALF_ANGLE_RAD:
        return Sector.FRONT
    if -SIDE_LIMIT_RAD <= a <= -FRONT_HALF_ANGLE_RAD:
        return Sector.RIGHT
    if FRONT_HALF_ANGLE_RAD <= a < SIDE_LIMIT_RAD:
        return Sector.LEFT
    return Sector.REAR


def rule(seen: Sector, seen_by_other: Sector, own_id: int, other_id: int) -> Role:
    """What the own vehicle does about the other: ``seen`` is where it sees the other,
    ``seen_by_other`` where the other sees it (the rule table in the module docstring)."""
    own_higher = own_id > other_id
    if seen == Sector.FRONT:
        return Role.AVOID
    if seen_by_other == Sector.FRONT:
        return Role.KEEP
    if seen == Sector.REAR and seen_by_other == Sector.REAR:
        return Role.AVOID if own_higher else Role.KEEP
    if seen_by_other == Sector.REAR:
        return Role.AVOID
    if seen == Sector.REAR:
        return Role.KEEP
    if seen == Sector.RIGHT:
        return Role.GIVE_WAY
    # seen == LEFT
    if seen_by_other == Sector.LEFT:
        return Role.GIVE_WAY if own_higher else Role.KEEP
    return Role.KEEP


def classify_array(azimuth: NDArray[np.float64]) -> NDArray[np.int64]:
    """:func:`classify` for an array of azimuths (sector numbers)."""
    a = np.asarray(azimuth, dtype=float)
    a = np.where((a >= -np.pi) & (a < np.pi), a, (a + np.pi) % (2.0 * np.pi) - np.pi)
    out = np.full(a.shape, int(Sector.REAR), dtype=np.int64)
    out[(a >= FRONT_HALF_ANGLE_RAD) & (a < SIDE_LIMIT_RAD)] = int(Sector.LEFT)
    out[(a >= -SIDE_LIMIT_RAD) & (a <= -FRONT_HALF_ANGLE_RAD)] = int(Sector.RIGHT)
    out[np.abs(a) < FRONT_HALF_ANGLE_RAD] = int(Sector.FRONT)
    return out


# _ROLE_TABLE[seen, seen_by_other, own_id_is_higher] = rule(...)
_ROLE_TABLE = np.array([[[int(rule(Sector(a), Sector(b), 1 + h, 2 - h)) for h in (0, 1)]
                         for b in range(4)] for a in range(4)], dtype=np.int64)


def lateral_offset_m(own_theta_rad: float, miss_m: NDArray[np.float64]) -> float:
    """Component of ``miss_m`` along the own vehicle's left-hand vector."""
    return float(miss_m[0]) * -math.sin(own_theta_rad) + float(miss_m[1]) * math.cos(own_theta_rad)


def avoid_side(own_theta_rad: float, miss_m: NDArray[np.float64], tie_offset_m: float,
               policy: str = "widen", starboard_band_m: float = 0.5) -> int:
    """The deciding vehicle's turn, ``TURN_RIGHT`` (-1) or ``TURN_LEFT`` (+1), for the miss
    ``m = p_other - p_own`` at closest approach: with ``policy="starboard"`` starboard
    unless the other passes more than ``starboard_band_m`` to starboard (then left, away
    from it); with ``"widen"`` the turn that widens the miss, starboard on a tie."""
    return _side_for(lateral_offset_m(own_theta_rad, miss_m), tie_offset_m, policy,
                     starboard_band_m)


def _side_for(lateral: float, tie_offset_m: float, policy: str, starboard_band_m: float) -> int:
    """:func:`avoid_side` from the lateral miss (the component along the own left)."""
    if policy == "starboard":
        return TURN_LEFT if lateral < -starboard_band_m else TURN_RIGHT
    if abs(lateral) <= tie_offset_m:
        return TURN_RIGHT
    return TURN_RIGHT if lateral > 0 else TURN_LEFT


def partner_side(theta_lo_rad: float, theta_hi_rad: float, side_lo: int) -> int:
    """The higher id's turn that moves it along the separation direction fixed by the
    lower id's turn ``side_lo`` (see :func:`joint_sides`)."""
    return _partner_for(math.cos(theta_hi_rad - theta_lo_rad), side_lo)


def _partner_for(cos_heading_difference: float, side_lo: int) -> int:
    """:func:`partner_side` from ``cos(theta_hi - theta_lo)``: the separation direction is
    ``n = sign * left_lo`` (``sign = 1`` when the lower id turns right), and a right turn
    moves the higher id along its right-hand vector, whose component along ``n`` is
    ``-sign * cos(theta_hi - theta_lo)``."""
    sign = 1.0 if side_lo == TURN_RIGHT else -1.0
    along = -sign * cos_heading_difference
    return TURN_RIGHT if along > 1e-9 else TURN_LEFT if along < -1e-9 else side_lo


def joint_sides(theta_lo_rad: float, theta_hi_rad: float, miss_m: NDArray[np.float64],
                tie_offset_m: float, policy: str = "widen",
                starboard_band_m: float = 0.5) -> tuple[int, int]:
    """Turns for a pair that both manoeuvre, decided once in the lower id's frame.

    ``miss_m`` is ``p_hi - p_lo`` at closest approach. The lower id turns as
    :func:`avoid_side` says; this fixes the separation direction
    ``n`` (the lower id's left when it turns right), and the higher id turns whichever
    way moves it along ``n``. Both moves push the pair apart along ``n``, so they can
    never cancel, whatever the tie zone or heading difference.
    """
    side_lo = avoid_side(theta_lo_rad, miss_m, tie_offset_m, policy, starboard_band_m)
    return side_lo, partner_side(theta_lo_rad, theta_hi_rad, side_lo)


@dataclass(frozen=True, eq=False)
class FleetSnapshot:
    """The fleet as perceived through the state bus, as arrays (N vehicles, K+1 steps).

    ``trajectory_xy_m[i, k]`` is vehicle ``i``'s shared predicted position (map frame)
    at ``k * dt_s`` from now; ``stalled`` marks vehicles that will not manoeuvre.
    """

    ids: NDArray[np.int64]
    xy_m: NDArray[np.float64]
    theta_rad: NDArray[np.float64]
    radius_m: NDArray[np.float64]
    altitude_m: NDArray[np.float64]
    trajectory_xy_m: NDArray[np.float64]
    dt_s: float
    stalled: NDArray[np.bool_]


class Conflict(NamedTuple):
    """One vehicle's view of one conflict: what it does about ``other_id``."""

    own_id: int
    other_id: int
    t_cpa_s: float
    miss_distance_m: float
    sector: Sector
    sector_seen_by_other: Sector
    role: Role
    side: int
    climb: bool


@dataclass(frozen=True, eq=False)
class Constraints:
    """What the rules allow each vehicle's DWA this tick (arrays aligned with the snapshot)."""

    side: NDArray[np.int64]
    speed_cap_m_s: NDArray[np.float64]
    climb_m: NDArray[np.float64]
    heading_offset_rad: NDArray[np.float64]
    conflicts: list[Conflict] = field(default_factory=list)


def close_pairs(snap: FleetSnapshot, params: ConflictParams) -> tuple[NDArray[np.int64],
                                                                      NDArray[np.int64]]:
    """Index pairs ``i < j`` inside the detection radius ``r_rule`` (fleet max speed)."""
    n = len(snap.ids)
    if n < 2:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty
    xy = np.ascontiguousarray(snap.xy_m, dtype=np.float64)
    iu, ju, unsure = _pairs_within(xy, np.ascontiguousarray(snap.radius_m, dtype=np.float64),
                                   2.0 * params.fleet_max_speed_m_s * params.horizon_s)
    if unsure.any():  # within rounding of r_rule: the distance itself decides
        u = np.nonzero(unsure)[0]
        d = xy[iu[u]] - xy[ju[u]]
        r_rule = (snap.radius_m[iu[u]] + snap.radius_m[ju[u]]
                  + 2.0 * params.fleet_max_speed_m_s * params.horizon_s)
        drop = u[~(np.hypot(d[:, 0], d[:, 1]) < r_rule)]
        iu, ju = np.delete(iu, drop), np.delete(ju, drop)
    return iu, ju


@njit(cache=True)
def _pairs_within(xy: NDArray[np.float64], radius: NDArray[np.float64], extra_m: float
                  ) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.bool_]]:
    """The pairs ``i < j`` (row-major) whose squared distance puts them inside
    ``r_i + r_j + extra_m``, or within rounding of it (``unsure``: the caller decides
    those by the distance itself)."""
    n = xy.shape[0]
    iu = np.empty(n * (n - 1) // 2, dtype=np.int64)
    ju = np.empty(n * (n - 1) // 2, dtype=np.int64)
    unsure = np.empty(n * (n - 1) // 2, dtype=np.bool_)
    c = 0
    for i in range(n):
        for j in range(i + 1, n):
            dx = xy[i, 0] - xy[j, 0]
            dy = xy[i, 1] - xy[j, 1]
            d2 = dx * dx + dy * dy
            r = radius[i] + radius[j] + extra_m
            inner = r * (1.0 - 1e-9)
            outer = r * (1.0 + 1e-9)
            if d2 <= outer * outer:
                iu[c] = i
                ju[c] = j
                unsure[c] = not (inner > 0.0 and d2 < inner * inner)
                c += 1
    return iu[:c], ju[:c], unsure[:c]


@njit(cache=True)
def _closest_approach(traj: NDArray[np.float64], iu: NDArray[np.int64], ju: NDArray[np.int64]
                      ) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
    """Per pair ``(iu[p], ju[p])`` of shared trajectories: the first step of closest
    approach, the distance then, and ``p_j - p_i`` then."""
    n = iu.shape[0]
    k_star = np.zeros(n, dtype=np.int64)
    d_min = np.empty(n)
    miss = np.empty((n, 2))
    for p in range(n):
        i, j = iu[p], ju[p]
        best = np.inf
        for k in range(traj.shape[1]):
            dx = traj[j, k, 0] - traj[i, k, 0]
            dy = traj[j, k, 1] - traj[i, k, 1]
            d2 = dx * dx + dy * dy
            if d2 < best:
                best = d2
                k_star[p] = k
                miss[p, 0] = dx
                miss[p, 1] = dy
        d_min[p] = math.sqrt(best)
    return k_star, d_min, miss


PairMemory = dict[tuple[int, int], tuple[Role, Role, int, int, bool]]
"""Per pair (lower id, higher id): the agreed roles, sides and whether the higher id
climbs, kept while in conflict."""


def _pair_mask(snap: FleetSnapshot, iu: NDArray[np.int64], ju: NDArray[np.int64],
               pairs: set[tuple[int, int]]) -> NDArray[np.bool_]:
    """Which of the index pairs ``(iu, ju)`` are among the id pairs ``pairs``."""
    a, b = snap.ids[iu], snap.ids[ju]
    stride = max(int(snap.ids.max()), *(hi for _, hi in pairs)) + 1
    pair_code = np.minimum(a, b) * stride + np.maximum(a, b)
    return np.isin(pair_code, [lo * stride + hi for lo, hi in pairs])


def _unstalled(role_i: int, role_j: int, stalled_i: bool, stalled_j: bool) -> tuple[int, int]:
    """A stalled vehicle (arrived, or stale on the bus) cannot manoeuvre, whatever was
    agreed before it stalled: the other avoids it."""
    if stalled_i:
        return int(Role.KEEP), int(Role.AVOID) if not stalled_j else int(Role.KEEP)
    if stalled_j:
        return int(Role.AVOID), int(Role.KEEP)
    return role_i, role_j


def detect(snap: FleetSnapshot, params: ConflictParams, memory: PairMemory | None = None,
           new_memory: PairMemory | None = None,
           imposed: PairMemory | None = None) -> list[Conflict]:
    """Every conflict, seen from both vehicles of each pair (two entries per pair).

    ``memory`` holds the previous tick's agreements; the pairs still in conflict are
    written to ``new_memory`` (pairs no longer in conflict are forgotten). ``imposed``
    holds agreements decided elsewhere (see the module docstring): they take the place
    of this side's computation for their pairs.
    """
    memory = memory if memory is not None else {}
    new_memory = new_memory if new_memory is not None else {}
    imposed = imposed if imposed is not None else {}
    iu, ju = close_pairs(snap, params)
    if len(iu) == 0:
        return []
    k_star, d_min, miss_all = _closest_approach(
        np.ascontiguousarray(snap.trajectory_xy_m, dtype=np.float64), iu, ju)
    safe = snap.radius_m[iu] + snap.radius_m[ju] + params.safety_margin_m
    vertical_ok = np.abs(snap.altitude_m[iu] - snap.altitude_m[ju]) < params.vertical_separation_m
    hit = (d_min < safe) & (k_star > 0) & vertical_ok
    climbing_pairs = {key for key, agreed in memory.items() if agreed[4]}
    if climbing_pairs:
        # a pair that agreed on a climb stays in conflict while its horizontal paths
        # still meet, or while they are still above each other, whatever the vertical
        # separation the climb has made: otherwise the climber would come straight back
        # down onto the other (and climb again: chatter)
        gap = np.hypot(*(snap.xy_m[ju] - snap.xy_m[iu]).T)
        hit |= (_pair_mask(snap, iu, ju, climbing_pairs)
                & (((d_min < safe) & (k_star > 0)) | (gap < safe)))
    if imposed:  # in conflict while within r_rule, as the authority decided
        hit |= _pair_mask(snap, iu, ju, set(imposed))
    out: list[Conflict] = []
    hits = np.nonzero(hit)[0]
    # everything per pair computed at once; the per-pair logic below uses plain Python
    # values (numpy scalars and enum constructors are slow at hundreds of pairs a tick)
    hi_, hj_ = iu[hits], ju[hits]
    th_i, th_j = snap.theta_rad[hi_], snap.theta_rad[hj_]
    miss = miss_all[hits]  # p_j - p_i at closest approach
    # lateral miss of the other, along each vehicle's own left-hand vector
    lat_i = (-miss[:, 0] * np.sin(th_i) + miss[:, 1] * np.cos(th_i)).tolist()
    lat_j = (miss[:, 0] * np.sin(th_j) - miss[:, 1] * np.cos(th_j)).tolist()
    cos_dth = np.cos(th_j - th_i).tolist()
    ids = snap.ids.tolist()
    stalled = snap.stalled.tolist()
    d = snap.xy_m[hj_] - snap.xy_m[hi_]
    bearing = np.arctan2(d[:, 1], d[:, 0])
    sec_ij = classify_array(bearing - th_i).tolist()
    sec_ji = classify_array(bearing + np.pi - th_j).tolist()
    i_higher = (snap.ids[hi_] > snap.ids[hj_]).astype(np.int64)
    roles_i = _ROLE_TABLE[sec_ij, sec_ji, i_higher].tolist()
    roles_j = _ROLE_TABLE[sec_ji, sec_ij, 1 - i_higher].tolist()
    t_cpa_all = (k_star[hits] * snap.dt_s).tolist()
    d_min_all = d_min[hits].tolist()
    tie, policy, flip = params.tie_offset_m, params.side_policy, params.flip_offset_m
    climbing = params.climb_m > 0
    keep, avoid = int(Role.KEEP), int(Role.AVOID)
    front, right = int(Sector.FRONT), int(Sector.RIGHT)
    for q, (i, j) in enumerate(zip(hi_.tolist(), hj_.tolist(), strict=True)):
        s_ij, s_ji = sec_ij[q], sec_ji[q]
        id_i, id_j = ids[i], ids[j]
        role_i, role_j = roles_i[q], roles_j[q]
        i_is_lo = id_i < id_j
        key = (id_i, id_j) if i_is_lo else (id_j, id_i)
        agreed = imposed.get(key)
        if agreed is not None:  # decided by the pair's authority, taken as it is
            role_lo, role_hi, side_lo, side_hi, climb = (int(agreed[0]), int(agreed[1]),
                                                         agreed[2], agreed[3], agreed[4])
            role_i, role_j = (role_lo, role_hi) if i_is_lo else (role_hi, role_lo)
            role_i, role_j = _unstalled(role_i, role_j, stalled[i], stalled[j])
            role_lo, role_hi = (role_i, role_j) if i_is_lo else (role_j, role_i)
        else:
            remembered = memory.get(key)
            if remembered is not None:
                # roles stay as first agreed while the conflict lasts (turning changes
                # sectors)
                role_lo, role_hi = int(remembered[0]), int(remembered[1])
                role_i, role_j = (role_lo, role_hi) if i_is_lo else (role_hi, role_lo)
            if stalled[i] or stalled[j]:
                role_i, role_j = _unstalled(role_i, role_j, stalled[i], stalled[j])
            role_lo, role_hi = (role_i, role_j) if i_is_lo else (role_j, role_i)
            lat_lo, lat_hi = (lat_i[q], lat_j[q]) if i_is_lo else (lat_j[q], lat_i[q])
            # two vehicles that each see the other on their RIGHT are passing starboard
            # to starboard: only they may turn left, away from each other (docstring)
            band = params.starboard_band_m if s_ij == right and s_ji == right else math.inf
            if role_lo != keep and role_hi != keep:
                side_lo = _side_for(lat_lo, tie, policy, band)
                if (remembered is not None and remembered[2] != side_lo
                        and abs(lat_lo) < flip):
                    side_lo = remembered[2]  # hysteresis: flip only on clear evidence
                side_hi = _partner_for(cos_dth[q], side_lo)
            else:
                side_lo = _side_for(lat_lo, tie, policy, band)
                side_hi = _side_for(lat_hi, tie, policy, band)
                if remembered is not None:
                    if remembered[2] != side_lo and abs(lat_lo) < flip:
                        side_lo = remembered[2]
                    if remembered[3] != side_hi and abs(lat_hi) < flip:
                        side_hi = remembered[3]
            # the upward option, decided once, when the pair first meets head-on: the
            # higher id climbs over the lower one, neither turns
            climb = (remembered[4] if remembered is not None
                     else climbing and s_ij == front and s_ji == front)
        if climb and not stalled[i] and not stalled[j]:
            role_lo, role_hi, side_lo, side_hi = keep, avoid, 0, 0
            role_i, role_j = (role_lo, role_hi) if i_is_lo else (role_hi, role_lo)
        new_memory[key] = (ROLES[role_lo], ROLES[role_hi], side_lo, side_hi, climb)
        t_cpa, d_m = t_cpa_all[q], d_min_all[q]
        side_i, side_j = (side_lo, side_hi) if i_is_lo else (side_hi, side_lo)
        out.append(Conflict(id_i, id_j, t_cpa, d_m, SECTORS[s_ij], SECTORS[s_ji],
                            ROLES[role_i], side_i, climb and id_i >= id_j))
        out.append(Conflict(id_j, id_i, t_cpa, d_m, SECTORS[s_ji], SECTORS[s_ij],
                            ROLES[role_j], side_j, climb and id_j >= id_i))
    return out


def resolve(snap: FleetSnapshot, params: ConflictParams, max_speed_m_s: float,
            memory: PairMemory | None = None, imposed: PairMemory | None = None
            ) -> tuple[Constraints, PairMemory]:
    """Constraints for every vehicle, and the updated side memory (``imposed``: see
    :func:`detect`).

    A vehicle in several conflicts takes the side of the most urgent one (smallest
    time to closest approach), the smallest speed cap and the largest climb.
    """
    new_memory: PairMemory = {}
    conflicts = detect(snap, params, memory, new_memory, imposed)
    n = len(snap.ids)
    side = [0] * n
    cap = [math.inf] * n
    climb = [0.0] * n
    urgency = [math.inf] * n
    index = {v: k for k, v in enumerate(snap.ids.tolist())}
    keep, give_way = Role.KEEP, Role.GIVE_WAY
    give_way_cap = params.give_way_speed_factor * max_speed_m_s
    for c in conflicts:
        role = c.role
        if role == keep:
            continue
        k = index[c.own_id]
        if c.t_cpa_s < urgency[k]:
            urgency[k] = c.t_cpa_s
            side[k] = c.side
        if role == give_way:
            cap[k] = min(cap[k], give_way_cap)
        if c.climb:
            climb[k] = max(climb[k], params.climb_m)
    side_a = np.array(side, dtype=np.int64)
    offset = side_a * params.avoid_angle_rad
    return Constraints(side_a, np.array(cap, dtype=float), np.array(climb, dtype=float),
                       offset.astype(float), conflicts), new_memory
