"""The link equation as a running fit, for acceptance and automatic re-identification.

The link obeys ``xi'' = omega0^2 (n/c) Gamma_coup`` (eq 5 with METHOD-NOTES'
sign) whatever the motor and its friction do. Both sides are passed through
a low-pass F(s) (:class:`LinkFilter`, :func:`fit_filter_wn`), which makes
``a = (F xi)''`` computable from the filter state without differentiating
noise; with ``phi = (n/c) F Gamma_coup``::

    a = omega0^2 phi + noise

is linear in omega0^2. Its least-squares fit over a window is an estimate of
omega0^2 from measured signals only, independent of the method that
identified omega0: the supervisor compares a candidate with the omega0 in use
on the sums of a window (:func:`flexarm_core.identify.acceptance.fits`), and
:class:`ResidualMonitor` compares the fit over the last ``residual_window``
with the omega0 in use to detect a payload change
(:class:`flexarm_core.identify.monitor.ResidualMonitor`).
"""

from __future__ import annotations

from typing import Any, TypeVar

import numpy as np

from flexarm_core.identify.lowpass import zoh_coefficients

F = TypeVar("F", float, np.ndarray)

# The fit's own low-pass, fixed rather than estimator.filter_wn/filter_zeta: the half-sample
# derivative below is accurate to a few 0.1 % only while wn Ts stays small (at wn = 60 rad/s,
# 2 ms, it biased the fit by 3 % with zeta 1, 7 % with zeta 2). 30 rad/s, zeta 1 is the default
# F, measured within 0.5 % noise-free; slower at long sample times to keep wn Ts <= 0.06.
FIT_ZETA = 1.0


def fit_filter_wn(sample_time: float) -> float:
    """Cut-off [rad/s] of the fit's low-pass at sample time ``sample_time`` [s]."""
    return min(30.0, 0.06 / sample_time)


def filtered_second_derivative(xi_prev: F, xi: F, fx_y: F, fx_dy: F, *, wn_sq: float, two_zeta_wn: float) -> F:
    """``(F xi)''`` [rad/s^2] at this sample from the state of ``F xi`` before it takes ``xi``.

    ``(F xi)'' = wn^2 (xi - F xi) - 2 zeta wn (F xi)'`` jumps at the sample with the held
    input; the mean of its values just before and after the sample is second-order
    accurate in Ts (the one-sided value is only first order: 10-40 % off at 2 ms).
    Floats or arrays.
    """
    return wn_sq * (0.5 * (xi_prev + xi) - fx_y) - two_zeta_wn * fx_dy


class LinkFilter:
    """``a = (F xi)''`` [rad/s^2] and ``phi = (n/c) F Gamma_coup`` [rad] of the latest sample.

    Runs on every sample from the first (the filters start at rest at the first
    sample's values), so at a restart of the identification they are settled.
    Its state lives in a buffer (B, fields) that :mod:`flexarm_core.identify.fit_kernel`'s compiled code updates (its
    own, or ``state`` ``(buffer, offset, batch)``: the estimator's, whose one call per sample updates it):
    floats read for one run, (B,) arrays for a batch (``size``).
    """

    def __init__(self, *, n_over_c: float, sample_time: float, size: int | None = None,
                 state: tuple[np.ndarray, int, bool] | None = None) -> None:  # fmt: skip
        from flexarm_core.identify import fit_kernel as fk

        self._fk = fk
        wn = fit_filter_wn(sample_time)
        self.n_over_c = n_over_c
        c = self._c = fk.constants()
        c[fk.WN_SQ], c[fk.TWO_ZETA_WN], c[fk.N_OVER_C] = wn**2, 2.0 * FIT_ZETA * wn, n_over_c
        c[fk.P00 : fk.G1 + 1] = zoh_coefficients(wn, FIT_ZETA, sample_time)
        s, o, batch = state or (np.zeros((size or 1, fk.LINK_FIELDS)), 0, size is not None)
        self._s, self._o = s, o
        self._get: Any = s.T.__getitem__ if batch else s.item
        s[:, o + fk.FIRST] = 1.0

    accel = property(lambda self: self._get(self._o + 6), doc="(F xi)'' [rad/s^2] (fit_kernel.ACCEL)")
    phi = property(lambda self: self._get(self._o + 7), doc="(n/c) F Gamma_coup [rad] (fit_kernel.PHI)")

    def step(self, theta_m: Any, gamma_coup: Any) -> None:
        """Take the sample ``theta_m`` [rad], ``gamma_coup`` [N m]; sets :attr:`accel` and :attr:`phi`."""
        s = self._s
        self._fk.link_batch(s, self._o, self._c, as_lane(theta_m, s), as_lane(gamma_coup, s))


def as_lane(x: Any, s: np.ndarray) -> np.ndarray:
    """``x`` (a float, or (B,) values) as the contiguous (B,) float array a kernel on ``s`` (B, fields) takes."""
    if x.__class__ is np.ndarray and x.dtype == np.float64 and x.flags.c_contiguous and x.shape == (s.shape[0],):
        return x
    return np.full(s.shape[0], x, dtype=float) if np.ndim(x) == 0 else np.array(x, dtype=float)  # (writable)


class LinkFit:
    """The least-squares fit of ``a = omega0^2 phi`` over one window, immune to what came before it.

    :class:`LinkFilter` runs across windows, so at a window's start its state
    carries the past (a payload change 0.1 s earlier, a move that just ended):
    ``a - omega0^2 phi`` there is not noise but the filters' free response
    from that state, which for ``t >= t_start`` lies in the span of the two
    modes of F, ``u(k) = e1' P^k`` (P the ZOH transition of F, k samples into
    the window). Regressing ``a`` on ``[phi, u1, u2]`` and keeping the omega0^2
    part (the Frisch-Waugh projection) gives the fit the link equation alone
    implies, whatever the history, as the algebraic formula is free of
    initial conditions. Works on floats or on (B,) arrays (``u`` is shared).
    """

    __slots__ = ("_p", "s11", "s12", "s22", "sa1", "sa2", "sap", "sp1", "sp2", "spp", "u1", "u2")

    def __init__(self, *, sample_time: float) -> None:
        p00, p01, p10, p11, _, _ = zoh_coefficients(fit_filter_wn(sample_time), FIT_ZETA, sample_time)
        self._p = (p00, p01, p10, p11)
        self.reset()

    def reset(self) -> None:
        """Start a new window: all sums zero, the modes at k = 0 (u = e1' P^0 = [1, 0])."""
        # Any: floats for a single run, (B,) arrays where the batch engine's members start windows apart
        self.u1: Any = 1.0
        self.u2: Any = 0.0
        self.s11: Any = 0.0
        self.s12: Any = 0.0
        self.s22: Any = 0.0
        self.sap: Any = 0.0
        self.spp: Any = 0.0
        self.sp1: Any = 0.0
        self.sp2: Any = 0.0
        self.sa1: Any = 0.0
        self.sa2: Any = 0.0

    def members(self, size: int) -> None:
        """Make the sums (B,) arrays, for a batch of ``size`` members whose windows start apart."""
        for name in self.__slots__[1:]:
            setattr(self, name, np.full(size, getattr(self, name)))

    def restart(self, members: Any = True) -> None:
        """:meth:`reset` of the ``members`` (a (B,) mask; True: all)."""
        if self.u1.__class__ is not np.ndarray:  # one run
            self.reset()
            return
        for name in self.__slots__[1:]:  # in place: nothing else holds these arrays
            getattr(self, name)[members] = 1.0 if name == "u1" else 0.0

    def add(self, accel: Any, phi: Any) -> None:
        """Take one sample of :class:`LinkFilter`'s ``accel`` [rad/s^2] and ``phi`` [rad]."""
        u1, u2 = self.u1, self.u2
        self.sap = self.sap + accel * phi
        self.spp = self.spp + phi * phi
        self.sp1 = self.sp1 + phi * u1
        self.sp2 = self.sp2 + phi * u2
        self.sa1 = self.sa1 + accel * u1
        self.sa2 = self.sa2 + accel * u2
        self.s11 += u1 * u1
        self.s12 += u1 * u2
        self.s22 += u2 * u2
        p00, p01, p10, p11 = self._p
        self.u1, self.u2 = u1 * p00 + u2 * p10, u1 * p01 + u2 * p11

    def projected(self) -> tuple[Any, Any]:
        """``(sum a phi, sum phi^2)`` with the two modes projected out [rad^2/s^2, rad^2]; fit = first / second.

        Both are zero (no fit) until the window has more samples than the modes can explain.
        """
        s11, s12, s22 = self.s11, self.s12, self.s22
        if s11.__class__ is np.ndarray:
            return self.projected_each()
        det = s11 * s22 - s12 * s12
        if det <= 1e-12 * s11 * s22:  # k < 2: the modes alone explain any data
            return 0.0 * self.sap, 0.0 * self.spp
        return self._project(det)

    def projected_each(self) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`projected` for (B,) members whose windows started at different samples.

        The batch engine's form (:mod:`flexarm_core.batch.estimators`): ``u1``, ``u2`` and
        ``s11``.. are (B,) arrays too, and the guard applies per member.
        """
        det = self.s11 * self.s22 - self.s12 * self.s12
        short = det <= 1e-12 * self.s11 * self.s22
        with np.errstate(divide="ignore", invalid="ignore"):
            ap, pp = self._project(np.where(short, 1.0, det))
        return np.where(short, 0.0 * self.sap, ap), np.where(short, 0.0 * self.spp, pp)

    def _project(self, det: Any) -> tuple[Any, Any]:
        s11, s12, s22 = self.s11, self.s12, self.s22
        p1, p2, a1, a2 = self.sp1, self.sp2, self.sa1, self.sa2
        ap = self.sap - (s22 * a1 * p1 - s12 * (a1 * p2 + a2 * p1) + s11 * a2 * p2) / det
        pp = self.spp - (s22 * p1 * p1 - 2.0 * s12 * p1 * p2 + s11 * p2 * p2) / det
        return ap, pp
