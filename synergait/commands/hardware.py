"""``synergait emulate`` (a Protocol 2.0 servo bus on a pty) and ``synergait deploy`` (the control loop)."""

from __future__ import annotations

import json
import os
import signal
import sys
import time


GAITS = ("cpg", "cpg-open", "stepping")
#: Default of ``deploy --gait``: the retargeted synergy CPG closed loop -- the twin walk's gyro / tilt
#: feedback and heading steering (controllers/biped.py) fed from the OP3 sub-controller's IMU, read in
#: the same bulk read as the servos. (Open loop, without an IMU on the bus, the CPG's survival hinged on
#: the start-up transient and the stepping gait was the default: 0.79 m in 30 s.)
DEFAULT_GAIT = "cpg"


def make_gait(config, gait: str = DEFAULT_GAIT, rate_hz: float | None = None):
    """The target provider of ``deploy --gait`` (a fresh, stateful one per run)."""
    from synergait.hardware.errors import DeployError
    from synergait.hardware.targets import ClosedLoopCPGGait, op3_stepping_gait, synergy_cpg_gait

    rate_hz = rate_hz or config.rate_hz
    if gait == "cpg":
        if config.subcontroller is None:
            raise DeployError(f"{config.source}: --gait cpg runs closed loop on the IMU of a sub-controller; the "
                              "config has no [subcontroller] (use --gait cpg-open)")
        return ClosedLoopCPGGait(config, rate_hz)
    if gait == "cpg-open":
        return synergy_cpg_gait(config, rate_hz)
    if gait == "stepping":
        return op3_stepping_gait(config)
    raise DeployError(f"unknown gait {gait!r} (known: {', '.join(GAITS)})")


# ---- parse-time checks of the numeric options (argparse reports "argument --rate: ...", exit 2) ----
def _number(kind, *, lo=None, hi=None, lo_open=False, what=""):
    import argparse
    import math

    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not {'an integer' if kind is int else 'a number'}") from None
        if isinstance(value, float) and not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
        if lo is not None and (value <= lo if lo_open else value < lo):
            raise argparse.ArgumentTypeError(f"must be {'>' if lo_open else '>='} {lo}{what}, got {text}")
        if hi is not None and value > hi:
            raise argparse.ArgumentTypeError(f"must be <= {hi}{what}, got {text}")
        return value

    return parse


#: the fastest rate any configuration could ask for (the bus capacity check follows once the robot is loaded)
MAX_RATE_HZ = 10_000.0


def _triple(text: str):
    import argparse

    parts = text.split(",")
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: give one number or three, comma separated (x,y,z)") from None
    if len(values) == 1:
        values = values * 3
    if len(values) != 3 or not all(abs(v) < 1e6 for v in values):
        raise argparse.ArgumentTypeError(f"{text!r}: give one number or three, comma separated (x,y,z)")
    return values


def register(sub) -> None:
    p = sub.add_parser("emulate", help="serve an emulated Dynamixel bus of a robot on a pseudo-terminal")
    p.add_argument("--robot", default="servo_biped", help="shipped robot name or a robot TOML file")
    p.add_argument("--faults", default=None,
                   help="fault injection, e.g. 'overload:id=11:after=300,drop:id=3:count=2' (see hardware.emulator)")
    p.add_argument("--baud", type=_number(int, lo=1), default=None, help="bus baud rate (default: the robot config's)")
    p.add_argument("--return-delay-us", type=_number(int, lo=0, hi=508), default=500,
                   help="return delay time of every device at power-up (factory default 500 us)")
    p.add_argument("--no-wire-timing", action="store_true", help="answer at once instead of at the wire rate")
    p.add_argument("--link", default=None, help="also create this symlink to the device")
    p.add_argument("--seed", type=_number(int, lo=0), default=0, help="seed of probabilistic faults and IMU noise")
    p.add_argument("--twin", action="store_true",
                   help="each servo follows its joint in the MuJoCo twin (mjcf/servo_biped.xml), physics in "
                        "lock-step with the bus clock (real time); the sub-controller's IMU reads the twin's; "
                        "see hardware.twin")
    p.add_argument("--twin-report", default=None, metavar="FILE",
                   help="with --twin: write the twin's figures (stayed up, distance walked, ...) as JSON on exit")
    p.add_argument("--imu-gyro-noise", type=_number(float, lo=0), default=0.0, metavar="RAD_S",
                   help="white noise std of the emulated gyro [rad/s] (default 0)")
    p.add_argument("--imu-gyro-bias", type=_triple, default=(0.0, 0.0, 0.0), metavar="X[,Y,Z]",
                   help="constant gyro bias [rad/s], robot frame")
    p.add_argument("--imu-acc-noise", type=_number(float, lo=0), default=0.0, metavar="M_S2",
                   help="white noise std of the emulated accelerometer [m/s^2]")
    p.add_argument("--imu-acc-bias", type=_triple, default=(0.0, 0.0, 0.0), metavar="X[,Y,Z]",
                   help="constant accelerometer bias [m/s^2], robot frame")
    p.add_argument("--imu-rpy-noise", type=_number(float, lo=0), default=0.0, metavar="RAD",
                   help="white noise std of the roll / pitch / yaw registers [rad]")
    p.add_argument("--json", action="store_true", help="print the device line and the final stats as JSON")
    p.set_defaults(func=_emulate)

    d = sub.add_parser("deploy", help="run the fixed-rate control loop on a servo bus (real or emulated)")
    d.add_argument("--robot", default="servo_biped", help="shipped robot name or a robot TOML file")
    d.add_argument("--port", default=None, help="serial device (default: the robot config's [bus] port)")
    d.add_argument("--seconds", type=_number(float, lo=0, lo_open=True), default=10.0,
                   help="run length [s] (cycles = seconds x rate; no cycle starts after it)")
    d.add_argument("--rate", type=_number(float, lo=0, lo_open=True, what=" Hz"), default=None,
                   help="control rate [Hz] (default: the robot config's control_cycle_ms, 125 Hz for servo_biped); "
                        "refused above what the bus can carry with its devices and the read mode")
    d.add_argument("--log", default=None, help="JSON-lines log, one line per cycle")
    d.add_argument("--provider", choices=("gait", "hold"), default="gait",
                   help="target source: the gait chosen by --gait, or a constant zero pose")
    d.add_argument("--gait", choices=GAITS, default=DEFAULT_GAIT,
                   help="cpg (default): the humanoid synergy CPG retargeted to the biped (controllers/retarget.py), "
                        "closed loop on the sub-controller's IMU with the twin walk's gyro / tilt feedback "
                        "(controllers/biped.py); cpg-open: the same CPG open loop; stepping: the OP3-style "
                        "sinusoidal stepping pattern")
    d.add_argument("--read-mode", choices=("sync", "fast"), default="sync",
                   help="sync: one status packet per device (bulk read with a sub-controller, else sync read); "
                        "fast: one frame for all (fast bulk / fast sync read)")
    d.add_argument("--on-fault", choices=("torque_off", "hold"), default="torque_off",
                   help="safe stop after a fault: torque off, or hold the present pose with torque on")
    d.add_argument("--retries", type=_number(int, lo=0, hi=100), default=2,
                   help="extra tries of a failed read within a cycle")
    d.add_argument("--ramp", type=_number(float, lo=0, hi=3600), default=1.0,
                   help="start-up ramp from the present pose [s]")
    d.add_argument("--max-speed", type=_number(float, lo=0, lo_open=True, hi=100, what=" rad/s"), default=5.0,
                   help="bound on the command change [rad/s]")
    d.add_argument("--rx-timeout-ms", type=_number(float, lo=0, lo_open=True, hi=10_000), default=100.0,
                   help="how long the replies of a cycle's read may take from its instruction [ms] before the try "
                        "counts as failed (the SDK's own: 34 ms + the bytes)")
    d.add_argument("--wait-port", type=_number(float, lo=0, hi=3600), default=5.0,
                   help="wait this long for the device to appear [s]")
    d.add_argument("--json", action="store_true", help="print the run's figures as JSON")
    d.set_defaults(func=_deploy)


def _emulate(args) -> int:
    from synergait.hardware.emulator import emulator_for_config
    from synergait.hardware.errors import HardwareError
    from synergait.hardware.robot_config import load_robot

    from synergait.hardware.emulator import ImuNoise

    twin = None
    try:
        if args.twin_report:
            folder = os.path.dirname(os.path.abspath(args.twin_report))
            if not args.twin:
                raise HardwareError("--twin-report needs --twin")
            if not os.path.isdir(folder):
                raise HardwareError(f"--twin-report {args.twin_report}: directory {folder} does not exist")
            if not os.access(folder, os.W_OK):
                raise HardwareError(f"--twin-report {args.twin_report}: directory {folder} is not writable")
        config = load_robot(args.robot)
        if args.baud is not None:
            from synergait.hardware.control_table import BAUD_RATES

            if args.baud not in BAUD_RATES.values():
                raise HardwareError(f"--baud {args.baud}: not an X-series rate "
                                    f"({', '.join(str(b) for b in BAUD_RATES.values())})")
        if args.return_delay_us % 2:
            raise HardwareError(f"--return-delay-us {args.return_delay_us}: must be even (the register counts 2 us)")
        noise = ImuNoise(args.imu_gyro_noise, tuple(args.imu_gyro_bias), args.imu_acc_noise,
                         tuple(args.imu_acc_bias), args.imu_rpy_noise)
        kw = dict(faults=args.faults, wire_timing=not args.no_wire_timing, return_delay=args.return_delay_us // 2,
                  seed=args.seed, baud=args.baud, imu_noise=noise)
        if args.twin:
            from synergait.hardware.twin import twin_emulator

            emu, twin = twin_emulator(config, **kw)
        else:
            emu = emulator_for_config(config, **kw)
    except HardwareError as exc:
        print(f"synergait: error: {exc}", file=sys.stderr)
        return 1
    stop = {"signal": None}

    def on_signal(signum, frame):
        stop["signal"] = signum

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        _freeze_heap()
        device = emu.start()
        if args.link:
            if os.path.islink(args.link):
                os.unlink(args.link)
            os.symlink(device, args.link)
        if args.json:
            print(json.dumps({"device": device, "link": args.link, "servos": len(config.joints),
                              "subcontroller": None if config.subcontroller is None else config.subcontroller.device_id,
                              "imu_noise": {"gyro_std": noise.gyro_std, "gyro_bias": list(noise.gyro_bias),
                                            "acc_std": noise.acc_std, "acc_bias": list(noise.acc_bias),
                                            "rpy_std": noise.rpy_std},
                              "baud_rate": emu.bus.baud, "wire_timing": emu.wire_timing,
                              "twin": twin is not None}), flush=True)
        else:
            print(device, flush=True)
            sub = config.subcontroller
            print(f"emulating {len(config.joints)} servos of {config.name}"
                  f"{f' and the {sub.model.name} sub-controller (ID {sub.device_id})' if sub else ''} at {emu.bus.baud} bps "
                  f"({'wire timing' if emu.wire_timing else 'no wire timing'}"
                  f"{', MuJoCo twin' if twin is not None else ''}); Ctrl-C to stop",
                  file=sys.stderr, flush=True)
        while stop["signal"] is None and emu.running:
            time.sleep(0.05)
    finally:
        emu.stop()
        if args.link and os.path.islink(args.link):
            os.unlink(args.link)
        for s, h in old.items():
            signal.signal(s, h)
    stats = emu.bus.stats
    why = "port closed by fault" if emu.closed_by_fault else (
        f"error: {emu.error!r}" if emu.error else "stopped")
    summary = {"stopped": why, "short_slice": emu.short_slice, "load_avg": _loadavg(),
               "packets": stats.packets, "replies": stats.replies, "crc_errors": stats.crc_errors,
               "bytes_in": stats.bytes_in, "bytes_out": stats.bytes_out, "faults_fired": stats.faults_fired}
    if twin is not None:
        summary["twin"] = twin.report()
        if args.twin_report:
            with open(args.twin_report, "w") as f:
                json.dump(summary["twin"], f, indent=2)
    print(json.dumps(summary) if args.json else f"emulator {why}: {summary}", file=sys.stderr if not args.json
          else sys.stdout, flush=True)
    return 1 if emu.error else 0


def _loadavg() -> list[float] | None:
    """The host's 1 / 5 / 15 minute load averages (reported with the timing figures), None off Linux."""
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except (OSError, AttributeError):
        return None


def _freeze_heap() -> None:
    """Before a real-time loop: collect once, then move every object alive now (MuJoCo model, synergy
    model, imported modules) into the collector's permanent generation, so that the periodic full
    passes of Python's cyclic collector over that large heap do not stall control cycles (measured:
    30-180 ms stalls on a loaded 2-core machine without it)."""
    import gc

    gc.collect()
    gc.freeze()


def check_rate(config, rate_hz: float, read_mode: str = "sync", option: str = "--rate") -> float:
    """The bus capacity [Hz] (1 / the wire time of one cycle); raises BusCapacityError above it."""
    from synergait.hardware.driver import bus_capacity_hz, cycle_bytes, read_instruction
    from synergait.hardware.errors import BusCapacityError

    capacity = bus_capacity_hz(config, read_mode)
    if rate_hz > capacity:
        tx, rx, wr = cycle_bytes(config, read_mode)
        devices = len(config.joints) + (config.subcontroller is not None)
        raise BusCapacityError(
            f"{option} {rate_hz:g} Hz is above what the bus can carry: {capacity:.1f} Hz at most for {devices} devices "
            f"at {config.baud_rate} bps with {read_instruction(config, read_mode)} ({tx + rx + wr} bytes per cycle, "
            f"return delay {config.return_delay_us} us each; --read-mode fast carries more)")
    return capacity


def deploy(config, port: str, *, seconds: float, rate_hz: float | None = None, log_path: str | None = None,
           provider=None, read_mode: str = "sync", safety=None, wait_port_s: float = 5.0,
           handle_signals: bool = True, rx_timeout_s: float | None = 0.1) -> dict:
    """Open the bus, check the servos, run the loop; the run's figures as a dict (what ``--json`` prints).
    ``rate_hz`` defaults to the config's control cycle and is refused above the bus capacity."""
    from synergait.hardware.driver import DynamixelDriver, read_instruction, wait_for_port
    from synergait.hardware.errors import DeployError
    from synergait.hardware.loop import ControlLoop, SafetyConfig
    from synergait.hardware.targets import op3_stepping_gait

    rate_hz = float(rate_hz or config.rate_hz)
    capacity = check_rate(config, rate_hz, read_mode)
    safety = safety or SafetyConfig()
    provider = provider or op3_stepping_gait(config)
    wait_for_port(port, wait_port_s)
    driver = DynamixelDriver(config, port, read_mode=read_mode, rx_timeout_s=rx_timeout_s)
    try:
        log = open(log_path, "w") if log_path else None
    except OSError as exc:
        raise DeployError(f"--log {log_path}: cannot write: {exc.strerror or exc}") from None
    try:
        driver.open()
        driver.ping_all()
        driver.configure()
        bytes0 = (driver.bytes_tx, driver.bytes_rx)
        _freeze_heap()
        from synergait.hardware.realtime import request_short_slice

        short_slice = request_short_slice(0.001)
        loop = ControlLoop(driver, config, provider, rate_hz=rate_hz, safety=safety, log=log,
                           handle_signals=handle_signals)
        result = loop.run(seconds=seconds)
    finally:
        if log:
            log.close()
        driver.close()
    out = result.as_dict()
    cycles = max(result.cycles, 1)
    out.update(robot=config.name, port=port, servos=len(config.joints), baud_rate=config.baud_rate,
               read_mode=read_mode, read_instruction=read_instruction(config, read_mode),
               subcontroller=None if config.subcontroller is None else config.subcontroller.device_id,
               rate_configured_hz=rate_hz, rate_error_pct=round(100 * (result.rate_hz / rate_hz - 1), 3),
               bus_capacity_hz=round(capacity, 1), log=log_path, short_slice=short_slice, load_avg=_loadavg(),
               pipelined=loop.pipelined,
               bytes_per_cycle=round((driver.bytes_tx - bytes0[0] + driver.bytes_rx - bytes0[1]) / cycles, 1))
    return out


def _deploy(args) -> int:
    from synergait.hardware.errors import HardwareError
    from synergait.hardware.loop import SafetyConfig
    from synergait.hardware.robot_config import load_robot
    from synergait.hardware.targets import hold_pose

    try:
        config = load_robot(args.robot, port=args.port)
        rate = args.rate or config.rate_hz
        check_rate(config, rate, args.read_mode)
        provider = make_gait(config, args.gait, rate) if args.provider == "gait" else hold_pose(config)
        safety = SafetyConfig(max_speed=args.max_speed, retries=args.retries, on_fault=args.on_fault,
                              ramp_s=args.ramp)
        out = deploy(config, config.port, seconds=args.seconds, rate_hz=rate, log_path=args.log,
                     provider=provider, read_mode=args.read_mode, safety=safety, wait_port_s=args.wait_port,
                     rx_timeout_s=args.rx_timeout_ms / 1e3)
        out["gait"] = args.gait if args.provider == "gait" else "hold"
    except HardwareError as exc:
        print(f"synergait: error: {exc}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        from synergait.hardware.loop import RunResult, run_summary_text

        fields = {k: out[k] for k in RunResult.__dataclass_fields__}
        print(run_summary_text(RunResult(**fields)))
    return 0 if out["stopped_reason"] == "completed" else 3
