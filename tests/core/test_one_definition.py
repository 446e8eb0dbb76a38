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

from flexarm_core import judge
from flexarm_core.estimator import STATUSES
from flexarm_core.methods import ESTIMATORS
from flexarm_core.monitor import ResidualMonitor
from flexarm_core.params import EstimatorParams
from flexarm_core.precision import FitNoise
from flexarm_core.running_fit import RunningFit
from flexarm_core.supervisor import Verdict, omega0_band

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
    steady, excited, contradicted = (rng.random(n) < q for q in (0.5, 0.9, 0.1))
    noise, many = FitNoise(sample_time=TS), FitNoise(sample_time=TS)
    many.s_dd, many.s_d0, many.s_00, many.s_g2 = (np.zeros(n) for _ in range(4))  # as a batch estimator's
    for _ in range(50):  # the noise of a window of 50 samples, on floats and as arrays
        phi, gamma = float(rng.normal(0.0, 1e-3)), float(rng.normal(0.0, 1e-3))
        noise.take(phi, gamma)
        many.take(np.full(n, phi), np.full(n, gamma))
    codes = set()
    for p in (EstimatorParams(min_time=0.1, delta=0.5, settle_extension=0.2, early_update=True),
              EstimatorParams(min_time=0.1, delta=0.5, acceptance=False)):  # fmt: skip
        value = judge.candidate(w2, conditioned, checks=p.acceptance)
        good = judge.admitted(value, tau, params=p, band=band, sample_time=TS)
        may_accept, final = judge.gates(tau, params=p, sample_time=TS)
        with np.errstate(invalid="ignore"):
            variance, wsq = judge.fit_spread(many, samples=50, sum_ap=ap, sum_pp=pp, n_over_c=0.1)
            code = judge.decide(params=p, final=final, may_accept=may_accept, good=good, steady=steady, value=value,
                                sum_ap=ap, sum_pp=pp, variance=variance, w_sq=wsq, excited=excited,
                                contradicted=contradicted)  # fmt: skip
        for i in range(n):
            v = judge.candidate(float(w2[i]), bool(conditioned[i]), checks=p.acceptance)
            assert v == value[i] or (math.isnan(v) and math.isnan(value[i]))
            g = judge.admitted(v, float(tau[i]), params=p, band=band, sample_time=TS)
            ma, fi = judge.gates(float(tau[i]), params=p, sample_time=TS)
            assert (g, ma, fi) == (good[i], may_accept[i], final[i])
            var, w = judge.fit_spread(noise, samples=50, sum_ap=float(ap[i]), sum_pp=float(pp[i]), n_over_c=0.1)
            assert w == wsq[i] and (var == variance[i] or (math.isnan(var) and math.isnan(variance[i])))
            one = judge.decide(params=p, final=fi, may_accept=ma, good=g, steady=bool(steady[i]), value=v,
                               sum_ap=float(ap[i]), sum_pp=float(pp[i]), variance=var, w_sq=w,
                               excited=bool(excited[i]), contradicted=bool(contradicted[i]))  # fmt: skip
            assert int(one) == int(code[i]), (p.acceptance, i)
        codes |= set(code.tolist())
    assert len(codes) >= 6  # accept, continue and several failures: the inputs reach every branch


def test_the_settle_ring_on_a_batch_is_its_runs_one_by_one() -> None:
    rng = np.random.default_rng(3)
    n, steps = 5, 3000
    batch = judge.SettleRing(n, SIZE)
    singles = [judge.SettleRing(n) for _ in range(SIZE)]
    settled_count = 0
    for _ in range(steps):
        value = 9.0 + rng.normal(0.0, 0.02, SIZE)  # within the 1 % tolerance most of the time
        running = rng.random(SIZE) < 0.9
        good = running & (rng.random(SIZE) < 0.95)
        bad = running & ~good
        restart = rng.random(SIZE) < 0.01
        batch.push(value, good, bad)
        steady = batch.steady(running, tolerance=0.01)
        batch.restart(restart)
        for b, ring in enumerate(singles):
            ring.push(float(value[b]), bool(good[b]), bool(bad[b]))
            assert ring.steady(bool(running[b]), tolerance=0.01) == steady[b]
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
