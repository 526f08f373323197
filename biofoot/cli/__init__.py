"""The ``biofoot`` command line: one module per subcommand in :mod:`biofoot.cli.commands`."""
