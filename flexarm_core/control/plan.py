"""A run's plan: what a run computes before its first period and only reads during it.

:func:`prepare_run` builds a :class:`RunPlan` for a configuration: the plausible omega0 band, the
outer-pole table over it (:func:`flexarm_core.control.tuning.pole_table`: 60-140 ms, where the noise-voltage
limit is on) and the discrete controllers the run starts with (tuned with the guess). A run is given
its plan (``RunSession(config, plan=...)``, built for it if not), so nothing a run needs lives in a
process-wide cache: on the server the API process prepares the plan and ships it to the loop process
with the start, and the plan of a mid-run change (:func:`plan_change`) with the change, so the loop
never builds one.

The plan is a value (frozen; its arrays read-only). A caller that meets the same few
configurations again (the server's API process, a sweep, the batch engine) keeps a
:class:`PlanCache` of its own; :func:`prepare_run` with ``reuse=`` takes what still applies from an
earlier plan (the table serves every payload: the tip mass is in no key).
"""

from __future__ import annotations

import dataclasses
import threading
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any

from flexarm_core.config.params import Config
from flexarm_core.control.discrete import inner_discrete
from flexarm_core.control.gpi import InnerDiscrete, InnerGains, OuterDiscrete, OuterGains, inner_gains
from flexarm_core.control.tuning import PoleTable, outer_tuning, pole_table, pole_table_key
from flexarm_core.identify.acceptance import omega0_band

#: plans and tables a :class:`PlanCache` keeps by default (a server meets one or two configurations
#: per run; a sweep over noise levels one table per level)
PLANS_KEPT = 16


def start_key(config: Config) -> tuple[object, ...]:
    """What a plan's first controller depends on beyond :func:`flexarm_core.control.tuning.pole_table_key` (fixed
    once a run starts: ``controller.omega0_initial`` cannot change during it)."""
    return (config.controller.omega0_initial,)


@dataclass(frozen=True, eq=False)
class RunPlan:
    """What a run of a configuration reads and never recomputes (module docstring).

    ``key``: the :func:`~flexarm_core.control.tuning.pole_table_key` of the configs it serves (everything a
    design depends on but omega0); ``start``: their :func:`start_key`; ``band``: the plausible omega0
    band [rad/s]; ``pole_table``: None with the noise-voltage limit off; ``outer_gains`` /
    ``outer``: the outer loop tuned with the guess; ``inner_gains`` / ``inner``: the inner loop.
    """

    key: tuple[object, ...]
    start: tuple[object, ...]
    band: tuple[float, float]
    pole_table: PoleTable | None
    outer_gains: OuterGains
    outer: OuterDiscrete
    inner_gains: InnerGains
    inner: InnerDiscrete

    def serves(self, config: Config) -> bool:
        """Whether a run of ``config`` may start on this plan."""
        return self.key == pole_table_key(config) and self.start == start_key(config)

    def serves_change(self, config: Config) -> bool:
        """Whether a run that changed to ``config`` mid-run may go on with this plan (its start is past)."""
        return self.key == pole_table_key(config)

    def outer_tuning(self, config: Config, omega0: float) -> tuple[OuterGains, OuterDiscrete]:
        """The outer loop of ``config`` tuned with ``omega0`` [rad/s], from this plan's table (a retune)."""
        return outer_tuning(config, omega0, self.pole_table)


def prepare_run(config: Config, *, reuse: RunPlan | None = None, table: PoleTable | None = None) -> RunPlan:
    """The plan of a run of ``config``.

    ``reuse``: an earlier plan, returned as is where it serves ``config``, else its table taken where its
    key is config's; ``table``: config's outer-pole table where the caller has it."""
    if reuse is not None and reuse.serves(config):
        return reuse
    key = pole_table_key(config)
    kin = reuse if reuse is not None and reuse.key == key else None
    if kin is not None:
        table = kin.pole_table
    elif table is None or not table.serves(config):
        table = pole_table(config)
    ctrl, plant, h = config.controller, config.plant, config.run.sample_time
    gains, outer = outer_tuning(config, float(ctrl.omega0_initial), table)
    return RunPlan(
        key=key, start=start_key(config),
        band=omega0_band(stiffness=plant.stiffness, length=plant.length, sample_time=h),
        pole_table=table, outer_gains=gains, outer=outer,
        inner_gains=inner_gains(ctrl.inner_pole, plant.A, plant.B),
        inner=inner_discrete(ctrl.inner_pole, plant.A, plant.B, h, ctrl.discretisation),
    )  # fmt: skip


def plan_change(plan: RunPlan, config: Config, *, table: PoleTable | None = None) -> RunPlan:
    """The plan of a run on ``plan`` that changed to ``config`` mid-run: its start stays (the first controller
    is past), the table and the inner loop follow ``config``; ``plan`` itself where its key is config's.

    ``table``: the table of ``config`` where the caller has it (else built here: 60-140 ms)."""
    key = pole_table_key(config)
    if key == plan.key:
        return plan
    ctrl, plant, h = config.controller, config.plant, config.run.sample_time
    return dataclasses.replace(
        plan, key=key, pole_table=table if table is not None and table.serves(config) else pole_table(config),
        band=omega0_band(stiffness=plant.stiffness, length=plant.length, sample_time=h),
        inner_gains=inner_gains(ctrl.inner_pole, plant.A, plant.B),
        inner=inner_discrete(ctrl.inner_pole, plant.A, plant.B, h, ctrl.discretisation),
    )  # fmt: skip


class PlanCache:
    """Plans and outer-pole tables by configuration, for one owner that meets the same few again (the
    server's API process, a sweep): bounded to ``size`` of each, least recently used dropped; safe to
    share between threads (a build holds the lock: two requests for one plan build it once)."""

    def __init__(self, size: int = PLANS_KEPT) -> None:
        self._size = size
        self._plans: OrderedDict[tuple[object, ...], RunPlan] = OrderedDict()
        self._tables: OrderedDict[tuple[object, ...], PoleTable | None] = OrderedDict()
        self._lock = threading.Lock()

    def plan(self, config: Config) -> RunPlan:
        """The plan of a run of ``config`` (:func:`prepare_run`), built once per key and start."""
        key = (pole_table_key(config), start_key(config))
        with self._lock:
            found = self._plans.get(key)
            if found is None:
                kin = next((p for p in reversed(self._plans.values()) if p.key == key[0]), None)
                found = prepare_run(config, reuse=kin, table=self._table(config) if kin is None else None)
                self._plans[key] = found
                _trim(self._plans, self._size)
            self._plans.move_to_end(key)
            return found

    def keep(self, plan: RunPlan) -> None:
        """Hold ``plan``, prepared elsewhere, for the configurations it serves (and its table)."""
        with self._lock:
            self._plans[(plan.key, plan.start)] = plan
            self._tables[plan.key] = plan.pole_table
            _trim(self._plans, self._size)
            _trim(self._tables, self._size)

    def table(self, config: Config) -> PoleTable | None:
        """The outer-pole table of ``config`` (:func:`flexarm_core.control.tuning.pole_table`), built once per key."""
        with self._lock:
            return self._table(config)

    def _table(self, config: Config) -> PoleTable | None:
        key = pole_table_key(config)
        if key not in self._tables:
            self._tables[key] = pole_table(config)
            _trim(self._tables, self._size)
        self._tables.move_to_end(key)
        return self._tables[key]


def _trim(store: OrderedDict[tuple[object, ...], Any], size: int) -> None:
    while len(store) > size:
        store.popitem(last=False)
