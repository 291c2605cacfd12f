"""planner.types: the core records' own behaviour."""

from __future__ import annotations

import dataclasses

import pytest

from planner.types import VehicleState


def test_a_state_moved_to_a_position_is_what_replace_gives() -> None:
    """Every field of a state with no default left (each one checked by name, so a new
    field is covered too) carried over, the position alone changed, the original kept."""
    st = VehicleState(7, 12.5, (1.0, 2.0, -5.0), (0.5, -0.1, 0.2), 0.3, -0.2, True,
                      "OFFBOARD", False, 0.61)
    defaults = VehicleState(0, 0.0, (0.0, 0.0, 0.0))
    assert all(getattr(st, f.name) != getattr(defaults, f.name)
               for f in dataclasses.fields(VehicleState))
    moved = st.moved_to((1.5, 2.5, -5.0))
    assert moved == dataclasses.replace(st, position_ned_m=(1.5, 2.5, -5.0))
    assert type(moved) is VehicleState and st.position_ned_m == (1.0, 2.0, -5.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        moved.time_s = 0.0  # type: ignore[misc]
