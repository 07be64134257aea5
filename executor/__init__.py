"""Runs instruction graphs on a robot over zenoh (§3.4-3.5); home of the `teachbot` CLI."""
