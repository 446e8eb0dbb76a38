"""The one interface between the dashboard and whatever runs the arm.

The dashboard is a view: all state (phase, parameters, the run's signals) lives
in a :class:`DashboardSource`. ``server`` implements it on top of its engine;
:mod:`web.fake_source` implements it for tests and development. Every method
must return quickly and must never wait on the control loop: the dashboard
calls ``snapshot`` and ``telemetry`` about 30 times a second from one thread,
and ``send`` from GUI callbacks on viser's thread pool.

Units are SI throughout: angles in rad (link side, ``theta_m`` = motor angle / n),
times in s, frequencies in rad/s, voltages in V, masses in kg.
"""

from __future__ import annotations

from typing import Any, Literal, NotRequired, Protocol, TypedDict, runtime_checkable

import numpy as np
import numpy.typing as npt

from flexarm_core.run.lifecycle import Phase

Mode = Literal["realtime", "fast"]
EstimatorStatus = Literal["not_ready", "ready", "frozen", "failed"]

PHASES: tuple[Phase, ...] = ("idle", "running", "stopped", "fault")
MODES: tuple[Mode, ...] = ("realtime", "fast")

#: Columns of :meth:`DashboardSource.telemetry`, each a float64 array of the same length.
TELEMETRY_COLUMNS: tuple[str, ...] = (
    "t",  # s, run time of the sample
    "theta_m",  # rad, motor angle (link side)
    "theta_t",  # rad, tip angle (true in simulation, eq (30) reconstruction on hardware)
    "theta_t_ref",  # rad, tip reference theta_t*
    "u",  # V, motor voltage written (after saturation)
    "omega0_estimate",  # rad/s, estimator output; NaN while not ready
    "omega0_used",  # rad/s, the value the controller is tuned with
    "omega0_true",  # rad/s, the plant's true omega0; NaN on hardware
    "theta_m_ref",  # rad, motor reference theta_m* (eq 23), link side
    "gamma_coup",  # N m, coupling torque measured by the strain gauges
    # The method's diagnostics (flexarm_core.run.record.COLUMNS); NaN where there is none at that sample
    # (a gap, never 0): no judgement, estimator idle, the svf-ls method, a source without them.
    "residual_ratio",  # 1, residual monitor's mismatch w_fit^2/omega0^2 - 1 where it judged
    "estimator_num",  # N m s^2, algebraic estimator's numerator (c/n) F n_e while identifying
    "estimator_den",  # N m s^4, its denominator F d_e: omega0^2 = estimator_num / estimator_den
)


class Identification(TypedDict):
    """One identification window: started at ``t_start`` s, controller updated at
    ``t_update`` s (None while still running) with ``omega0_estimate`` rad/s (None until then)."""

    t_start: float
    t_update: float | None
    omega0_estimate: float | None


class TransferFunction(TypedDict):
    """Polynomial coefficients in s, highest power first (numpy.polyval order)."""

    num: list[float]
    den: list[float]


class Feedforward(TypedDict):
    """Feedforward gains: eq (36)/(40) ``u_c* = inv_A θm*'' + B_over_A θm*'`` (1/A in V s^2/rad,
    B/A in V s/rad) and eq (23)/(42)/(44) ``θm* = inv_omega0_sq θt*'' + θt*`` (s^2)."""

    inv_A: float
    B_over_A: float
    inv_omega0_sq: float


class ControllerView(TypedDict):
    """The two-stage GPI with its current coefficients.

    ``outer``: eq (28), (θm − θm*)/(θt* − θt) = (γ1 s + γ0)/(s + γ2): num [γ1, γ0], den [1, γ2].
    ``inner``: eq (35), (u_c − u_c*)/(θm* − θm) = (α2 s² + α1 s + α0)/(s (s + α3)):
    num [α2, α1, α0], den [1, α3, 0].
    """

    outer: TransferFunction
    inner: TransferFunction
    feedforward: Feedforward


class Timing(TypedDict):
    """Lateness of the control loop's periods against their absolute deadlines (µs) and
    the number of missed periods since the run started."""

    p50_us: float
    p99_us: float
    max_us: float
    missed: int


class RunLabels(TypedDict):
    """What the run being shown was started with (its record, never a control's value):
    ``scenario`` (None if it was started from bare parameters), ``mode``, the estimator
    ``method``, whether it adapts omega0 (``adapt``), its initial guess ``omega0_initial`` rad/s,
    and the residual monitor's ``residual_threshold`` (the |mismatch| past which it fires; None
    when the run did not re-identify on its own, absent in labels from elsewhere)."""

    run_id: str
    scenario: str | None
    mode: Mode
    method: str
    adapt: bool
    omega0_initial: float
    residual_threshold: NotRequired[float | None]


class KnownRatio(TypedDict):
    """Simulation only (issue 13): the shown run's RMS true tip error over that of the same run with
    the true omega0 known from the start, for its first move and the first move after a payload
    change; ``status`` computing (the replay runs after the run), done or unavailable (``unavailable``
    says why). Absent on hardware."""

    status: Literal["computing", "done", "unavailable"]
    first_move: float | None
    payload_move: float | None
    unavailable: str | None
    #: the first move counted from its request against the known-omega0 loop: the ratio of the integrals of
    #: |true tip - the move as requested|, and the times [s] from the request until the tip stays within 1 % of
    #: the target, this run's and the known loop's (None: not by the span's end); absent or None where the
    #: replay gave none
    from_request: NotRequired[FromRequestFigures | None]


class FromRequestFigures(TypedDict):
    """:attr:`KnownRatio.from_request`: ``ratio``, ``band_time_s`` / ``known_band_time_s`` [s]."""

    ratio: float | None
    band_time_s: float | None
    known_band_time_s: float | None


class Snapshot(TypedDict):
    """The state of the source at one instant; cheap to build, returned by value."""

    phase: Phase
    mode: Mode
    run_id: str  # changes whenever a new run starts or the run is reset
    t: float  # s, run time of the latest sample (0 when idle)
    theta_m: float  # rad
    theta_t: float  # rad
    theta_t_ref: float  # rad
    u: float  # V, what the amplifier gets now (0 after an e-stop or a stop)
    omega0_estimate: float | None  # rad/s, None while the estimator is not ready
    omega0_used: float  # rad/s, the value the controller is tuned with
    omega0_true: float | None  # rad/s, None on hardware
    omega0_initial: float  # rad/s, the initial guess omega0_i
    estimator_status: EstimatorStatus
    identifications: list[Identification]
    controller: ControllerView
    timing: Timing
    backend: str  # "simulated" | "udp-bridge"
    fault_reason: str | None
    params: dict[str, dict[str, Any]]  # nested, keys as flexarm_core.PARAM_SPECS dotted keys
    scenario: str  # the scenario the next run's parameters come from (the dropdown's)
    run: RunLabels | None  # the run whose data is shown; None before the first run
    known_omega0: NotRequired[KnownRatio | None]  # simulation only, after a run; absent on hardware


class StartCommand(TypedDict):
    """Start a new run of ``scenario`` with the full nested ``params`` in ``mode`` (``scenario``
    ``""``: from the next run's defaults as they are, under no scenario's name)."""

    type: Literal["start"]
    scenario: str
    params: dict[str, dict[str, Any]]
    mode: Mode


class PayloadCommand(TypedDict):
    """Change the tip mass now (simulation only), ``tip_mass`` in kg."""

    type: Literal["payload"]
    tip_mass: float


class SetParamsCommand(TypedDict):
    """Change parameters (nested, partial): the next run's when idle/stopped, live when running."""

    type: Literal["set_params"]
    params: dict[str, dict[str, Any]]


class SelectScenarioCommand(TypedDict):
    """Load a scenario's preset as the next run's parameters (idle/stopped only)."""

    type: Literal["select_scenario"]
    scenario: str


class SimpleCommand(TypedDict):
    """``stop`` ends the run; ``reset`` returns to idle and clears a fault; ``estop`` zeroes
    the voltage at once and faults; ``reidentify`` restarts the identification window."""

    type: Literal["stop", "reset", "estop", "reidentify"]


class EstopCommand(TypedDict):
    """An e-stop from a dashboard session (any session, a viewer's too): ``by`` says whose
    (``"browser 3 (viewer)"``), for the log."""

    type: Literal["estop"]
    by: str


Command = (StartCommand | PayloadCommand | SetParamsCommand | SelectScenarioCommand | SimpleCommand
           | EstopCommand)

FloatArray = npt.NDArray[np.float64]


@runtime_checkable
class DashboardSource(Protocol):
    """What the dashboard reads and where it sends commands."""

    def snapshot(self) -> Snapshot:
        """The current state (see :class:`Snapshot`)."""
        ...

    def telemetry(self, since_seq: int) -> tuple[int, dict[str, FloatArray]]:
        """Samples of the current run with sequence number > ``since_seq``.

        Returns ``(last_seq, columns)``: ``columns`` maps every name in
        :data:`TELEMETRY_COLUMNS` to a float64 array (all the same length, possibly 0),
        oldest first; ``last_seq`` is the sequence number of the newest sample (pass it
        back next time). Sequence numbers increase over the source's lifetime and are
        never reused. ``since_seq=-1`` asks for everything retained of the current run;
        the source may drop old samples (keep at least the last 60 s) and may return a
        decimated stream, but never samples of an earlier run.
        """
        ...

    def comparison(self) -> dict[str, FloatArray] | None:
        """The fixed-omega0 comparison run for the current run (columns ``t`` s and
        ``theta_t`` rad), or None if there is none."""
        ...

    def send(self, command: Command) -> None:
        """Enqueue ``command``; never blocks, never raises for a well-formed command.
        Results show up in later snapshots (a rejected command sets nothing, or a fault)."""
        ...

    def scenarios(self) -> list[str]:
        """Names of the scenarios a run can start from (flexarm_core.SCENARIOS)."""
        ...


def empty_telemetry() -> dict[str, FloatArray]:
    """A telemetry mapping with every column present and no samples."""
    return {name: np.zeros(0) for name in TELEMETRY_COLUMNS}


def run_labels(run_id: str, config: Any, *, scenario: str | None, mode: str) -> RunLabels:
    """The :class:`RunLabels` of a run started with ``config`` (a flexarm_core.Config)."""
    return {"run_id": run_id, "scenario": scenario, "mode": "fast" if mode == "fast" else "realtime",
            "method": str(config.estimator.method), "adapt": bool(config.controller.adapt),
            "omega0_initial": float(config.controller.omega0_initial),
            "residual_threshold": monitor_threshold(bool(config.controller.adapt),
                                                    bool(config.estimator.auto_reidentify),
                                                    float(config.estimator.residual_threshold))}


def monitor_threshold(adapt: bool, auto_reidentify: bool, threshold: float) -> float | None:
    """The residual monitor's firing threshold of a run, or None: it judges only a run that adapts
    and re-identifies automatically (flexarm_core.run.controller ``auto_reidentify``)."""
    return threshold if adapt and auto_reidentify else None
