"""The paper's scenarios and everything that runs them: the catalogue (:mod:`.catalog`),
controller and robot factories (:mod:`.factories`), the in-process runner (:mod:`.runner`)
and its lock-step counterpart over Zenoh (:mod:`.lockstep`), the per-step run log
(:mod:`.runlog`), metrics, plots, MCAP run logs and the summary table.

This is the only code besides the `rabic` CLI that wires a controller to a robot in one
process; the dashboard, the FR3 bridge's benchmark and the CLI import it, it imports
none of them. Nothing is imported eagerly here.
"""
