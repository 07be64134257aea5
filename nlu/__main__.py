"""`python -m nlu`: the nlu subcommands (parse, teach) without the rest of teachbot."""

import sys

from executor.cli import main

sys.exit(main(modules=("nlu.cli",)))
