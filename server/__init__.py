"""telesdm.server: the robot -- the simulated PA10-6C, its lease, safety, pacing and health.

:class:`~telesdm.server.robot.RobotServer` is the server; ``docs/server.md`` says how it works.
"""
