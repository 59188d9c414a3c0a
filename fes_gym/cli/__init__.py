"""The command line: ``kneefes <subcommand>`` (``fes_gym.cli.main``, one table of subcommands) and what every
command shares (``fes_gym.cli.common``: the parser, argument types, all-or-nothing outputs, ``run``)."""
