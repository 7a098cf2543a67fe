"""Arm configs (docs/reference.md, "Arm configs"): YAML -> validated, frozen dataclasses.

A config names the arm (`arm:`, `obstacles:`, parsed by `armctl.sections`, the same code problem
files use), one servo per link (`servos:`), the bus (`bus:`), the control loop (`control:`) and
the calibration file (`calibration:`). Every error is a ConfigError of one line that starts with
the file and key and says what to fix.

Relative paths inside a config (`calibration`, `control.log`) are relative to the directory of the
config file, so a config works the same from any working directory.
"""

from __future__ import annotations

import difflib
import os
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from armctl.errors import ConfigError, InputError
from armctl.kinematics.model import Arm
from armctl.kinematics.obstacles import Obstacle
from armctl.kinematics.settings import AVOIDANCE_MODES, METHODS, SolverSettings
from armctl.loader import load_yaml
from armctl.sections import check_keys, fail, mapping, number, parse_arm, parse_obstacles
from armctl.servo_models import ServoModel, known_models, model_by_name

SIM_PORT = "sim"
DEFAULT_CONFIG = "default_arm.yaml"  # inside the package: armctl/data/
ON_EXIT = ("hold", "torque_off")
# Dynamixel X-series Baud Rate (8) values that dynamixel-sdk's PortHandler can also set.
BAUDRATES = (9600, 57600, 115200, 1_000_000, 2_000_000, 3_000_000, 4_000_000)
# control.rate_hz: at least a few cycles per bus-watchdog period (the loop arms 0.5 s), at most
# what one sync read + one sync write a cycle allows at 4 Mbaud (about 4,400 cycles/s, issue 4).
RATE_HZ_RANGE = (5.0, 4000.0)
_TOP_KEYS = ("name", "arm", "obstacles", "servos", "bus", "control", "calibration")
_BUS_KEYS = ("port", "baudrate", "protocol", "latency_timer_ms", "timeout_ms", "retries",
             "fast_sync_read")
_CONTROL_KEYS = ("rate_hz", "max_speed", "max_accel", "max_jerk", "method", "avoidance", "margin",
                 "damping", "tolerance", "on_exit", "home", "log", "realtime_priority")


@dataclass(frozen=True)
class ServoConfig:
    """The servo that drives one link: its bus ID and model (from the SDK's tables)."""

    link: str
    id: int
    model: ServoModel


@dataclass(frozen=True)
class BusConfig:
    """How to reach the servos.

    ``latency_timer_ms``: the USB-serial adapter's latency timer, which the SDK hard-codes as 16 ms
    (the FTDI default) in every status timeout; set it to what the adapter is set to (1 ms after
    ``echo 1 > /sys/bus/usb-serial/devices/ttyUSB0/latency_timer``). ``timeout_ms``: the slack
    added to each status timeout (the SDK's fixed 2 ms). ``retries``: extra attempts after a lost
    or corrupt status before the bus gives up with a CommError naming the servo.
    ``fast_sync_read``: read the cycle's positions with FAST SYNC READ (one status packet for
    all servos: 32 bytes for three instead of 45) when every servo answers it at connect
    (Protocol 2.0; X-series firmware 45 and later); false keeps the plain SYNC READ.
    """

    port: str = SIM_PORT
    baudrate: int = 1_000_000
    protocol: float = 2.0
    latency_timer_ms: float = 16.0
    timeout_ms: float = 2.0
    retries: int = 3
    fast_sync_read: bool = True

    @property
    def is_sim(self) -> bool:
        return self.port == SIM_PORT


@dataclass(frozen=True)
class ControlConfig:
    """The control loop: rate, speed limits, IK settings and what happens on exit."""

    rate_hz: float = 100.0
    max_speed: float = 1.5  # rad/s per joint
    max_accel: float = 8.0  # rad/s^2 per joint
    max_jerk: float = 50.0  # rad/s^3 per joint: the host's Ruckig trajectory (control.motion)
    method: str = "dls"
    avoidance: str = "constraint"
    margin: float = 0.01  # m
    damping: float = 0.05  # m
    tolerance: float = 1e-3  # m
    on_exit: str = "hold"
    home: tuple[float, ...] = ()  # rad per link; () = all zeros
    log: Path | None = None
    realtime_priority: int = 0  # 1..99: the loop's thread under SCHED_FIFO where allowed

    def solver_settings(self, **overrides: Any) -> SolverSettings:
        """The IK settings this config asks for (other SolverSettings fields at defaults)."""
        base = dict(method=self.method, avoidance=self.avoidance, margin=self.margin,
                    damping=self.damping, tolerance=self.tolerance)
        base.update(overrides)
        return SolverSettings(**base)


@dataclass(frozen=True)
class ArmConfig:
    """A validated arm config. ``calibration`` is an absolute path or None (nominal, sim only)."""

    name: str
    arm: Arm
    obstacles: tuple[Obstacle, ...]
    servos: tuple[ServoConfig, ...]
    bus: BusConfig = field(default_factory=BusConfig)
    control: ControlConfig = field(default_factory=ControlConfig)
    calibration: Path | None = None
    path: Path | None = None  # the file it came from

    @property
    def ids(self) -> tuple[int, ...]:
        return tuple(s.id for s in self.servos)

    @property
    def where(self) -> str:
        return str(self.path) if self.path is not None else f"<{self.name}>"

    @property
    def joint_ranges(self) -> tuple[tuple[float, float], ...]:
        """(lower, upper) link limits (rad) per servo, link order: what the HAL's nominal
        calibration needs of the kinematic arm, so the HAL never touches `Arm`."""
        return tuple((link.lower, link.upper) for link in self.arm.links)

    def home(self) -> tuple[float, ...]:
        return self.control.home or (0.0,) * self.arm.n

    def with_port(self, port: str | None) -> ArmConfig:
        """The same config on another port (``--port``); None keeps the configured one."""
        if port is not None and not port.strip():
            raise InputError("--port is empty; give a serial device such as /dev/ttyUSB0, or "
                             "'sim' for simulated servos")
        if port is None or port == self.bus.port:
            return self
        from dataclasses import replace

        return replace(self, bus=replace(self.bus, port=port))


def read_yaml(path: Path) -> Any:
    """YAML from ``path`` through the one loader (size, encoding, YAML 1.2, duplicate keys)."""
    return load_yaml(path, what="an arm config")


def load_config(path: str | os.PathLike[str], *, require_calibration: bool | None = None
                ) -> ArmConfig:
    """Load and validate an arm config.

    ``require_calibration``: whether the calibration file must exist. None (the default) means
    "unless the bus port is sim", where a missing file falls back to the nominal calibration;
    `armctl calibrate` passes False because it is about to write the file.
    """
    path = Path(path)
    data = read_yaml(path)
    return config_from_dict(data, path, require_calibration=require_calibration)


def calibration_note(config: ArmConfig) -> str | None:
    """What to tell a user whose config names a calibration file that does not exist, on the
    simulated bus (where the nominal calibration stands in): None when there is nothing to say."""
    if config.bus.is_sim and config.calibration is not None and not config.calibration.is_file():
        return (f"{config.where}: calibration file {config.calibration} not found; on the "
                "simulated bus the nominal calibration is used (zero at each model's zero tick, "
                "direction +1, range from the link limits)")
    return None


def default_config() -> ArmConfig:
    """The arm config shipped inside the package: 3 XL430-W250 links on the simulated bus."""
    ref = resources.files("armctl") / "data" / DEFAULT_CONFIG
    with resources.as_file(ref) as real:
        return load_config(real)


def config_from_dict(data: Any, path: Path, *, require_calibration: bool | None = None
                     ) -> ArmConfig:
    where = str(path)
    if data is None:
        raise fail(where, "the file is empty; start from a documented example such as "
                   "config/xl430_3link.yaml")
    data = mapping(data, where)
    check_keys(data, _TOP_KEYS, where)
    for key in ("arm", "servos"):
        if key not in data:
            raise fail(where, f"missing section {key!r}; see config/xl430_3link.yaml")
    name = data.get("name", path.stem)
    if not isinstance(name, str) or not name.strip():
        raise fail(f"{where}: name", f"expected a non-empty string, got {name!r}")
    arm = parse_arm(data["arm"], f"{where}: arm")
    obstacles = parse_obstacles(data.get("obstacles"), f"{where}: obstacles")
    bus = _bus(data.get("bus") or {}, f"{where}: bus")
    servos = _servos(data["servos"], arm, f"{where}: servos", bus.protocol)
    control = _control(data.get("control") or {}, arm, path.parent, f"{where}: control")
    calibration = _calibration_path(data.get("calibration"), path.parent, f"{where}: calibration")
    must_exist = (not bus.is_sim) if require_calibration is None else require_calibration
    if must_exist:
        if calibration is None:
            raise fail(f"{where}: calibration", f"port {bus.port!r} is real hardware and needs a "
                       "calibration file; add `calibration: ../calib/<arm>.yaml` and run "
                       "`armctl calibrate`")
        if not calibration.is_file():
            raise fail(f"{where}: calibration", f"file {calibration} not found; create it with "
                       f"`armctl calibrate --config {where}`")
    return ArmConfig(name.strip(), arm, obstacles, servos, bus, control, calibration, path)


def _integer(value: Any, where: str, lo: int | None = None, hi: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise fail(where, f"expected a whole number, got {value!r}")
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        raise fail(where, f"must be in {lo}..{hi}, got {value}")
    return value


def _servos(raw: Any, arm: Arm, where: str, protocol: float = 2.0) -> tuple[ServoConfig, ...]:
    if not isinstance(raw, list):
        raise fail(where, "expected a list with one {id, model} per link, in link order")
    if len(raw) != arm.n:
        raise fail(where, f"{len(raw)} servos for {arm.n} links ({', '.join(arm.names)}); "
                   "give exactly one servo per link, in link order")
    out: list[ServoConfig] = []
    for i, item in enumerate(raw):
        at = f"{where}[{i}]"
        item = mapping(item, at)
        check_keys(item, ("id", "model", "link"), at)
        for key in ("id", "model"):
            if key not in item:
                raise fail(at, f"missing key {key!r}")
        # ID 0..252: 253 is reserved, 254 is broadcast (e-manual, Protocol 2.0 "Packet ID").
        sid = _integer(item["id"], f"{at}.id", 0, 252)
        for j, prev in enumerate(out):
            if prev.id == sid:
                raise fail(f"{at}.id", f"ID {sid} is already used by servos[{j}] "
                           f"(link {prev.link!r}); every servo needs its own ID")
        link = item.get("link", arm.names[i])
        if link != arm.names[i]:
            raise fail(f"{at}.link", f"servos are in link order: entry {i} drives "
                       f"{arm.names[i]!r}, not {link!r}")
        out.append(ServoConfig(arm.names[i], sid, _model(item["model"], f"{at}.model",
                                                         protocol)))
    return tuple(out)


def _model(value: Any, where: str, protocol: float = 2.0) -> ServoModel:
    if not isinstance(value, str):
        raise fail(where, f"expected a model name such as 'XL430-W250', got {value!r}")
    try:
        model_by_name(value)
    except ConfigError:
        names = [m.name for m in known_models()]
        close = difflib.get_close_matches(value.upper().replace("_", "-"), names, n=3, cutoff=0.5)
        hint = f"did you mean {', '.join(close)}? " if close else ""
        raise fail(where, f"{value!r} is not a model the SDK knows; {hint}"
                   f"known: {', '.join(names)}") from None
    try:  # the table for the bus's protocol: "MX-28" on Protocol 1.0 is MX-28-P1
        return model_by_name(value, protocol)
    except ConfigError as exc:
        raise fail(where, str(exc)) from None


def _bus(raw: Any, where: str) -> BusConfig:
    raw = mapping(raw, where)
    check_keys(raw, _BUS_KEYS, where)
    d = BusConfig()
    port = raw.get("port", d.port)
    if not isinstance(port, str) or not port:
        raise fail(f"{where}.port", f"expected 'sim' or a device path like /dev/ttyUSB0, got "
                   f"{port!r}")
    baud = _integer(raw.get("baudrate", d.baudrate), f"{where}.baudrate")
    if baud not in BAUDRATES:
        raise fail(f"{where}.baudrate", f"{baud} is not a Dynamixel baud rate; use one of "
                   f"{', '.join(str(b) for b in BAUDRATES)}")
    protocol = raw.get("protocol", d.protocol)
    if isinstance(protocol, bool) or protocol not in (1, 2):
        raise fail(f"{where}.protocol", f"expected 1.0 (AX, MX in Protocol 1.0) or 2.0 (X "
                   f"series), got {protocol!r}")
    latency = number(raw.get("latency_timer_ms", d.latency_timer_ms),
                     f"{where}.latency_timer_ms", nonneg=True)
    timeout = number(raw.get("timeout_ms", d.timeout_ms), f"{where}.timeout_ms", positive=True)
    retries = _integer(raw.get("retries", d.retries), f"{where}.retries", 0, 20)
    fast = raw.get("fast_sync_read", d.fast_sync_read)
    if not isinstance(fast, bool):
        raise fail(f"{where}.fast_sync_read", f"expected true or false, got {fast!r}")
    return BusConfig(port, baud, float(protocol), latency, timeout, retries, fast)


def _choice(value: Any, choices: tuple[str, ...], where: str) -> str:
    if value not in choices:
        close = difflib.get_close_matches(str(value), choices, n=1)
        hint = f"did you mean {close[0]!r}? " if close else ""
        raise fail(where, f"{value!r} is not allowed; {hint}use one of {', '.join(choices)}")
    return value


def _control(raw: Any, arm: Arm, base_dir: Path, where: str) -> ControlConfig:
    raw = mapping(raw, where)
    check_keys(raw, _CONTROL_KEYS, where)
    d = ControlConfig()
    values: dict[str, Any] = {}
    for key in ("rate_hz", "max_speed", "max_accel", "max_jerk", "damping", "tolerance"):
        values[key] = number(raw.get(key, getattr(d, key)), f"{where}.{key}",
                             positive=key != "damping", nonneg=True)
    lo, hi = RATE_HZ_RANGE
    if not lo <= values["rate_hz"] <= hi:
        raise fail(f"{where}.rate_hz", f"{values['rate_hz']:g} Hz is outside {lo:g}..{hi:g}: "
                   "slower starves the servos' 0.5 s bus watchdog between cycles, faster than "
                   "a 4 Mbaud bus carries a cycle (100 is the usual rate)")
    values["margin"] = number(raw.get("margin", d.margin), f"{where}.margin", nonneg=True)
    values["method"] = _choice(raw.get("method", d.method), METHODS, f"{where}.method")
    values["avoidance"] = _choice(raw.get("avoidance", d.avoidance), AVOIDANCE_MODES,
                                  f"{where}.avoidance")
    values["on_exit"] = _choice(raw.get("on_exit", d.on_exit), ON_EXIT, f"{where}.on_exit")
    values["realtime_priority"] = _integer(raw.get("realtime_priority", d.realtime_priority),
                                           f"{where}.realtime_priority", 0, 99)
    home = raw.get("home")
    if home is not None:
        if not isinstance(home, list) or len(home) != arm.n:
            raise fail(f"{where}.home", f"expected {arm.n} angles in radians (one per link), got "
                       f"{home!r}")
        angles = tuple(number(v, f"{where}.home[{i}]") for i, v in enumerate(home))
        for i, (a, link) in enumerate(zip(angles, arm.links, strict=True)):
            if not (link.lower <= a <= link.upper):
                raise fail(f"{where}.home[{i}]", f"{a} rad is outside link {link.name!r}'s limits "
                           f"[{link.lower}, {link.upper}]")
        values["home"] = angles
    log = raw.get("log")
    if log is not None:
        if not isinstance(log, str) or not log:
            raise fail(f"{where}.log", f"expected a file path or null, got {log!r}")
        values["log"] = (base_dir / log).resolve()
    try:
        settings = ControlConfig(**values)
        settings.solver_settings()
    except InputError as exc:
        raise fail(where, str(exc)) from None
    return settings


def _calibration_path(value: Any, base_dir: Path, where: str) -> Path | None:
    if value is None:
        return None
    if not isinstance(value, str) or not value:
        raise fail(where, f"expected a path to a calibration file (relative to the config's "
                   f"directory) or null, got {value!r}")
    return (base_dir / value).resolve()

