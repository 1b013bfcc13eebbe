"""``python -m dbnslam`` runs the command-line interface."""

from .cli import run

run()
