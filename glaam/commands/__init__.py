"""``glaam`` subcommands, one module each: parse the arguments, call the library, print.

A command module defines ``add_parser(subparsers)``, which adds its parser
and sets ``func`` (called with the parsed args; returns an exit status or
None). List its name in ``glaam.cli.COMMANDS``. Raise ``GlaamError`` for
bad input: the CLI prints it as one line and exits 2.

Every command module is imported to build the parser, so each imports the
library inside its ``func``: with the library at module top, ``glaam --help``
and ``glaam info`` would load NumPy, OpenCV and moderngl (0.1 s -> 0.7 s
measured with ``/usr/bin/time python -c "import glaam.pipeline.track"``).
"""
