"""The blocks written once over floats or (B,) arrays: a batch of B is its B runs one by one.

The single run takes each block's float path and the batch engine its array path (masks where
members differ); these tests drive both with the same random inputs and demand the same result to
the last bit (the same float operations in the same order), so a change that makes the two paths
disagree fails here, next to the block, and not only in a whole-run comparison.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexarm_core.config.params import Config, EstimatorParams
from flexarm_core.control.control_law import ControlLaw
from flexarm_core.control.gpi import InnerGPI, OuterGPI
from flexarm_core.control.plan import RunPlan, prepare_run
from flexarm_core.control.replan import ReplanWindow
from flexarm_core.identify import judge
from flexarm_core.identify.acceptance import Verdict, omega0_band, settled
from flexarm_core.identify.estimator import STATUSES
from flexarm_core.identify.identification import IdentificationSequence
from flexarm_core.identify.methods import ESTIMATORS
from flexarm_core.identify.monitor import ResidualMonitor
from flexarm_core.identify.precision import FitNoise
from flexarm_core.identify.running_fit import RunningFit
from flexarm_core.lanes import at
from flexarm_core.run.configure import apply_overrides

TS = 2e-3  # s, the default sample time
SIZE = 6


def test_the_residual_monitor_on_a_batch_is_its_runs_one_by_one() -> None:
    p = EstimatorParams(residual_time=0.02, residual_window=0.2)  # a short dwell: many firings in 1,500 samples
    rng = np.random.default_rng(11)
    t = np.arange(1500) * TS
    w_true = np.array([6.0, 9.0, 12.0, 9.0, 20.0, 9.0])  # the monitor judges against 9: most members are off
    phi = np.sin(np.outer(t, np.full(SIZE, 5.0))) * 0.02 + rng.normal(0.0, 2e-4, (t.size, SIZE))
    phi[:, 5] = 0.0  # a member without motion: quiet, never judged
    accel = phi * w_true**2 + rng.normal(0.0, 0.05, phi.shape)
    gamma = rng.normal(0.0, 1e-3, phi.shape)
    judged = rng.random(phi.shape) < 0.8  # members identifying are not judged
    batch_fit = RunningFit(window=p.residual_window, sample_time=TS, n_over_c=0.1)
    batch_fit.members(SIZE)
    batch = ResidualMonitor(p, sample_time=TS, fit=batch_fit, size=SIZE)
    fits = [RunningFit(window=p.residual_window, sample_time=TS, n_over_c=0.1) for _ in range(SIZE)]
    singles = [ResidualMonitor(p, sample_time=TS, fit=f) for f in fits]
    omega0 = np.full(SIZE, 9.0)
    fired_total = 0
    for k in range(t.size):
        batch_fit.accumulate(accel[k], phi[k], gamma[k])
        fired = batch.update(omega0, judge=judged[k])
        rearm = rng.random(SIZE) < 0.01  # an identification ended
        batch.rearm(rearm)
        for b, (f, m) in enumerate(zip(fits, singles, strict=True)):
            f.accumulate(float(accel[k, b]), float(phi[k, b]), float(gamma[k, b]))
            assert bool(m.update(9.0, judge=bool(judged[k, b]))) == bool(fired[b]), (k, b)
            if rearm[b]:
                m.rearm()
            assert m.state.tolist() == batch.state[b].tolist(), (k, b)  # the dwell count, mismatch, significance
            assert m.ratio == batch.ratio[b] or (math.isnan(m.ratio) and math.isnan(batch.ratio[b]))
        fired_total += int(np.count_nonzero(fired))
    assert fired_total > 10  # the off members did fire, again and again


def test_the_judges_steps_on_a_batch_are_its_runs_one_by_one() -> None:
    band = omega0_band(stiffness=1.0, length=0.5, sample_time=TS)
    rng = np.random.default_rng(5)
    n = 4000
    w2 = rng.uniform(-20.0, 900.0, n)
    w2[rng.random(n) < 0.05] = math.nan
    conditioned = rng.random(n) < 0.9
    tau = rng.uniform(0.0, 1.0, n)
    ap, pp = rng.normal(1.0, 1.0, n), rng.normal(0.01, 0.01, n)
    steady, excited, contradicted, doubted = (rng.random(n) < q for q in (0.5, 0.9, 0.1, 0.2))
    noise, many = FitNoise(sample_time=TS), FitNoise(sample_time=TS)
    many.members(n)  # as a batch estimator's
    for _ in range(50):  # the noise of a window of 50 samples, on floats and as arrays
        phi, gamma = float(rng.normal(0.0, 1e-3)), float(rng.normal(0.0, 1e-3))
        noise.take(phi, gamma)
        many.take(np.full(n, phi), np.full(n, gamma))
    codes = set()
    for p in (EstimatorParams(min_time=0.1, delta=0.5, settle_extension=0.2, early_update=True),
              EstimatorParams(min_time=0.1, delta=0.5, acceptance=False)):  # fmt: skip
        limits = judge.limits(p, band=band, sample_time=TS)
        value, good, may_accept, final = judge.screen(w2, conditioned, tau, limits, p.acceptance)
        with np.errstate(invalid="ignore"):
            variance, wsq = judge.fit_spread(many, samples=50, sum_ap=ap, sum_pp=pp, n_over_c=0.1)
            code = judge.decide(params=p, final=final, may_accept=may_accept, good=good, steady=steady, value=value,
                                sum_ap=ap, sum_pp=pp, variance=variance, w_sq=wsq, excited=excited,
                                contradicted=contradicted, doubted=doubted)  # fmt: skip
        for i in range(n):
            v, g, ma, fi = judge.screen(float(w2[i]), bool(conditioned[i]), float(tau[i]), limits, p.acceptance)
            assert v == value[i] or (math.isnan(v) and math.isnan(value[i]))
            assert (g, ma, fi) == (good[i], may_accept[i], final[i])
            var, w = judge.fit_spread(noise, samples=50, sum_ap=float(ap[i]), sum_pp=float(pp[i]), n_over_c=0.1)
            assert w == wsq[i] and (var == variance[i] or (math.isnan(var) and math.isnan(variance[i])))
            one = judge.decide(params=p, final=fi, may_accept=ma, good=g, steady=bool(steady[i]), value=v,
                               sum_ap=float(ap[i]), sum_pp=float(pp[i]), variance=var, w_sq=w,
                               excited=bool(excited[i]), contradicted=bool(contradicted[i]),
                               doubted=bool(doubted[i]))  # fmt: skip
            assert int(one) == int(code[i]), (p.acceptance, i)
        codes |= set(code.tolist())
    assert len(codes) >= 6  # accept, continue and several failures: the inputs reach every branch


def test_the_settle_ring_on_a_batch_is_its_runs_one_by_one() -> None:
    rng = np.random.default_rng(3)
    n, steps = 5, 3000
    batch = judge.SettleRing(n, SIZE, tolerance=0.01)
    singles = [judge.SettleRing(n, tolerance=0.01) for _ in range(SIZE)]
    settled_count = 0
    for _ in range(steps):
        value = 9.0 + rng.normal(0.0, 0.02, SIZE)  # within the 1 % tolerance most of the time
        running = rng.random(SIZE) < 0.9
        good = running & (rng.random(SIZE) < 0.95)
        bad = running & ~good
        restart = rng.random(SIZE) < 0.01
        steady = batch.push(value, good, bad, running)
        batch.restart(restart)
        for b, ring in enumerate(singles):
            assert ring.push(float(value[b]), bool(good[b]), bool(bad[b]), bool(running[b])) == steady[b]
            if restart[b]:
                ring.restart()
        settled_count += int(np.count_nonzero(steady))
    assert 0 < settled_count < SIZE * steps  # both outcomes occur


def _same(x: float, y: float) -> bool:
    return x == y or (math.isnan(x) and math.isnan(y))


def _link_signals(rng: np.random.Generator, n: int, *, c: float, gear: float) -> tuple[np.ndarray, ...]:
    """(t, theta_m, gamma) (n,), (n, SIZE), (n, SIZE) of arms that obey the link equation: a periodic move of the
    tip at six omega0 [rad/s], one arm at rest from 2 s, the gauge's noise 1x to 10x the default."""
    t = np.arange(n) * TS
    w = np.array([6.0, 9.0, 15.2, 30.0, 15.2, 60.0])
    k = 2.0 * math.pi / 1.5
    tip = np.outer(0.5 * (1.0 - np.cos(k * t)), np.ones(SIZE))
    acc = np.outer(0.5 * k * k * np.cos(k * t), np.ones(SIZE))
    rest = t > 2.0
    acc[rest, 4], tip[rest, 4] = 0.0, tip[~rest, 4][-1]
    gamma = (c / gear) * acc / w**2  # xi'' = omega0^2 (n/c) Gamma_coup, xi the tip
    theta_m = tip + (gear / c) * gamma
    return t, theta_m, gamma + rng.normal(0.0, 1e-5, gamma.shape) * np.array([1, 1, 1, 5, 1, 10])


@pytest.mark.parametrize("method", ["algebraic", "svf-ls"])
def test_the_estimator_on_a_batch_is_its_runs_one_by_one(method: str) -> None:
    """The estimator (its method's candidate and the judging) with size=B, as the batch engine builds it, against
    B single runs' estimators on the same samples, each member restarted at its own random samples: every
    status, estimate, settle time, quotient, verdict and failure's reason the same to the bit."""
    c, gear = 1.2, 50.0
    p = EstimatorParams(method=method)
    band = omega0_band(stiffness=c, length=0.5, sample_time=TS)
    rng = np.random.default_rng(7)
    t, theta_m, gamma = _link_signals(rng, 3000, c=c, gear=gear)
    cls = ESTIMATORS[method]
    batch = cls(p, stiffness=c, gear_ratio=gear, sample_time=TS, band=band, size=SIZE)
    batch.omega0_in_use = np.full(SIZE, 9.0)
    singles = [cls(p, stiffness=c, gear_ratio=gear, sample_time=TS, band=band) for _ in range(SIZE)]
    for one in singles:
        one.restart(0.0, omega0_in_use=9.0)
    verdicts = set()
    for k in range(t.size):
        restart = rng.random(SIZE) < 0.004  # a re-identification: the open one ends (RESTARTED)
        closed = batch.close(float(t[k]), Verdict.RESTARTED, restart)
        reasons = {b: batch.reason(b) for b in np.flatnonzero(closed).tolist()}
        batch.restart(float(t[k]), omega0_in_use=np.full(SIZE, 9.0), members=restart)
        ended = batch.update(float(t[k]), theta_m[k], gamma[k])
        for b, one in enumerate(singles):
            if restart[b]:
                assert bool(one.close(float(t[k]), Verdict.RESTARTED)) == closed[b], (k, b)
                if closed[b]:
                    assert one.failure == reasons[b], (k, b)
                    verdicts.add(Verdict.RESTARTED)
                one.restart(float(t[k]), omega0_in_use=9.0)
            assert bool(one.update(float(t[k]), float(theta_m[k, b]), float(gamma[k, b]))) == ended[b], (k, b)
            assert STATUSES[batch.status[b]] is one.status and one.running == batch.running[b], (k, b)
            for name in ("estimate", "settled_at", "frozen_value", "t_frozen"):
                assert _same(getattr(one, name), getattr(batch, name)[b]), (k, b, name)
            assert not one.running or _same(one.numerator, batch.numerator[b]), (k, b)
            if ended[b]:
                assert one.verdict == batch.verdict[b], (k, b)
                verdicts.add(one.verdict)
                assert one.failure == (None if one.verdict is Verdict.ACCEPT else batch.reason(b)), (k, b)
    # accepted, refused for want of excitation (the arm at rest), for the latest data, unsettled, restarted
    assert {Verdict.ACCEPT, Verdict.NO_EXCITATION, Verdict.CHANGED, Verdict.RESTARTED} <= verdicts, verdicts


def _laws(config: Config, omegas: np.ndarray) -> tuple[ControlLaw, list[ControlLaw], list[RunPlan]]:
    """A law of SIZE members (each its own omega0's outer loop, as the batch engine builds it) and the SIZE
    single runs' laws (as the controller builds its own)."""
    plans = [prepare_run(apply_overrides(config, {"controller.omega0_initial": float(w)})) for w in omegas]
    p0 = plans[0]
    batch = ControlLaw(config, OuterGPI.lanes(p0.outer_gains, [p.outer for p in plans]),
                       InnerGPI(p0.inner_gains, p0.inner, anti_windup=config.controller.anti_windup, size=SIZE),
                       np.array([1.0 / float(w) ** 2 for w in omegas]))  # fmt: skip
    singles = [ControlLaw(config, OuterGPI(p.outer_gains, p.outer),
                          InnerGPI(p.inner_gains, p.inner, anti_windup=config.controller.anti_windup),
                          1.0 / float(w) ** 2) for p, w in zip(plans, omegas, strict=True)]  # fmt: skip
    return batch, singles, plans


@pytest.mark.parametrize(("mode", "anti_windup"), [("reinit", True), ("ramp", True), ("none", False)])
def test_the_control_law_and_its_retunes_on_a_batch_are_its_runs_one_by_one(mode: str, anti_windup: bool) -> None:
    """The two-stage GPI law with retunes at random samples (a retune on top of one in progress too), the
    loss-of-control fallback and a re-plan's join, on B members and on B single runs' laws: every voltage,
    saturation, theta_m_ref and state the same to the bit."""
    # the noise-voltage limit off: the outer pole as set, no pole table to build (the law does not read it)
    config = apply_overrides(Config(), {"controller.retune": mode, "controller.ramp_periods": 7,
                                        "controller.anti_windup": anti_windup, "controller.max_noise_voltage": 0.0})
    rng = np.random.default_rng(17)
    omegas = rng.uniform(8.0, 30.0, SIZE)
    batch, singles, plans = _laws(config, omegas)
    clipped = retuned = 0
    for k in range(800):
        theta_t, theta_m = rng.normal(0.0, 0.2, SIZE), rng.normal(0.0, 0.2, SIZE)
        gamma = rng.normal(0.0, 0.01, SIZE)
        shared = [float(x) for x in rng.normal(0.0, 1.0, 5) * (1.0, 3.0, 30.0, 300.0, 3000.0)]
        r = [np.full(SIZE, x) for x in shared] if k % 2 else shared  # a shared reference, or one per member
        u, sat, ref = batch.step(theta_t, theta_m, gamma, *r)
        for b, one in enumerate(singles):
            mine = [x if isinstance(x, float) else float(x[b]) for x in r]
            ub, satb, refb = one.step(float(theta_t[b]), float(theta_m[b]), float(gamma[b]), *mine)
            assert (ub, satb, refb) == (u[b], sat[b], ref[b]), (k, b)
            o = batch.outer
            assert (one.iw2, one.outer.x, one.inner.w1, one.inner.w2) == (batch.iw2[b], o.x[b], batch.inner.w1[b],
                                                                         batch.inner.w2[b]), (k, b)  # fmt: skip
            assert one.outer.coefs == o.member(b), (k, b)
        clipped += int(np.count_nonzero(sat))
        for b in np.flatnonzero(rng.random(SIZE) < 0.03).tolist():  # an omega0 update (set_omega0)
            w = float(rng.uniform(6.0, 40.0))
            outer = plans[b].outer_tuning(config, w)[1]
            for law, member in ((batch, b), (singles[b], 0)):
                law.retune(member, outer, None, 1.0 / (w * w))
            retuned += 1
        for b in np.flatnonzero(rng.random(SIZE) < 0.005).tolist():  # loss of control, or a re-plan's join
            for law, member in ((batch, b), (singles[b], 0)):
                law.join_now(member) if k % 3 == 0 else law.feedback_off(member)
    assert retuned > 50 and 0 < clipped < SIZE * 800  # the retunes and both sides of the clip are exercised


class _Window:
    """A re-plan window's count of provisional retunes (replan.ReplanWindow.provisional_in_window)."""

    def __init__(self, value: object) -> None:
        self.provisional_in_window = value


def test_the_identification_sequencing_on_a_batch_is_its_runs_one_by_one() -> None:
    """Start, finish and restart of identifications (restarts asked at random samples for random reasons, some
    members adapting and re-identifying on their own, a payload change of the link at 2.5 s, failures after
    provisional retunes restarting) on B members and on B single runs: every record and event, every mask and
    omega0 the same."""
    c, gear = 1.2, 50.0
    p = EstimatorParams(residual_time=0.02)
    band = omega0_band(stiffness=c, length=0.5, sample_time=TS)
    rng = np.random.default_rng(23)
    t, theta_m, gamma = _link_signals(rng, 4500, c=c, gear=gear)
    change = t > 2.5  # the payload: the link's omega0 changes on members 0-2 (gamma scales as 1/omega0^2)
    gamma[change, :3] *= 2.0
    theta_m[change, :3] -= (gear / c) * gamma[change, :3] / 2.0
    cls = ESTIMATORS["algebraic"]
    est = cls(p, stiffness=c, gear_ratio=gear, sample_time=TS, band=band, size=SIZE)
    est.omega0_in_use = np.full(SIZE, 9.0)
    provisional = np.zeros(SIZE, dtype=np.int64)
    batch = IdentificationSequence(est, ResidualMonitor(p, sample_time=TS, fit=est.recent, size=SIZE), size=SIZE,
                                   replan_window=_Window(provisional))  # fmt: skip
    singles, windows = [], [_Window(0) for _ in range(SIZE)]
    for b in range(SIZE):
        one = cls(p, stiffness=c, gear_ratio=gear, sample_time=TS, band=band)
        one.restart(0.0, omega0_in_use=9.0)
        singles.append(IdentificationSequence(one, ResidualMonitor(p, sample_time=TS, fit=one.recent), size=None,
                                              replan_window=windows[b]))  # fmt: skip
    omega0, w_one = np.full(SIZE, 9.0), [9.0] * SIZE
    adapt = np.array([True, True, True, True, False, True])
    auto = adapt & np.array([True, True, True, False, True, True])
    for k in range(t.size):
        for b in np.flatnonzero(rng.random(SIZE) < 0.001).tolist():
            reason = str(rng.choice(["command", "hold", "move"]))
            batch.ask(b, reason)
            singles[b].ask(0, reason)
        provisional[:] = rng.random(SIZE) < 0.3
        running, accepted, omega0 = batch.step(float(t[k]), theta_m[k], gamma[k], omega0, adapt, auto)
        for b, one in enumerate(singles):
            windows[b].provisional_in_window = int(provisional[b])
            run_b, acc_b, w_one[b] = one.step(float(t[k]), float(theta_m[k, b]), float(gamma[k, b]), w_one[b],
                                              bool(adapt[b]), bool(auto[b]))  # fmt: skip
            mine = (running[b], at(accepted, b), omega0[b], batch.restart[b])
            assert (run_b, acc_b, w_one[b], one.restart) == mine, k
    batch.close(float(t[-1]) + TS, omega0, adapt)
    reasons: set[str] = set()
    for b, one in enumerate(singles):
        one.close(float(t[-1]) + TS, w_one[b], bool(adapt[b]))
        assert [i.as_dict() for i in one.identifications[0]] == [i.as_dict() for i in batch.identifications[b]], b
        assert one.events[0] == batch.events[b], b
        reasons |= {i.reason for i in one.identifications[0]}
    kinds = {e.type for member in batch.events for e in member}
    # restarted by the monitor, by an ask, after a failure with provisional retunes; accepted, failed, fired
    assert {"residual", "provisional", "command"} <= reasons, reasons
    assert {"omega0_update", "identification_failed", "residual_mismatch"} <= kinds, kinds


def test_the_replan_window_on_a_batch_is_its_runs_one_by_one() -> None:
    """The re-plan's window (replan.ReplanWindow: the integrals, the line fit's sums, the rest, the provisional
    schedule, the omega0 of the last re-plan) on B members and on B single windows: windows starting at random
    samples (the batch's mask-free path, ``new=False``, where none starts, as BatchReplan passes it), rests and
    motions, identifications open or not; every state field, schedule and change the same bits."""
    cfg = apply_overrides(Config(), {"controller.provisional_start": 0.05, "controller.provisional_period": 0.02})
    rng = np.random.default_rng(31)
    n = 1500
    theta_m = np.cumsum(rng.normal(0.0, 1e-3, (n, SIZE)), axis=0)
    gamma = 1e-3 * np.sin(np.outer(np.arange(n) * TS, rng.uniform(5.0, 30.0, SIZE))) + rng.normal(0.0, 1e-5, (n, SIZE))
    batch = ReplanWindow(cfg, size=SIZE)
    singles = [ReplanWindow(cfg) for _ in range(SIZE)]
    omega0, started, due_seen, moved_seen = np.full(SIZE, 9.0), 0, 0, 0
    at_rest = np.ones(SIZE, dtype=bool)
    open_ = np.zeros(SIZE, dtype=bool)
    opened = np.zeros(SIZE)
    for k in range(n):
        t = k * TS
        new = rng.random(SIZE) < 0.004 if k else np.ones(SIZE, dtype=bool)
        opened = np.where(new, t, opened)
        at_rest = np.where(rng.random(SIZE) < 0.01, at_rest ^ True, at_rest)  # rests and motions of ~0.2 s
        open_ = np.where(new, True, np.where(rng.random(SIZE) < 0.003, False, open_))
        omega0 = np.where(rng.random(SIZE) < 0.01, omega0 * rng.uniform(0.98, 1.02, SIZE), omega0)
        batch.take(t, theta_m[k], gamma[k], new=new if new.any() else False, t_start=t, at_rest=at_rest)
        due = batch.provisional_due(t, open_=open_, at_rest=at_rest, opened=opened)
        moved = batch.changed(omega0)
        started += int(new.sum())
        due_seen += int(due.sum())
        moved_seen += int(moved.sum())
        for b, one in enumerate(singles):
            one.take(t, float(theta_m[k, b]), float(gamma[k, b]), new=bool(new[b]), t_start=t, at_rest=bool(at_rest[b]))
            assert one.provisional_due(t, open_=bool(open_[b]), at_rest=bool(at_rest[b]), opened=float(opened[b])) \
                == due[b], k  # fmt: skip
            assert one.changed(float(omega0[b])) == moved[b], k
            mine = (one.i1, one.i2, one.g_last, one.t_start, one.n, one.rest_end, one.next_provisional,
                    one.omega0_last, one.covered(), one.speed(), *one.sums)  # fmt: skip
            theirs = (batch.i1[b], batch.i2[b], batch.g_last[b], batch.t_start[b], batch.n[b], batch.rest_end[b],
                      batch.next_provisional[b], batch.omega0_last[b], batch.covered()[b], batch.speed(b),
                      *(s[b] for s in batch.sums))  # fmt: skip
            # NaN (a schedule armed, no re-plan yet) equals NaN here
            assert np.array_equal(np.array(mine, dtype=float), np.array(theirs, dtype=float), equal_nan=True), k
    assert started > 30 and due_seen > 20 and moved_seen > 20, "windows, provisional retunes and changes are exercised"


def test_the_settle_ring_of_one_run_keeps_its_window_extremes() -> None:
    """One run's ring keeps the extremes as candidates arrive; they must be min() and max() of the window
    exactly (a selection, no arithmetic), also where the one leaving a full ring was an extreme: trends
    up and down make the oldest the extreme on every sample, noise and ties the other cases."""
    rng = np.random.default_rng(5)
    n = 7
    ring, window = judge.SettleRing(n, tolerance=1e-3), []
    for k in range(4000):
        phase = (k // 50) % 3
        value = (9.0 + 1e-3 * (k % 50), 9.0 - 1e-3 * (k % 50), round(9.0 + rng.normal(0.0, 0.02), 2))[phase]
        if rng.random() < 0.02:
            ring.restart()
            window = []
            continue
        if rng.random() < 0.03:  # identifying, not admitted: the ring empties
            steady = ring.push(value, False, True, True)
            window = []
        else:
            steady = ring.push(value, True, False, True)
            window = [*window, value][-n:]
        if window:
            assert (ring.lowest, ring.highest) == (min(window), max(window)), k
        full = len(window) == n
        assert steady == (full and settled(min(window), max(window), tolerance=1e-3)), k
