"""The contract shared by every rabic-hil process: robot types, wire messages, keys, clocks.

This package is the floor of the dependency graph: it imports none of the others.
"""
