"""``python -m clnormals`` = the ``clnormals`` command."""

from .cli import run

run()
