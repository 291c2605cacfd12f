"""The controller's parameters and records: its modes, what it needs of the state bus
(`Bus`, and `publish_all` through it), its parameters (`ControllerParams`), a
controlled vehicle (`VehicleSpec`, with its own flight limits in a mixed fleet) and its
progress (`VehicleStatus`). The control loop itself is
`gcs.controller.SwarmController`, which re-exports these names."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

from planner.conflict import ConflictParams
from planner.dwa import DwaParams
from planner.errors import ConfigError
from planner.passages import PassageParams
from planner.safety import ShieldParams
from planner.types import Intent, Neighbour, Path, VehicleState

MODES = ("conflict", "dwa-jps", "dwa-jps-coop")
# the paper's baseline: JPS routes + DWA + the shield, the others known only from their
# measured position and velocity (see the module docstring)
ISOLATED_MODES = ("dwa-jps",)


class Bus(Protocol):
    """The part of :class:`links.statebus.StateBus` the controller uses."""

    def publish(self, state: VehicleState, intent: Intent | None = None) -> None: ...

    def neighbours(self, own_id: int) -> list[Neighbour]: ...


def publish_all(bus: Bus, items: Sequence[tuple[VehicleState, Intent | None]]) -> None:
    """Publish ``items`` (state, intent) through ``bus``: in one call where the bus takes
    a batch (``publish_many``), else one by one."""
    many = getattr(bus, "publish_many", None)
    if many is not None:
        many(items)
    else:
        for state, intent in items:
            bus.publish(state, intent)


@dataclass(frozen=True)
class ControllerParams:
    """Control-loop parameters: mode, recovery and perception range."""

    mode: str = "conflict"
    stall_time_s: float = 5.0
    stall_progress_m: float = 0.3
    replan_cooldown_s: float = 5.0
    block_radius_m: float = 2.5
    max_obstacles: int = 12
    intent_speed_factor: float = 1.0
    velocity_lag_s: float = 0.25
    lag_headroom: float = 0.0
    lag_deadband_m_s: float = 0.0
    """The lag compensation ignores this much of the difference between the planned and
    the measured velocity (a soft dead band): about three standard deviations of the
    measured velocity's noise. Measured in the stress suite: with 0.05 m/s white noise
    and none, the compensation (2.5 times the difference at the defaults) made vehicles
    held in a queue random-walk into each other."""
    detour_after_s: float = 8.0
    unstick_after_s: float = 0.5
    unstick_speed_factor: float = 0.4
    make_way_m: float = 2.5
    landing_m: float = 2.0
    """Within this of its goal a vehicle makes no manoeuvre of the rules (the DWA still
    avoids everyone): measured in the pillars family, a vehicle turning away from one
    that had landed beside its goal circled that one for good."""
    around_hovering_m: float = 8.0
    """Once a second a vehicle looks this far along its route for vehicles that hold
    still on it (arrived ones, hovering at their goals, within both radii of the route;
    not those about its own goal, which make way when it lands); where there is one, it
    takes a route around all of them, kept when at most ``around_detour_m`` longer than
    what is left of its own (0: never). Measured in the bottleneck family: the last
    vehicles through threaded a field of fifty arrived ones for 40 s."""
    around_detour_m: float = 4.0
    unloop_s: float = 5.0
    """A vehicle that went round a full circle (its heading, at speed) without getting
    closer to its goal flies straight along its route, as a multirotor can, instead of
    on the DWA's arcs, for this long or until a metre closer to its goal: measured in the
    gridmap family, a vehicle turning right (the rules' side, then the only turns its
    window held) went round and round a target beside it until the time ran out."""
    dwa: DwaParams = field(default_factory=DwaParams)
    conflict: ConflictParams = field(default_factory=ConflictParams)
    safety: ShieldParams = field(default_factory=ShieldParams)
    passages: PassageParams = field(default_factory=PassageParams)

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ConfigError(f"unknown controller mode {self.mode!r}; choose one of: "
                              + ", ".join(MODES))
        for name in ("stall_time_s", "stall_progress_m", "replan_cooldown_s",
                     "block_radius_m", "unloop_s"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ConfigError(f"{name} must be a finite number > 0, got {value!r}")
        for name in ("around_hovering_m", "around_detour_m"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and 0 <= value <= 1000):
                raise ConfigError(f"{name} must be in [0, 1000] m, got {value!r}")
        if not (isinstance(self.landing_m, (int, float)) and 0 <= self.landing_m <= 50):
            raise ConfigError(f"landing_m must be in [0, 50] m, got {self.landing_m!r}")
        if not (self.velocity_lag_s >= 0 and self.lag_headroom >= 0):
            raise ConfigError("velocity_lag_s and lag_headroom must be >= 0")
        if not (isinstance(self.lag_deadband_m_s, (int, float))
                and 0 <= self.lag_deadband_m_s <= 10):
            raise ConfigError(f"lag_deadband_m_s must be in [0, 10] m/s, got "
                              f"{self.lag_deadband_m_s!r}")
        if not 0 < self.intent_speed_factor <= 1:
            raise ConfigError("intent_speed_factor must be in (0, 1]")
        if int(self.max_obstacles) != self.max_obstacles or self.max_obstacles < 1:
            raise ConfigError("max_obstacles must be an integer >= 1")


@dataclass(frozen=True)
class VehicleSpec:
    """A controlled vehicle: id, goal (map frame), cruise altitude and radius, and its own
    flight limits where they are tighter than the fleet's (None: the DWA's, the fleet's).
    Its own speed caps what it is commanded (and the intent it shares), its acceleration
    how fast a command may grow, its climb rate its vertical command; braking, and the
    conflict rules' collision field, keep the fleet's limits (the field is sized by the
    fleet's maximum speed, as the paper's is)."""

    vehicle_id: int
    goal_xy_m: tuple[float, float]
    altitude_m: float = 2.0
    radius_m: float = 0.5
    max_speed_m_s: float | None = None
    max_accel_m_s2: float | None = None
    max_climb_m_s: float | None = None

    def __post_init__(self) -> None:
        if self.radius_m <= 0:
            raise ConfigError(f"vehicle {self.vehicle_id}: radius_m must be > 0")
        for name in ("max_speed_m_s", "max_accel_m_s2", "max_climb_m_s"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value > 0):
                raise ConfigError(f"vehicle {self.vehicle_id}: {name} must be > 0, got {value}")


@dataclass
class VehicleStatus:
    """Controller-owned progress of one vehicle (read by reports)."""

    route: Path
    planned_length_m: float
    segment: int = 0
    speed_cmd_m_s: float = 0.0
    omega_cmd_rad_s: float = 0.0
    theta_cmd_rad: float | None = None
    arrived: bool = False
    arrival_time_s: float | None = None
    best_remaining_m: float = math.inf
    last_progress_s: float = 0.0
    last_replan_s: float = -math.inf
    replans: int = 0
    no_admissible_ticks: int = 0
    cross_track_m: float = 0.0
    remaining_m: float = math.inf
    held_s: float = 0.0
    made_way: bool = False
    held_still_s: float = 0.0
    spin_rad: float = 0.0
    """Signed heading change flown (at speed) since it last got closer to its goal."""
    spin_goal_m: float = math.inf
    """Its distance to the goal then."""
    last_theta_rad: float | None = None
    unloop_until_s: float = -math.inf
    """Until when it flies straight along its route (it went round a full circle)."""
    unloop_goal_m: float = math.inf
    """Its distance to the goal when it went round a full circle."""
    around_check_s: float = -math.inf
    """When it next looks for vehicles holding still in its way."""
