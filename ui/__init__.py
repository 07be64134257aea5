"""The web page for the assistant: `teachbot ui` serves it, a zenoh client of a daemon and a robot."""
