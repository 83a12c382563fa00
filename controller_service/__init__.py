"""The controller: RABIC and PD control math (numpy only) and the Zenoh node around them.

The math modules (:mod:`.params`, :mod:`.impedance`, :mod:`.rabic`, :mod:`.pd`,
:mod:`.limits`, :mod:`.trajectories`) import nothing but numpy and the standard library
(plus the error types of the contract package); the node (:mod:`.node`) wraps them.
"""
