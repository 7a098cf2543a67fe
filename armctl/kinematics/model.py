"""The planar arm as a tree of links (docs/architecture.md, conventions).

A link's angle is relative to its parent link (a root link's to +x); joint i rotates link i, and
link i starts at the tip of its parent (a root link at the base). Links are stored parents first,
so one forward pass over the tuple visits every parent before its children.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from armctl.errors import InputError

BASE = -1  # parent index of a link attached to the base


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
    """A fixed-base planar arm; the arrays below are derived once and cached."""

    links: tuple[Link, ...]
    base: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        if not self.links:
            raise InputError("an arm needs at least one link")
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

    @cached_property
    def names(self) -> tuple[str, ...]:
        return tuple(link.name for link in self.links)

    def index(self, name: str) -> int:
        """The index of the link called `name`; an InputError listing the names otherwise."""
        try:
            return self.names.index(name)
        except ValueError:
            raise InputError(
                f"no link named {name!r}; the arm's links are {', '.join(self.names)}"
            ) from None

    @cached_property
    def parents(self) -> np.ndarray:
        return np.array([link.parent for link in self.links], dtype=np.int64)

    @cached_property
    def lengths(self) -> np.ndarray:
        return np.array([link.length for link in self.links])

    @cached_property
    def lower(self) -> np.ndarray:
        return np.array([link.lower for link in self.links])

    @cached_property
    def upper(self) -> np.ndarray:
        return np.array([link.upper for link in self.links])

    @cached_property
    def radii(self) -> np.ndarray:
        return np.array([link.radius for link in self.links])

    @cached_property
    def base_xy(self) -> np.ndarray:
        return np.array(self.base, dtype=float)

    @cached_property
    def ancestors(self) -> np.ndarray:
        """``ancestors[i, j]`` is True when joint j moves link i (j is i or an ancestor of i)."""
        anc = np.zeros((self.n, self.n), dtype=bool)
        for i, link in enumerate(self.links):
            if link.parent != BASE:
                anc[i] = anc[link.parent]
            anc[i, i] = True
        return anc

    @cached_property
    def is_serial(self) -> bool:
        return bool(np.all(self.parents == np.arange(-1, self.n - 1)))

    @cached_property
    def link_reach(self) -> tuple[float, ...]:
        """How far each link's tip can be from the base: its chain's lengths, fully stretched."""
        return tuple(float(r) for r in self.ancestors @ self.lengths)

    @cached_property
    def reach(self) -> float:
        """The longest distance from the base to any link tip when fully stretched."""
        return max(self.link_reach)

    def within_limits(self, q: np.ndarray, tol: float = 1e-12) -> bool:
        return bool(np.all(q >= self.lower - tol) and np.all(q <= self.upper + tol))

    def clamp(self, q: np.ndarray) -> np.ndarray:
        return np.clip(q, self.lower, self.upper)
