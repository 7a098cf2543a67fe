"""The IK iteration: one step (`ik_step`, the controller calls it once per control cycle) and the
loop to convergence (`iterate`).

Every iteration (Buss 2004, sec. 5; Buss & Kim 2005, sec. 4):
1. the task error is clamped per target to a trust radius, which starts at D_max
   (`settings.max_error`) and, for dls, grows after a clamped step the linear model predicted
   well and halves (not below D_max) after one it predicted badly (`next_radius`); the joint
   step's bound (`settings.max_step`, step 3) scales with it;
2. the chosen method proposes Δθ; joints at a limit that the step would push further out lose
   their Jacobian column and the step is solved again, so the arm keeps moving on its free joints;
3. the step is scaled down uniformly to `settings.max_step` and must not increase the summed
   squared task error: if it would, dls raises λ four-fold and the other methods halve the
   step, until it descends; after an accepted step dls sets the next λ from how well the
   linear model predicted the decrease (Levenberg–Marquardt, `next_damping`);
4. a `step_filter` (obstacle avoidance) may replace that step; whatever it returns is scaled
   uniformly to `max_step` again and the result is clipped to the joint limits; the
   constraint filter's step is then halved while it would increase the error (`_descending`).
Because no accepted step increases the error, the arm comes to rest instead of oscillating: at a
target it is `reached`; at rest short of it (stretched toward a target out of reach, or held by a
limit) it is `unreachable` with the distance left; out of iterations it is `stalled`.

Held tips (`Target.hold`, the locked joints of the course framework) are hard, by task priority
(Nakamura 1987; Siciliano & Slotine 1991): they are the primary task and the other targets the
secondary one, solved by the method in the null space of the holds (`methods.priority_step`).
A saturated joint loses its column in both tasks. "Does not increase the error" then means: the
secondary (free targets') summed squared error does not grow, and the holds stay within
`tolerance` or do not get worse; dls's λ damps (and its gain ratio measures) the secondary task.
A drag that would need a held tip to move so ends at rest with the hold kept: `unreachable`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np

from armctl.kinematics.fk import Pose, forward
from armctl.kinematics.ik import step
from armctl.kinematics.ik.methods import method_step, priority_step
from armctl.kinematics.ik.step import MAX_TRIES, MIN_DAMPING
from armctl.kinematics.jit import njit
from armctl.kinematics.model import Arm
from armctl.kinematics.settings import SolverSettings
from armctl.kinematics.targets import (
    Target,
    clamp_error,
    hold_rows,
    resolve_holds,
    target_errors,
    task_error,
    task_jacobian,
)


class StepContext(NamedTuple):
    """What a step filter sees: the iterate, its pose, the stacked task Jacobian, the clamped
    task error, the method's proposed (limit-respecting, descending) step, and the settings.
    With held tips the proposal is the task-priority step (holds first); jacobian and error
    still stack every target, holds included."""

    q: np.ndarray
    pose: Pose
    jacobian: np.ndarray
    error: np.ndarray
    dq_task: np.ndarray
    settings: SolverSettings
    arm: Arm
    targets: tuple[Target, ...]


StepFilter = Callable[[StepContext], np.ndarray]


class IKRun(NamedTuple):
    """status: reached | unreachable | stalled; error: the worst target's error (m);
    path: every iterate from the start (k+1 rows) when asked for, else None."""

    status: str
    q: np.ndarray
    error: float
    iterations: int
    path: np.ndarray | None


def row_groups(targets: Sequence[Target]) -> tuple[slice, ...]:
    """The task rows of each end-effector quantity (a position: 2 rows, an orientation: 1)."""
    groups: list[slice] = []
    r = 0
    for t in targets:
        groups.append(slice(r, r + 2))
        r += 2
        if t.orientation is not None:
            groups.append(slice(r, r + 1))
            r += 1
    return tuple(groups)


class TaskSplit(NamedTuple):
    """The task's rows by priority: `hold` masks the held targets' rows (None without holds);
    `groups` are the row groups the method sees (the secondary task's, re-indexed, with holds)."""

    hold: np.ndarray | None
    held: tuple[int, ...]  # indices of the held targets
    groups: tuple[slice, ...]


def split_task(targets: Sequence[Target]) -> TaskSplit:
    mask = hold_rows(targets)
    if not mask.any():
        return TaskSplit(None, (), row_groups(targets))
    held = tuple(k for k, t in enumerate(targets) if t.held)
    return TaskSplit(mask, held, row_groups([t for t in targets if not t.held]))


def scale_step(dq: np.ndarray, max_step: float) -> np.ndarray:
    """Uniform scaling to the max joint step (max-norm): the direction is kept, never distorted."""
    big = float(np.abs(dq).max()) if dq.size else 0.0
    return dq * (max_step / big) if big > max_step else dq


def limited_step(arm: Arm, q: np.ndarray, jac: np.ndarray, e: np.ndarray,
                 settings: SolverSettings, damping: float,
                 groups: Sequence[slice], hold: np.ndarray | None = None) -> np.ndarray:
    """The method's step with joints at a limit (pushed outward) removed and the rest re-solved;
    with `hold` (a row mask) the task-priority step, the removed columns gone from both tasks."""
    free = np.ones(arm.n, dtype=bool)
    dq = np.zeros(arm.n)
    for _ in range(arm.n + 1):
        jf = jac * free
        if hold is None:
            dq = method_step(settings.method, jf, e, settings, damping, groups)
        else:
            dq = priority_step(settings.method, jf[hold], e[hold], jf[~hold], e[~hold],
                               settings, damping, groups)
        outward = ((q <= arm.lower) & (dq < 0.0)) | ((q >= arm.upper) & (dq > 0.0))
        newly = outward & free
        if not newly.any():
            break
        free &= ~newly
    dq[~free] = 0.0
    return dq


class _Cost(NamedTuple):
    """What a step must not make worse: the secondary (free targets') Σe², and for the holds
    their Σe² and worst error (0 without holds; then `task` is the whole task's Σe²)."""

    task: float
    hold: float
    hold_worst: float


class _Proposal(NamedTuple):
    dq: np.ndarray  # the step actually taken (after scaling and the clip to limits)
    q: np.ndarray
    pose: Pose
    cost: _Cost
    damping: float  # λ for the next iteration
    radius: float  # the trust radius for the next iteration


def damping_floor(settings: SolverSettings, worst: float) -> float:
    """The smallest λ allowed at this error: the configured λ while the worst target is D_max or
    farther (large, well-damped steps that swing the arm round rather than curl it up), shrinking
    in proportion as the target nears, so the last iterations converge like Gauss–Newton."""
    return max(MIN_DAMPING, settings.damping * min(1.0, worst / settings.max_error))


def _cost(pose: Pose, targets: Sequence[Target], split: TaskSplit,
          e: np.ndarray | None = None) -> _Cost:
    if e is None:
        e = task_error(pose, targets)
    if split.hold is None:
        return _Cost(float(e @ e), 0.0, 0.0)
    e_h, e_s = e[split.hold], e[~split.hold]
    worst = float(np.max(target_errors(pose, [targets[k] for k in split.held])))
    return _Cost(float(e_s @ e_s), float(e_h @ e_h), worst)


def _no_worse(new: _Cost, old: _Cost, tol: float) -> bool:
    """The acceptance test: the secondary error does not grow, the holds stay within `tol` or
    do not get worse (without holds: the summed squared error does not grow)."""
    return new.task <= old.task and (new.hold_worst <= tol or new.hold <= old.hold)


def gain_ratio(cost: float, new_cost: float, predicted: float) -> float:
    """ρ = actual / predicted decrease of the summed squared error (0 when none was predicted)."""
    return (cost - new_cost) / predicted if predicted > 0.0 else 0.0


def next_damping(lam: float, floor: float, rho: float) -> float:
    """Levenberg–Marquardt's λ update from the gain ratio ρ (Marquardt 1963; Madsen, Nielsen &
    Tingleff 2004, sec. 3.2): a step that did much less than the linear model promised
    (ρ < 1/4, e.g. swinging past a stretched pose to its mirror image) doubles λ; one that did
    what it promised (ρ > 3/4) halves it, down to `floor`."""
    if rho < 0.25:
        return lam * 2.0
    if rho > 0.75:
        return max(lam * 0.5, floor)
    return max(lam, floor)


def next_radius(radius: float, max_error: float, rho: float, grows: bool) -> float:
    """The trust radius the next error is clamped to (Nocedal & Wright 2006, Algorithm 4.1, with
    Buss & Kim's D_max as its start and floor): ×`step.GROW` after a step that `grows` (it
    was clamped, no target is held and no filter changes the steps) and did what the linear
    model promised (ρ > 3/4), halved down to D_max after one that did not (ρ < 1/4). The joint
    step's bound scales with it (max_step · radius / D_max). A far target is then reached in a
    few long steps instead of many of D_max (or max_step) each: on `armctl bench ik`'s targets
    the median dls solve takes 7 / 6 / 5 iterations at 3 / 6 / 12 links instead of 11 / 9 / 6.
    Without growth (a filter, a hold: their first-order models are trusted only nearby) both
    bounds stay as set."""
    if rho < 0.25:
        return max(radius * 0.5, max_error)
    if rho > 0.75 and grows:
        return radius * step.GROW
    return radius


def _propose(arm: Arm, q: np.ndarray, cost: _Cost, jac: np.ndarray, e: np.ndarray,
             e_full: np.ndarray, targets: Sequence[Target], settings: SolverSettings,
             damping: float, split: TaskSplit, floor: float, radius: float,
             grows: bool) -> _Proposal:
    """The largest descending step of the method (step 3 of the module docstring); `grows`:
    whether `radius` may grow after it (`next_radius`)."""
    dls = settings.method == "dls"
    lam = damping
    shrink = 1.0
    max_step = settings.max_step * (radius / settings.max_error)  # the radius scales both
    for _ in range(MAX_TRIES):
        dq = scale_step(limited_step(arm, q, jac, e, settings, lam, split.groups, split.hold)
                        * shrink, max_step)
        q_try = arm.clamp(q + dq)
        pose = forward(arm, q_try)
        c = _cost(pose, targets, split)
        if _no_worse(c, cost, settings.tolerance):
            step = q_try - q
            if not dls:
                return _Proposal(step, q_try, pose, c, damping, radius)
            left = e_full - jac @ step  # the linear model's error after the step
            if split.hold is not None:
                left = left[~split.hold]  # λ damps the secondary task: its model is judged
            rho = gain_ratio(cost.task, c.task, cost.task - float(left @ left))
            return _Proposal(step, q_try, pose, c, next_damping(lam, floor, rho),
                             next_radius(radius, settings.max_error, rho, grows))
        if dls:
            lam = max(lam, MIN_DAMPING) * 4.0
        else:
            shrink *= 0.5
    return _Proposal(np.zeros(arm.n), q, forward(arm, q), cost, lam if dls else damping, radius)


def _apply_filter(arm: Arm, ctx: StepContext, step_filter: StepFilter) -> np.ndarray:
    """The next q from the filter's step (scaled to max_step, clipped to the limits)."""
    return _moved(arm, ctx.q, step_filter(ctx), ctx.settings.max_step)


def _moved(arm: Arm, q: np.ndarray, dq: np.ndarray, max_step: float) -> np.ndarray:
    """q + dq, dq scaled to max_step (`scale_step`) and the sum clipped to the limits."""
    dq = np.asarray(dq, dtype=float)
    out = np.empty(arm.n)
    if dq.shape != (arm.n,) or not _move(q, dq, arm.lower, arm.upper, max_step, out):
        raise ValueError(f"step filter returned {dq!r}; it must be {arm.n} finite numbers")
    return out


@njit
def _move(q, dq, lower, upper, max_step, out):
    """`_moved`'s arithmetic, compiled (every filtered iteration runs it): out = q + dq with dq
    scaled uniformly to max_step as `scale_step` does, clipped to the limits as `Arm.clamp`
    does, the same operations in the same order; False, out untouched, if dq is not finite."""
    n = q.shape[0]
    big = 0.0
    for j in range(n):
        if not math.isfinite(dq[j]):
            return False
        big = max(big, abs(dq[j]))
    if big > max_step:
        scale = max_step / big
        for j in range(n):
            out[j] = min(max(q[j] + dq[j] * scale, lower[j]), upper[j])
    else:
        for j in range(n):
            out[j] = min(max(q[j] + dq[j], lower[j]), upper[j])
    return True


HALVINGS = 6  # a filtered step that would increase the error is halved at most this often


def filtered_step(eng: Engine | Reference, q: np.ndarray, floor: float, arm: Arm,
                  targets: tuple[Target, ...], settings: SolverSettings,
                  step_filter: StepFilter) -> np.ndarray:
    """One iteration under a step filter from q, whose pose and error `eng` holds (after
    `start` or `settle` at q): the proposal (λ floor `floor`), the filter's step, scaled to
    max_step and clipped to the limits (`_descending` then halves it where it would increase
    the error); the next q, a new array, at which `eng` is left settled. A filter with a
    `filter_arrays(q, jacobian, error, dq_task, targets, max_step)` method (the constraint
    filter) gets the engine's scratch as it is, read-only and not kept; any other gets a
    `StepContext` of copies."""
    before = eng.task_cost
    arrays = getattr(step_filter, "filter_arrays", None)
    if arrays is not None:
        eng.propose(q, floor)
        dq = arrays(q, eng.jac, eng.ec, eng.taken, targets, settings.max_step)
        q_next = _moved(arm, q, dq, settings.max_step)
    else:
        pose = eng.pose()  # the pose at q, kept (propose writes its trials over it)
        eng.propose(q, floor)
        q_next = _apply_filter(arm, eng.context(q, pose, arm, targets, settings), step_filter)
    return _descending(eng, q, q_next, before, step_filter)


def _descending(eng: Engine | Reference, q: np.ndarray, q_next: np.ndarray, before: float,
                step_filter: StepFilter) -> np.ndarray:
    """The filter's step, halved (at most HALVINGS times, else no step) while it would increase
    the free targets' summed squared error: backtracking along the filtered direction, the
    acceptance test the unfiltered proposal has passed. To first order a step the dampers
    project still descends; a long one may not, and at a pose pressed against an obstacle
    (stretched toward a target out of reach, say) full steps then zigzag along the boundary
    for ever, a real arm's buzz. Only for a filter that says how clear a pose is
    (`clearance(q)`, `margin`: the constraint filter) and only while q is outside the margin,
    where every damper bounds how fast a gap may close, so a shorter step along the same
    direction satisfies it too; each shorter step is checked against the true clearance."""
    eng.settle(q_next)
    clearance = getattr(step_filter, "clearance", None)
    if eng.task_cost <= before or clearance is None:
        return q_next
    margin = step_filter.margin  # type: ignore[attr-defined]
    if clearance(q) < margin:  # a damper may require a gap to open: the step stays whole
        return q_next
    for _ in range(HALVINGS):
        half = q + (q_next - q) * 0.5
        if clearance(half) < margin:
            break
        q_next = half
        eng.settle(q_next)
        if eng.task_cost <= before:
            return q_next
    eng.settle(q)
    return q.copy()


class Engine:
    """One arm, targets and settings in the compiled step (`ik.step`): `start` (its `begin`) at
    a q0, then `propose` and `settle` on one scratch array, whose row blocks (the pose, the
    Jacobian, the clamped error, the trial and the proposal) this reads without copying. A
    caller that solves again (the control loop, every cycle, toward a goal that moves:
    `retarget`) keeps one."""

    def __init__(self, arm: Arm, targets: tuple[Target, ...], settings: SolverSettings,
                 filtered: bool = False) -> None:
        self.targets = targets
        self.arrays = step.arm_arrays(arm)
        self.tgt = step.pack_targets(targets)
        self.filtered = filtered
        self.prm = step.params(arm.base, settings, not filtered)
        n, m = arm.n, sum(t.rows for t in targets)
        ws = self.ws = np.empty(step.work_size(n, m))
        self.st = np.empty(step.N_STATE)
        self.q = np.empty(n)
        self.held = 0
        self.starts = ws[step.R_STARTS:step.R_STARTS + 2, :n].T
        self.tips = ws[step.R_TIPS:step.R_TIPS + 2, :n].T
        self.angles = ws[step.R_ANGLES, :n]
        self.q_try, self.taken = ws[step.R_QTRY, :n], ws[step.R_TAKEN, :n]
        self.ec = ws[step.R_EC, :m]
        self.jac = ws[step.R_JAC:step.R_JAC + m, :n]

    def retarget(self, targets: tuple[Target, ...]) -> bool:
        """Aim at `targets` instead, in place, when they differ from the packed ones only in
        their goals (the same links, orientation rows and holds, so the same scratch layout):
        the control loop's target moves every cycle. False (nothing changed) otherwise."""
        if targets is self.targets:
            return True
        old = self.targets
        if len(targets) != len(old):
            return False
        for t, o in zip(targets, old, strict=True):
            if (t.position is None or t.link != o.link or t.held != o.held
                    or (t.orientation is None) != (o.orientation is None)):
                return False
        tgt = self.tgt
        for k, t in enumerate(targets):
            tgt[k, step.T_X], tgt[k, step.T_Y] = t.position
            if t.orientation is not None:
                tgt[k, step.T_ORI] = t.orientation
        self.targets = targets
        return True

    def start(self, q0: np.ndarray) -> None:
        self.held = step.begin(*self.arrays, self.tgt, self.prm,
                               np.ascontiguousarray(q0, dtype=float), self.q, self.st, self.ws)

    @property
    def worst(self) -> float:
        return float(self.st[step.S_WORST])

    @property
    def task_cost(self) -> float:
        """The free targets' summed squared error at the settled pose."""
        return float(self.st[step.S_COST])

    def pose(self) -> Pose:
        """A copy of the pose in the scratch (the next `propose` overwrites it)."""
        return Pose(self.starts.copy(), self.tips.copy(), self.angles.copy())

    def propose(self, q: np.ndarray, floor: float) -> bool:
        return step.propose(*self.arrays, self.tgt, self.prm, q, self.st, self.ws, self.held,
                            floor)

    def settle(self, q: np.ndarray) -> None:
        step.settle(self.arrays.parents, self.arrays.lengths, self.tgt, self.prm, q, self.st,
                    self.ws)

    def context(self, q: np.ndarray, pose: Pose, arm: Arm, targets: tuple[Target, ...],
                settings: SolverSettings) -> StepContext:
        return StepContext(q, pose, self.jac.copy(), self.ec.copy(), self.taken.copy(), settings,
                           arm, targets)


class Reference:
    """The numpy oracle of `Engine`, with the same interface (`start`, `propose`, `settle`, the
    pose, Jacobian, clamped error, trial and proposal of the last `propose`): the tests compare
    the two iterate for iterate."""

    def __init__(self, arm: Arm, targets: tuple[Target, ...], settings: SolverSettings,
                 filtered: bool = False) -> None:
        self.arm, self.targets, self.settings = arm, targets, settings
        self.split = split_task(targets)
        self.grows = not filtered and self.split.hold is None

    def start(self, q0: np.ndarray) -> None:
        self.q = self.arm.clamp(np.asarray(q0, dtype=float))
        self.lam = max(self.settings.damping, MIN_DAMPING)
        self.radius = self.settings.max_error
        self.settle(self.q)

    @property
    def worst(self) -> float:
        return self._worst

    @property
    def task_cost(self) -> float:
        return self._cost.task

    def pose(self) -> Pose:
        """The pose at the current q (a new one replaces it, none is written in place)."""
        return self._pose

    def propose(self, q: np.ndarray, floor: float) -> bool:
        self.jac = task_jacobian(self.arm, self._pose, self.targets)
        self.ec, cut = clamp_error(self._e, self.targets, self.radius, self.settings.gamma_max)
        prop = _propose(self.arm, q, self._cost, self.jac, self.ec, self._e, self.targets,
                        self.settings, self.lam, self.split, floor, self.radius,
                        cut and self.grows)
        self.lam, self.radius = prop.damping, prop.radius
        self.taken, self.q_try = prop.dq, prop.q
        moved = prop.q is not q
        if moved:
            self._take(prop.pose)
        return moved

    def settle(self, q: np.ndarray) -> None:
        self._take(forward(self.arm, q))

    def _take(self, pose: Pose) -> None:
        self._pose = pose
        self._e = task_error(pose, self.targets)
        self._cost = _cost(pose, self.targets, self.split, self._e)
        self._worst = float(np.max(target_errors(pose, self.targets))) if self.targets else 0.0

    def context(self, q: np.ndarray, pose: Pose, arm: Arm, targets: tuple[Target, ...],
                settings: SolverSettings) -> StepContext:
        return StepContext(q, pose, self.jac, self.ec, self.taken, settings, arm, targets)


def _use_compiled(settings: SolverSettings, compiled: bool | None) -> bool:
    if compiled is None:
        return step.supports(settings)
    if compiled and not step.supports(settings):
        raise ValueError(f"the compiled step has no method {settings.method!r}")
    return compiled


def _stepper(arm: Arm, targets: tuple[Target, ...], settings: SolverSettings,
             compiled: bool | None, filtered: bool,
             engine: Engine | None = None) -> Engine | Reference:
    if not _use_compiled(settings, compiled):
        return Reference(arm, targets, settings, filtered)
    if engine is not None and engine.filtered == filtered and engine.retarget(targets):
        return engine
    return Engine(arm, targets, settings, filtered)


def ik_step(arm: Arm, q: np.ndarray, targets: Sequence[Target], settings: SolverSettings,
            step_filter: StepFilter | None = None, compiled: bool | None = None) -> np.ndarray:
    """One iteration from `q` toward `targets`: the next q, inside the joint limits.

    A hold target (position None) holds where its tip is at this `q`; a controller that wants
    it held where it was at the start resolves it once with `resolve_holds`. Every method
    runs the compiled step (`compiled=False`: the numpy oracle).
    """
    q = arm.clamp(np.asarray(q, dtype=float))
    targets = resolve_holds(arm, q, targets)
    eng = _stepper(arm, targets, settings, compiled, step_filter is not None)
    eng.start(q)
    floor = max(settings.damping, MIN_DAMPING)
    if step_filter is not None:
        return filtered_step(eng, q, floor, arm, targets, settings, step_filter)
    return eng.q_try.copy() if eng.propose(q, floor) else q


def iterate(arm: Arm, q0: np.ndarray, targets: Sequence[Target], settings: SolverSettings,
            step_filter: StepFilter | None = None,
            on_iterate: Callable[[int, np.ndarray], None] | None = None,
            record_path: bool = False, compiled: bool | None = None,
            engine: Engine | None = None) -> IKRun:
    """Iterate from `q0` (clipped to the limits) until reached, at rest or out of iterations.

    Hold targets keep their tips where they are at `q0`. `on_iterate(k, q)` sees every iterate,
    k = 0 for the start. Every method takes the compiled step (`ik.step`; without a filter
    or callback the whole loop is one compiled call, `step.run`); `compiled=False` runs the
    numpy oracle of the same step (`Reference`). `engine` (an
    `Engine` for these settings, and targets it can `retarget` to) saves building one per call.
    """
    q = arm.clamp(np.asarray(q0, dtype=float))
    targets = resolve_holds(arm, q, targets)
    if step_filter is None and on_iterate is None and _use_compiled(settings, compiled):
        return _run(arm, q, targets, settings, record_path)
    eng = _stepper(arm, targets, settings, compiled, step_filter is not None, engine)
    eng.start(q)
    q = eng.q.copy()
    path = [q] if record_path else None
    if on_iterate is not None:
        on_iterate(0, q)
    status = "stalled"
    k = 0
    while True:
        if eng.worst <= settings.tolerance:
            status = "reached"
            break
        if k >= settings.max_iterations:
            break
        floor = damping_floor(settings, eng.worst)
        if step_filter is not None:
            q_next = filtered_step(eng, q, floor, arm, targets, settings, step_filter)
        elif eng.propose(q, floor):
            q_next = eng.q_try.copy()
        else:
            q_next = q
            eng.settle(q)
        moved_by = float(np.abs(q_next - q).max())
        q = q_next
        k += 1
        if path is not None:
            path.append(q)
        if on_iterate is not None:
            on_iterate(k, q)
        if moved_by < settings.rest_step:
            status = "reached" if eng.worst <= settings.tolerance else "unreachable"
            break
    return IKRun(status, q, eng.worst, k, np.array(path) if path is not None else None)


def _run(arm: Arm, q: np.ndarray, targets: tuple[Target, ...], settings: SolverSettings,
         record_path: bool) -> IKRun:
    """The whole loop in one compiled call."""
    n = arm.n
    path = np.empty((settings.max_iterations + 1 if record_path else 0, n))
    q_out = np.empty(n)
    ws = np.empty(step.work_size(n, sum(t.rows for t in targets)))
    code, worst, k = step.run(*step.arm_arrays(arm), step.pack_targets(targets),
                              step.params(arm.base, settings), np.ascontiguousarray(q), path, 0,
                              q_out, ws)
    return IKRun(step.STATUS_NAMES[code], q_out, float(worst), k,
                 path[:k + 1].copy() if record_path else None)
