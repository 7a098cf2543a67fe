"""Joint calibration: where a link's zero is in servo ticks, which way it turns, and its safe range.

Why: a Dynamixel reports an absolute encoder tick (X series: 0..4095 over one turn), while the
controller thinks in link angles (radians, counter-clockwise positive, relative to the parent
link). Per joint the calibration holds the tick at which the link angle is 0, a direction
(+1: ticks grow as the angle grows, -1: the servo is mounted the other way round) and the safe
range in ticks; ``rad_per_tick`` comes from the SDK's model table (`armctl.servo_models`).

    angle = direction * (tick - zero_tick) * rad_per_tick

The file (``calib/<arm>.yaml``) stores ticks (the truth) and the same range in radians (for a
human reading it); on load the two must agree. It is written atomically (temp file + rename),
so a crash never leaves half a calibration behind.
"""

from __future__ import annotations

import math
import os
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from armctl.errors import ConfigError, SafetyStop
from armctl.servo_models import ServoModel, model_by_name, model_by_number

_JOINT_KEYS = ("link", "id", "model", "model_number", "zero_tick", "direction", "min_tick",
               "max_tick", "min_rad", "max_rad")
_FILE_KEYS = ("arm", "joints")
_RAD_AGREEMENT_TICKS = 1.0  # stored radians may differ from the ticks by rounding, not more


@dataclass(frozen=True)
class JointCalibration:
    """One joint: servo ``id`` of ``model``, zero tick, direction and safe range in ticks."""

    link: str
    id: int
    model: ServoModel
    zero_tick: int
    direction: int
    min_tick: int
    max_tick: int

    def __post_init__(self) -> None:
        if self.direction not in (1, -1):
            raise ConfigError(f"joint {self.link!r}: direction must be 1 or -1, not "
                              f"{self.direction!r}")
        if not (self.model.min_tick <= self.min_tick < self.max_tick <= self.model.max_tick):
            raise ConfigError(
                f"joint {self.link!r}: range {self.min_tick}..{self.max_tick} ticks must be "
                f"increasing and inside {self.model.name}'s {self.model.min_tick}.."
                f"{self.model.max_tick}"
            )

    def to_rad(self, tick: float) -> float:
        return self.direction * (tick - self.zero_tick) * self.model.rad_per_tick

    @property
    def min_rad(self) -> float:
        """Lower link-angle limit; with direction -1 it comes from the upper tick."""
        return min(self.to_rad(self.min_tick), self.to_rad(self.max_tick))

    @property
    def max_rad(self) -> float:
        return max(self.to_rad(self.min_tick), self.to_rad(self.max_tick))

    def contains_tick(self, tick: int) -> bool:
        return self.min_tick <= tick <= self.max_tick


@dataclass(frozen=True)
class Calibration:
    """The calibration of a whole arm, joints in link order; vectorised conversions."""

    arm: str
    joints: tuple[JointCalibration, ...]
    nominal: bool = False  # made up from the model and the link limits, not measured

    @property
    def ids(self) -> tuple[int, ...]:
        return tuple(j.id for j in self.joints)

    @cached_property
    def _zero(self) -> np.ndarray:
        return np.array([j.zero_tick for j in self.joints], dtype=float)

    @cached_property
    def _scale(self) -> np.ndarray:
        """Radians per tick, signed by direction."""
        return np.array([j.direction * j.model.rad_per_tick for j in self.joints])

    @cached_property
    def min_ticks(self) -> np.ndarray:
        return np.array([j.min_tick for j in self.joints], dtype=np.int64)

    @cached_property
    def max_ticks(self) -> np.ndarray:
        return np.array([j.max_tick for j in self.joints], dtype=np.int64)

    @cached_property
    def lower(self) -> np.ndarray:
        """Calibrated lower limits in radians, link order."""
        return np.array([j.min_rad for j in self.joints])

    @cached_property
    def upper(self) -> np.ndarray:
        return np.array([j.max_rad for j in self.joints])

    @cached_property
    def _plain(self) -> tuple[tuple[float, float, float, float, int, int], ...]:
        """Per joint (zero, scale, lower, upper, min tick, max tick) as Python numbers: the
        cycle converts 3 values, where each numpy call costs about a microsecond."""
        return tuple(zip(self._zero.tolist(), self._scale.tolist(), self.lower.tolist(),
                         self.upper.tolist(), self.min_ticks.tolist(), self.max_ticks.tolist(),
                         strict=True))

    def to_rad(self, ticks: Sequence[int] | np.ndarray) -> np.ndarray:
        return (np.asarray(ticks, dtype=float) - self._zero) * self._scale

    def goal_ticks(self, q: Sequence[float] | np.ndarray) -> np.ndarray:
        """Joint angles -> goal ticks, clamped to the calibrated range: never a tick outside it.

        NaN has no safe meaning and raises SafetyStop naming the joint (nothing may be written);
        +-inf and out-of-range angles clamp to the nearest limit. The clamp is applied in radians
        and again in ticks after rounding, so rounding can never step past a limit.
        """
        return np.array(self.goal(q)[0], dtype=np.int64)

    def goal(self, q: Sequence[float] | np.ndarray) -> tuple[list[int], list[float]]:
        """`goal_ticks` as plain ints, and the angles those ticks stand for (what `to_rad` of
        them gives): the control cycle's write, both conversions in one pass over 3 floats."""
        q = np.asarray(q, dtype=float)
        if q.shape != (len(self.joints),):
            raise SafetyStop(
                f"expected {len(self.joints)} joint angles (one per link), got shape {q.shape}"
            )
        ticks: list[int] = []
        rads: list[float] = []
        for i, (a, (zero, scale, lo, hi, tmin, tmax)) in enumerate(
                zip(q.tolist(), self._plain, strict=True)):
            if a != a:  # NaN
                j = self.joints[i]
                raise SafetyStop(
                    f"goal for joint {j.link!r} (ID {j.id}) is NaN; nothing was written")
            a = min(max(a, lo), hi)  # same as np.clip for finite bounds, inf included
            tick = min(max(round(zero + a / scale), tmin), tmax)  # round: half to even, as rint
            ticks.append(tick)
            rads.append((tick - zero) * scale)
        return ticks, rads

    def outside(self, ticks: Sequence[int]) -> list[str]:
        """One phrase per joint whose tick is outside its calibrated range (empty: all inside)."""
        out = []
        for j, t in zip(self.joints, ticks, strict=True):
            if not j.contains_tick(int(t)):
                out.append(
                    f"joint {j.link!r} (ID {j.id}) is at tick {int(t)} ({j.to_rad(t):+.3f} rad), "
                    f"outside its calibrated range {j.min_tick}..{j.max_tick} "
                    f"({j.min_rad:+.3f}..{j.max_rad:+.3f} rad)"
                )
        return out


def nominal_joint(link: str, servo_id: int, model: ServoModel, lower: float,
                  upper: float) -> JointCalibration:
    """Zero at the model's zero tick, direction +1, range from the link limits (or the model's
    whole range where a limit is infinite), cut to the model's tick range."""
    def tick(angle: float, default: int) -> int:
        if not math.isfinite(angle):
            return default
        return int(round(model.zero_tick + angle / model.rad_per_tick))

    lo = max(model.min_tick, tick(lower, model.min_tick))
    hi = min(model.max_tick, tick(upper, model.max_tick))
    return JointCalibration(link, servo_id, model, model.zero_tick, 1, lo, hi)


def nominal_calibration(
    arm_name: str,
    links: Sequence[str],
    servos: Sequence[tuple[int, ServoModel]],
    limits: Sequence[tuple[float, float]],
) -> Calibration:
    """The calibration a simulated arm uses when no file exists (see `nominal_joint`)."""
    joints = tuple(
        nominal_joint(link, sid, model, lo, hi)
        for link, (sid, model), (lo, hi) in zip(links, servos, limits, strict=True)
    )
    return Calibration(arm_name, joints, nominal=True)


# ---- the file -------------------------------------------------------------------------------


def calibration_to_dict(calib: Calibration) -> dict[str, Any]:
    return {
        "arm": calib.arm,
        "joints": [
            {
                "link": j.link,
                "id": j.id,
                "model": j.model.name,
                "model_number": j.model.number,
                "zero_tick": j.zero_tick,
                "direction": j.direction,
                "min_tick": j.min_tick,
                "max_tick": j.max_tick,
                "min_rad": round(j.min_rad, 6),
                "max_rad": round(j.max_rad, 6),
            }
            for j in calib.joints
        ],
    }


def save_calibration(calib: Calibration, path: str | os.PathLike[str]) -> Path:
    """Write ``calib`` to ``path`` atomically: a temp file in the same directory, then rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    text = (
        f"# armctl calibration of arm {calib.arm!r}; written by `armctl calibrate`.\n"
        "# angle = direction * (tick - zero_tick) * rad_per_tick; ticks are the truth,\n"
        "# min_rad/max_rad repeat the range in link radians for reading.\n"
        + yaml.safe_dump(calibration_to_dict(calib), sort_keys=False, default_flow_style=False)
    )
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def load_calibration(path: str | os.PathLike[str]) -> Calibration:
    """Read and validate a calibration file; every error names the file and key."""
    path = Path(path)
    from armctl.loader import load_yaml

    if not path.exists():
        raise ConfigError(
            f"{path}: calibration file not found; create it with `armctl calibrate`"
        )
    return calibration_from_dict(load_yaml(path, what="a calibration file"), str(path))


def calibration_from_dict(data: Any, where: str) -> Calibration:
    from armctl.sections import check_keys, fail, mapping

    data = mapping(data, where)
    check_keys(data, _FILE_KEYS, where)
    arm = data.get("arm")
    if not isinstance(arm, str) or not arm:
        raise fail(f"{where}: arm", "expected the arm's name (a non-empty string)")
    raw = data.get("joints")
    if not isinstance(raw, list) or not raw:
        raise fail(f"{where}: joints", "expected a non-empty list, one entry per link")
    joints = []
    for i, item in enumerate(raw):
        at = f"{where}: joints[{i}]"
        item = mapping(item, at)
        check_keys(item, _JOINT_KEYS, at)
        for key in ("link", "id", "model", "zero_tick", "direction", "min_tick", "max_tick"):
            if key not in item:
                raise fail(at, f"missing key {key!r}")
        if not isinstance(item["link"], str):
            raise fail(f"{at}.link", f"expected a link name, got {item['link']!r}")
        try:
            model = model_by_name(str(item["model"]))
        except ConfigError as exc:
            raise fail(f"{at}.model", str(exc)) from None
        if "model_number" in item and _integer(item["model_number"], f"{at}.model_number") \
                != model.number:
            raise fail(f"{at}.model_number", f"{item['model_number']} is not {model.name}'s "
                       f"number {model.number}; fix one of model/model_number")
        try:
            joint = JointCalibration(
                link=item["link"],
                id=_integer(item["id"], f"{at}.id"),
                model=model,
                zero_tick=_integer(item["zero_tick"], f"{at}.zero_tick"),
                direction=_integer(item["direction"], f"{at}.direction"),
                min_tick=_integer(item["min_tick"], f"{at}.min_tick"),
                max_tick=_integer(item["max_tick"], f"{at}.max_tick"),
            )
        except ConfigError as exc:
            if str(exc).startswith(where):
                raise
            raise fail(at, str(exc)) from None
        for key, value in (("min_rad", joint.min_rad), ("max_rad", joint.max_rad)):
            if key in item:
                stored = item[key]
                if isinstance(stored, bool) or not isinstance(stored, (int, float)) or \
                        not abs(float(stored) - value) <= _RAD_AGREEMENT_TICKS * model.rad_per_tick:
                    raise fail(f"{at}.{key}", f"{stored!r} does not match the ticks ({value:.6f}); "
                               "edit ticks, not radians, or delete the radian keys")
        joints.append(joint)
    ids = [j.id for j in joints]
    for i, sid in enumerate(ids):
        if sid in ids[:i]:
            raise fail(f"{where}: joints[{i}].id", f"servo ID {sid} is listed twice")
    return Calibration(arm, tuple(joints))


def _integer(value: Any, where: str) -> int:
    from armctl.sections import fail

    if isinstance(value, bool) or not isinstance(value, int):
        if isinstance(value, float) and value.is_integer():
            return int(value)
        raise fail(where, f"expected an integer, got {value!r}")
    return value


def check_against(calib: Calibration, links: Sequence[str], servos: Mapping[int, int],
                  where: str) -> None:
    """The file must describe this arm: same links in order, and each servo ID present with the
    model number the bus reports (``servos``: ID -> model number from a ping)."""
    names = [j.link for j in calib.joints]
    if names != list(links):
        raise ConfigError(
            f"{where}: joints are for links {names}, but the arm has {list(links)}; "
            "recalibrate with `armctl calibrate`"
        )
    for j in calib.joints:
        number = servos.get(j.id)
        if number is None:
            raise ConfigError(f"{where}: joint {j.link!r} expects servo ID {j.id}, which is not on "
                              "the bus; check the wiring or recalibrate")
        if number != j.model.number:
            try:
                found = model_by_number(number).name
            except ConfigError:
                found = f"model number {number}"
            raise ConfigError(f"{where}: joint {j.link!r} (ID {j.id}) was calibrated for "
                              f"{j.model.name} but the servo reports {found}; recalibrate")
