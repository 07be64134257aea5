"""A pybullet CoBot in its own process, served over zenoh as the project's robot API."""
