"""The state bus: every vehicle's state and intent, shared so agents learn their neighbours.

An agent publishes its own :class:`~planner.types.VehicleState` (and optionally its
:class:`~planner.types.Intent`) and learns about the others *only* from what the bus
delivers, so agents can move between processes or machines without code changes.

Two implementations share the :class:`StateBus` protocol and its semantics:

* :class:`MemoryStateBus` - one shared in-process object every agent publishes into;
  for unit tests and the in-process simulator.
* :class:`ZenohStateBus` - one zenoh session per bus object; key expression
  ``swarm/<mission>/<vehicle_id>/state`` carries the encoded state
  (:mod:`links.statecodec`), liveliness tokens ``swarm/<mission>/<vehicle_id>/alive``
  carry presence, and ``swarm/<mission>/<vehicle_id>/claim/<nonce>`` say which session
  (a random nonce per bus object) publishes for the vehicle: two ground stations that
  claim one vehicle see each other's claim (:meth:`ZenohStateBus.claimed_elsewhere`).

Semantics common to both
------------------------
* ``publish(state, intent)`` makes ``state`` (and ``intent``) the latest known for
  ``state.vehicle_id``. A bus may publish for one vehicle (a vehicle agent) or for many
  (the GCS); a vehicle's presence starts with its first publish (or when declared).
* ``neighbours(own_id)`` lists every other known vehicle, sorted by id, with
  ``stale=True`` when nothing was received from it for longer than ``lease_s`` (on the
  *receiving* bus's clock) or when its presence ended. Stale neighbours stay listed at
  their last known state: the local planner treats them as stalled obstacles. A vehicle
  known only by its presence (no state received yet) is not a neighbour: there is
  nothing to avoid yet (``present_ids()`` lists it).
* ``presence_events()`` drains the ``joined`` / ``left`` events seen since the last call.
  Presence ends when a vehicle leaves (``leave``, ``close``, its session lost); silence
  alone only makes it stale.
"""

from __future__ import annotations

import logging
import secrets
import threading
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any, Literal, Protocol

import numpy as np

from links import statecodec
from links.busconfig import (
    BusConfig,
    access_control,
    alive_key,
    claim_key,
    endpoint_problem,
    load_credentials,
    state_key,
    zenoh_config,
)
from links.clock import Clock, MonotonicClock
from links.lifetime import Closing
from planner.errors import ConfigError, SwarmError
from planner.types import Intent, Neighbour, VehicleState

logger = logging.getLogger(__name__)

PresenceKind = Literal["joined", "left"]


class StateBusError(SwarmError):
    """The state bus cannot do what was asked (closed bus, bad argument, zenoh failure)."""


@dataclass(frozen=True)
class PresenceEvent:
    """A vehicle appeared on or left the bus, at ``time_s`` on the observing bus's clock."""

    kind: PresenceKind
    vehicle_id: int
    time_s: float


class StateBus(Protocol):
    """Shares vehicle states and intents; see the module docstring for the semantics."""

    def publish(self, state: VehicleState, intent: Intent | None = None) -> None:
        """Make ``state`` (and ``intent``) the latest known for ``state.vehicle_id``."""
        ...

    def neighbours(self, own_id: int) -> list[Neighbour]:
        """Every known vehicle except ``own_id``, sorted by id, stale ones flagged."""
        ...

    def presence_events(self) -> list[PresenceEvent]:
        """Drain the presence events seen since the previous call (oldest first)."""
        ...

    def close(self) -> None:
        """Release the bus; idempotent. Vehicles published through it leave."""
        ...


@dataclass
class _Entry:
    """Latest knowledge of one vehicle, as held by a receiving bus."""

    state: VehicleState
    intent: Intent | None
    received_s: float
    alive: bool = True


def _frozen_intent(intent: Intent | None) -> Intent | None:
    """A copy of ``intent`` whose trajectory cannot be changed behind the bus's back;
    ``intent`` itself when that is what it already is (a read-only N x 3 float64
    trajectory that owns its data, and a tuple of agreements)."""
    if intent is None:
        return None
    tr = intent.trajectory_ned_m
    if (isinstance(tr, np.ndarray) and tr.base is None and not tr.flags.writeable
            and tr.dtype == np.float64 and tr.ndim == 2 and tr.shape[1] == 3
            and type(intent.agreements) is tuple):
        return intent
    traj = np.array(intent.trajectory_ned_m, dtype=np.float64, copy=True).reshape(-1, 3)
    traj.setflags(write=False)
    return Intent(
        vehicle_id=intent.vehicle_id,
        time_s=intent.time_s,
        dt_s=intent.dt_s,
        trajectory_ned_m=traj,
        speed_m_s=intent.speed_m_s,
        radius_m=intent.radius_m,
        priority=intent.priority,
        stalled=intent.stalled,
        agreements=tuple(intent.agreements),
    )


def _check_pair(state: VehicleState, intent: Intent | None) -> None:
    if intent is not None and intent.vehicle_id != state.vehicle_id:
        raise StateBusError(
            f"intent of vehicle {intent.vehicle_id} published with the state of "
            f"vehicle {state.vehicle_id}"
        )


class _Table:
    """Thread-safe latest-state table plus presence-event queue (shared by both buses)."""

    def __init__(self, clock: Clock, lease_s: float) -> None:
        self._clock = clock
        self._lease_s = lease_s
        self._lock = threading.Lock()
        self._entries: dict[int, _Entry] = {}
        self._alive_ids: set[int] = set()
        self._events: list[PresenceEvent] = []

    def update(self, items: Iterable[tuple[VehicleState, Intent | None]]) -> None:
        """Make each (state, intent) of ``items`` the latest of its vehicle."""
        now = self._clock.now()
        with self._lock:
            entries, alive = self._entries, self._alive_ids
            for state, intent in items:
                vid = state.vehicle_id
                entry = entries.get(vid)
                if entry is None:
                    entries[vid] = _Entry(state, intent, now, alive=True)
                else:  # in place: no reference to an entry leaves the table
                    entry.state, entry.intent, entry.received_s, entry.alive = (
                        state, intent, now, True)
                if vid not in alive:
                    # A state counts as presence: a vehicle heard from is there.
                    alive.add(vid)
                    self._events.append(PresenceEvent("joined", vid, now))

    def joined(self, vid: int) -> None:
        now = self._clock.now()
        with self._lock:
            if vid in self._alive_ids:
                return
            self._alive_ids.add(vid)
            self._events.append(PresenceEvent("joined", vid, now))
            entry = self._entries.get(vid)
            if entry is not None:
                entry.alive = True

    def left(self, vid: int) -> None:
        now = self._clock.now()
        with self._lock:
            if vid not in self._alive_ids:
                return
            self._alive_ids.discard(vid)
            self._events.append(PresenceEvent("left", vid, now))
            entry = self._entries.get(vid)
            if entry is not None:
                entry.alive = False

    def neighbours(self, own_id: int) -> list[Neighbour]:
        now = self._clock.now()
        with self._lock:
            items = sorted(self._entries.items())
            return [
                Neighbour(
                    state=e.state,
                    intent=e.intent,
                    stale=(not e.alive) or (now - e.received_s > self._lease_s),
                )
                for vid, e in items
                if vid != own_id
            ]

    def drain(self) -> list[PresenceEvent]:
        with self._lock:
            events, self._events = self._events, []
        return events

    def alive_ids(self) -> set[int]:
        with self._lock:
            return set(self._alive_ids)


class _TableBus(Closing):
    """What both buses answer from their table of received states and presence."""

    _table: _Table

    def neighbours(self, own_id: int) -> list[Neighbour]:
        return self._table.neighbours(own_id)

    def presence_events(self) -> list[PresenceEvent]:
        return self._table.drain()

    def present_ids(self) -> set[int]:
        """Vehicles present: declared (a liveliness token on zenoh) or recently
        published, and not left."""
        return self._table.alive_ids()


class MemoryStateBus(_TableBus):
    """An in-process state bus: one shared object that every agent publishes into.

    Same semantics as :class:`ZenohStateBus` (see the module docstring), except that
    values are not encoded, so no float32 rounding happens. Presence ends for a vehicle
    with :meth:`leave` (its agent stopped) or for all with :meth:`close`; a vehicle that
    merely stops publishing turns stale after ``lease_s`` without a ``left`` event, just
    as a zenoh peer that is still connected but silent would.
    """

    def __init__(self, clock: Clock, lease_s: float = 1.0) -> None:
        if not lease_s > 0:
            raise StateBusError(f"lease_s must be > 0, got {lease_s}")
        self._table = _Table(clock, lease_s)
        self._closed = False
        self.counters: dict[str, int] = {"published": 0, "received": 0, "malformed": 0}

    def publish(self, state: VehicleState, intent: Intent | None = None) -> None:
        self.publish_many(((state, intent),))

    def publish_many(self, items: Iterable[tuple[VehicleState, Intent | None]]) -> None:
        """:meth:`publish` for each (state, intent) of ``items``: all, or none when one
        is refused."""
        if self._closed:
            raise StateBusError("publish on a closed MemoryStateBus")
        checked = []
        for state, intent in items:
            _check_pair(state, intent)
            checked.append((state, _frozen_intent(intent)))
        self._table.update(checked)
        self.counters["published"] += len(checked)
        self.counters["received"] += len(checked)

    def declare(self, vehicle_ids: Iterable[int]) -> None:
        """Announce vehicles as present before their first state (like a liveliness token)."""
        for vid in vehicle_ids:
            self._table.joined(int(vid))

    def leave(self, vehicle_id: int) -> None:
        """End ``vehicle_id``'s presence: others see it stale from now on."""
        self._table.left(vehicle_id)

    def close(self) -> None:
        if self._closed:
            return
        for vid in sorted(self._table.alive_ids()):
            self._table.left(vid)
        self._closed = True


# --------------------------------------------------------------------------- zenoh

ReceiveHook = Callable[[VehicleState, "Intent | None", float], None]
"""Called (on the bus's receive thread) with each accepted state, its intent and receive time."""


class ZenohRouter(Closing):
    """A zenoh router opened from Python, for clients that cannot reach each other directly.

    A mission spread over machines can point every agent (``mode="client"``) at it;
    tests use it to join two processes on 127.0.0.1.
    """

    def __init__(self, listen: tuple[str, ...], lease_s: float = 1.0,
                 credentials_file: str | None = None, user: str | None = None) -> None:
        import zenoh

        if not listen:
            raise ConfigError("a zenoh router needs at least one listen endpoint")
        for ep in listen:
            problem = endpoint_problem(ep, listen=True)
            if problem:
                raise ConfigError(f"router endpoint: {problem}")
        self.listen = tuple(listen)
        # with credentials the router admits only the file's users (no ACL: it routes
        # for missions it does not know; each member's session filters its own keys)
        creds = load_credentials(credentials_file, user) if credentials_file else None
        conf = zenoh_config("router", (), listen, lease_s, False, 5.0, creds)
        try:
            self._session: Any = zenoh.open(conf)
        except Exception as exc:  # zenoh raises its own ZError
            raise StateBusError(
                f"cannot open a zenoh router on {', '.join(listen)}: {exc}"
            ) from exc

    def close(self) -> None:
        """Close the router; idempotent."""
        if not self._session.is_closed():
            self._session.close()


class ZenohStateBus(_TableBus):
    """The state bus over zenoh: one session, any number of vehicles published through it.

    A vehicle agent publishes for its own vehicle; the GCS may publish for many (one
    declared publisher and liveliness token per vehicle in the same session). Each bus
    subscribes ``swarm/<mission>/*/state`` and ``swarm/<mission>/*/alive`` and keeps the
    latest decoded state per vehicle; malformed messages are dropped and counted in
    ``counters["malformed"]``. States published through this bus enter its own table
    directly (unrounded; other buses see them rounded to float32 by the codec), and
    only so: a remote state for one of them (someone publishing in its name) is dropped
    and counted in ``counters["own_remote_state"]``, a withdrawal of its presence by
    anyone but this bus in ``counters["own_remote_presence"]``. With ``accept_ids``
    (e.g. the mission's vehicles) the states and presence of any other id are dropped on
    arrival, counted in ``counters["foreign_id"]``. Pair agreements in an intent that the
    codec dropped as invalid are counted in ``counters["bad_agreements"]``.

    Claims: every vehicle this bus publishes for also holds a liveliness token
    ``swarm/<mission>/<vid>/claim/<session_nonce>``. A claim with another nonce on one of
    our vehicles (another session means to fly it) is counted in
    ``counters["claimed_elsewhere"]``; :meth:`claimed_elsewhere` lists
    our vehicles that another session claims now, so that a ground station can refuse to
    arm them. A state in our name without a claim (what a spoofer sends) stays what the
    gate's rules make it: dropped and counted (``own_remote_state``), no reason to
    refuse. (A claim can be forged too on an open bus; it only ever stops an arming,
    and with credentials only members can make one.) Claims are separate keys from
    states because with access control zenoh itself denies another session's puts on
    our state keys (the duplicate would then fly unseen). Sessions are told apart by the
    nonce rather than zenoh's source info: it is in the key, so liveliness queries and
    access control see it too.

    ``on_receive`` (optional) is called with every state entering the table, on the bus's receive
    thread for remote ones and in ``publish`` for our own; keep it short.

    Samples are queued in zenoh's own FIFO (``receive_queue`` deep) and decoded on one
    receive thread the bus owns, so state decoding never runs on a zenoh network thread
    (only the rare, tiny liveliness callback does): heavy traffic does not hold zenoh's
    threads hostage to the interpreter.
    """

    def __init__(
        self,
        config: BusConfig,
        vehicle_ids: Iterable[int] = (),
        clock: Clock | None = None,
        on_receive: ReceiveHook | None = None,
        accept_ids: Iterable[int] | None = None,
    ) -> None:
        import zenoh

        self.config = config
        # None: any vehicle; else remote states and presence of other ids are dropped
        # (counted) before they take a table entry, so a flood of ids cannot grow it
        self._accept_ids = frozenset(int(v) for v in accept_ids) \
            if accept_ids is not None else None
        self._clock: Clock = clock if clock is not None else MonotonicClock()
        self._table = _Table(self._clock, config.lease_s)
        self._on_receive = on_receive
        self._lock = threading.Lock()
        self._closed = False
        self._publishers: dict[int, Any] = {}
        self._tokens: dict[int, Any] = {}
        self._claims: dict[int, Any] = {}
        self.session_nonce = secrets.token_hex(8)
        # (vid, nonce) of the other sessions' live claims, and our vehicles heard from them
        self._foreign_claims: set[tuple[int, str]] = set()
        self.claimed_ever: set[int] = set()  # our vehicles another session ever claimed
        self._warned_malformed = False
        self._warned_own = False
        self._own_ids: set[int] = set()  # vehicles this bus publishes for (see _is_own)
        self.counters: dict[str, int] = {
            "published": 0,
            "received": 0,
            "malformed": 0,
            "hook_errors": 0,
            "own_remote_state": 0,
            "own_remote_presence": 0,
            "foreign_id": 0,
            "bad_agreements": 0,
            "claimed_elsewhere": 0,
        }
        self._congestion = (
            zenoh.CongestionControl.BLOCK
            if config.congestion == "block"
            else zenoh.CongestionControl.DROP
        )
        creds = (load_credentials(config.credentials_file, config.user)
                 if config.credentials_file is not None else None)
        vehicle_ids = [int(v) for v in vehicle_ids]
        acl = (access_control(config.mission, vehicle_ids)
               if creds is not None and config.access_control else None)
        conf = zenoh_config(
            config.mode,
            config.connect,
            config.listen if config.mode == "peer" else (),
            config.lease_s,
            config.multicast_scouting,
            config.open_timeout_s,
            creds,
            acl,
        )
        try:
            self._session: Any = zenoh.open(conf)
        except Exception as exc:  # zenoh raises its own ZError
            where = ", ".join(config.connect or config.listen)
            raise StateBusError(
                f"cannot open a zenoh {config.mode} session ({where}): {exc}"
            ) from exc
        try:
            prefix = f"swarm/{config.mission}"
            # States published through this bus go straight into its table (see publish),
            # so the subscriber takes only other sessions' samples: no decoding of our own.
            self._sub = self._session.declare_subscriber(
                f"{prefix}/*/state",
                zenoh.handlers.FifoChannel(config.receive_queue),
                allowed_origin=zenoh.Locality.REMOTE,
            )
            self._alive_sub = self._session.liveliness().declare_subscriber(
                f"{prefix}/*/alive", self._on_alive, history=True
            )
            self._claim_sub = self._session.liveliness().declare_subscriber(
                f"{prefix}/*/claim/*", self._on_claim, history=True
            )
            self._rx = threading.Thread(
                target=self._receive_loop, name=f"statebus-rx-{config.mission}", daemon=True
            )
            self._rx.start()
            for vid in vehicle_ids:
                self._declare(int(vid))
        except BaseException:
            self._session.close()
            raise

    # -- publishing ---------------------------------------------------------------

    def _declare(self, vid: int) -> Any:
        """Declare the publisher and liveliness token of ``vid`` (once)."""
        import zenoh

        with self._lock:
            if self._closed:
                raise StateBusError("publish on a closed ZenohStateBus")
            pub = self._publishers.get(vid)
            if pub is not None:
                return pub
            if not 0 <= vid <= 0xFFFFFFFF:
                raise StateBusError(f"vehicle_id {vid} does not fit in 32 bits")
            pub = self._session.declare_publisher(
                state_key(self.config.mission, vid),
                congestion_control=self._congestion,
                reliability=zenoh.Reliability.RELIABLE,
                priority=zenoh.Priority.DATA_HIGH,
            )
            self._publishers[vid] = pub
            self._own_ids.add(vid)
            self._tokens[vid] = self._session.liveliness().declare_token(
                alive_key(self.config.mission, vid)
            )
            self._claims[vid] = self._session.liveliness().declare_token(
                claim_key(self.config.mission, vid, self.session_nonce)
            )
        # Present from its declaration on, whatever liveliness says (see _on_alive).
        self._table.joined(vid)
        return pub

    def declare(self, vehicle_ids: Iterable[int]) -> None:
        """Announce vehicles (publisher + liveliness token) before their first state."""
        for vid in vehicle_ids:
            self._declare(int(vid))

    def publish(self, state: VehicleState, intent: Intent | None = None) -> None:
        _check_pair(state, intent)
        try:
            payload = statecodec.encode(state, intent)
        except statecodec.EncodeError as exc:
            raise StateBusError(f"vehicle {state.vehicle_id}: cannot encode state: {exc}") from exc
        pub = self._declare(state.vehicle_id)
        try:
            pub.put(payload)
        except Exception as exc:  # ZError on a closed session
            raise StateBusError(f"vehicle {state.vehicle_id}: zenoh put failed: {exc}") from exc
        with self._lock:
            self.counters["published"] += 1
        self._accept(state, _frozen_intent(intent))

    def leave(self, vehicle_id: int) -> None:
        """Stop publishing for ``vehicle_id`` and withdraw its liveliness token."""
        with self._lock:
            pub = self._publishers.pop(vehicle_id, None)
            token = self._tokens.pop(vehicle_id, None)
            claim = self._claims.pop(vehicle_id, None)
            self._own_ids.discard(vehicle_id)
        if claim is not None:
            claim.undeclare()
        if token is not None:
            token.undeclare()
        if pub is not None:
            pub.undeclare()

    # -- receiving ----------------------------------------------------------------

    def _count(self, name: str) -> None:
        with self._lock:
            self.counters[name] += 1

    def _receive_loop(self) -> None:
        """Decode queued samples until the subscriber is undeclared (which ends the loop)."""
        while True:
            try:
                for sample in self._sub:
                    self._on_sample(sample)
                return
            except Exception:  # a bug in here must not silently end all reception
                logger.exception("state bus receive loop failed; continuing")
                if self._closed:
                    return

    def _on_sample(self, sample: Any) -> None:
        # Never let an exception escape, never trust the bytes.
        key = str(sample.key_expr)
        try:
            key_vid = int(key.split("/")[2])
            state, intent, bad_agreements = statecodec.decode_counted(
                sample.payload.to_bytes())
            if state.vehicle_id != key_vid:
                raise statecodec.DecodeError(
                    f"state of vehicle {state.vehicle_id} on the key of {key_vid}"
                )
        except (ValueError, IndexError, statecodec.DecodeError) as exc:
            self._count("malformed")
            if not self._warned_malformed:
                self._warned_malformed = True
                logger.warning(
                    "dropping malformed state on %s: %s (counting further ones)", key, exc
                )
            return
        if self._accept_ids is not None and key_vid not in self._accept_ids:
            self._count("foreign_id")
            return
        if bad_agreements:
            with self._lock:
                self.counters["bad_agreements"] += bad_agreements
        if self._is_own(key_vid):
            # Someone else publishes in the name of a vehicle this bus publishes for: its
            # state comes from its own telemetry here, never from the network.
            self._count("own_remote_state")
            if not self._warned_own:
                self._warned_own = True
                logger.warning(
                    "ignoring a remote state for vehicle %d, which this bus publishes "
                    "(counting further ones)", key_vid
                )
            return
        self._count("received")
        self._accept(state, intent)

    def _accept(self, state: VehicleState, intent: Intent | None) -> None:
        now = self._clock.now()
        self._table.update(((state, intent),))
        if self._on_receive is not None:
            try:
                self._on_receive(state, intent, now)
            except Exception:
                self._count("hook_errors")
                logger.exception("state bus on_receive hook failed")

    def _on_alive(self, sample: Any) -> None:
        import zenoh

        key = str(sample.key_expr)
        try:
            vid = int(key.split("/")[2])
        except (ValueError, IndexError):
            logger.warning("ignoring liveliness token with unexpected key %s", key)
            return
        if self._is_own(vid):
            # Our own token's events arrive here too; a withdrawal while we still hold
            # the token is someone else's (a spoofed token): ignored. Ours ends in
            # leave() / close(), after the token is dropped from _tokens.
            if sample.kind != zenoh.SampleKind.PUT:
                self._count("own_remote_presence")
                logger.warning("ignoring a presence withdrawal for vehicle %d, which this "
                               "bus publishes", vid)
            return
        if self._accept_ids is not None and vid not in self._accept_ids:
            self._count("foreign_id")
            return
        if sample.kind == zenoh.SampleKind.PUT:
            self._table.joined(vid)
        else:
            self._table.left(vid)

    def _on_claim(self, sample: Any) -> None:
        import zenoh

        key = str(sample.key_expr)
        parts = key.split("/")
        try:
            if len(parts) != 5:
                raise ValueError(key)
            vid, nonce = int(parts[2]), parts[4]
        except ValueError:
            logger.warning("ignoring a claim with unexpected key %s", key)
            return
        if nonce == self.session_nonce:
            return  # ours
        if self._accept_ids is not None and vid not in self._accept_ids:
            self._count("foreign_id")
            return
        if sample.kind != zenoh.SampleKind.PUT:
            self._foreign_claims.discard((vid, nonce))
            return
        if (vid, nonce) in self._foreign_claims:
            return  # the same claim again (a liveliness query after the subscriber)
        self._foreign_claims.add((vid, nonce))
        if self._is_own(vid):
            # counted here; the station decides what it means (refuse to arm, or log it
            # once in flight), so this is no warning of its own
            self._count("claimed_elsewhere")
            self.claimed_ever.add(vid)
            logger.info("vehicle %d, which this bus publishes, is claimed by another "
                        "session on the bus (%s)", vid, nonce)

    def claimed_elsewhere(self, query_timeout_s: float = 0.0) -> set[int]:
        """Our vehicles that another session claims now (its claim token is alive). With
        ``query_timeout_s`` > 0, first ask the network for every claim alive now (a
        liveliness query, bounded by that timeout), rather than rely on the subscriber
        having heard them already."""
        if query_timeout_s > 0:
            try:
                replies = self._session.liveliness().get(
                    f"swarm/{self.config.mission}/*/claim/*", timeout=query_timeout_s)
                for reply in replies:
                    if reply.ok is not None:
                        self._on_claim(reply.ok)
            except Exception as exc:  # ZError on a closed session, a timeout
                logger.warning("claim query on the bus failed: %s", exc)
        return {vid for vid, _ in set(self._foreign_claims)} & set(self._own_ids)

    def _is_own(self, vid: int) -> bool:
        # No lock: zenoh may run the liveliness callback inside declare_token, on the
        # thread that holds self._lock; a set lookup is atomic under the GIL.
        return vid in self._own_ids

    # -- lifetime -----------------------------------------------------------------

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
            tokens = list(self._claims.values()) + list(self._tokens.values())
            pubs = list(self._publishers.values())
            self._claims.clear()
            self._tokens.clear()
            self._publishers.clear()
            self._own_ids.clear()
        try:
            for token in tokens:
                token.undeclare()
            for pub in pubs:
                pub.undeclare()
            self._alive_sub.undeclare()
            self._claim_sub.undeclare()
            self._sub.undeclare()  # ends the receive loop once the queue is drained
        finally:
            self._session.close()
        self._rx.join(timeout=5.0)
        if self._rx.is_alive():
            logger.warning("state bus receive thread did not stop within 5 s")
        # Nothing is heard any more: everyone is stale to this bus from now on.
        for vid in sorted(self._table.alive_ids()):
            self._table.left(vid)

