"""The mission file (TOML): map, vehicles, limits, planner parameters, output.

This module is the format's reference and its public face; the work is done in
`gcs.mission_model` (the typed mission, the range of every number, what a mission
builds), `gcs.mission_reader` (each table read and checked, `load_mission`) and
`gcs.toml_reader` (values read with the line they came from).

A mission is loaded and validated in one go; every problem raises `MissionError` naming
the file, the line where we could find it, the table and the field, so the CLI prints
one line such as::

    examples/bad.toml:14: [[vehicles]] #2 field 'start': cell 3,4 is blocked on the map

`load_mission` is the one validation path of ``swarm check``, ``swarm run`` and
``swarm sim``: besides reading the file it builds everything ``swarm run`` builds from it
without opening a socket (the controller, DWA and conflict parameters, the sitl_fake
configuration, the zenoh bus configuration, the vehicles' connection URLs), so a file
that ``swarm check`` calls ok is one that ``swarm run`` accepts.

Coordinates in the file are map-frame metres (x grows with the grid column, y with the
row; see `planner.types`). Minimal example::

    [mission]
    name = "cross"

    [map]
    size_m = [30, 30]
    resolution_m = 0.5
    obstacles = [ { box = [12, 12, 18, 18] } ]

    [[vehicles]]
    id = 1
    start = [2, 15]
    goal = [28, 15]

Plausible ranges
----------------
Every number of the file must lie in its range (``[a, b]`` closed, ``(a, b]`` open at
``a``); anything else, NaN and infinity included, is refused. The same table, with what
each field means, is in ``docs/missions.md``; `RANGES` is the code's copy.

============================================  ==========================
field                                         range
============================================  ==========================
mission.time_limit_s                          [1, 86400] s
mission.arrival_radius_m                      [0.01, 100] m
mission.ready_timeout_s                       [0.1, 3600] s
mission.start_tolerance_m                     [0.01, 100] m
map.resolution_m                              [0.01, 100] m
map.size_m                                    (0, 100000] m
map.origin_m                                  [-1e+06, 1e+06] m
map.obstacles.coordinate_m                    [-1e+06, 1e+06] m
map.obstacles.radius_m                        (0, 100000] m
map.geo_origin.lat_deg                        (-90, 90) deg
map.geo_origin.lon_deg                        [-180, 180] deg
limits.max_speed_m_s                          [0.01, 50] m/s
limits.max_accel_m_s2                         [0.01, 50] m/s^2
limits.max_yaw_rate_rad_s                     [0.01, 10] rad/s
limits.max_climb_m_s                          [0.01, 20] m/s
planner.margin_m                              [0, 10] m
vehicles.start                                [-1e+06, 1e+06] m
vehicles.goal                                 [-1e+06, 1e+06] m
vehicles.altitude_m                           [0.5, 500] m
vehicles.radius_m                             [0.01, 50] m
vehicles.priority                             [-1000, 1000] (whole number)
vehicles.max_speed_m_s                        [0.01, 50] m/s, at most the [limits] one
vehicles.max_accel_m_s2                       [0.01, 50] m/s^2, at most the [limits] one
vehicles.max_climb_m_s                        [0.01, 20] m/s, at most the [limits] one
vehicles.connection.port                      [1, 65535] (whole number)
vehicles.connection.baud                      [50, 4e+06] (whole number)
obstacles.start                               [-1e+06, 1e+06] m
obstacles.velocity_m_s                        [-100, 100] m/s
obstacles.radius_m                            (0, 1000] m
obstacles.waypoints                           [-1e+06, 1e+06] m
obstacles.speed_m_s                           [0, 100] m/s
sitl.speedup                                  [0.01, 100]
sitl.home.lat_deg                             (-90, 90) deg
sitl.home.lon_deg                             [-180, 180] deg
sitl.home.alt_m                               [-500, 9000] m
sitl.faults.loss_in                           [0, 1]
sitl.faults.loss_out                          [0, 1]
sitl.faults.latency_s                         [0, 10] s
sitl.faults.cut                               [0, 86400] s
local_planner.stall_time_s                    [0.1, 3600] s
local_planner.stall_progress_m                (0, 100] m
local_planner.replan_cooldown_s               [0.1, 3600] s
local_planner.block_radius_m                  (0, 100] m
local_planner.max_obstacles                   [1, 1000] (whole number)
local_planner.intent_speed_factor             (0, 1]
local_planner.velocity_lag_s                  [0, 10] s
local_planner.lag_headroom                    [0, 10]
local_planner.lag_deadband_m_s                [0, 10] m/s
local_planner.unstick_after_s                 [0, 60] s
local_planner.unstick_speed_factor            (0, 1]
local_planner.make_way_m                      [0, 50] m
local_planner.landing_m                       [0, 50] m
local_planner.detour_after_s                  [0.1, 3600] s
local_planner.unloop_s                        [0.1, 3600] s
local_planner.around_hovering_m               [0, 1000] m
local_planner.around_detour_m                 [0, 1000] m
dwa.max_yaw_accel_rad_s2                      (0, 100] rad/s^2
dwa.brake_accel_m_s2                          (0, 100] m/s^2
dwa.brake_yaw_accel_rad_s2                    (0, 100] rad/s^2
dwa.control_dt_s                              [0.005, 1] s
dwa.horizon_s                                 (0, 60] s
dwa.predict_dt_s                              [0.005, 1] s
dwa.v_samples                                 [2, 101] (whole number)
dwa.omega_samples                             [2, 101] (whole number)
dwa.heading_weight                            [0, 1000]
dwa.clearance_weight                          [0, 1000]
dwa.velocity_weight                           [0, 1000]
dwa.progress_weight                           [0, 1000]
dwa.side_weight                               [0, 1000]
dwa.clearance_cap_m                           (0, 100] m
dwa.safety_margin_m                           [0, 10] m
dwa.veto_time_s                               [0, 60] s
dwa.lookahead_m                               (0, 1000] m
dwa.goal_tolerance_m                          (0, 100] m
dwa.altitude_gain_1_s                         (0, 100] 1/s
conflict.horizon_s                            (0, 60] s
conflict.fleet_max_speed_m_s                  (0, 50] m/s
conflict.safety_margin_m                      [0, 10] m
conflict.give_way_speed_factor                (0, 1]
conflict.climb_m                              [0, 100] m
conflict.vertical_separation_m                (0, 100] m
conflict.tie_offset_m                         [0, 10] m
conflict.starboard_band_m                     [0, 100] m
conflict.flip_offset_m                        [0, 100] m
conflict.avoid_angle_rad                      [0, 1.5708] rad
safety.margin_m                               [0, 2] m
safety.response_tau_s                         (0, 5] s
safety.latency_s                              [0, 2] s
safety.rollout_dt_s                           [0.005, 0.5] s
safety.escape_speed_m_s                       (0, 10] m/s
safety.return_speed_m_s                       (0, 10] m/s
safety.jitter_sigmas                          [0, 10]
passages.pass_width_m                         [0, 50] m
passages.pass_slack_m                         [0, 50] m
passages.two_way_slack_m                      [0, 50] m
passages.two_way_length_m                     [0, 1000] m
passages.sample_m                             [0.05, 1] m
passages.approach_m                           [0, 200] m
passages.approach_speed_m_s                   (0, 50] m/s
passages.slot_spacing_m                       [0, 10] m
passages.turn_s                               [0, 60] s
passages.max_wait_s                           [0, 3600] s
passages.lane_before_m                        [0, 50] m
passages.exit_lane_m                          [0, 50] m
passages.lane_clear_m                         [0, 10] m
passages.corner_speed_m_s                     (0, 50] m/s
============================================  ==========================

A vehicle's ``start`` may be ``"current"``: ``swarm run`` then plans its route from the
position the vehicle reports after connecting (`gcs.preflight`), with the checks a
written start gets; every written start must match the reported position within
``[mission] start_tolerance_m`` (default 1 m) or nothing arms. ``[map] geo_origin =
[lat_deg, lon_deg]`` pins the map's 0, 0 to the Earth (a geographic mission): every
vehicle's LOCAL_NED origin must then lie there. A geographic mission may give a vehicle's
``start_geo`` / ``goal_geo = [lat_deg, lon_deg]`` instead of ``start`` / ``goal`` (in the
ranges of geo_origin; converted flat-earth, `gcs.geo`), and its ``[map] geojson`` is in
WGS84 [longitude, latitude] as RFC 7946 says; without geo_origin a GeoJSON file is in
map-frame metres [x, y].

Beyond single numbers: a map has at most `planner.grid.MAX_GRID_CELLS` (16 M) cells;
a vehicle's ``radius_m + margin_m`` spans at most `MAX_INFLATION_CELLS` cells; a vehicle
must fit in the map (2 x radius_m <= the map's smaller side); two vehicles' starts (and
goals) are at least r1 + r2 apart; ``[dwa]`` horizon_s / predict_dt_s is at most
`MAX_DWA_STEPS`; strings are at most `MAX_STRING` characters. ``[dwa] closest_ds``
(boolean, default false) selects the paper's DS in Eq. 6 (see `planner.dwa`);
``[passages] enabled`` and ``centre_single_track`` (booleans, default true) switch the
narrow passages' timetable and the route down a single-track passage's middle;
``[local_planner] name`` is ``dwa``, ``dwa-jps`` (the paper's baseline) or
``dwa-jps-coop``.
"""

from __future__ import annotations

from gcs.mission_model import (
    CURRENT,
    RANGES,
    BusSpec,
    Limits,
    Mission,
    MissionError,
    ObstacleSpec,
    SitlSpec,
    VehicleSpec,
    bus_config,
    controller_params,
    placement_problem,
)
from gcs.mission_reader import (
    BUS_KEYS,
    FAULT_KEYS,
    LIMIT_KEYS,
    MISSION_KEYS,
    OBSTACLE_KEYS,
    SITL_KEYS,
    VEHICLE_KEYS,
    load_mission,
    param_fields,
)

__all__ = [
    "BUS_KEYS", "CURRENT", "FAULT_KEYS", "LIMIT_KEYS", "MISSION_KEYS", "OBSTACLE_KEYS",
    "RANGES", "SITL_KEYS", "VEHICLE_KEYS", "BusSpec", "Limits", "Mission", "MissionError",
    "ObstacleSpec", "SitlSpec", "VehicleSpec", "bus_config", "controller_params",
    "load_mission", "param_fields", "placement_problem",
]
