"""The ``formations`` command line: the commands of deploy/commands/ (and keys, ctl) assembled."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from deploy.cluster import ClusterError
from deploy.commands import EXIT_BAD_INPUT, EXIT_INCOMPLETE, EXIT_OK, atlas, catalog, recordings, run, sweep
from deploy.ctl import add_ctl_parser, ctl_command
from deploy.keys_cli import add_keys_parser, keys_command
from deploy.netns import NetnsError
from deploy.pki import KeysError
from deploy.scenario import ScenarioError
from deploy.supervisor import SupervisorError
from recording.reader import RecordingError

__all__ = ["EXIT_BAD_INPUT", "EXIT_INCOMPLETE", "EXIT_OK", "main"]

PROCESSES = {
    "world": ("world.process", "the world process (what the supervisor starts; see --help)"),
    "agent": ("agents.process", "one robot's process: formations agent --id N --run RUN ..."),
    "record": ("recording.process", "the recorder process: formations record --run RUN --out F"),
}


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="formations",
        description="Decentralized robot formations from non-linear attractor dynamics "
        "(Monteiro & Bicho): run, record and measure teams of robots.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    run.add_parser(sub)
    recordings.add_parsers(sub)
    sweep.add_parser(sub)
    atlas.add_parser(sub)
    for name, what in PROCESSES.items():
        sub.add_parser(name, help=what[1], add_help=False)
    add_keys_parser(sub)
    sub.choices["keys"].set_defaults(handler=keys_command)
    add_ctl_parser(sub)
    sub.choices["ctl"].set_defaults(handler=ctl_command)
    catalog.add_parsers(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in PROCESSES:  # the processes parse their own arguments
        import importlib

        module = importlib.import_module(PROCESSES[argv[0]][0])
        code: int = module.main(argv[1:])
        return code
    args = _parser().parse_args(argv)
    try:
        status: int = args.handler(args)
        return status
    except (ScenarioError, RecordingError, KeysError, ClusterError) as error:
        print(f"formations: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except BrokenPipeError:  # e.g. `formations run --json | head`
        sys.stderr.close()
        return 0
    except (SupervisorError, NetnsError, OSError) as error:
        print(f"formations: the run failed: {error}", file=sys.stderr)
        return EXIT_INCOMPLETE
    except KeyboardInterrupt:
        print("\nformations: interrupted; the recording was finished and is readable", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
