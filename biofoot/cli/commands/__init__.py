"""One module per ``biofoot`` subcommand (NAME, HELP, add_arguments, run)."""
