"""Typed messages of the wire contract (design.md section 3).

Every message is a frozen ``msgspec.Struct`` carrying ``schema`` (the schema
version) and a ``type`` tag.  Units: metres, radians, seconds; ``t_s`` is sim
time since the run's start.  Floats must be finite (a NaN or an infinity in a
payload is rejected on decode).
"""

from __future__ import annotations

from typing import Annotated, Literal

import msgspec

from protocol.faults import FaultRule

SCHEMA_VERSION = 1

Finite = Annotated[float, msgspec.Meta(ge=-1e12, le=1e12)]
"""A finite float (the bounds reject NaN and infinities)."""
NonNegative = Annotated[float, msgspec.Meta(ge=0.0, le=1e12)]
Positive = Annotated[float, msgspec.Meta(gt=0.0, le=1e12)]
RobotId = Annotated[int, msgspec.Meta(ge=0, lt=1_000_000)]
Tick = Annotated[int, msgspec.Meta(ge=0)]
RelationKind = Literal["line", "column", "oblique"]


class Message(msgspec.Struct, frozen=True, kw_only=True, tag=True):
    """Base of every message: the schema version is checked on decode."""

    schema: int = SCHEMA_VERSION

    def __post_init__(self) -> None:
        if self.schema != SCHEMA_VERSION:
            raise ValueError(f"schema version {self.schema} is not {SCHEMA_VERSION} (this build's)")


# --- world -> robots ---------------------------------------------------------


class WorldTick(Message, frozen=True, kw_only=True, tag="tick"):
    """``world/tick``: the lockstep clock."""

    tick: Tick
    t_s: NonNegative


class Sense(Message, frozen=True, kw_only=True, tag="sense"):
    """``robot/<id>/sense``: odometry, IR readings and the target, for one robot.

    ``ir_m[s]`` is the distance from the body surface to the nearest obstruction
    in sensor s's sector; a reading equal to the sensor range means nothing sensed.
    """

    tick: Tick
    t_s: NonNegative
    robot: RobotId
    x: Finite
    y: Finite
    phi: Finite
    ir_m: list[NonNegative]
    target: tuple[Finite, Finite] | None = None


# --- robot -> followers / world ----------------------------------------------


class Place(msgspec.Struct, frozen=True, kw_only=True):
    """Where a robot would stand in formation (correction C12, docs/dynamics.md): its
    desired place laid out from its leader's place, the place's heading (the team
    leader's, passed down the chain) and the speed it moves at (the team leader's)."""

    x: Finite
    y: Finite
    phi: Finite
    v: Finite


class State(Message, frozen=True, kw_only=True, tag="state"):
    """``robot/<id>/state``: what a leader tells its followers (eqs. 17-18 need v_j).

    ``place``: this robot's place in formation (C12), for its followers to lay out
    theirs from; None when its place is its pose (the team leader, C12 off, or a
    robot that knows nothing of its leader).
    """

    tick: Tick
    t_s: NonNegative
    robot: RobotId
    x: Finite
    y: Finite
    phi: Finite
    v: Finite
    place: Place | None = None


class Cmd(Message, frozen=True, kw_only=True, tag="cmd"):
    """``robot/<id>/cmd``: path velocity (m/s) and turn rate (rad/s) for this tick.

    ``state``: the ``State`` the robot told its followers this tick, for the recorder: the
    world relays it inside its ``Truth`` (as it does the command), so no observer needs
    a subscription to every robot's state (one delivery per robot and tick fewer).
    """

    tick: Tick
    robot: RobotId
    v: Finite
    omega: Finite
    state: State | None = None


FIELD_SAMPLES = 36
"""Diag's heading fields are sampled at phi_k = -pi + 2 pi k / FIELD_SAMPLES."""


class Diag(Message, frozen=True, kw_only=True, tag="diag"):
    """``robot/<id>/diag``: what the agent computed this tick, for observers.

    ``field_*`` sample phi-dot's contributions over headings (``FIELD_SAMPLES``
    points from -pi): the obstacles' force-lets, the formation (or target)
    attractors, and their sum, as the paper's Fig. 7 plots them.
    """

    tick: Tick
    t_s: NonNegative
    robot: RobotId
    regime: Literal["leader", "formation", "obstacle"]
    leader: RobotId | None = None
    """None: the team leader (a recording's JSON leaves the field out)."""
    phi: Finite
    v: Finite
    f_obstacles: Finite
    f_formation: Finite
    phi_dot: Finite
    omega: Finite
    v_d: Finite
    masked: int
    compute_us: NonNegative
    received: int = 0
    """Leader states received so far."""
    stale: int = 0
    malformed: int = 0
    messages: int = 0
    """Every message delivered to this agent so far (sense, states, commands)."""
    dropped: int = 0
    delayed: int = 0
    duplicated: int = 0
    reordered: int = 0
    """Faults injected on this agent's leader links so far."""
    leader_age: int = 0
    """Ticks since the leader state used this tick was sent."""
    leader_losses: int = 0
    command: Tick = 0
    """The seq of the last team command this agent applied (0: the run's initial formation)."""
    field_obstacles: list[Finite] = []
    field_formation: list[Finite] = []
    field_total: list[Finite] = []


# --- observers ---------------------------------------------------------------


class RobotTruth(msgspec.Struct, frozen=True, kw_only=True):
    id: RobotId
    x: Finite
    y: Finite
    phi: Finite
    v: Finite
    alive: bool = True


class Contact(msgspec.Struct, frozen=True, kw_only=True):
    """A body contact: robot ``a`` touched ``other`` ("robot", "wall", "circle", "polygon")."""

    a: RobotId
    other: Literal["robot", "wall", "circle", "polygon"]
    index: int
    x: Finite
    y: Finite


class Truth(Message, frozen=True, kw_only=True, tag="truth"):
    """``world/truth``: every pose and this tick's contacts (never read by agents).

    It also carries what the world sent and received in the tick, for the
    recorder: ``senses``, the tick's ``robot/<id>/sense`` messages, and ``cmds``,
    the ``robot/<id>/cmd`` messages received during the tick (applied or not),
    in (tick, robot) order.  It goes out with the next tick's senses, or at the
    run's end (``WorldNode.finish``), once the tick's commands are in.
    """

    tick: Tick
    t_s: NonNegative
    robots: list[RobotTruth]
    contacts: list[Contact] = []
    malformed: int = 0
    """Malformed messages the world has received and ignored so far."""
    senses: list[Sense] = []
    cmds: list[Cmd] = []


class WorldMap(Message, frozen=True, kw_only=True, tag="map"):
    """``world/map``: the arena's walls (bounds) and obstacles."""

    bounds: tuple[Finite, Finite, Finite, Finite]
    circles: list[tuple[Finite, Finite, Positive]] = []
    polygons: list[list[tuple[Finite, Finite]]] = []


# --- supervisor -> robots ----------------------------------------------------


class Relation(msgspec.Struct, frozen=True, kw_only=True):
    """How robot ``robot`` follows ``leader`` (None: the team leader, drives to the target).

    ``d`` is the desired gap between the bodies (m), ``theta`` the oblique
    angle (rad), ``side`` +1 for a line follower on its leader's left, -1 right.
    """

    robot: RobotId
    leader: RobotId | None = None
    kind: RelationKind | None = None
    d: NonNegative = 0.0
    theta: Finite = 0.0
    side: Literal[-1, 1] = 1


class TeamCommand(Message, frozen=True, kw_only=True, tag="command"):
    """``team/command``: a formation switch and/or a target move, effective at ``tick``.

    The supervisor sends it ahead of time; an agent subscribes to a new
    leader on receipt and switches at the first ``sense`` of ``tick`` or later,
    so the switch never depends on the order in which messages arrive.
    """

    seq: int
    tick: Tick
    t_s: NonNegative
    formation: str | None = None
    relations: list[Relation] | None = None
    target: tuple[Finite, Finite] | None = None
    joins: list[RobotSpec] | None = None
    """Robots that join the run at ``tick`` (a live ``add_robot``): the world adds their bodies
    at rest, the agents learn their radii; ``relations`` holds their relations."""


class LinkCommand(Message, frozen=True, kw_only=True, tag="link"):
    """``team/link``: the run's link faults (protocol/faults.py) from now on, all of them.

    The supervisor alone says it (a live link change, deploy/live_actions.py); an agent
    applies the highest ``seq`` on receipt.  Each rule's own window (``from_s``, ``until_s``)
    says when it acts, so the agents hold the same rules as a run whose scenario file had
    them from the start: ``tick`` is the first tick the change acts on.
    """

    seq: int
    tick: Tick
    t_s: NonNegative
    faults: list[FaultRule]


class SensorSpec(msgspec.Struct, frozen=True, kw_only=True):
    """The IR ring: sensors at ``zeta`` (rad, from the heading), each a sector."""

    zeta: list[Finite]
    sector_width: Positive
    rays_per_sensor: Annotated[int, msgspec.Meta(ge=1, le=64)]
    range_m: Positive
    noise_std_m: NonNegative = 0.0


class RobotSpec(msgspec.Struct, frozen=True, kw_only=True):
    id: RobotId
    radius: Positive
    x: Finite
    y: Finite
    phi: Finite


class RunConfig(Message, frozen=True, kw_only=True, tag="config"):
    """``run/config``: everything a process needs to take part in a run."""

    run: str
    scenario: str
    seed: int
    dt: Positive
    robots: list[RobotSpec]
    relations: list[Relation]
    formation: str
    target: tuple[Finite, Finite]
    sensors: SensorSpec
    world: WorldMap
    v_max: Positive
    v_min: Finite
    omega_max: Positive
    params: dict[str, Finite | bool] = {}
    faults: list[FaultRule] = []
    scenario_text: str = ""
    metadata: dict[str, str] = {}
    """What the recorder writes as run metadata (mode, phases, ...)."""
    hold_ticks: list[Tick] = []
    """Lockstep: ticks before which the world holds for the supervisor's process faults."""

    @property
    def ticks(self) -> int:
        """The run's length in ticks, from the metadata's duration_s (0 when it has none)."""
        return round(float(self.metadata.get("duration_s", "0")) / self.dt)


class Event(Message, frozen=True, kw_only=True, tag="event"):
    """``run/event``: something an observer should know (a process fault, a loss, ...)."""

    t_s: NonNegative
    text: str
    level: Literal["info", "warning", "error"] = "info"
    source: str = "supervisor"


class Control(Message, frozen=True, kw_only=True, tag="control"):
    """``run/control``: the supervisor starts the run; the world announces its end.

    In lockstep the world also ``hold``s before a tick on which a process fault
    is due, until the supervisor has applied it and says ``go`` (same tick):
    the fault then falls between the same two ticks in every run.  The supervisor's
    ``hold-at`` asks a lockstep world to hold before ``tick`` too (a live action stated for
    that tick, ``formations ctl --at``)."""

    action: Literal["start", "end", "hold", "go", "hold-at"]
    tick: Tick = 0
    missed: int = 0
    """At the end: robot-ticks whose command was not there in time (the robot held or stopped)."""
    overruns: int = 0
    """At the end (realtime): ticks the world itself started late."""
    timeouts: int = 0
    """At the end (lockstep): ticks that hit the tick timeout."""
    clock_hz: NonNegative = 0.0
    """At the end: ticks per wall second the world kept, from tick 1 (realtime: from the end of
    its lockstep warm-up) to its last; 0 when the run is too short."""
    gone: list[RobotId] = []
    """At a go: the robots the supervisor killed at this hold. The world marks them dead before
    the tick, as their liveliness tokens' end may reach it before the go or after."""


AnyMessage = (
    WorldTick | Sense | State | Cmd | Diag | Truth | WorldMap | TeamCommand | LinkCommand | RunConfig | Control | Event
)
MESSAGE_TYPES: tuple[type[Message], ...] = (
    WorldTick,
    Sense,
    State,
    Cmd,
    Diag,
    Truth,
    WorldMap,
    TeamCommand,
    LinkCommand,
    RunConfig,
    Control,
    Event,
)
