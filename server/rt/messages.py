"""What crosses between the server and the loop process: small picklable records.

Commands go server -> loop on one queue and take effect at the next sample
boundary; every command carries ``req`` and is answered by an :class:`Ack`.
Events go loop -> server; they are rare (a few per run), sampled data never
travels here (it goes through :mod:`server.rt.shared`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

from flexarm_core.config.params import Config
from flexarm_core.control.plan import RunPlan
from flexarm_core.run.lifecycle import LifeCommand
from server.rt.faults import FaultPlan

Mode = Literal["realtime", "fast"]
BackendKind = Literal["sim", "udp", "faults"]  # "faults": test-only (server.rt.faults)


@dataclass(frozen=True)
class BackendSpec:
    """Which arm a run drives: the simulated one, a rig at ``rig_address`` (host, port), or
    (tests only) the simulated one misbehaving per ``faults``."""

    kind: BackendKind = "sim"
    rig_address: tuple[str, int] = ("127.0.0.1", 9870)
    sync_timeout_s: float = 1.0
    read_timeout_s: float = 0.0
    faults: FaultPlan | None = None


@dataclass(frozen=True)
class LoopSpec:
    """How the loop process runs: its default period, priority and watchdog."""

    sample_time_s: float = 2e-3
    spin_s: float = 1e-3  # spin at most this long before each deadline (capped at half the period); 0 = plain sleep
    # size the spin from the measured sleep overshoot (server.rt.pacer). Off by default: on the
    # shared 2-core VM it saved ~10 % of a core but let the loaded p99 reach 279 µs (fixed: 1 µs)
    adaptive_spin: bool = False
    rt_priority: int = 50  # SCHED_FIFO priority; 0 = do not ask
    cpu: int | None = None  # pin the loop to this CPU
    watchdog_periods: int = 5  # consecutive bad periods before the loop faults
    #: a realtime run faults (0 V) once the API's heartbeat (shared.C.API_HEARTBEAT) is this
    #: old [s]: a server too busy to answer could not pass on an e-stop either. 0 = no rule
    api_silence_s: float = 0.0
    parent_pid: int = 0
    #: how the loop and seat processes start (server.rt.parentage.START_METHODS): "forkserver" forks each
    #: from an interpreter that has the loop's modules imported; "spawn" starts a fresh one (2-4 s)
    start_method: str = "forkserver"
    seats: int = 0  # sandbox seats, stepped in a process of their own (server.rt.seat_process); 0 = no class
    #: the warm-up run's plans (server.rt.warmup.warm_up_plans: the defaults' and a pole change's), prepared
    #: by the parent once for every loop process it starts; None: the loop prepares them at start-up
    warm_up_plans: tuple[RunPlan, RunPlan] | None = None


@dataclass(frozen=True)
class Start:
    req: int
    serial: int
    config: Config
    mode: Mode
    seed: int
    backend: BackendSpec
    #: the run's plan (flexarm_core.control.plan.prepare_run: its outer-pole table, first tuning, controllers),
    #: prepared by the sender: the loop process never evaluates the noise model (UpdateParams.plan)
    plan: RunPlan | None = None
    #: time.monotonic() [s] at which the loop stops the run itself, wherever its samples are (a class's rig
    #: slot: periods missed under load must not carry the run past the slot's end); None: run.duration only
    end_by: float | None = None


@dataclass(frozen=True)
class Stop:
    req: int


@dataclass(frozen=True)
class EmergencyStop:
    req: int


@dataclass(frozen=True)
class Reset:
    req: int


@dataclass(frozen=True)
class Payload:
    req: int
    tip_mass_kg: float
    reason: str = "command"  # the parameter log's reason (a seat's instructor: "instructor")


@dataclass(frozen=True)
class Reidentify:
    req: int


@dataclass(frozen=True)
class UpdateParams:
    req: int
    overrides: dict[str, Any]
    #: the run's plan after the change where it needs another (flexarm_core.control.plan.plan_change: a new
    #: outer-pole table), prepared by the sender: a loop process that had to build it mid-run would stall
    #: 60-140 ms, 30-70 periods (its watchdog trips at 5); and its temporaries grew the loop's heap (1 MiB
    #: more RSS over the soak's 15 s)
    plan: RunPlan | None = None


@dataclass(frozen=True)
class Shutdown:
    req: int


@dataclass(frozen=True)
class SeatCommand:
    """``command`` for seat ``seat`` alone (its own ``req`` is unused: this one is answered)."""

    req: int
    seat: int
    command: Start | Stop | EmergencyStop | Reset | Payload | Reidentify | UpdateParams


Command = Start | Stop | EmergencyStop | Reset | Payload | Reidentify | UpdateParams | Shutdown | SeatCommand

ErrorKind = Literal["param", "conflict", "unavailable", "unsupported"]


@dataclass(frozen=True)
class Ack:
    """Answer to command ``req``; on refusal ``kind`` says why and ``key`` names a bad parameter."""

    req: int
    ok: bool
    message: str = ""
    kind: ErrorKind | None = None
    key: str | None = None
    t: float | None = None  # run time [s] at which the command takes effect


@dataclass(frozen=True)
class Ready:
    scheduler: str


@dataclass(frozen=True)
class RunEnded:
    """A run is over: ``status`` finished, stopped or fault; the record's closing facts."""

    serial: int
    status: str
    reason: str | None
    summary: dict[str, Any]
    param_log: list[dict[str, Any]]
    timing: dict[str, Any] | None
    last_voltage: float
    extra: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Identifications:
    """The live run's identification windows changed (a start, an update): all of them, as dicts."""

    serial: int
    windows: list[dict[str, Any]]


@dataclass(frozen=True)
class SeatEvent:
    """A seat's run ended or its identification windows changed."""

    seat: int
    event: RunEnded | Identifications


Event = Ack | Ready | RunEnded | Identifications | SeatEvent


def life_command(cmd: Stop | Reset | Payload | Reidentify | UpdateParams) -> LifeCommand:
    """The lifecycle's name for a run command (flexarm_core.run.lifecycle.transition), for the arm and a seat."""
    return ("reset" if isinstance(cmd, Reset) else "stop" if isinstance(cmd, Stop)
            else "payload" if isinstance(cmd, Payload) else "reidentify" if isinstance(cmd, Reidentify)
            else "params")
