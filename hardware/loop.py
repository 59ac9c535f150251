"""Fixed-rate control loop over a servo bus, with deadline accounting and safety.

Each cycle k (release time r_k, deadline r_k + period):

1. read present position / velocity / current of every servo, and the sub-controller's IMU when the
   bus has one (bounded retries on communication errors; after the last retry a safe stop). With a
   backend that can split the read (``request_state`` / ``collect_state``: the driver) the read is
   *pipelined* as in the ROBOTIS framework: cycle k-1 sends it right after its goals, the replies
   arrive while the host sleeps, cycle k collects them -- the state is then sampled about one
   period before it is used, and the bus latency is off the critical path,
2. any status with the hardware alert bit -> read Hardware Error Status of that servo, stop, report
   the servo, its joint and the bit,
3. target = provider(k * period) (nominal time), blended in from the start pose during the ramp,
4. clamped to the config's joint limits, change per cycle bounded (``max_speed`` / rate),
5. converted to ticks, checked against the tick limits, sync-written (if the host was silent for
   over 80 % of the bus watchdog time, the watchdog is cleared and re-armed first: a servo whose
   watchdog expired refuses goals until then, and sync writes get no reply to say so),
6. one JSON line logged and flushed.

Late cycles (finished after their deadline) are counted and logged, never skipped: every cycle
index runs. Releases sit on a fixed grid ``r_k = r_0 + k * period``, so after an overrun the
following cycles start at once until the loop is back on the grid; if it falls more than
``max_lag`` periods behind, the grid is re-anchored at "now" (counted as a ``resync``; the target
time stays ``k * period``). The clock and the sleep are injected. Torque goes off on exit, on SIGINT/SIGTERM and on a fault (or, with
``on_fault="hold"``, the servos are commanded to their present pose, the watchdog is cleared and
torque is left on: reported as ``torque_on_at_exit``).
"""

from __future__ import annotations

import json
import signal
import threading
import time
from dataclasses import dataclass, field
from typing import IO, Callable

import numpy as np

from synergait.angles import smoothstep
from synergait.hardware.control_table import hardware_error_names
from synergait.hardware.driver import BusBackend, BusState
from synergait.hardware.errors import CommError, DeployError, HardwareError, PortError, RobotConfigError
from synergait.hardware.robot_config import RobotConfig
from synergait.hardware.targets import TargetProvider

STOP_COMPLETED = "completed"
STOP_HARDWARE_ERROR = "hardware_error"
STOP_COMM_FAILURE = "comm_failure"
STOP_PORT_ERROR = "port_error"
STOP_SIGNAL = "signal"
STOP_PROVIDER_ERROR = "provider_error"


@dataclass(frozen=True)
class SafetyConfig:
    """Safety parameters. ``max_speed`` [rad/s] bounds the per-cycle change of every command."""

    max_speed: float = 5.0
    retries: int = 2  # extra tries of a failed read within one cycle
    on_fault: str = "torque_off"  # or "hold"
    ramp_s: float = 1.0  # start-up ramp from the present pose to the target
    watchdog_ms: int | None = None  # None: the robot config's [bus] watchdog_ms
    max_lag: int = 10  # periods behind the grid before it is re-anchored

    def __post_init__(self):
        if self.on_fault not in ("torque_off", "hold"):
            raise ValueError(f"on_fault must be 'torque_off' or 'hold', got {self.on_fault!r}")
        if self.retries < 0 or self.max_speed <= 0 or self.ramp_s < 0:
            raise ValueError("retries >= 0, max_speed > 0 and ramp_s >= 0 required")


@dataclass
class RunResult:
    """Figures of one run. ``rate_hz``: 1 / slope of a least-squares line through the cycle start
    times (robust to the jitter of the first and last start); ``rate_hz_endpoints``: (cycles - 1) /
    (last start - first start). ``bus_ms_*``: time spent in the bus reads and writes per cycle;
    ``wire_min_ms``: the bytes of one cycle at the baud rate plus the return delays;
    ``wire_min_read_ms``: the same for the read alone (the part the host has to wait for)."""

    rate_hz: float
    rate_hz_endpoints: float
    cycles: int
    late_cycles: int
    out_of_limit_commands: int
    clamped_targets: int
    rate_limited_commands: int
    comm_retries: int
    resyncs: int
    watchdog_rearms: int
    log_lines: int
    stopped_reason: str
    stop_detail: str
    fault: dict | None
    duration_s: float
    bus_ms_mean: float
    bus_ms_median: float
    bus_ms_max: float
    wire_min_ms: float
    wire_min_read_ms: float
    max_overrun_ms: float
    torque_on_at_exit: bool
    period_s: float = field(default=0.01)

    def as_dict(self) -> dict:
        return {k: (round(v, 3) if isinstance(v, float) else v) for k, v in self.__dict__.items()}


def _rates(starts: list[float]) -> tuple[float, float]:
    if len(starts) < 2 or starts[-1] <= starts[0]:
        return 0.0, 0.0
    t = np.asarray(starts) - starts[0]
    k = np.arange(len(t), dtype=float)
    slope = float(np.polyfit(k, t, 1)[0])
    return (1.0 / slope if slope > 0 else 0.0), (len(t) - 1) / float(t[-1])


class _Stop(Exception):
    def __init__(self, reason: str, detail: str, fault: dict | None = None):
        super().__init__(detail)
        self.reason, self.detail, self.fault = reason, detail, fault


class ControlLoop:
    """Run ``provider`` on ``bus`` at ``rate_hz``; see the module docstring.

    ``bus``: a :class:`~synergait.hardware.driver.BusBackend` (opened, configured).
    ``log``: a text file for the JSON lines (one per cycle, flushed per cycle), or None.
    """

    def __init__(self, bus: BusBackend, config: RobotConfig, provider: TargetProvider, *, rate_hz: float = 100.0,
                 safety: SafetyConfig = SafetyConfig(), log: IO[str] | None = None,
                 clock: Callable[[], float] = time.monotonic, sleep: Callable[[float], None] = time.sleep,
                 handle_signals: bool = True, pipeline: bool = True):
        if rate_hz <= 0:
            raise ValueError(f"rate_hz must be positive, got {rate_hz}")
        self.bus, self.config, self.provider = bus, config, provider
        self.rate_hz = float(rate_hz)
        self.period = 1.0 / self.rate_hz
        self.safety = safety
        self.log = log
        self.clock, self.sleep = clock, sleep
        self.handle_signals = handle_signals
        self.names = config.names
        self.n = len(self.names)
        self.q_min, self.q_max = config.limits()  # (n,)
        lims = np.array([j.tick_limits for j in config.joints])  # (n, 2)
        self.tick_lo, self.tick_hi = lims[:, 0], lims[:, 1]
        self.max_step = safety.max_speed * self.period
        self.stop_signal: int | None = None
        self.log_lines = 0
        self.duration_s: float | None = None
        self.pipelined = bool(pipeline) and hasattr(bus, "request_state") and hasattr(bus, "collect_state")
        self._requested = False

    # -- signals ----------------------------------------------------------------------------------
    def _on_signal(self, signum, frame) -> None:
        self.stop_signal = signum

    def request_stop(self, signum: int = signal.SIGINT) -> None:
        self.stop_signal = signum

    # -- pieces -----------------------------------------------------------------------------------
    def _read(self, events: list[str]) -> tuple[BusState, int]:
        tries = 0
        if self._requested:  # pipelined: the read went out at the end of the last cycle
            self._requested = False
            try:
                return self.bus.collect_state(), 0
            except CommError as exc:
                tries = self._retry(events, exc, tries)
        while True:
            try:
                return self.bus.read_state(), tries
            except CommError as exc:
                tries = self._retry(events, exc, tries)

    def _retry(self, events: list[str], exc: CommError, tries: int) -> int:
        """Note a failed read in ``events``; the next try's count, or a comm-failure stop once
        ``safety.retries`` retries are spent."""
        events.append(str(exc))
        if tries >= self.safety.retries:
            raise _Stop(STOP_COMM_FAILURE, f"{exc}; gave up after {tries + 1} tries",
                        {"servo_id": exc.servo_id, "joint": self.config.joint_of_servo(exc.servo_id)
                         if exc.servo_id is not None else None, "result": exc.result}) from exc
        return tries + 1

    def _check_alerts(self, state: BusState, cycle: int) -> None:
        alert = np.flatnonzero(state.errors & 0x80)
        if alert.size == 0:
            return
        k = int(alert[0])
        joint = self.config.joints[k]
        try:
            status = self.bus.hardware_error(joint.servo_id)
        except CommError as exc:
            status = -1
            bits = [f"hardware error status unreadable: {exc}"]
        else:
            bits = hardware_error_names(status)
        others = [self.config.joints[int(i)].servo_id for i in alert[1:]]
        when = f"cycle {cycle}" if cycle >= 0 else "start-up"
        detail = (f"{self.config.describe_servo(joint.servo_id)}: hardware alert at {when}: "
                  f"{', '.join(bits) or 'no bit set'}" + (f" (also alerting: IDs {others})" if others else ""))
        raise _Stop(STOP_HARDWARE_ERROR, detail, {"servo_id": joint.servo_id, "joint": joint.name,
                                                   "hardware_error_status": status, "bits": bits,
                                                   "also_alerting": others})

    def _target(self, t: float, state: BusState | None = None) -> np.ndarray:
        if getattr(self.provider, "uses_imu", False):
            value = self.provider(t, None if state is None else state.imu)
        else:
            value = self.provider(t)
        if isinstance(value, dict) or hasattr(value, "keys"):
            q = self.config.vector(dict(value), default=self._last_target)
        else:
            q = np.asarray(value, dtype=float)
            if q.shape != (self.n,):
                raise DeployError(f"target provider returned shape {q.shape}, expected ({self.n},) "
                                  f"for joints {', '.join(self.names)}")
        if not np.all(np.isfinite(q)):
            bad = [self.names[i] for i in np.flatnonzero(~np.isfinite(q))]
            raise DeployError(f"target provider returned non-finite angles for {', '.join(bad)} at t={t:.3f} s")
        return q

    def _write_line(self, record: dict) -> None:
        if self.log is None:
            self.log_lines += 1
            return
        self.log.write(json.dumps(record, separators=(",", ":")) + "\n")
        self.log.flush()
        self.log_lines += 1

    # -- run --------------------------------------------------------------------------------------
    def run(self, seconds: float | None = None, cycles: int | None = None) -> RunResult:
        """Run ``cycles`` cycles (or ``round(seconds * rate_hz)``); torque off at the end. With
        ``seconds`` the run is also bounded by its duration: no cycle starts later than ``seconds`` plus
        the tolerated lag (``max_lag`` periods) after the first -- a run that fell behind ends with
        fewer cycles (the stop detail says so), it never runs long."""
        self.duration_s = seconds
        if cycles is None:
            if seconds is None:
                raise ValueError("give seconds or cycles")
            if not seconds > 0 or not np.isfinite(seconds):
                raise ValueError(f"seconds must be a positive finite number, got {seconds}")
            cycles = int(round(seconds * self.rate_hz))
        old_handlers = {}
        if self.handle_signals and threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                old_handlers[sig] = signal.signal(sig, self._on_signal)
        try:
            return self._run(cycles)
        finally:
            for sig, handler in old_handlers.items():
                signal.signal(sig, handler)

    def _run(self, n_cycles: int) -> RunResult:
        counts = dict(late=0, out_of_limit=0, clamped=0, rate_limited=0, retries=0, resyncs=0, watchdog_rearms=0)
        bus_times: list[float] = []
        overruns = [0.0]
        reason, detail, fault = STOP_COMPLETED, f"ran {n_cycles} cycles", None
        torque_on = False
        holding = False
        starts: list[float] = []
        wire_min = self.bus.cycle_wire_time()
        wire_read = getattr(self.bus, "read_wire_time", lambda: float("nan"))()
        last_present: np.ndarray | None = None
        self._last_target = np.zeros(self.n)
        t_begin = self.clock()
        k = 0
        try:
            # start-up: read the pose, goals := present (no jump), torque on, watchdog armed
            events: list[str] = []
            state, tries = self._read(events)
            counts["retries"] += tries
            self._check_alerts(state, -1)
            last_present = state.position.copy()
            q_start = np.clip(self.config.ticks_to_rad(state.position), self.q_min, self.q_max)
            prev_cmd = q_start.copy()
            self.bus.write_goals(np.clip(state.position, self.tick_lo, self.tick_hi))
            self.bus.set_torque(True)
            torque_on = True
            watchdog = self.safety.watchdog_ms if self.safety.watchdog_ms is not None else self.config.watchdog_ms
            if watchdog:
                self.bus.set_watchdog(watchdog)
            anchor, k_anchor = self.clock(), 0
            first_release = anchor
            duration = getattr(self, "duration_s", None)
            last_contact = anchor
            for k in range(n_cycles):
                release = anchor + (k - k_anchor) * self.period
                if duration is not None and self.clock() >= first_release + duration + self.safety.max_lag * self.period:
                    detail = (f"ran {k} of {n_cycles} cycles: the {duration} s duration (plus the tolerated lag of "
                              f"{self.safety.max_lag} periods) was reached")
                    break
                if self.stop_signal is not None:
                    name = signal.Signals(self.stop_signal).name
                    raise _Stop(STOP_SIGNAL, f"{name} received before cycle {k}")
                now = self.clock()
                if now < release:
                    self.sleep(release - now)
                start = self.clock()
                starts.append(start)
                deadline = release + self.period
                t_nom = k * self.period
                events = []
                record: dict = {"cycle": k, "t": round(t_nom, 6), "wall": round(start - t_begin, 6)}
                if k == 0:
                    record["joints"] = list(self.names)
                bus_s = 0.0
                try:
                    t0 = self.clock()
                    sends_now = not self._requested  # a pipelined read went out last cycle
                    state, tries = self._read(events)
                    bus_s += self.clock() - t0
                    counts["retries"] += tries
                    if sends_now or tries:
                        last_contact = t0  # the read's instruction went out at t0 (a retry: later still)
                    last_present = state.position.copy()
                    self._check_alerts(state, k)
                    target = self._target(t_nom, state)
                    self._last_target = target
                    ramp = smoothstep(t_nom / self.safety.ramp_s) if self.safety.ramp_s > 0 else 1.0
                    desired = q_start + ramp * (target - q_start)
                    clamped = np.clip(desired, self.q_min, self.q_max)
                    n_clamped = int(np.count_nonzero(np.abs(clamped - desired) > 1e-12))
                    step = np.clip(clamped - prev_cmd, -self.max_step, self.max_step)
                    n_limited = int(np.count_nonzero(np.abs(step - (clamped - prev_cmd)) > 1e-12))
                    cmd = prev_cmd + step
                    ticks = self.config.rad_to_ticks(cmd)
                    outside = (ticks < self.tick_lo) | (ticks > self.tick_hi)
                    n_out = int(np.count_nonzero(outside))
                    ticks = np.clip(ticks, self.tick_lo, self.tick_hi)
                    t0 = self.clock()
                    gap = t0 - last_contact  # bus silence: since the host last transmitted
                    if watchdog and gap > 0.8e-3 * watchdog:
                        # the host was silent for most of the watchdog time (a stall anywhere in the
                        # cycle): the servos may have stopped and refuse goals until the watchdog
                        # is cleared -- re-arm it before the goals
                        self.bus.set_watchdog(0)
                        self.bus.set_watchdog(watchdog)
                        counts["watchdog_rearms"] += 1
                        record["watchdog_rearm"] = round(gap * 1e3, 3)
                    self.bus.write_goals(ticks)
                    last_contact = self.clock()
                    if self.pipelined and k + 1 < n_cycles:
                        try:
                            self.bus.request_state()
                            self._requested = True
                            last_contact = self.clock()
                        except CommError as exc:  # the next cycle reads afresh
                            events.append(str(exc))
                    bus_s += self.clock() - t0
                    prev_cmd = cmd
                    counts["clamped"] += n_clamped
                    counts["rate_limited"] += n_limited
                    counts["out_of_limit"] += n_out
                    if state.imu is not None:
                        record.update(gyro=np.round(state.imu.gyro, 5).tolist(), rpy=np.round(state.imu.rpy, 5).tolist())
                    record.update(target=np.round(target, 5).tolist(), command=ticks.tolist(),
                                  present=state.position.tolist(), velocity=state.velocity.tolist(),
                                  current=state.current.tolist(), status=state.errors.tolist(),
                                  clamped=n_clamped, rate_limited=n_limited, out_of_limit=n_out, retries=tries)
                except (_Stop, PortError, DeployError, RobotConfigError) as exc:
                    if isinstance(exc, _Stop):
                        stop = exc
                    elif isinstance(exc, PortError):
                        stop = _Stop(STOP_PORT_ERROR, str(exc))
                    else:
                        stop = _Stop(STOP_PROVIDER_ERROR, f"target provider at cycle {k}: {exc}")
                    record.update(event=stop.reason, detail=stop.detail, comm_errors=events)
                    self._finish_record(record, start, deadline, counts, bus_times, overruns, bus_s)
                    self._write_line(record)
                    raise stop from None
                if events:
                    record["comm_errors"] = events
                self._finish_record(record, start, deadline, counts, bus_times, overruns, bus_s)
                self._write_line(record)
                end = self.clock()
                if end > deadline + self.safety.max_lag * self.period:
                    anchor, k_anchor = end, k + 1
                    counts["resyncs"] += 1
            k = n_cycles
        except _Stop as stop:
            reason, detail, fault = stop.reason, stop.detail, stop.fault
        except PortError as exc:
            reason, detail = STOP_PORT_ERROR, str(exc)
        finally:
            torque_on = self._shutdown(reason, last_present, torque_on)
            holding = torque_on
        cycles_run = len(starts)
        rate, rate_endpoints = _rates(starts)
        return RunResult(
            rate_hz=rate, rate_hz_endpoints=rate_endpoints, cycles=cycles_run, late_cycles=counts["late"],
            out_of_limit_commands=counts["out_of_limit"], clamped_targets=counts["clamped"],
            rate_limited_commands=counts["rate_limited"], comm_retries=counts["retries"], resyncs=counts["resyncs"],
            watchdog_rearms=counts["watchdog_rearms"],
            log_lines=self.log_lines, stopped_reason=reason, stop_detail=detail, fault=fault,
            duration_s=self.clock() - t_begin,
            bus_ms_mean=1e3 * float(np.mean(bus_times)) if bus_times else 0.0,
            bus_ms_median=1e3 * float(np.median(bus_times)) if bus_times else 0.0,
            bus_ms_max=1e3 * float(np.max(bus_times)) if bus_times else 0.0,
            wire_min_ms=1e3 * wire_min, wire_min_read_ms=1e3 * wire_read, max_overrun_ms=1e3 * max(overruns), torque_on_at_exit=holding,
            period_s=self.period)

    def _finish_record(self, record, start, deadline, counts, bus_times, overruns, bus_s) -> None:
        end = self.clock()
        bus_times.append(bus_s)
        late = end > deadline
        if late:
            counts["late"] += 1
            overruns.append(end - deadline)
        record.update(bus_ms=round(1e3 * bus_s, 3), cycle_ms=round(1e3 * (end - start), 3), late=late)

    def _shutdown(self, reason: str, present: np.ndarray | None, torque_on: bool) -> bool:
        """Safe stop; returns whether torque is left on."""
        if self._requested:
            self._requested = False
            getattr(self.bus, "cancel_request", lambda: None)()
        if reason == STOP_PORT_ERROR:
            return torque_on  # nothing can reach the servos; the watchdog stops them
        try:
            if self.safety.on_fault == "hold" and reason in (STOP_COMM_FAILURE, STOP_HARDWARE_ERROR) \
                    and present is not None and torque_on:
                self.bus.write_goals(np.clip(present, self.tick_lo, self.tick_hi))
                self.bus.set_watchdog(0)
                return True
            self.bus.set_watchdog(0)
            self.bus.set_torque(False)
            return False
        except HardwareError:
            return torque_on


def run_summary_text(result: RunResult) -> str:
    lines = [f"{result.cycles} cycles at {result.rate_hz:.2f} Hz ({result.late_cycles} late), "
             f"stopped: {result.stopped_reason} -- {result.stop_detail}",
             f"bus time per cycle {result.bus_ms_mean:.2f} ms mean / {result.bus_ms_max:.2f} ms max, "
             f"wire minimum {result.wire_min_ms:.2f} ms (read alone {result.wire_min_read_ms:.2f} ms)",
             f"out-of-limit commands {result.out_of_limit_commands}, clamped targets {result.clamped_targets}, "
             f"rate-limited {result.rate_limited_commands}, retries {result.comm_retries}, resyncs {result.resyncs}, "
             f"log lines {result.log_lines}"]
    return "\n".join(lines)

