"""`rabic sweep`: the paper's claims checked over a grid of scenes and gains.

:mod:`.grid` parses and checks the axes, :mod:`.plan` turns them into runs keyed by the
hash of their configuration, :mod:`.local_engine` (a process pool) or :mod:`.ray_engine`
(a Ray cluster) runs them, :mod:`.outputs` and :mod:`.plots` write the tables, the report
and the plots, :mod:`.claims_api` is what a claim must offer, and :mod:`.driver` ties them
together (resume, progress, Ctrl-C).
"""
