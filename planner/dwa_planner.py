"""The DWA as a :class:`planner.types.LocalPlanner` for one vehicle: the batched
:class:`planner.dwa.DwaBatch` with N = 1, fed from one vehicle's state, route and
perceived neighbours."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from planner.dwa import STATUS_OK, DwaBatch, DwaInput, DwaParams
from planner.errors import ConfigError
from planner.motion import command_to_setpoint, heading_from_state
from planner.prediction import neighbour_prediction, predict_constant_velocity
from planner.tracking import track_routes
from planner.types import DynamicObstacle, Grid, Neighbour, Path, Setpoint, VehicleState


def climb_rate(altitude_m: float, target_altitude_m: float, params: DwaParams) -> float:
    """Vertical channel: proportional altitude hold, limited to the climb rate."""
    rate = params.altitude_gain_1_s * (target_altitude_m - altitude_m)
    return max(-params.max_climb_rate_m_s, min(params.max_climb_rate_m_s, rate))


class DwaPlanner:
    """The :class:`planner.types.LocalPlanner` for one vehicle (the batch with N = 1).

    Neighbours and dynamic obstacles are moving obstacles predicted at constant velocity
    from their perceived state (stale neighbours held still), exactly as
    :class:`gcs.controller.SwarmController` predicts them for its batched DWA; neighbours
    that are neither stale nor stalled cooperate (see V_safe in the module docstring).
    """

    def __init__(self, grid: Grid, params: DwaParams, radius_m: float = 0.5,
                 altitude_m: float = 2.0) -> None:
        if radius_m <= 0:
            raise ConfigError("radius_m must be > 0")
        self.batch = DwaBatch(grid, params)
        self.params = params
        self.radius_m = radius_m
        self.altitude_m = altitude_m
        self.last_status = STATUS_OK

    def build_input(self, state: VehicleState, route: Path, neighbours: list[Neighbour],
                    obstacles: list[DynamicObstacle]) -> DwaInput:
        p = self.params
        north, east, _down = state.position_ned_m
        x, y = east, north
        track = track_routes([route.waypoints_m], np.zeros(1, dtype=np.int64),
                             np.array([x]), np.array([y]), p.lookahead_m,
                             np.array([self.radius_m]), self.batch.field)
        cap = math.sqrt(2.0 * p.brake_accel_m_s2 * max(track[0, 3] - 0.5 * p.goal_tolerance_m,
                                                        0.0))
        trajs: list[NDArray[np.float64]] = []
        radii: list[float] = []
        coop: list[bool] = []
        for nb in neighbours:
            trajs.append(neighbour_prediction(nb, state.time_s, p.steps, p.predict_dt_s,
                                              use_intent=False))
            radii.append(nb.intent.radius_m if nb.intent is not None else self.radius_m)
            coop.append(not nb.stale and not (nb.intent is not None and nb.intent.stalled))
        for ob in obstacles:
            pos = np.array(ob.position_at(state.time_s))
            trajs.append(predict_constant_velocity(pos, np.array(ob.velocity_m_s), p.steps,
                                                   p.predict_dt_s)[0])
            radii.append(ob.radius_m)
            coop.append(False)
        m = len(trajs)
        obs = np.stack(trajs) if m else np.zeros((0, p.steps + 1, 2))
        return DwaInput(
            x_m=np.array([x]), y_m=np.array([y]),
            theta_rad=np.array([heading_from_state(state)]),
            speed_m_s=np.array([min(state.speed_m_s, p.max_speed_m_s)]),
            omega_rad_s=np.array([-state.yaw_rate_rad_s]),
            radius_m=np.array([self.radius_m]), speed_cap_m_s=np.array([cap]),
            side=np.zeros(1, dtype=np.int64), target_x_m=track[:, 0],
            target_y_m=track[:, 1], obstacle_xy_m=obs,
            obstacle_radius_m=np.array(radii, dtype=float),
            obstacle_ptr=np.array([0, m], dtype=np.int64),
            obstacle_index=np.arange(m, dtype=np.int64),
            obstacle_cooperative=np.array(coop, dtype=bool),
        )

    def step(self, state: VehicleState, route: Path, neighbours: list[Neighbour],
             obstacles: list[DynamicObstacle]) -> Setpoint:
        inp = self.build_input(state, route, neighbours, obstacles)
        out = self.batch.choose(inp)
        self.last_status = int(out[0, 2])
        climb = climb_rate(-state.position_ned_m[2], self.altitude_m, self.params)
        return command_to_setpoint(state.time_s, float(inp.theta_rad[0]), float(out[0, 0]),
                                   float(out[0, 1]), climb, self.params.control_dt_s)


