"""`python -m graph`: the graph subcommands (show, tasks) on their own."""

import sys

from executor.cli import main

sys.exit(main(modules=("graph.cli",)))
