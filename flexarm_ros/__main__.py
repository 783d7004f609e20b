"""``python -m flexarm_ros``: the ``flexarm`` command."""

from flexarm_ros.commands.cli import entry

entry()
