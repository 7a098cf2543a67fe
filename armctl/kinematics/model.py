"""The planar arm as a tree of links (docs/architecture.md, conventions).

A link's angle is relative to its parent link (a root link's to +x); joint i rotates link i, and
link i starts at the tip of its parent (a root link at the base). Links are stored parents first,
so one forward pass over the tuple visits every parent before its children.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from armctl.errors import InputError

BASE = -1  # parent index of a link attached to the base
# The most links an arm may have. Checked before anything is allocated: clearance pairs every
# two links that share no joint (self-collision), about n²/2 pairs, so 2,000 links already
# make two million pairs (64 MB of indices); 10,000 would make fifty million. A Dynamixel bus
# addresses at most 253 servos, so no physical arm comes near either.
MAX_LINKS = 2000


@dataclass(frozen=True)
class Link:
    """One rigid link and the revolute joint at its start."""

    name: str
    length: float
    parent: int = BASE
    lower: float = -math.inf
    upper: float = math.inf
    radius: float = 0.0  # half the link's thickness: links are capsules for clearance


@dataclass(frozen=True)
class Arm:
    """A fixed-base planar arm. The arrays below are derived once, in `__post_init__`, as fields
    of their own (not compared, not in repr): data of the arm, not caches written later."""

    links: tuple[Link, ...]
    base: tuple[float, float] = (0.0, 0.0)
    names: tuple[str, ...] = field(init=False, repr=False, compare=False)
    parents: np.ndarray = field(init=False, repr=False, compare=False)
    lengths: np.ndarray = field(init=False, repr=False, compare=False)
    lower: np.ndarray = field(init=False, repr=False, compare=False)
    upper: np.ndarray = field(init=False, repr=False, compare=False)
    radii: np.ndarray = field(init=False, repr=False, compare=False)
    base_xy: np.ndarray = field(init=False, repr=False, compare=False)
    # how far each link's tip can be from the base: its chain's lengths, fully stretched
    link_reach: tuple[float, ...] = field(init=False, repr=False, compare=False)
    is_serial: bool = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not self.links:
            raise InputError("an arm needs at least one link")
        if len(self.links) > MAX_LINKS:
            raise InputError(f"the arm has {len(self.links)} links; armctl handles at most "
                             f"{MAX_LINKS} (clearance pairs every two links)")
        seen: set[str] = set()
        for i, link in enumerate(self.links):
            if link.name in seen:
                raise InputError(f"link name {link.name!r} is used twice; give each link its own")
            seen.add(link.name)
            if not (BASE <= link.parent < i):
                raise InputError(
                    f"link {link.name!r}: its parent must be listed before it (parents first)"
                )
            if not (math.isfinite(link.length) and link.length > 0):
                raise InputError(f"link {link.name!r}: length must be a positive number of metres")
            if not (math.isfinite(link.radius) and link.radius >= 0):
                raise InputError(f"link {link.name!r}: radius must be >= 0 metres")
            if math.isnan(link.lower) or math.isnan(link.upper) or link.lower > link.upper:
                raise InputError(f"link {link.name!r}: limits need lower <= upper")
        if not all(math.isfinite(c) for c in self.base):
            raise InputError("the base must be two finite numbers [x, y]")
        links = self.links
        derived = {
            "names": tuple(link.name for link in links),
            "parents": np.array([link.parent for link in links], dtype=np.int64),
            "lengths": np.array([link.length for link in links]),
            "lower": np.array([link.lower for link in links]),
            "upper": np.array([link.upper for link in links]),
            "radii": np.array([link.radius for link in links]),
            "base_xy": np.array(self.base, dtype=float),
        }
        reach: list[float] = []
        for link in links:  # root first, as numeric.chain_length sums
            reach.append((reach[link.parent] if link.parent != BASE else 0.0) + link.length)
        derived["link_reach"] = tuple(reach)
        derived["is_serial"] = all(link.parent == i - 1 for i, link in enumerate(links))
        for name, value in derived.items():
            object.__setattr__(self, name, value)

    @classmethod
    def serial(
        cls,
        lengths: Sequence[float],
        limits: Sequence[tuple[float, float]] | None = None,
        radii: Sequence[float] | None = None,
        base: tuple[float, float] = (0.0, 0.0),
    ) -> Arm:
        """A serial chain: link i's parent is link i-1; names link1..linkN."""
        n = len(lengths)
        limits = limits if limits is not None else [(-math.inf, math.inf)] * n
        radii = radii if radii is not None else [0.0] * n
        links = tuple(
            Link(f"link{i + 1}", float(lengths[i]), i - 1, float(limits[i][0]),
                 float(limits[i][1]), float(radii[i]))
            for i in range(n)
        )
        return cls(links, (float(base[0]), float(base[1])))

    @property
    def n(self) -> int:
        return len(self.links)

    def index(self, name: str) -> int:
        """The index of the link called `name`; an InputError listing the names otherwise."""
        try:
            return self.names.index(name)
        except ValueError:
            raise InputError(
                f"no link named {name!r}; the arm's links are {', '.join(self.names)}"
            ) from None

    def chain(self, link: int) -> np.ndarray:
        """The joints that move `link`: itself and its ancestors, root first (O(depth))."""
        out = []
        j = link % self.n
        while j != BASE:
            out.append(j)
            j = self.links[j].parent
        return np.array(out[::-1], dtype=np.int64)

    @property
    def ancestors(self) -> np.ndarray:
        """``ancestors[i, j]`` is True when joint j moves link i (j is i or an ancestor of i).
        An n×n matrix, built once per arm (`_ancestors`, cached outside the frozen arm) and
        read-only; code that needs a few rows walks `chain` (O(depth)) instead."""
        return _ancestors(self)

    @property
    def reach(self) -> float:
        """The longest distance from the base to any link tip when fully stretched."""
        return max(self.link_reach)

    def within_limits(self, q: np.ndarray, tol: float = 1e-12) -> bool:
        return bool(np.all(q >= self.lower - tol) and np.all(q <= self.upper + tol))

    def clamp(self, q: np.ndarray) -> np.ndarray:
        """q clipped to the limits (np.clip's values, without its ~3 µs of dispatch)."""
        return np.minimum(np.maximum(q, self.lower), self.upper)


@lru_cache(maxsize=64)
def _ancestors(arm: Arm) -> np.ndarray:
    """`Arm.ancestors`, O(n²) once per arm instead of at every access; read-only, since every
    caller of one arm shares the array."""
    anc = np.zeros((arm.n, arm.n), dtype=bool)
    for i, link in enumerate(arm.links):
        if link.parent != BASE:
            anc[i] = anc[link.parent]
        anc[i, i] = True
    anc.flags.writeable = False
    return anc
