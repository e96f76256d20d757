"""The ``formations`` commands, a module each (or one per role): ``add_parser(sub)`` adds the
command's parser to the subcommands and sets its handler, ``handler(args) -> exit status``;
deploy/cli.py assembles them."""

from __future__ import annotations

import argparse

EXIT_OK = 0
"""A complete run (or report) whose summary says what happened."""
EXIT_BAD_INPUT = 2
"""Bad input (a scenario, an option, a file): nothing ran."""
EXIT_INCOMPLETE = 3
"""The run failed or is incomplete (ticks missing, ended before its duration): see the summary."""


def add_cluster_argument(parser: argparse.ArgumentParser) -> None:
    """``--cluster ADDRESS``: where a sweep's or an atlas's points run (deploy/cluster.py)."""
    parser.add_argument(
        "--cluster",
        metavar="ADDRESS",
        help="run the points on the Dask scheduler at ADDRESS (tcp://host:8786), or on a local "
        "Dask cluster of N workers with local[:N] (docs/scale.md; default: local processes)",
    )
