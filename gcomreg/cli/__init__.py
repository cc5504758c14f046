"""The ``gcomreg`` command line: one click group, one module per subcommand, all thin.

Each command parses options, loads files through :mod:`gcomreg.io`, calls a core
function and saves the result. Errors become one ``Error: ...`` line on stderr and
a non-zero exit status; warnings become ``Warning: ...`` lines.
"""
