"""Line of sight as the route tracker judges it (planner.tracking.in_sight)."""

from __future__ import annotations

import numpy as np
import pytest

from planner.fields import fine_distance_field
from planner.tracking import PackedRoutes, in_sight, route_intents, track_routes
from planner.types import Grid

R = 0.4


def wall_field() -> tuple[np.ndarray, float, float, float]:
    """A 20 x 10 m map at 0.5 m cells with a wall of blocked squares at x in [9, 10],
    y in [0, 6]: a gap above it."""
    occ = np.zeros((20, 40), dtype=bool)
    occ[0:12, 18:20] = True
    grid = Grid(occ, 0.5, name="wall")
    f, res = fine_distance_field(grid)
    return f, res, 0.0, 0.0


@pytest.mark.parametrize(("target", "seen"), [((11.0, 4.0), False), ((11.0, 8.5), False),
                                              ((8.0, 8.5), True), ((6.0, 5.0), True)])
def test_a_target_round_the_walls_corner_is_out_of_sight(target: tuple[float, float],
                                                          seen: bool) -> None:
    """From beside the wall (x = 8.4, y = 5): points behind it and beyond its corner are
    not in sight; points up along its side and away from it are."""
    assert in_sight(8.4, 5.0, *target, R, wall_field()) is seen


def test_a_disc_already_closer_than_its_radius_needs_only_the_clearance_it_has() -> None:
    """0.25 m from the wall's face (its radius is 0.4 m): sliding up along the face keeps
    that clearance and is in sight; heading closer is not."""
    f = wall_field()
    assert in_sight(8.75, 3.0, 8.75, 5.5, R, f)
    assert not in_sight(8.75, 3.0, 8.85, 5.5, R, f)


def test_packed_routes_are_reused_only_for_the_very_same_arrays() -> None:
    """Packed once, the same arrays give the same packing back; one route replaced (even
    by an equal copy) gives a new one; tracking and intents read either form alike."""
    a = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 3.0]])
    b = np.array([[1.0, 1.0, 5.0], [1.0, 6.0, 5.0]])  # x, y, altitude: the third is left
    packed = PackedRoutes([a, b])
    assert packed.of([a, b]) is packed
    again = packed.of([a, b.copy()])
    assert again is not packed and again.flat.tolist() == packed.flat.tolist()
    assert packed.of([a]).ptr.tolist() == [0, 3]
    assert packed.ptr.tolist() == [0, 3, 5] and packed.flat.shape == (5, 2)
    seg = np.zeros(2, dtype=np.int64)
    x, y = np.array([1.0, 1.2]), np.array([0.1, 2.0])
    want = track_routes([a, b], seg, x, y, 1.5)
    assert track_routes(packed, seg, x, y, 1.5).tobytes() == want.tobytes()
    speed = np.array([1.0, 0.5])
    assert (route_intents(packed, seg, x, y, speed, 10, 0.1).tobytes()
            == route_intents([a, b], seg, x, y, speed, 10, 0.1).tobytes())
