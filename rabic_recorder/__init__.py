"""Recording and replay of a robot's Zenoh traffic: :mod:`.recorder` writes every
``state``, ``command``, ``telemetry``, ``health`` and ``meta`` message of one robot to an
MCAP file (and reads such files back); :mod:`.replay` re-publishes a recording at its pace.

Imports only the contract package, zenoh, msgpack, numpy and mcap. Nothing is imported here.
"""
