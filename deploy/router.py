"""A host's zenoh router: ``python -m deploy.router --keys DIR --listen E --connect E``.

On a run over several hosts each host has one; the host's processes are its
clients, and it links to the supervisor's router over mutual TLS.  It carries
the run's access-control policy (its identity directory's), so it polices its
own clients.  It runs until SIGTERM or Ctrl-C.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence

from protocol.transport import add_transport_arguments, config_from_args, stop_on_signals
from protocol.zenoh_bus import ZenohBus


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m deploy.router", description=__doc__)
    add_transport_arguments(p, default_mode="router")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="router: %(message)s")
    done = stop_on_signals()
    bus = ZenohBus(config_from_args(args))
    try:
        while not done.wait(0.5):
            pass
    finally:
        bus.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
