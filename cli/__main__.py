"""`python -m cli ...` is `teachbot ...`."""

import sys

from cli.main import main

sys.exit(main())
