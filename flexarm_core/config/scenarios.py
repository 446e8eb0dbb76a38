"""Named experiment presets: the product's method on the paper's first experiment (the default), the paper's two
experiments run as the paper runs them, Fig. 6's fixed-omega0 arm, a payload change."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class Scenario:
    """A named preset: ``overrides`` of the defaults
    (its config: :func:`flexarm_core.run.configure.scenario_config`)."""

    name: str
    description: str
    overrides: dict[str, object] = field(default_factory=dict)


#: The paper's schedule: the first move at t = 0, the update at the freeze at Delta, a 2 s run (the defaults
#: update as soon as the estimate passes: estimator.early_update)
PAPER_SCHEDULE: dict[str, object] = {
    "estimator.early_update": False,
    "run.duration": 2.0,
}

#: Every mechanism beyond the paper, off (each key's default turns it on): the acceptance tests, the residual
#: monitor, the loss-of-control response, anti-windup, the bumpless retune (the paper swaps the gains raw);
#: the settle extension, the noise-voltage limit, the re-plan and the provisional retunes: PAPER_RULES.
PAPER_MECHANISMS_OFF: dict[str, object] = {
    "estimator.acceptance": False,
    "estimator.auto_reidentify": False,
    "controller.retune": "none",
    "controller.anti_windup": False,
    "divergence.enabled": False,
}

#: The paper's method exactly (Sec. II-IV), on its schedule: the identification ends at the freeze at Delta
#: and its quotient is taken as it is (no acceptance tests, no settle extension), the outer pole is the one
#: set whatever the noise voltage (no limit), the reference is the nominal one (no re-plan, no provisional
#: retune), and every other mechanism beyond the paper is off
#: (PAPER_MECHANISMS_OFF). tests/core/test_paper_exact.py checks a run against the paper's equations
#: written out independently, sample for sample.
PAPER_RULES: dict[str, object] = {
    "estimator.settle_extension": 0.0,
    "controller.max_noise_voltage": 0.0,
    "controller.replan": False,
    "controller.provisional_start": 0.0,
    **PAPER_MECHANISMS_OFF,
    **PAPER_SCHEDULE,
}

#: The scenario the CLI's ``simulate``, the server's first run and its API's default start run.
DEFAULT_SCENARIO = "flexarm-exp1"

#: Sec. IV's first experiment: the arm's true omega0 is 15.2 rad/s (the default tip mass, 27.7 g), the controller
#: starts at the guess of 9 rad/s, one 1 rad move over 1 s (the default trajectory).
PAPER_EXP1_ARM: dict[str, object] = {"controller.omega0_initial": 9.0}

SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in (
        Scenario(
            DEFAULT_SCENARIO,
            "the product's method (every mechanism on: the defaults) on Sec. IV's first experiment: true omega0"
            " 15.2 rad/s, guess 9; the move starts at once and the estimator identifies on it, the controller"
            " retunes provisionally from 0.12 s into it and at the update as soon as the estimate passes its"
            " tests, the rest of the move re-planned from the arm's state each time; a 2 s run. The paper's"
            " method on the same arm: paper-exp1",
            PAPER_EXP1_ARM,
        ),
        Scenario(
            "paper-exp1",
            "Sec. IV first experiment, the paper's method exactly: true omega0 15.2 rad/s, initial guess 9,"
            " update at Delta = 0.5 s, every mechanism beyond the paper off",
            {**PAPER_EXP1_ARM, **PAPER_RULES},
        ),
        Scenario(
            "paper-exp2",
            "Sec. IV second experiment (Fig. 8): initial guess 20 rad/s",
            {"controller.omega0_initial": 20.0, **PAPER_RULES},
        ),
        Scenario(
            "fixed-omega0",
            "Fig. 6's comparison: guess 9 rad/s and no adaptation; the tip leads the move by up to 0.105 rad"
            " at 0.44 s, then lags it by up to 0.076 rad at 0.85 s, and creeps back over the second after it"
            " (no oscillation)",
            {"controller.omega0_initial": 9.0, "controller.adapt": False, **PAPER_RULES},
        ),
        Scenario(
            "payload-change",
            "back-and-forth moves; the tip mass goes from 27.7 g to 55 g at t = 3.7 s, near the third move's end, and"
            " the arm re-identifies; a move that starts while omega0 is not identified restarts the identification"
            " on it",
            {
                "controller.omega0_initial": 9.0,
                "trajectory.moves": 4,
                "trajectory.move_time": 1.0,
                "trajectory.dwell_time": 0.5,
                "run.duration": 6.0,
                "payload.change_time": 3.7,
                "payload.new_tip_mass": 0.055,
                # Update as soon as the estimate has settled and is precise, within 0.5 s of the change
                # (detection takes ~0.1 s of it).
                "estimator.early_update": True,
            },
        ),
    )
}
