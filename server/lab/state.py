"""The typed state model behind ``GET /api/state`` (its JSON keys are the API's, unchanged).

Assembled from one consistent read of the loop's status block, so the phase, the run it
belongs to and the timing figures always describe the same moment.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, Field

from flexarm_core.run.lifecycle import Phase


class Timing(BaseModel):
    """Lateness of the loop against its absolute deadlines (µs) in the run ``of_run``.

    While that run goes the figures grow; once it has ended they are frozen at its end
    (``frozen``): idle time is not a control period and is not counted.
    """

    periods: int
    missed: int
    p50_us: float | None
    p99_us: float | None
    p999_us: float | None
    max_us: float | None
    total_periods: int = Field(description="periods paced in runs since the loop process started")
    total_missed: int
    sample_time_s: float
    scheduler: str
    of_run: str | None = Field(description="the run these figures describe")
    frozen: bool = Field(description="true once that run has ended: the figures are its final ones")


class BridgeFrames(BaseModel):
    accepted: int
    truncated: int
    malformed: int
    duplicate: int
    stale: int


class InputCounters(BaseModel):
    """What the loop refused to act on, since the backend opened."""

    non_finite_reads: int
    bridge_frames: BridgeFrames


NOTE = ("simulation only: RMS of the true tip minus the reference over the move's window, this run over the same "
        "run with the true omega0 known from the start (same seed, same noise); first_move_from_request counts the "
        "first move from its request; no arm on a bench knows its truth")


class FromRequest(BaseModel):
    """The first move counted from its request (``trajectory.start_time``) against a loop that knows the true omega0
    (:func:`flexarm_core.run.known_shadow.first_move_from_request`), simulation only."""

    t_start: float = Field(description="s, when the run's first move started")
    t_to: float = Field(description="s, the end of the span judged (the first move's window, or the run's end)")
    band_time: float | None = Field(description="s from the request until the true tip stays within 1 % of the "
                                                "target; None: not by t_to")
    known_band_time: float | None = Field(description="the same for the known-omega0 loop")
    abs_error_integral: float = Field(description="rad s, integral of |true tip - the move as requested| from the "
                                                  "request to t_to")
    known_abs_error_integral: float = Field(description="the same for the known-omega0 loop")
    ratio_to_known: float | None = Field(description="abs_error_integral over known_abs_error_integral (1 = no price)")


class KnownOmega0(BaseModel):
    """The last simulated run's tip-error ratios to a loop that knew the true omega0."""

    run_id: str
    status: Literal["computing", "done", "unavailable"] = Field(
        description="computing: the replay runs after the run's end; unavailable: see ``unavailable``")
    first_move_ratio_to_known: float | None = Field(
        default=None, description="first move's RMS true tip error over the known-omega0 loop's (1 = no price)")
    payload_move_ratio_to_known: float | None = Field(
        default=None, description="the same for the first move after the true omega0 changed (a payload change)")
    first_move_from_request: FromRequest | None = Field(
        default=None, description="the first move from its request against the known-omega0 loop: when the tip "
                                  "arrives, the error against the move as requested")
    unavailable: str | None = Field(default=None, description="why there is no ratio")
    simulation_only: bool = Field(default=True, description="always true: the truth is known only in simulation")
    note: str = NOTE


class LoopPlacement(BaseModel):
    """Where the loop process runs, as the kernel reports it."""

    pid: int | None
    cpus: list[int] = Field(description="the CPUs it may run on")
    policy: str = Field(description="its scheduling policy, e.g. SCHED_FIFO priority 50")


class WorkerProcess(BaseModel):
    pid: int
    cpus: list[int]
    nice: int
    policy: str


class WorkerPlacement(BaseModel):
    """Where a job (sweep, experiments) process runs: what one gets at its spawn, and the running ones."""

    cpus: list[int] = Field(description="the CPUs a job process keeps to: off the loop's where one is spare")
    nice: int
    policy: str
    running: list[WorkerProcess]


class Placement(BaseModel):
    """The loop's CPU set and policy against the job processes' (sweep workers run below the loop)."""

    loop: LoopPlacement
    workers: WorkerPlacement


class LabState(BaseModel):
    """Phase, the newest sample (s, rad, V, N m, rad/s), estimator status, run id, fault reason,
    loop timing. The signal fields are the run's that ``run_id`` names: left unset (absent from the JSON)
    before its first sample, never another run's."""

    phase: Phase
    run_id: str | None
    mode: str | None
    fault_reason: str | None
    backend: str
    voltage_written: float | None
    loss_of_control: Literal["none", "lost", "regained"] | None = Field(
        default=None, description="the run's control: never lost, lost now, or lost and regained (divergence.py)")
    t: float | None = None
    theta_m: float | None = None
    theta_t: float | None = None
    theta_t_ref: float | None = None
    theta_m_ref: float | None = None
    u: float | None = None
    gamma_coup: float | None = None
    omega0_estimate: float | None = None
    omega0_used: float | None = None
    theta_t_true: float | None = None
    omega0_true: float | None = None
    estimator_status: Literal["not_ready", "ready", "frozen", "failed", "unknown"] | None = None
    saturated: bool | None = None
    timing: Timing | None
    input: InputCounters | None
    placement: Placement | None = Field(
        default=None, description="CPU sets and scheduling of the loop and of the job processes")
    known_omega0: KnownOmega0 | None = Field(
        default=None, description="simulation only: the last run's tip-error ratio to a loop that knew the true"
        " omega0 (absent on hardware and before the first simulated run ends)")
