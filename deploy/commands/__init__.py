"""The ``formations`` commands, a module each (or one per role): ``add_parser(sub)`` adds the
command's parser to the subcommands and sets its handler, ``handler(args) -> exit status``;
deploy/cli.py assembles them."""

EXIT_OK = 0
"""A complete run (or report) whose summary says what happened."""
EXIT_BAD_INPUT = 2
"""Bad input (a scenario, an option, a file): nothing ran."""
EXIT_INCOMPLETE = 3
"""The run failed or is incomplete (ticks missing, ended before its duration): see the summary."""
