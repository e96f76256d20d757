"""Process faults on agents' processes: kill (SIGKILL), freeze (SIGSTOP), resume (SIGCONT), restart.

A scenario's [[process_fault]] tables and the live actions of a driven run (deploy/live.py)
both come here.  In lockstep the world holds while a fault is applied: a killed robot is
named in the go (the world marks it dead before the tick), and the world holds until a
restarted agent is up.
"""

from __future__ import annotations

import signal
from typing import TYPE_CHECKING

from deploy.scenario import ProcessFault

if TYPE_CHECKING:
    from deploy.supervisor import Supervisor

START_TIMEOUT_S = 60.0


def due(fault: ProcessFault, supervisor: Supervisor) -> bool:
    """Lockstep: when the world holds at (or past) the fault's tick, so that it falls between
    the same two ticks in every run; realtime: when the sim clock has passed it."""
    if supervisor.mode == "lockstep":
        holding = supervisor.hold.holding
        return holding is not None and supervisor.scenario.tick_of(fault.at_s) <= holding
    return supervisor.tick * supervisor.config.dt >= fault.at_s


def apply_process_fault(fault: ProcessFault, supervisor: Supervisor) -> None:
    """Do ``fault`` to its robot's process at once, and say so on /events."""
    children = supervisor.children
    child = children.agent(fault.robot)
    if child is None:
        return
    running = child.process.poll() is None
    if fault.action == "kill" and running:
        children.kill(child)
        supervisor.event(f"killed agent {fault.robot} (pid {child.process.pid}, SIGKILL)", "warning")
        if supervisor.mode == "lockstep":
            supervisor.hold.gone.append(fault.robot)
    elif fault.action == "freeze" and running:
        child.process.send_signal(signal.SIGSTOP)
        supervisor.event(f"froze agent {fault.robot} (pid {child.process.pid}, SIGSTOP)", "warning")
    elif fault.action == "resume" and running:
        child.process.send_signal(signal.SIGCONT)
        supervisor.event(f"resumed agent {fault.robot} (pid {child.process.pid}, SIGCONT)")
    elif fault.action == "restart":
        if running:
            children.kill(child)
        name = f"robot/{fault.robot}"
        seen = supervisor.watch.appearances.get(name, 0)
        supervisor.spawn_agent(fault.robot)
        supervisor.event(f"restarted agent {fault.robot}")
        supervisor.resend_schedule = True
        if supervisor.mode == "lockstep":  # the world holds until the new agent is up
            supervisor.watch.wait_reappeared(name, seen, START_TIMEOUT_S)
