"""``synergait emulate`` (a Protocol 2.0 servo bus on a pty) and ``synergait deploy`` (the control loop)."""

from __future__ import annotations

import json
import os
import signal
import sys
import time


GAITS = ("cpg", "stepping")
#: Default of ``deploy --gait``. Through the deploy loop (safety on, 100 Hz, twin in lock-step with an
#: injected clock, 10 s runs, start ramps 0.25, 0.75, 1, 1.25, 1.5, 2, 3 s) the stepping gait stayed up
#: in 7 of 7 runs (0.20-0.24 m walked), the open-loop synergy CPG in 3 of 7 (falls at 3.7-6.6 s with
#: ramps 0.25, 0.75, 1.5, 2; with the default 1 s ramp it stays up for 30 s, 1.5 m in 10 s, but veers
#: by 0.65 rad per 10 s). Without an IMU on the bus there is no balance or heading feedback, so the
#: CPG's survival hinges on the start-up transient: ``stepping``.
DEFAULT_GAIT = "stepping"


def make_gait(config, gait: str = DEFAULT_GAIT, rate_hz: float = 100.0):
    """The target provider of ``deploy --gait`` (a fresh, stateful one per run)."""
    from synergait.hardware.errors import DeployError
    from synergait.hardware.targets import op3_stepping_gait, synergy_cpg_gait

    if gait == "cpg":
        return synergy_cpg_gait(config, rate_hz)
    if gait == "stepping":
        return op3_stepping_gait(config)
    raise DeployError(f"unknown gait {gait!r} (known: {', '.join(GAITS)})")


def register(sub) -> None:
    p = sub.add_parser("emulate", help="serve an emulated Dynamixel bus of a robot on a pseudo-terminal")
    p.add_argument("--robot", default="servo_biped", help="shipped robot name or a robot TOML file")
    p.add_argument("--faults", default=None,
                   help="fault injection, e.g. 'overload:id=11:after=300,drop:id=3:count=2' (see hardware.emulator)")
    p.add_argument("--baud", type=int, default=None, help="bus baud rate (default: the robot config's)")
    p.add_argument("--return-delay-us", type=int, default=500,
                   help="return delay time of every servo at power-up (factory default 500 us)")
    p.add_argument("--no-wire-timing", action="store_true", help="answer at once instead of at the wire rate")
    p.add_argument("--link", default=None, help="also create this symlink to the device")
    p.add_argument("--seed", type=int, default=0, help="seed of probabilistic faults")
    p.add_argument("--twin", action="store_true",
                   help="each servo follows its joint in the MuJoCo twin (mjcf/servo_biped.xml), physics in "
                        "lock-step with the bus clock (real time); see hardware.twin")
    p.add_argument("--twin-report", default=None, metavar="FILE",
                   help="with --twin: write the twin's figures (stayed up, distance walked, ...) as JSON on exit")
    p.add_argument("--json", action="store_true", help="print the device line and the final stats as JSON")
    p.set_defaults(func=_emulate)

    d = sub.add_parser("deploy", help="run the fixed-rate control loop on a servo bus (real or emulated)")
    d.add_argument("--robot", default="servo_biped", help="shipped robot name or a robot TOML file")
    d.add_argument("--port", default=None, help="serial device (default: the robot config's [bus] port)")
    d.add_argument("--seconds", type=float, default=10.0, help="run length [s] (cycles = seconds x rate)")
    d.add_argument("--rate", type=float, default=100.0, help="control rate [Hz]")
    d.add_argument("--log", default=None, help="JSON-lines log, one line per cycle")
    d.add_argument("--provider", choices=("gait", "hold"), default="gait",
                   help="target source: the gait chosen by --gait, or a constant zero pose")
    d.add_argument("--gait", choices=GAITS, default=DEFAULT_GAIT,
                   help="cpg: the humanoid synergy CPG retargeted to the biped (controllers/retarget.py), open loop; "
                        "stepping: the OP3-style sinusoidal stepping pattern (default: %(default)s -- it stays up "
                        "in the twin, the open-loop CPG falls with some start ramps; see DEFAULT_GAIT in "
                        "synergait/commands/hardware.py)")
    d.add_argument("--read-mode", choices=("sync", "fast"), default="sync", help="sync read or fast sync read")
    d.add_argument("--on-fault", choices=("torque_off", "hold"), default="torque_off",
                   help="safe stop after a fault: torque off, or hold the present pose with torque on")
    d.add_argument("--retries", type=int, default=2, help="extra tries of a failed read within a cycle")
    d.add_argument("--ramp", type=float, default=1.0, help="start-up ramp from the present pose [s]")
    d.add_argument("--max-speed", type=float, default=5.0, help="bound on the command change [rad/s]")
    d.add_argument("--wait-port", type=float, default=5.0, help="wait this long for the device to appear [s]")
    d.add_argument("--json", action="store_true", help="print the run's figures as JSON")
    d.set_defaults(func=_deploy)


def _emulate(args) -> int:
    from synergait.hardware.emulator import emulator_for_config
    from synergait.hardware.errors import HardwareError
    from synergait.hardware.robot_config import load_robot

    twin = None
    try:
        config = load_robot(args.robot)
        kw = dict(faults=args.faults, wire_timing=not args.no_wire_timing, return_delay=args.return_delay_us // 2,
                  seed=args.seed, baud=args.baud)
        if args.twin:
            from synergait.hardware.twin import twin_emulator

            emu, twin = twin_emulator(config, **kw)
        else:
            if args.twin_report:
                raise HardwareError("--twin-report needs --twin")
            emu = emulator_for_config(config, **kw)
    except HardwareError as exc:
        print(f"synergait: error: {exc}", file=sys.stderr)
        return 1
    stop = {"signal": None}

    def on_signal(signum, frame):
        stop["signal"] = signum

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        device = emu.start()
        if args.link:
            if os.path.islink(args.link):
                os.unlink(args.link)
            os.symlink(device, args.link)
        if args.json:
            print(json.dumps({"device": device, "link": args.link, "servos": len(config.joints),
                              "baud_rate": emu.bus.baud, "wire_timing": emu.wire_timing,
                              "twin": twin is not None}), flush=True)
        else:
            print(device, flush=True)
            print(f"emulating {len(config.joints)} servos of {config.name} at {emu.bus.baud} bps "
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
    summary = {"stopped": why, "packets": stats.packets, "replies": stats.replies, "crc_errors": stats.crc_errors,
               "bytes_in": stats.bytes_in, "bytes_out": stats.bytes_out, "faults_fired": stats.faults_fired}
    if twin is not None:
        summary["twin"] = twin.report()
        if args.twin_report:
            with open(args.twin_report, "w") as f:
                json.dump(summary["twin"], f, indent=2)
    print(json.dumps(summary) if args.json else f"emulator {why}: {summary}", file=sys.stderr if not args.json
          else sys.stdout, flush=True)
    return 1 if emu.error else 0


def deploy(config, port: str, *, seconds: float, rate_hz: float = 100.0, log_path: str | None = None,
           provider=None, read_mode: str = "sync", safety=None, wait_port_s: float = 5.0,
           handle_signals: bool = True) -> dict:
    """Open the bus, check the servos, run the loop; the run's figures as a dict (what ``--json`` prints)."""
    from synergait.hardware.driver import DynamixelDriver, wait_for_port
    from synergait.hardware.loop import ControlLoop, SafetyConfig
    from synergait.hardware.targets import op3_stepping_gait

    safety = safety or SafetyConfig()
    provider = provider or op3_stepping_gait(config)
    wait_for_port(port, wait_port_s)
    driver = DynamixelDriver(config, port, read_mode=read_mode)
    log = open(log_path, "w") if log_path else None
    try:
        driver.open()
        driver.ping_all()
        driver.configure()
        bytes0 = (driver.bytes_tx, driver.bytes_rx)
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
               read_mode=read_mode, log=log_path,
               bytes_per_cycle=round((driver.bytes_tx - bytes0[0] + driver.bytes_rx - bytes0[1]) / cycles, 1))
    return out


def _deploy(args) -> int:
    from synergait.hardware.errors import HardwareError
    from synergait.hardware.loop import SafetyConfig
    from synergait.hardware.robot_config import load_robot
    from synergait.hardware.targets import hold_pose

    try:
        config = load_robot(args.robot, port=args.port)
        provider = make_gait(config, args.gait, args.rate) if args.provider == "gait" else hold_pose(config)
        safety = SafetyConfig(max_speed=args.max_speed, retries=args.retries, on_fault=args.on_fault,
                              ramp_s=args.ramp)
        out = deploy(config, config.port, seconds=args.seconds, rate_hz=args.rate, log_path=args.log,
                     provider=provider, read_mode=args.read_mode, safety=safety, wait_port_s=args.wait_port)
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
