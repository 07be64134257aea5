"""Instruction graphs (§3.1-3.3): the data model, the builder, the task store and pictures.

graph/ knows nothing of audio, zenoh or the robot; it is plain data and files.
"""
