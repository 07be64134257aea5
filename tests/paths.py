"""Where the tests find the repository and their data: one definition for every test module."""

from pathlib import Path

TESTS = Path(__file__).resolve().parent
REPO = TESTS.parent
GOLDEN = TESTS / "golden"  # the paper's conversations and their expected graphs
BAD_TASKS = TESTS / "bad_tasks"  # task files that must be refused, each with its expected error
AUDIO_FIXTURES = REPO / "audio_fixtures"
