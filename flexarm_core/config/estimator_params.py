"""The estimator's parameter group (the algebraic method, the SVF least-squares baseline, the acceptance
of an estimate and the residual monitor): a frozen dataclass whose fields carry unit, range and text
(:func:`flexarm_core.config.param_spec.param`), re-exported by :mod:`flexarm_core.config.param_groups`.
"""

from __future__ import annotations

from dataclasses import dataclass

from flexarm_core.config.param_spec import param as _p


@dataclass(frozen=True)
class EstimatorParams:
    """omega0 estimator: the algebraic method (eqs 11, 15, 16) or the SVF least-squares baseline.

    The freeze/settle/acceptance/residual rules are shared by both methods (:mod:`flexarm_core.identify.acceptance`);
    the plausible omega0 band is not a setting: it follows from the plant.tip_mass range.
    """

    method: str = _p(
        "algebraic",
        "",
        None,
        None,
        "identification method: the paper's algebraic estimator or the svf-ls baseline",
        detail=(
            "identification method: the paper's algebraic estimator, or least squares on "
            "state-variable-filtered signals (the textbook baseline)"
        ),
        choices=("algebraic", "svf-ls"),
    )
    delta: float = _p(0.5, "s", 0.01, 10.0, "freeze time Delta after a (re)start (paper: 0.5 s)")
    settle_extension: float = _p(
        0.5, "s", 0.0, 5.0,
        "how long after Delta an unaccepted identification may go on; 0 = none",
        detail=(
            "how long after Delta an identification whose estimate is not yet accepted (not settled, or not "
            "precise) may go on, ending (accepted) as soon as it passes; 0: it ends at Delta either way (the "
            "paper's freeze, its presets' setting). 0.5 s halves the spurious re-identifications and the "
            "failures at every noise level (bench/RESULTS.md, Trust)"
        ),
    )
    filter_wn: float = _p(30.0, "rad/s", 1.0, 500.0, "cut-off of the invariant low-pass filter F(s) (eq 14)")
    filter_zeta: float = _p(1.0, "", 0.1, 5.0, "damping of F(s)")
    early_update: bool = _p(
        True, "", None, None,
        "update the controller once the estimate settles, not at the freeze at Delta",
        detail=(
            "update the controller as soon as the estimate has settled (and passes every acceptance test), "
            "rather than at the freeze at Delta (false: the paper's, its presets' setting)"
        ),
    )
    settle_window: float = _p(0.05, "s", 0.004, 1.0, "window over which the estimate must stay put to count as settled")
    settle_tolerance: float = _p(0.002, "", 1e-5, 0.1, "relative spread allowed over the settle window")
    min_time: float = _p(0.1, "s", 0.0, 5.0, "no estimate is reported before this time after a (re)start")
    conditioning: float = _p(
        0.1, "", 0.0, 1.0,
        "share of its peak the estimate's denominator must keep; 0 = off",
        detail=(
            "a candidate counts as well conditioned while its denominator (algebraic: |F d_e|; svf-ls: the "
            "information 1/P) is at least this fraction of its peak since the restart: away from the zero "
            "crossings where the quotient spikes (METHOD-NOTES); 0 = off"
        ),
    )
    min_excitation: float = _p(
        2e-5, "N m", 0.0, 1.0,
        "refuse an identification whose filtered coupling torque RMS is lower; 0 = off",
        detail=(
            "an identification whose coupling torque, low-passed by F(s), has a smaller RMS over the window "
            "is refused (the arm did not move); 2e-5 N m is ~17x the filtered default noise (1.2e-6 N m RMS), "
            "1.7x at 10x noise, and below the smallest motion window measured (2.1e-5 N m: ringing after the "
            "default move at omega0 = 80 rad/s); 0 = off"
        ),
    )
    fit_tolerance: float = _p(
        0.02, "", 0.0, 1.0,
        "accept an omega0^2 only within this fraction of the window's link fit; 0 = off",
        detail=(
            "an estimate is accepted only if its omega0^2 is within this fraction of the least-squares fit of "
            "the link equation over the identification window (0.02: 1% in omega0; correct estimates measured "
            "within 0.009 at the default noise, 0.016 at 5x; those more than 2% off at 0.03 or more); 0 = off"
        ),
    )
    max_sd: float = _p(
        0.005, "", 0.0, 0.5,
        "accept an omega0 only if the window determines it to this relative std; 0 = off",
        detail=(
            "an estimate is accepted only if the window's data determine omega0 to this relative standard "
            "deviation or better: the link fit's spread from the strain gauge's noise measured over the "
            "window (flexarm_core/identify/precision.py). 0.005 (an estimate 2 % off is a 4-sigma event at the limit) "
            "with the settle extension: no identification of either method accepted more than 2 % off from 1x "
            "to 10x noise; 0.007 let one svf-ls estimate 2.05 % off through, 0.01 an algebraic one 2.26 % off "
            "(bench/RESULTS.md, Trust); 0 = off"
        ),
    )
    hold_significance: float = _p(
        3.0, "", 0.0, 100.0,
        "SEs at which the recent data off by fit_tolerance hold an acceptance; 0 = off",
        detail=(
            "an estimate is not accepted (the identification goes on) while the running fit of the last "
            "residual_window misses its omega0^2 by more than fit_tolerance and by at least this many of the "
            "fit's standard errors: a link change (a payload change) inside the window shows there first, "
            "while the window's own fit still holds the arm before it. 3: none of the estimates accepted 20-46 "
            "ms after bench_trust's payload change (the window opened 0.7 s before it, 40 % off), which the "
            "monitor's own test (residual_threshold at residual_significance) let through at 3.2-4.7 SE "
            "(bench/RESULTS.md, Trust); 0 = off"
        ),
    )
    acceptance: bool = _p(
        True, "", None, None,
        "judge each identification by the acceptance tests; false: the paper's (none)",
        detail=(
            "judge each identification by the acceptance tests (conditioning, plausible, excited, settled, "
            "precise, recent, fits: flexarm_core/identify/acceptance.py) before the controller may use it; false: the "
            "candidate at the freeze is taken as it is, the paper's rule (its presets' setting); a quotient "
            "that is not a positive number, or lies beyond 0.9 of the Nyquist frequency, still cannot be used"
        ),
    )
    auto_reidentify: bool = _p(
        True, "", None, None,
        "restart identification when the residual grows or a move starts unidentified",
        detail=(
            "restart the identification when the residual monitor finds the model no longer fits (reason "
            "residual), and on the first sample of a move that starts while omega0 is not identified (one "
            "open, or the last one not accepted: reason move, so the window has the whole move; "
            "flexarm_core/supervise/move_gate.py); false: the paper's, its presets' setting"
        ),
    )  # fmt: skip
    residual_threshold: float = _p(
        0.05, "", 0.01, 10.0,
        "model mismatch |w_fit^2/omega0^2 - 1| at which the monitor re-identifies",
        detail=(
            "relative mismatch |w_fit^2/omega0^2 - 1| of the running link-equation fit that says the model no "
            "longer fits (0.05: omega0 about 2.5% off; a 27.7 -> 55 g payload change gives 0.5). The "
            "significance test (residual_significance, on the gauge noise model's standard error) is what "
            "keeps noise from firing: 0.05 detected every payload change of bench_first_move's grid (15.2 -> "
            "8-30 rad/s) before the next move, where 0.2 missed 14-16 rad/s (p95 129x the known loop's "
            "error), with no misfire at 1x-5x noise in bench_trust's no-change cells at either value "
            "(bench/RESULTS.md)"
        ),
    )
    residual_time: float = _p(0.04, "s", 0.002, 2.0, "minimum dwell: how long the mismatch must last to fire")
    residual_window: float = _p(
        0.05, "s", 0.005, 2.0, "time constant of the residual monitor's running fit (its energy window)"
    )
    residual_min_accel: float = _p(
        2.0, "rad/s^2", 0.0, 1000.0,
        "least RMS tip acceleration over the window for the monitor to judge",
        detail=(
            "RMS over the window of the filtered tip acceleration that the link equation explains, below "
            "which the monitor makes no judgement (the default 1 rad, 1 s move peaks at 9.4 rad/s^2; at rest: "
            "noise)"
        ),
    )
    residual_significance: float = _p(
        5.0, "", 1.0, 100.0,
        "standard errors of the running fit the mismatch must also exceed",
        detail=(
            "the mismatch must also exceed this many standard errors of the running fit, the error estimated "
            "from the fit's unexplained residual (the noise floor measured from the data)"
        ),
    )
    svf_lambda: float = _p(
        30.0, "rad/s", 1.0, 500.0, "svf-ls only: double pole of the state-variable filter 1/(s + lambda)^2",
                                   detail=(
                                       "svf-ls only: pole of the state-variable filter 1/(s + lambda)^2 (double pole)"
                                   )
    )
    forgetting: float = _p(
        1.0, "", 0.9, 1.0, "svf-ls only: RLS forgetting factor per sample (1 = none)",
                           detail=(
                               "svf-ls only: RLS forgetting factor per sample (1 = none; 0.999 forgets in ~2 s at 2 ms)"
                           )
    )
