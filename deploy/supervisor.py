"""The supervisor: every robot its own OS process, over Zenoh (design.md sections 3-4).

``formations run SCENARIO --mode lockstep|realtime``: start a Zenoh router (a
Python session in router mode) unless ``--connect`` names one, serve the run's
configuration on ``run/config``, start the recorder, the world and one agent
process per robot, wait for every process's liveliness token (no sleeps),
publish the team commands, start the run, show progress, and stop everything
at the end, on Ctrl-C, and when any child fails.  Children get
PR_SET_PDEATHSIG, so none outlives the supervisor, even a SIGKILLed one.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import msgspec

from agents.params import Params
from deploy.ctl_server import CtlServer
from deploy.deployment import Deployment
from deploy.hosts import Placement
from deploy.identities import RunIdentities
from deploy.netns import NetworkNamespaces
from deploy.pki import Authority, role_of_robot
from deploy.report import report
from deploy.runconfig import run_config, schedule
from deploy.runner import RunResult, default_out, run_metadata, sigterm_exits
from deploy.scenario import ProcessFault, Scenario
from protocol.codec import CodecError, decode, encode
from protocol.keys import Keys
from protocol.messages import Control, Event, TeamCommand, WorldTick
from protocol.transport import free_tcp_endpoint, scheme, zenoh_config
from protocol.zenoh_bus import ZenohBus
from recording.paths import claim

if TYPE_CHECKING:
    from deploy.live_actions import LiveAction

PR_SET_PDEATHSIG = 1
START_TIMEOUT_S = 60.0
MANUAL_START_TIMEOUT_S = 900.0
"""A deployment with manual hosts: the user starts their processes by hand."""


RECORDER_IDLE = ("--idle",)
"""In lockstep the recorder runs under SCHED_IDLE: it is on no tick's critical path and catches
up between ticks (+6 % ticks/s for 6 robots at nice 10, +5 % more under SCHED_IDLE). Not in
realtime: niced, a 64-robot run lost 4 whole ticks (likely a starved recorder's full queue
blocking its publishers)."""


PEER_MAX_ROBOTS = 16
"""Topology "auto": a peer mesh up to this many robots, a router above. Measured here (lockstep,
ticks/s): 6 robots peer 479-530 against router 420-439, 16 robots peer 199-218 against router
183-189; realtime 20 Hz, 32 robots: both hold it, the mesh on 1.09 cores against 0.70; 64
robots: the router holds it, the mesh does not (17.4 ticks/s)."""


def resolve_topology(topology: str, robots: int, netns: bool, process_faults: bool = False) -> str:
    """``auto`` -> ``peer`` for up to PEER_MAX_ROBOTS robots without process faults, else
    ``router``; network namespaces always use the router on their bridge.

    Process faults take the router: a frozen or restarted peer must re-link to every other,
    and in one of 5 runs of column-freeze as a mesh robot 1 was seen back 9 s after its
    resume and the column never re-formed (over the router it always does)."""
    if topology not in ("auto", "router", "peer"):
        raise ValueError(f"topology must be 'auto', 'router' or 'peer', got {topology!r}")
    if netns:
        return "router"
    if topology == "auto":
        return "peer" if robots <= PEER_MAX_ROBOTS and not process_faults else "router"
    return topology


class SupervisorError(RuntimeError):
    """A child failed or never came up; the message names it and quotes its error."""


def _role(name: str) -> str:
    """The role (certificate common name) of a child: ``agent 3`` -> ``robot-3``."""
    kind, _, ident = name.partition(" ")
    if kind == "router":
        return f"router-{ident}"
    return role_of_robot(int(ident)) if kind == "agent" else kind


def _die_with_parent() -> None:
    """In the child, before exec: SIGKILL me when my parent dies."""
    libc = ctypes.CDLL("libc.so.6", use_errno=True)
    libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    os.setpgrp()  # a Ctrl-C in the terminal reaches the supervisor only; it stops us in order


@dataclass
class Child:
    name: str
    argv: list[str]
    process: subprocess.Popen[bytes]
    log_path: Path

    def error_tail(self, lines: int = 6) -> str:
        try:
            text = self.log_path.read_text(errors="replace").strip().splitlines()
        except OSError:
            return ""
        return "\n".join(text[-lines:])


class Supervisor:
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
    ) -> None:
        self.driven = driven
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
                [r.id for r in scenario.robots],
                authority,
                hosts=hosts,
                routers=[_role(r) for r in self.placement.routers()] if self.placement else (),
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
        self.announce = announce or (lambda text: print(text, file=sys.stderr))
        self.children: list[Child] = []
        self._peer_endpoints: dict[str, str] = {}  # peer topology: each child's listen endpoint
        self.alive: set[str] = set()
        self.changed = threading.Condition(self.bus.lock)
        self.tick = 0
        self.killed: set[int] = set()
        self.started = False
        self._changes: list[tuple[str, bool]] = []
        self._resend_schedule = False
        payload = encode(self.config)
        self.bus.serve(self.keys.run_config(), lambda: payload)
        self.bus.watch_liveliness(self.keys.alive("**"), self._on_liveliness)
        self.bus.subscribe(self.keys.tick(), self._on_tick)
        self.bus.subscribe(self.keys.control(), self._on_control)
        self._holding: int | None = None  # the tick the world holds before (lockstep)
        self.ended: float | None = None  # perf_counter when the world announced the end
        self._appearances: dict[str, int] = {}
        self.actions: list[LiveAction] = []
        """Live actions to apply, in order (deploy/live_actions.py), at the next hold (lockstep)
        or at once (realtime)."""
        self.at_holds = driven and mode == "lockstep"
        """Live actions wait for the next hold (the world holds before every tick)."""
        self.go_before = 0 if self.at_holds else None
        """Driven lockstep: the world may run the ticks before this one (None: every tick)."""
        self.finished = False  # the world has exited
        self.commands = len(schedule(scenario))  # the team commands sent so far (their seq)
        self._live_commands: list[TeamCommand] = []
        self._gone: list[int] = []  # robots killed at this hold (the go tells the world)
        self.ctl: CtlServer | None = None

    def _on_liveliness(self, key: str, alive: bool) -> None:
        name = key[len(self.keys.alive("")) :].strip("/")
        (self.alive.add if alive else self.alive.discard)(name)
        if alive:
            self._appearances[name] = self._appearances.get(name, 0) + 1
        self._changes.append((name, alive))
        self.changed.notify_all()

    def _on_tick(self, key: str, payload: bytes) -> None:
        with contextlib.suppress(CodecError):
            self.tick = decode(payload, WorldTick).tick

    def _on_control(self, key: str, payload: bytes) -> None:
        with contextlib.suppress(CodecError):
            control = decode(payload, Control)
            if control.action == "hold":
                self._holding = control.tick
                self.changed.notify_all()
            elif control.action == "end" and self.ended is None:
                self.ended = time.perf_counter()

    def _due(self, fault: ProcessFault) -> bool:
        """Lockstep: when the world holds at (or past) the fault's tick, so that it falls between
        the same two ticks in every run; realtime: when the sim clock has passed it."""
        if self.mode == "lockstep":
            return self._holding is not None and self.scenario.tick_of(fault.at_s) <= self._holding
        return self.tick * self.config.dt >= fault.at_s

    # --- children -------------------------------------------------------------------

    def _spawn(self, name: str, module: str, args: list[str]) -> Child | None:
        if self.placement is not None:
            return self._spawn_placed(name, module, args)
        transport = [a for endpoint in self.endpoints for a in ("--connect", endpoint)]
        if self.identities is not None:  # the path of its own identity, never a key
            transport += ["--keys", str(self.identities.directory(_role(name)))]
        if self.topology == "peer":
            transport += ["--zmode", "peer", *self._mesh_links(name)]
        argv = [sys.executable, "-m", module, *args, *transport, *self.extra.get(name.split()[0], [])]
        if self.testbed is not None:
            argv = self.testbed.prefix(name) + argv
        return self._popen(name, argv)

    def _spawn_placed(self, name: str, module: str, args: list[str]) -> Child | None:
        """A deployed run: the process on its host, a client of that host's router; None for a
        manual host (the user starts it; the supervisor waits for its liveliness)."""
        assert self.placement is not None
        identity = self.identities.directory(_role(name)) if self.identities else None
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
        return self._popen(name, argv)

    def _popen(self, name: str, argv: list[str]) -> Child:
        log_path = Path(self._logs.name) / f"{name.replace(' ', '-')}.log"
        with open(log_path, "wb") as log_file:
            process = subprocess.Popen(
                argv, stdout=subprocess.DEVNULL, stderr=log_file, stdin=subprocess.DEVNULL, preexec_fn=_die_with_parent
            )
        child = Child(name, argv, process, log_path)
        self.children.append(child)
        self.announce(f"  started {name} (pid {process.pid})")
        return child

    def _mesh_links(self, name: str) -> list[str]:
        """A peer's place in a configured mesh: it listens on its own endpoint and connects to
        every peer started before it, so each pair has one link, made once (the router idles).

        Found by gossip instead, some pair of peers failed to link in 4 of 12 runs of 6 robots
        (each side waiting for the other), and the mesh routes only over direct links."""
        if name not in self._peer_endpoints:  # a restarted agent keeps its endpoint
            self._peer_endpoints[name] = free_tcp_endpoint(protocol=self.protocol)
        own = self._peer_endpoints[name]
        names = list(self._peer_endpoints)
        earlier = [self._peer_endpoints[other] for other in names[: names.index(name)]]
        return ["--no-gossip", "--listen", own, *[a for e in earlier for a in ("--connect", e)]]

    def _check_children(self) -> None:
        """Raise for the first child that exited with an error (exit 0 is a finished child)."""
        for child in self.children:
            code = child.process.poll()
            if code is not None and code != 0 and child.process.pid not in self.killed:
                raise SupervisorError(
                    f"{child.name} (pid {child.process.pid}) exited with status {code}:\n"
                    f"{child.error_tail() or '(no output)'}"
                )

    def _wait_until(self, done: Callable[[], bool], failure: Callable[[], str], timeout_s: float) -> None:
        """Wait on liveliness changes until ``done()``; SupervisorError(failure()) after timeout_s."""
        deadline = time.monotonic() + timeout_s
        with self.changed:
            while not done():
                self._check_children()
                if time.monotonic() > deadline:
                    raise SupervisorError(failure())
                self.changed.wait(0.1)

    def _wait_alive(self, names: set[str], timeout_s: float) -> None:
        def failure() -> str:
            missing = sorted(names - self.alive)
            tails = [
                f"{c.name}: {c.error_tail(3) or '(no output)'}"
                for c in self.children
                if c.name.replace("agent ", "robot/") in missing
            ]
            return "\n".join([f"no liveliness from {', '.join(missing)} within {timeout_s:.0f} s", *tails])

        self._wait_until(lambda: names <= self.alive, failure, timeout_s)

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
                *(RECORDER_IDLE if self.mode == "lockstep" else ()),
            ],
        )
        if self.topology != "peer":  # (a peer goes live only once linked to all the others)
            self._wait_alive({"recorder"}, START_TIMEOUT_S)
        for robot in self.config.robots:
            self._spawn(f"agent {robot.id}", "agents", [*base, "--id", str(robot.id), "--mode", self.mode])
        self._spawn("world", "world", [*base, "--mode", self.mode])
        expected = {"recorder", "world"} | {f"robot/{r.id}" for r in self.config.robots}
        manual = self.placement is not None and self.placement.deployment.uses_manual()
        self._wait_alive(expected, MANUAL_START_TIMEOUT_S if manual else START_TIMEOUT_S)
        for command in schedule(self.scenario):
            self.bus.publish(self.keys.team_command(), encode(command))
        self.ctl = CtlServer(self)
        self.bus.publish(self.keys.control(), encode(Control(action="start")))
        self.started = True

    def event(self, text: str, level: str = "info") -> None:
        """A line on the recording's /events, at the current sim time."""
        self.announce(f"  {text}")
        self.bus.publish(self.keys.event(), encode(Event(t_s=self.tick * self.config.dt, text=text, level=level)))  # type: ignore[arg-type]

    def _agent(self, robot: int) -> Child | None:
        return next((c for c in reversed(self.children) if c.name == f"agent {robot}"), None)

    def process_fault(self, fault: ProcessFault) -> None:
        """Apply a process fault now (a scheduled one when due, a live one at once)."""
        self._process_fault(fault)

    def team_command(self, command: TeamCommand) -> None:
        """Send a team command (a live switch or target move); it counts in the seq numbering."""
        self.commands = max(self.commands, command.seq)
        self._live_commands.append(command)
        self.bus.publish(self.keys.team_command(), encode(command))

    def _process_fault(self, fault: ProcessFault) -> None:
        child = self._agent(fault.robot)
        if child is None:
            return
        if fault.action == "kill" and child.process.poll() is None:
            child.process.send_signal(signal.SIGKILL)
            child.process.wait()
            self.killed.add(child.process.pid)
            self.event(f"killed agent {fault.robot} (pid {child.process.pid}, SIGKILL)", "warning")
            if self.mode == "lockstep":
                self._gone.append(fault.robot)
        elif fault.action == "freeze" and child.process.poll() is None:
            child.process.send_signal(signal.SIGSTOP)
            self.event(f"froze agent {fault.robot} (pid {child.process.pid}, SIGSTOP)", "warning")
        elif fault.action == "resume" and child.process.poll() is None:
            child.process.send_signal(signal.SIGCONT)
            self.event(f"resumed agent {fault.robot} (pid {child.process.pid}, SIGCONT)")
        elif fault.action == "restart":
            if child.process.poll() is None:
                child.process.send_signal(signal.SIGKILL)
                child.process.wait()
                self.killed.add(child.process.pid)
            name = f"robot/{fault.robot}"
            seen = self._appearances.get(name, 0)
            self._spawn(
                f"agent {fault.robot}", "agents", ["--run", self.run, "--id", str(fault.robot), "--mode", self.mode]
            )
            self.event(f"restarted agent {fault.robot}")
            self._resend_schedule = True
            if self.mode == "lockstep":  # the world holds until the new agent is up
                self._wait_until(
                    lambda: self._appearances.get(name, 0) > seen,
                    lambda: f"restarted agent {fault.robot} showed no liveliness within {START_TIMEOUT_S:.0f} s",
                    START_TIMEOUT_S,
                )

    def _may_go(self, holding: int) -> bool:
        return self.go_before is None or holding < self.go_before

    def _apply_actions(self, holding: int | None) -> None:
        """Apply the queued live actions at this hold (a driven lockstep run) or now."""
        if self.at_holds and holding is None:
            return
        with self.bus.lock:
            actions, self.actions = self.actions, []
        for action in actions:
            action.apply(self)

    def _idle(self) -> bool:
        """Nothing for the loop to do until a callback or the script wakes it."""
        if self._changes:
            return False
        if self.actions and (not self.at_holds or self._holding is not None):
            return False
        return self._holding is None or not self._may_go(self._holding)

    def _on_liveliness_change(self, name: str, alive: bool) -> None:
        if name.startswith("robot/") and self.started and self.tick < self.scenario.ticks:
            self.event(f"{name.replace('/', ' ')} {'appeared' if alive else 'is gone'}", "info" if alive else "warning")

    def wait(self, progress: Callable[[int, int], None] | None = None) -> None:
        world = next(c for c in self.children if c.name == "world")
        recorder = next(c for c in self.children if c.name == "recorder")
        last_shown = 0.0
        faults = list(self.scenario.process_faults)
        while world.process.poll() is None:
            self._check_children()
            holding = self._holding
            if holding is not None:
                self.tick = holding  # the faults' events are stamped with the exact tick
            while faults and self._due(faults[0]):
                self._process_fault(faults.pop(0))
            self._apply_actions(holding)
            if holding is not None and self.driven:
                with self.changed:  # the script waits for the hold to be seen through
                    self.changed.notify_all()
            with self.bus.lock:
                changes, self._changes = self._changes, []
            for name, alive in changes:
                self._on_liveliness_change(name, alive)
                if alive and self._resend_schedule and name.startswith("robot/"):
                    for command in [*schedule(self.scenario), *self._live_commands]:  # a rejoining agent needs them
                        self.bus.publish(self.keys.team_command(), encode(command))
                    self._resend_schedule = False
            if holding is not None and not self._resend_schedule and self._may_go(holding):
                self._holding = None
                gone, self._gone = self._gone, []
                self.bus.publish(self.keys.control(), encode(Control(action="go", tick=holding, gone=gone)))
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
        self._check_children()
        try:
            recorder.process.wait(timeout=15)
        except subprocess.TimeoutExpired:  # it missed the end (or is still draining): tell it
            self.announce("  the recorder did not see the end within 15 s: stopping it (SIGTERM)")
            recorder.process.send_signal(signal.SIGTERM)
            try:
                recorder.process.wait(timeout=15)
            except subprocess.TimeoutExpired:
                raise SupervisorError("the recorder did not finish its file within 30 s of the run's end") from None
        self._check_children()

    def stop(self) -> None:
        """Stop every child still running (SIGTERM, then SIGKILL), by PID; close the router."""
        if self.ctl is not None:
            self.ctl.close()
            self.ctl = None
        with self.bus.lock:
            unapplied, self.actions = self.actions, []
        for action in unapplied:
            action.fail("the run ended before it was applied")
        for child in self.children:
            if child.process.poll() is None:
                child.process.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + 5.0
        for child in self.children:
            try:
                child.process.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                child.process.kill()
                child.process.wait()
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
) -> RunResult:
    """Run a scenario with one OS process per robot; measure from the recording.

    ``netns_loss``: run every process in its own network namespace, with that
    packet loss on every namespace's outgoing link (deploy/netns.py).
    ``testbed``: namespaces the caller made (and removes), e.g. to cut a host's link.
    ``secure`` (the default): every process holds a certificate of the run's CA (made for
    the run, or signed by ``authority``), every link is mutual TLS, and the run's access
    control polices every session (docs/security.md).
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
            topology=topology,
            testbed=testbed,
            secure=secure,
            authority=authority,
            deployment=deployment,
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
