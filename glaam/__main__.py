"""``python -m glaam``: the same as the ``glaam`` command."""

from glaam.cli import run

run()
