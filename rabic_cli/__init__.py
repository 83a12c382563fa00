"""The roof: the `rabic` CLI, the in-process scenario runner and the benchmarks.

The only code that wires a controller to a robot in one process.
"""
