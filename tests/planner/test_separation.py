"""The pairs' barrier (planner.separation): closing in no faster than the gap allows."""

from __future__ import annotations

import numpy as np
import pytest

from planner.errors import ConfigError
from planner.separation import PairBarrier

R = 0.4


def one_pair(gap_m: float, command: tuple[float, float], cooperative: bool = True,
             nb_velocity: tuple[float, float] = (0.0, 0.0), nb_id: int = 2,
             barrier: PairBarrier | None = None, deadband_m_s: float = 0.0,
             ) -> tuple[np.ndarray, list[int]]:
    """Vehicle 1 at the origin, its neighbour ``gap_m`` beyond both radii on +x."""
    b = barrier or PairBarrier(rate_1_s=4.0, rise_m_s=0.3)
    out, changed = b.apply(
        np.array([1]), np.zeros((1, 2)), np.zeros((1, 2)), np.array([command], dtype=float),
        np.array([R]),
        np.array([nb_id]), np.array([[2 * R + gap_m, 0.0]]), np.array([nb_velocity]),
        np.array([R]), np.array([cooperative]), np.array([0, 1]), np.array([0]), 0.1,
        deadband_m_s)
    return out[0], changed.tolist()


@pytest.mark.parametrize(("gap_m", "changed"), [(0.24, True), (0.26, False)])
def test_closing_in_on_a_cooperating_neighbour_is_cut_to_half_the_rate_times_the_gap(
        gap_m: float, changed: bool) -> None:
    """0.5 m/s straight at a cooperating neighbour: allowed 4/s * 1/2 * gap, so 0.48 m/s
    at 0.24 m and everything at 0.26 m."""
    out, which = one_pair(gap_m, (0.5, 0.0))
    assert (which == [0]) is changed
    assert out[0] == pytest.approx(min(0.5, 2.0 * gap_m))
    assert out[1] == 0.0


@pytest.mark.parametrize(("gap_m", "changed"), [(0.12, True), (0.13, False)])
def test_one_holding_still_takes_none_of_the_gap_so_the_vehicle_takes_all(
        gap_m: float, changed: bool) -> None:
    out, which = one_pair(gap_m, (0.5, 0.0), cooperative=False)
    assert (which == [0]) is changed
    assert out[0] == pytest.approx(min(0.5, 4.0 * gap_m))


def test_at_no_gap_nothing_closes_in_and_nothing_is_pushed() -> None:
    """Touching (and overlapping, as noise may show it): the way in is cut, the way
    along and the way out stay, and a command that is already clear is not pushed."""
    for gap in (0.0, -0.05):
        along, _ = one_pair(gap, (0.3, 0.4))
        assert along == pytest.approx([0.0, 0.4])
        out, which = one_pair(gap, (-0.2, 0.1))
        assert out.tolist() == [-0.2, 0.1] and which == []
        hover, which = one_pair(gap, (0.0, 0.0))
        assert hover.tolist() == [0.0, 0.0] and which == []


@pytest.mark.parametrize(("away_m_s", "allowed"), [(0.1, 0.0), (0.3, 0.15), (0.5, 0.35)])
def test_a_neighbour_moving_away_opens_room_beyond_the_noise(away_m_s: float,
                                                            allowed: float) -> None:
    """At no gap, a neighbour flying off at 0.3 m/s with a 0.15 m/s velocity dead band
    lets the vehicle follow at 0.15 m/s; 0.1 m/s away is within the noise."""
    out, _ = one_pair(0.0, (1.0, 0.0), nb_velocity=(away_m_s, 0.0), deadband_m_s=0.15)
    assert out[0] == pytest.approx(allowed)


@pytest.mark.parametrize(("flying_m_s", "allowed_m_s"),
                         [(0.0, 0.675), (0.1, 0.425), (0.195, 0.2), (0.3, 0.2)])
def test_a_vehicle_still_slower_than_the_limit_gets_the_same_feed_forward(
        flying_m_s: float, allowed_m_s: float) -> None:
    """At 0.1 m from a cooperating neighbour the limit is 0.2 m/s. A vehicle flying in
    slower may be commanded 2.5 times the shortfall more, beyond a 0.01 m/s dead band
    (as the controller's lag compensation asks more than its plan): 0.675 m/s from rest,
    0.425 m/s at 0.1 m/s; within the dead band of the limit, or faster, just the limit."""
    b = PairBarrier()
    out, _ = b.apply(
        np.array([1]), np.zeros((1, 2)), np.array([[flying_m_s, 0.0]]), np.array([[1.0, 0.0]]),
        np.array([R]), np.array([2]), np.array([[2 * R + 0.1, 0.0]]), np.zeros((1, 2)),
        np.array([R]), np.array([True]), np.array([0, 1]), np.array([0]), 0.1,
        deadband_m_s=0.01, lag_gain=2.5)
    assert out[0, 0] == pytest.approx(allowed_m_s)


def test_dynamic_obstacles_are_the_local_planners() -> None:
    out, which = one_pair(0.0, (1.0, 0.0), nb_id=-1)
    assert out.tolist() == [1.0, 0.0] and which == []


def test_the_gap_estimate_follows_a_sample_down_at_once_and_rises_slowly() -> None:
    """A noisy sample 0.15 m wider after one at 0.05 m raises the estimate by 0.03 m
    (0.3 m/s over 0.1 s) only; a pair opening at 0.5 m/s raises it by 0.05 m more; a
    lower sample sets it; a pair unseen once is forgotten."""
    b = PairBarrier(rate_1_s=4.0, rise_m_s=0.3)
    for gap_m, away_m_s, want in ((0.05, 0.0, 0.05), (0.2, 0.0, 0.08), (0.3, 0.5, 0.16),
                                  (0.02, 0.5, 0.02)):
        one_pair(gap_m, (0.0, 0.0), barrier=b, nb_velocity=(away_m_s, 0.0))
        assert b._gap.tolist() == [pytest.approx(want)]
    one_pair(0.2, (0.0, 0.0), barrier=b, nb_id=-1)  # no pair of vehicles this time
    assert b._gap.tolist() == []
    one_pair(0.2, (0.0, 0.0), barrier=b)
    assert b._gap.tolist() == [pytest.approx(0.2)]
    # and apply uses it: after a sample at 0.05 m, a noisy 0.2 m allows 2 * 0.08 m/s
    b2 = PairBarrier(rate_1_s=4.0, rise_m_s=0.3)
    one_pair(0.05, (0.0, 0.0), barrier=b2)
    out, _ = one_pair(0.2, (0.5, 0.0), barrier=b2)
    assert out[0] == pytest.approx(2.0 * 0.08)


def test_squeezed_between_two_the_vehicle_keeps_only_the_way_along() -> None:
    """Neighbours touching on both sides (+x and -x): a command across loses its x part
    and keeps its y part, whichever side it heads to."""
    b = PairBarrier()
    nb_xy = np.array([[2 * R, 0.0], [-2 * R, 0.0]])
    for cmd in ((0.5, 0.3), (-0.5, 0.3)):
        out, which = b.apply(
            np.array([1]), np.zeros((1, 2)), np.zeros((1, 2)), np.array([cmd]), np.array([R]),
            np.array([2, 3]), nb_xy, np.zeros((2, 2)), np.array([R, R]),
            np.array([True, True]), np.array([0, 2]), np.array([0, 1]), 0.1)
        assert which == [0]
        assert out[0] == pytest.approx([0.0, 0.3])


def ratchet_flight(barrier: PairBarrier | None, seed: int, ticks: int = 1200) -> float:
    """Two vehicles 0.3 m apart, each seeing both positions with 0.05 m and velocities
    with 0.05 m/s of white noise, each flying a controller that creeps in (0.1 m/s)
    whenever the gap *looks* wider than 0.1 m (as the branches' margins do); the
    smallest true gap over two minutes (velocities follow the commands at once)."""
    rng = np.random.default_rng(seed)
    pos = np.array([[0.0, 0.0], [2 * R + 0.3, 0.0]])
    cmd = np.zeros((2, 2))
    ids, radius = np.array([1, 2]), np.array([R, R])
    smallest = np.inf
    for _ in range(ticks):
        seen = pos + rng.normal(0.0, 0.05, pos.shape)
        seen_v = cmd + rng.normal(0.0, 0.05, pos.shape)
        d = seen[1] - seen[0]
        gap = float(np.hypot(*d)) - 2 * R
        u = d / np.hypot(*d)
        cmd = np.array([0.1 * u, -0.1 * u]) if gap > 0.1 else np.zeros((2, 2))
        if barrier is not None:
            cmd, _ = barrier.apply(ids, seen, seen_v, cmd, radius, ids, seen, seen_v, radius,
                                   np.array([True, True]), np.array([0, 1, 2]),
                                   np.array([1, 0]), 0.1, deadband_m_s=0.15)
        pos = pos + 0.1 * cmd
        smallest = min(smallest, float(np.hypot(*(pos[1] - pos[0]))) - 2 * R)
    return smallest


@pytest.mark.parametrize("seed", range(5))
def test_perception_noise_no_longer_ratchets_a_pair_into_contact(seed: int) -> None:
    """Without the barrier the creeping pair touches (the flight is a real hazard);
    with it, the true gap stays open."""
    assert ratchet_flight(None, seed) < 0.0
    assert ratchet_flight(PairBarrier(), seed) > 0.0


@pytest.mark.parametrize(("gap_m", "closing"), [(0.04, False), (0.06, True)])
def test_the_buffer_is_kept_beyond_both_radii(gap_m: float, closing: bool) -> None:
    """With a 0.05 m buffer (the controller's: the shield's margin), a vehicle 0.04 m from
    its neighbour's disc may not close in at all, one 0.06 m from it may, at the rate
    times the gap beyond the buffer (under noise, closing in at the limit right to the
    disc touched it: pillars-22 of swarm stress)."""
    out, _ = one_pair(gap_m, (0.5, 0.0), barrier=PairBarrier(4.0, 0.3, buffer_m=0.05))
    assert bool(out[0] > 0.0) is closing
    assert out[0] == pytest.approx(max(0.0, 2.0 * (gap_m - 0.05)))


def test_a_buffer_out_of_range_is_refused() -> None:
    for bad in (-0.01, 2.5):
        with pytest.raises(ConfigError):
            PairBarrier(buffer_m=bad)


@pytest.mark.parametrize(("away_m_s", "allowed_m_s"), [
    (0.55, 0.2),            # a leader's speed below the drop is no room at all
    (0.69, 0.2),
    (0.71, 0.2 + 0.01),     # just above it, what is left of it is
    (1.0, 0.2 + 0.3),
])
def test_a_leader_moving_away_is_room_only_beyond_what_its_braking_can_take_back(
        away_m_s: float, allowed_m_s: float) -> None:
    """0.1 m behind a cooperating leader flying off, the follower may close in at 2 x
    0.1 m/s plus what is left of the leader's speed once it has braked for 0.35 s at
    2 m/s^2 (0.7 m/s): bottleneck-15 of swarm stress touched, 0.1 m apart, when the
    leader stopped while the one behind still flew at 0.6 m/s into its room."""
    barrier = PairBarrier(rate_1_s=4.0, rise_m_s=0.3, credit_drop_m_s=0.7)
    out, which = one_pair(0.1, (0.9, 0.0), nb_velocity=(away_m_s, 0.0), barrier=barrier)
    assert which == [0]
    assert out[0] == pytest.approx(allowed_m_s)


@pytest.mark.parametrize("bad", [-0.1, float("inf"), float("nan")])
def test_the_credit_drop_is_checked(bad: float) -> None:
    with pytest.raises(ConfigError, match="credit_drop_m_s"):
        PairBarrier(credit_drop_m_s=bad)


def numpy_barrier(state: dict[str, np.ndarray], b: PairBarrier, own_ids: np.ndarray,
                  xy: np.ndarray, vel: np.ndarray, cmd: np.ndarray, radius: np.ndarray,
                  nb_ids: np.ndarray, nb_xy: np.ndarray, nb_vel: np.ndarray,
                  nb_r: np.ndarray, coop: np.ndarray, ptr: np.ndarray, index: np.ndarray,
                  dt: float, dead: float, lag_gain: float | np.ndarray,
                  ) -> tuple[np.ndarray, np.ndarray]:
    """What PairBarrier.apply computed with numpy before its compiled pass; ``state``
    holds the estimates (keys, gap) across calls."""
    n = len(own_ids)
    rows = np.repeat(np.arange(n), np.diff(ptr))
    cols = np.asarray(index, dtype=np.int64)
    rows, cols = rows[nb_ids[cols] >= 0], cols[nb_ids[cols] >= 0]
    out = np.array(cmd, dtype=float, copy=True)
    e = xy[rows] - nb_xy[cols]
    d = np.maximum(np.hypot(e[:, 0], e[:, 1]), 1e-9)
    nx, ny = e[:, 0] / d, e[:, 1] / d
    keys = own_ids[rows] * (1 << 32) + nb_ids[cols]
    away = -(nx * nb_vel[cols, 0] + ny * nb_vel[cols, 1])
    opening = nx * vel[rows, 0] + ny * vel[rows, 1] + away - np.sqrt(2.0) * dead
    gap = d - radius[rows] - nb_r[cols]
    if len(state["keys"]) and len(keys):
        pos = np.minimum(np.searchsorted(state["keys"], keys), len(state["keys"]) - 1)
        seen = state["keys"][pos] == keys
        rise = (np.maximum(opening[seen], 0.0) + b.rise_m_s) * dt
        gap[seen] = np.minimum(gap[seen], state["gap"][pos[seen]] + rise)
    order = np.argsort(keys, kind="stable")
    state["keys"], state["gap"] = keys[order], gap[order]
    share = np.where(coop[cols], 0.5, 1.0)
    allowed = (np.maximum(away - dead - b.credit_drop_m_s, 0.0)
               + b.rate_1_s * share * np.maximum(gap - b.buffer_m, 0.0))
    gain = np.broadcast_to(np.asarray(lag_gain, dtype=float), (n,))[rows]
    if np.any(gain > 0.0):
        flying = -(nx * vel[rows, 0] + ny * vel[rows, 1])
        allowed += gain * np.maximum(allowed - flying - dead, 0.0)
    closing = -(nx * out[rows, 0] + ny * out[rows, 1])
    too_fast = np.unique(rows[closing > allowed + 1e-9])
    for i in too_fast.tolist():
        q = np.nonzero(rows == i)[0]
        ux, uy = float(out[i, 0]), float(out[i, 1])
        for _ in range(4):
            for j in q.tolist():
                excess = -(nx[j] * ux + ny[j] * uy) - allowed[j]
                if excess > 0.0:
                    ux, uy = ux + excess * nx[j], uy + excess * ny[j]
        if np.any(-(nx[q] * ux + ny[q] * uy) > allowed[q] + 1e-9):
            ux, uy = 0.0, 0.0
        out[i] = (ux, uy)
    return out, too_fast.astype(np.int64)


@pytest.mark.parametrize("seed", range(3))
def test_the_compiled_barrier_is_the_numpy_formula_bit_for_bit(seed: int) -> None:
    """Crowds of up to 24 vehicles and a few dynamic obstacles, over several ticks (the
    estimates carried on), with and without a feed-forward and a dead band: the same
    commands, the same vehicles cut and the same estimates; and many are cut."""
    rng = np.random.default_rng(seed)
    cut = 0
    for _ in range(40):
        b = PairBarrier(rate_1_s=rng.uniform(1, 6), rise_m_s=rng.uniform(0.01, 0.1),
                        buffer_m=rng.uniform(0, 0.2), credit_drop_m_s=rng.uniform(0, 1))
        state = {"keys": np.zeros(0, dtype=np.int64), "gap": np.zeros(0)}
        n = int(rng.integers(1, 25))
        ids = np.sort(rng.choice(200, n, replace=False)).astype(np.int64)
        for _tick in range(4):
            xy, vel = rng.uniform(0, 6, (n, 2)), rng.normal(0, 1, (n, 2))
            cmd, r = rng.normal(0, 1.5, (n, 2)), rng.uniform(0.2, 0.6, n)
            m = n + int(rng.integers(0, 4))
            nb_ids = np.concatenate([ids, -np.ones(m - n, dtype=np.int64)])
            nb_xy = (np.concatenate([xy, rng.uniform(0, 6, (m - n, 2))])
                     + rng.normal(0, 0.05, (m, 2)))
            nb_vel = rng.normal(0, 1, (m, 2))
            nb_r = np.concatenate([r, rng.uniform(0.2, 0.6, m - n)])
            coop = rng.random(m) < 0.7
            lists = [np.array([j for j in rng.permutation(m)
                               if j != i and rng.random() < 0.6], dtype=np.int64)
                     for i in range(n)]
            ptr = np.concatenate([[0], np.cumsum([len(x) for x in lists])]).astype(np.int64)
            idx = np.concatenate([*lists, np.zeros(0, dtype=np.int64)])
            gain = rng.uniform(0, 3, n) * (rng.random(n) < 0.5) if rng.random() < 0.5 else 0.0
            dead = float(rng.choice([0.0, 0.07]))
            args = (ids, xy, vel, cmd, r, nb_ids, nb_xy, nb_vel, nb_r, coop, ptr, idx, 0.1,
                    dead, gain)
            want = numpy_barrier(state, b, *args)
            got = b.apply(*args)
            assert got[0].tobytes() == want[0].tobytes()
            assert got[1].tolist() == want[1].tolist()
            assert b._keys.tolist() == state["keys"].tolist()
            assert b._gap.tobytes() == state["gap"].tobytes()
            cut += len(got[1])
    assert cut > 200
