"""`python -m voice`: the voice subcommands (`hear`, `listen`) of the teachbot CLI."""

import sys

from executor.cli import main

sys.exit(main(modules=("voice.cli",)))
