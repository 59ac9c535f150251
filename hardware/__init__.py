"""synergait.hardware: Dynamixel servo buses, their emulator and deployment.

``protocol`` (Protocol 2.0 codec), ``control_table`` (XM430-W350 / XL430-W250 tables),
``conversions`` (SI <-> raw, pure functions), ``robot_config`` (+ ``robots/*.toml``), ``emulator``
(a servo bus on a pty that the real SDK talks to), ``driver`` (dynamixel_sdk backend), ``loop``
(fixed-rate control loop with safety), ``targets`` (target providers), ``errors``.
"""
