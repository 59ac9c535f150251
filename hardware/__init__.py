"""synergait.hardware: Dynamixel servo buses, their emulator and deployment.

``protocol`` (Protocol 2.0 codec), ``control_table`` (XM430-W350 / XL430-W250 tables, indirect
addresses, the OP3's OpenCR sub-controller),
``conversions`` (SI <-> raw, pure functions), ``robot_config`` (+ ``robots/*.toml``), ``emulator``
(a servo bus on a pty that the real SDK talks to), ``driver`` (dynamixel_sdk backend), ``loop``
(fixed-rate control loop with safety, pipelined reads), ``targets`` (target providers, the closed-loop
CPG), ``twin`` (the MuJoCo twin behind the emulator), ``realtime`` (short scheduler slices for the
real-time threads), ``errors`` (the exception root :class:`HardwareError`).
"""
