"""The command line: options, exit codes, signals, start-up."""
