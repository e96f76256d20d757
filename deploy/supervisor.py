"""The supervisor: every robot its own OS process, over Zenoh (design.md sections 3-4).

``formations run SCENARIO --mode lockstep|realtime``: start a Zenoh router (a
Python session in router mode) unless ``--connect`` names one, serve the run's
configuration on ``run/config``, start the recorder, the world and one agent
process per robot, wait for every process's liveliness token (no sleeps),
publish the team commands, start the run, show progress, and stop everything
at the end, on Ctrl-C, and when any child fails.  Its roles have their own modules:
the children (deploy/children.py), the topology (deploy/mesh.py), liveliness
(deploy/liveliness.py), process faults (deploy/process_faults.py), hold and go
(deploy/hold.py), live actions (deploy/live_actions.py, deploy/ctl_server.py).
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from contextlib import ExitStack
from pathlib import Path
from typing import TYPE_CHECKING

import msgspec

from agents.params import Params
from deploy.children import Child, Children, SupervisorError, role_of
from deploy.ctl_server import CtlServer
from deploy.deployment import Deployment
from deploy.hold import HoldControl
from deploy.hosts import Placement
from deploy.identities import RunIdentities
from deploy.live_actions import check_spot, truth_bodies
from deploy.liveliness import LivelinessWatch
from deploy.mesh import PEER_MAX_ROBOTS, MeshPlan, resolve_topology
from deploy.netns import NetworkNamespaces
from deploy.pki import Authority
from deploy.process_faults import START_TIMEOUT_S, apply_process_fault, due
from deploy.report import report
from deploy.runconfig import run_config, schedule
from deploy.runner import RunResult, default_out, run_metadata, sigterm_exits
from deploy.scenario import ProcessFault, Scenario, ScenarioError
from protocol.codec import CodecError, decode, encode
from protocol.keys import Keys
from protocol.messages import Control, Event, LinkCommand, Relation, RobotSpec, TeamCommand, Truth
from protocol.transport import free_tcp_endpoint, scheme, zenoh_config
from protocol.zenoh_bus import ZenohBus
from recording.paths import claim

if TYPE_CHECKING:
    from deploy.live_actions import AddRobot, LiveAction

__all__ = ["PEER_MAX_ROBOTS", "Supervisor", "SupervisorError", "resolve_topology", "run_distributed"]

MANUAL_START_TIMEOUT_S = 900.0
"""A deployment with manual hosts: the user starts their processes by hand."""


RECORDER_NICE = ("--nice", "10")
"""In lockstep the recorder runs at nice 10: it is on no tick's critical path while it keeps
within the world's window (world/process.py RECORDER_WINDOW), and catches up between ticks.
Not SCHED_IDLE: beside other CPU-bound work that policy starves it for seconds, and the
window then stalls the run. Not in realtime: niced, a 64-robot run lost 4 whole ticks."""


class Supervisor:
    """One distributed run: its router, its children and its loop (``start``, ``wait``, ``stop``)."""

    def __init__(
        self,
        scenario: Scenario,
        params: Params,
        mode: str,
        out: Path,
        connect: Sequence[str] = (),
        paper_literal: bool = False,
        extra_args: dict[str, list[str]] | None = None,
        announce: Callable[[str], None] | None = None,
        topology: str = "auto",
        testbed: NetworkNamespaces | None = None,
        secure: bool = True,
        authority: Authority | None = None,
        deployment: Deployment | None = None,
        driven: bool = False,
        quiet: bool = False,
        spare_robots: int = 0,
    ) -> None:
        self.driven = driven
        if spare_robots < 0:
            raise ValueError(f"spare_robots must be >= 0, got {spare_robots}")
        first_spare = max(r.id for r in scenario.robots) + 1
        self.spares = list(range(first_spare, first_spare + spare_robots))
        """Robot ids ``add_robot`` gives, in order: their identities and access-control rules are
        made with the run's (every session's policy is fixed when it opens)."""
        self.topology = resolve_topology(
            topology,
            len(scenario.robots),
            testbed is not None or deployment is not None,
            bool(scenario.process_faults) or driven,
        )
        self.placement = Placement(deployment, testbed, deployment.address) if deployment else None
        if self.placement is not None and not secure:
            raise SupervisorError("a deployed run is secure: drop --insecure")
        self.testbed = testbed
        self.scenario, self.params, self.mode, self.out = scenario, params, mode, out
        self.run = f"{scenario.name}-{scenario.seed}-{os.getpid()}".replace(".", "_")
        self.keys = Keys(self.run)
        self.config = run_config(
            scenario, self.run, params, {**run_metadata(scenario, mode, paper_literal), "topology": self.topology}
        )
        if driven and mode == "lockstep":  # the world holds before every tick: the script steps it
            self.config = msgspec.structs.replace(self.config, hold_ticks=list(range(scenario.ticks + 1)))
        self._logs = tempfile.TemporaryDirectory(prefix="formations-")  # owner-only (mkdtemp)
        self.identities: RunIdentities | None = None
        if secure:
            if connect:
                raise SupervisorError(
                    "a secure run starts its own router: drop --connect, or add "
                    "--insecure to use a router without authentication"
                )
            hosts = (
                ([testbed.router_address] if testbed is not None else [])
                if self.placement is None
                else self.placement.all_addresses()
            )
            self.identities = RunIdentities(
                Path(self._logs.name) / "keys",
                self.keys,
                [*(r.id for r in scenario.robots), *self.spares],
                authority,
                hosts=hosts,
                routers=[role_of(r) for r in self.placement.routers()] if self.placement else (),
            )
        own = self.identities.directory("supervisor") if self.identities else None
        self.protocol = scheme(own)
        if connect:
            self.endpoints = list(connect)
            self.bus = ZenohBus(zenoh_config("client", connect=self.endpoints))
        elif self.placement is not None:  # the hosts' routers link to this one
            self.endpoints = [self.placement.supervisor_endpoint]
            self.bus = ZenohBus(zenoh_config("router", listen=self.endpoints, identity=own, gossip=False))
        elif testbed is not None:  # the router on the bridge, every child in its namespace
            port = free_tcp_endpoint().rsplit(":", 1)[1]
            self.endpoints = [f"{self.protocol}/{testbed.router_address}:{port}"]
            self.bus = ZenohBus(zenoh_config("router", listen=self.endpoints, identity=own, gossip=own is None))
        else:
            self.endpoints = [free_tcp_endpoint(protocol=self.protocol)]
            self.bus = ZenohBus(
                zenoh_config("router", listen=self.endpoints, identity=own, gossip=own is None)
            )  # a secure run never gossips
        self.extra = extra_args or {}
        self.warn = announce or (lambda text: print(text, file=sys.stderr))
        """Where a warning goes (announce's, else stderr), with ``quiet`` too."""
        self.announce = (lambda text: None) if quiet else self.warn
        """Where an info line goes (the processes started, the robots appeared)."""
        self.changed = threading.Condition(self.bus.lock)
        """Notified on every liveliness change, hold and live action (the bus's lock)."""
        self.children = Children(Path(self._logs.name), self.announce)
        self.mesh = MeshPlan(self.protocol)
        self.watch = LivelinessWatch(self.keys, self.changed, self.children)
        self.hold = HoldControl(self.bus, self.keys, self.changed, driven and mode == "lockstep")
        self.tick = 0
        self.started = False
        self.finished = False  # the world has exited
        self.resend_schedule = False  # a restarted agent needs the team commands again
        self.actions: list[LiveAction] = []
        """Live actions to apply, in order (deploy/live_actions.py), at the next hold (a driven
        lockstep run) or at once."""
        self.commands = len(schedule(scenario))  # the team commands sent so far (their seq)
        self._live_commands: list[TeamCommand] = []
        self.link_faults = list(self.config.faults)
        """The run's link faults as the agents hold them (the file's, then each live change)."""
        self.link_commands = 0  # the link commands sent so far (their seq)
        self._last_link: LinkCommand | None = None
        self.ctl: CtlServer | None = None
        self._config_payload = encode(self.config)
        self.bus.serve(self.keys.run_config(), lambda: self._config_payload)
        self._truth: bytes | None = None  # the latest world/truth (add_robot's free spot)
        self._truths = self.bus.latest(self.keys.truth())  # looked at by wait(), not delivered per tick
        self.bus.watch_liveliness(self.keys.alive("**"), self.watch.on_liveliness)
        self.bus.subscribe(self.keys.control(), self.hold.on_control)

    @property
    def ended(self) -> float | None:
        """perf_counter when the world announced the end."""
        return self.hold.ended

    def _take_truth(self) -> None:
        """The world's latest truth, if one came since the last look: ``tick`` is then the tick
        the world has begun after it (a truth goes out with the next tick's senses)."""
        payload = self._truths.take()
        if payload is None:
            return
        with contextlib.suppress(CodecError):
            self.tick = min(decode(payload, Truth).tick + 1, self.scenario.ticks)
            self._truth = payload

    # --- children -------------------------------------------------------------------

    def _spawn(self, name: str, module: str, args: list[str]) -> Child | None:
        if self.placement is not None:
            return self._spawn_placed(name, module, args)
        transport = [a for endpoint in self.endpoints for a in ("--connect", endpoint)]
        if self.identities is not None:  # the path of its own identity, never a key
            transport += ["--keys", str(self.identities.directory(role_of(name)))]
        if self.topology == "peer":
            transport += ["--zmode", "peer", *self.mesh.links(name)]
        argv = [sys.executable, "-m", module, *args, *transport, *self.extra.get(name.split()[0], [])]
        if self.testbed is not None:
            argv = self.testbed.prefix(name) + argv
        return self.children.popen(name, argv)

    def _spawn_placed(self, name: str, module: str, args: list[str]) -> Child | None:
        """A deployed run: the process on its host, a client of that host's router; None for a
        manual host (the user starts it; the supervisor waits for its liveliness)."""
        assert self.placement is not None
        identity = self.identities.directory(role_of(name)) if self.identities else None
        try:
            argv = self.placement.command(
                name,
                module,
                [*args, *self.placement.transport(name), *self.extra.get(name.split()[0], [])],
                identity,
                sys.executable,
                self.run,
            )
        except subprocess.CalledProcessError as error:  # ssh hosts: copying the identity failed
            raise SupervisorError(
                f"{name}: `{' '.join(map(str, error.cmd))}` failed: "
                f"{(error.stderr or b'').decode(errors='replace').strip()}"
            ) from None
        except FileNotFoundError as error:
            raise SupervisorError(f"{name}: {error.filename} is not installed") from None
        if isinstance(argv, str):
            self.announce(f"  {argv}")
            return None
        return self.children.popen(name, argv)

    def spawn_agent(self, robot: int) -> Child | None:
        return self._spawn(f"agent {robot}", "agents", ["--run", self.run, "--id", str(robot), "--mode", self.mode])

    def start(self) -> None:
        base = ["--run", self.run]
        for router in self.placement.routers() if self.placement else []:
            self._spawn(router, "deploy.router", [])
        self._spawn(
            "recorder",
            "recording.process",
            [
                *base,
                "--out",
                str(self.out),
                "--claimed",
                "--start-ns",
                str(time.time_ns()),
                *(RECORDER_NICE if self.mode == "lockstep" else ()),
            ],
        )
        if self.topology != "peer":  # (a peer goes live only once linked to all the others)
            self.watch.wait_alive({"recorder"}, START_TIMEOUT_S)
        for robot in self.config.robots:
            self.spawn_agent(robot.id)
        self._spawn("world", "world", [*base, "--mode", self.mode])
        expected = {"recorder", "world"} | {f"robot/{r.id}" for r in self.config.robots}
        manual = self.placement is not None and self.placement.deployment.uses_manual()
        self.watch.wait_alive(expected, MANUAL_START_TIMEOUT_S if manual else START_TIMEOUT_S)
        for command in schedule(self.scenario):
            self.bus.publish(self.keys.team_command(), encode(command))
        self.ctl = CtlServer(self)
        self.bus.publish(self.keys.control(), encode(Control(action="start")))
        self.started = True

    # --- what the run's loop and its live actions do ----------------------------------

    def event(self, text: str, level: str = "info") -> None:
        """A line on the recording's /events, at the current sim time."""
        (self.announce if level == "info" else self.warn)(f"  {text}")
        self.bus.publish(self.keys.event(), encode(Event(t_s=self.tick * self.config.dt, text=text, level=level)))  # type: ignore[arg-type]

    def process_fault(self, fault: ProcessFault) -> None:
        """Apply a process fault now (a scheduled one when due, a live one at once)."""
        apply_process_fault(fault, self)

    def has_robot(self, robot: int) -> bool:
        return self.children.agent(robot) is not None

    def join_robot(self, action: AddRobot) -> int:
        """A robot that is not in the scenario joins: the next spare id.  One team command
        (``joins``) tells the world to add its body and every agent its radius and relation;
        its agent process starts with a run configuration that holds it (``run/config``), and
        the loop sends it the commands so far (as to a restarted agent) once it is up.  Lockstep:
        at this hold, the command's tick the held one, and the world holds until the agent is up.
        Realtime: the command's tick the next one after the latest the world published (the
        world adds the body at the first tick it begins after the command came in), and the
        clock goes on while the agent starts.  The free spot is checked against the latest
        truth the supervisor has (in lockstep that of two ticks before the hold)."""
        holding = self.hold.holding
        if self.mode == "lockstep" and holding is None:
            raise SupervisorError("add_robot: a robot joins while the world holds: give formations ctl --at T")
        if not self.spares:
            raise SupervisorError(
                "add_robot: no spare robot id left: start the run with a larger spare_robots "
                "(formations.start(..., spare_robots=N), formations run --spare-robots N)"
            )
        radius = self.scenario.robots[0].radius
        truth = decode(self._truth, Truth) if self._truth is not None else None
        alive = {r.id for r in self.config.robots} - set(self.hold.gone)
        alive -= {r.id for r in (truth.robots if truth is not None else []) if not r.alive}
        check_spot(action, radius, self.config.world.bounds, truth_bodies(truth, self.config.robots, radius))
        leader = action.follows if action.follows is not None else max(alive)
        if leader not in alive:
            raise ScenarioError(f"add_robot: no live robot {leader} to follow")
        tick = holding if holding is not None else self.tick + 1
        robot = self.spares.pop(0)
        relation = Relation(robot=robot, leader=leader, kind="column", d=action.d)
        spec = RobotSpec(id=robot, radius=radius, x=action.x, y=action.y, phi=action.phi)
        self.config = msgspec.structs.replace(
            self.config, robots=[*self.config.robots, spec], relations=[*self.config.relations, relation]
        )
        self._config_payload = encode(self.config)
        # the join goes out first, long before the go (the new process takes a while to come
        # up), so the world and every agent have it before the held tick begins
        self.team_command(
            TeamCommand(
                seq=self.commands + 1,
                tick=tick,
                t_s=round(tick * self.config.dt, 9),
                relations=[relation],
                joins=[spec],
            )
        )
        action.tick = tick
        name = f"robot/{robot}"
        seen = self.watch.appearances.get(name, 0)
        try:
            self.spawn_agent(robot)
            if self.mode == "lockstep":  # the world holds until the new agent is up
                self.watch.wait_reappeared(name, seen, START_TIMEOUT_S)
        except SupervisorError:
            self.hold.gone.append(robot)  # its body stays, at rest; the world waits for no agent
            self.event(f"robot {robot}'s agent did not come up: its body stays at rest", "warning")
            raise
        self.resend_schedule = True
        self.event(
            f"live: robot {robot} joins at ({action.x:g}, {action.y:g}), following robot {leader} "
            f"(column, d = {action.d:g} m)"
        )
        return robot

    def team_command(self, command: TeamCommand) -> None:
        """Send a team command (a live switch or target move); it counts in the seq numbering."""
        self.commands = max(self.commands, command.seq)
        self._live_commands.append(command)
        self.bus.publish(self.keys.team_command(), encode(command))

    def link_command(self, command: LinkCommand) -> None:
        """Send the run's link faults as changed live (``team/link``)."""
        self.link_commands = max(self.link_commands, command.seq)
        self._last_link = command
        self.bus.publish(self.keys.team_link(), encode(command))

    def _due(self, action: LiveAction, holding: int | None) -> bool:
        """Whether the loop has something to do with ``action`` now."""
        if action.at_tick is not None:
            return holding is not None or not action.hold_asked
        return not self.hold.at_holds or holding is not None

    def _apply_actions(self, holding: int | None) -> None:
        """Apply the queued live actions: at this hold (a driven lockstep run), at the hold
        before their stated tick (``at_tick``), or now."""
        with self.changed:
            actions, self.actions = self.actions, []
        waiting: list[LiveAction] = []
        for action in actions:
            if action.at_tick is None:
                if self.hold.at_holds and holding is None:
                    waiting.append(action)
                else:
                    action.apply(self)
            elif holding == action.at_tick or (action.sent_ahead and self.tick < action.at_tick):
                action.apply(self)
            elif self.tick >= action.at_tick or (holding is not None and holding > action.at_tick):
                at_s, now_s = action.at_tick * self.config.dt, self.tick * self.config.dt
                action.fail(f"t = {at_s:g} s is past: the run is at t = {now_s:g} s; give a later --at")
            else:
                if not action.hold_asked:  # the world holds before that tick, if it is not there yet
                    self.bus.publish(self.keys.control(), encode(Control(action="hold-at", tick=action.at_tick)))
                    action.hold_asked = True
                waiting.append(action)
        if waiting:
            with self.changed:
                self.actions[:0] = waiting

    def _idle(self) -> bool:
        """Nothing for the loop to do until a callback or the script wakes it."""
        if self.watch.changes:
            return False
        holding = self.hold.holding
        if any(self._due(action, holding) for action in self.actions):
            return False
        return holding is None or not self.hold.may_go(holding)

    def _on_liveliness_change(self, name: str, alive: bool) -> None:
        if name.startswith("robot/") and self.started and self.tick < self.scenario.ticks:
            self.event(f"{name.replace('/', ' ')} {'appeared' if alive else 'is gone'}", "info" if alive else "warning")

    def wait(self, progress: Callable[[int, int], None] | None = None) -> None:
        world = self.children.named("world")
        recorder = self.children.named("recorder")
        assert world is not None and recorder is not None
        last_shown = 0.0
        faults = list(self.scenario.process_faults)
        while world.process.poll() is None:
            self.children.check()
            self._take_truth()
            holding = self.hold.holding
            if holding is not None:
                self.tick = holding  # the faults' events are stamped with the exact tick
            while faults and due(faults[0], self):
                self.process_fault(faults.pop(0))
            self._apply_actions(holding)
            if holding is not None and self.driven:
                with self.changed:  # the script waits for the hold to be seen through
                    self.changed.notify_all()
            for name, alive in self.watch.take_changes():
                self._on_liveliness_change(name, alive)
                if alive and self.resend_schedule and name.startswith("robot/"):
                    for command in [*schedule(self.scenario), *self._live_commands]:  # a rejoining agent needs them
                        self.bus.publish(self.keys.team_command(), encode(command))
                    if self._last_link is not None:  # and the link faults as changed live
                        self.bus.publish(self.keys.team_link(), encode(self._last_link))
                    self.resend_schedule = False
            if holding is not None and not self.resend_schedule and self.hold.may_go(holding):
                self.hold.release(holding)
            if progress is not None and time.monotonic() - last_shown > 0.5:
                progress(self.tick, self.scenario.ticks)
                last_shown = time.monotonic()
            with self.changed:  # woken early by a hold, a liveliness change or a live action
                if self._idle():
                    self.changed.wait(0.05)
        self.started = False  # the run is over: processes leaving now is no news
        with self.changed:
            self.finished = True
            self.changed.notify_all()
        self.children.check()
        try:
            recorder.process.wait(timeout=15)
        except subprocess.TimeoutExpired:  # it missed the end (or is still draining): tell it
            self.warn("  the recorder did not see the end within 15 s: stopping it (SIGTERM)")
            recorder.process.send_signal(signal.SIGTERM)
            try:
                recorder.process.wait(timeout=15)
            except subprocess.TimeoutExpired:
                raise SupervisorError("the recorder did not finish its file within 30 s of the run's end") from None
        self.children.check()

    def stop(self) -> None:
        """Stop every child still running (SIGTERM, then SIGKILL), by PID; close the router."""
        if self.ctl is not None:
            self.ctl.close()
            self.ctl = None
        with self.changed:
            unapplied, self.actions = self.actions, []
        for action in unapplied:
            action.fail("the run ended before it was applied")
        self.children.stop()
        self.bus.close()
        self._logs.cleanup()


def run_distributed(
    scenario: Scenario,
    params: Params,
    *,
    mode: str = "lockstep",
    out: Path | None = None,
    connect: Sequence[str] = (),
    paper_literal: bool = False,
    extra_args: dict[str, list[str]] | None = None,
    progress: Callable[[int, int], None] | None = None,
    topology: str = "auto",
    announce: Callable[[str], None] | None = None,
    netns_loss: float | None = None,
    secure: bool = True,
    authority: Authority | None = None,
    deployment: Deployment | None = None,
    testbed: NetworkNamespaces | None = None,
    quiet: bool = False,
    spare_robots: int = 0,
) -> RunResult:
    """Run a scenario with one OS process per robot; measure from the recording.

    ``quiet``: no info lines on stderr (the processes started, the robots appeared), only
    warnings.
    ``netns_loss``: run every process in its own network namespace, with that
    packet loss on every namespace's outgoing link (deploy/netns.py).
    ``testbed``: namespaces the caller made (and removes), e.g. to cut a host's link.
    ``secure`` (the default): every process holds a certificate of the run's CA (made for
    the run, or signed by ``authority``), every link is mutual TLS, and the run's access
    control polices every session (docs/security.md).
    ``spare_robots``: robot ids ``formations ctl RUN add`` may give (identities and access
    control made at the start).
    """
    out = claim(out or default_out(scenario), suffix_if_taken=out is None)
    with ExitStack() as stack:
        if testbed is None and (netns_loss is not None or (deployment is not None and deployment.uses_netns())):
            testbed = stack.enter_context(NetworkNamespaces(loss=netns_loss or 0.0))
        supervisor = Supervisor(
            scenario,
            params,
            mode,
            out,
            connect,
            paper_literal,
            extra_args,
            announce=announce,
            quiet=quiet,
            topology=topology,
            testbed=testbed,
            secure=secure,
            authority=authority,
            deployment=deployment,
            spare_robots=spare_robots,
        )
        try:
            with sigterm_exits():
                supervisor.start()
                started = time.perf_counter()
                supervisor.wait(progress)
                # the run proper: start to the world's end (not the recorder's finishing)
                wall_s = (supervisor.ended or time.perf_counter()) - started
        finally:
            supervisor.stop()
    summary = report(out)
    summary.update(mode=mode, wall_s=round(wall_s, 4), out=str(out), processes=len(supervisor.children))
    return RunResult(summary, out)
