"""The robot side of the Zenoh interface, shared by the emulators and the FR3 bridge.

:mod:`.endpoint` (publishers, subscribers and queryables of one robot, command checks),
:mod:`.loop` (the 1 kHz robot loop for real time and lock-step, around any
:class:`~rabic_contract.robot.RobotBackend`), :mod:`.deadline` (the deadline statistics a
real FR3 keeps), :mod:`.lease` (one controller at a time) and :mod:`.safety` (e-stop,
recover, restart and health, as both robot loops handle them).

Imports only the contract package, zenoh and numpy: never MuJoCo (a robot PC with
pylibfranka and no MuJoCo runs the bridge).
"""
