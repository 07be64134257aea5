"""`python -m sim ...` is `teachbot sim ...`."""

import sys

from executor.cli import main

if __name__ == "__main__":
    sys.exit(main(["sim", *sys.argv[1:]], modules=("sim.cli",)))
