r"""Identification of a one-axis actuator on the bench: mass, viscous and dry friction, force offset.

The model (the rigid actuator of a voice coil or of a prismatic drive, on one axis):

.. math::

    m \ddot x = u - c \dot x - F_f(\dot x) - f_0 ,

with ``u`` the force on the load [N], ``x`` its position [m], ``m`` the moving mass [kg],
``c`` the viscous coefficient [N s/m], ``F_f`` the dry friction [N] and ``f_0`` a constant force
offset [N]. Written as the inverse dynamic model (IDIM) it is linear in the parameters:

.. math::

    u = \ddot x\, m + \dot x\, c + \operatorname{sign}(\dot x)\, F_c + 1 \cdot f_0
      = W(\dot x, \ddot x)\, \theta .

Friction laws (:class:`ActuatorIdentifier` ``friction=``, ``asymmetric=``):

* ``coulomb``: :math:`F_f = F_c \operatorname{sign}(\dot x)`; parameters ``mass, viscous,
  coulomb, offset``;
* ``stribeck``: :math:`F_f = \operatorname{sign}(\dot x)\,[F_c + (F_s - F_c)
  e^{-(\dot x / v_s)^2}]` (the project's Stribeck law, :mod:`sysid.model.friction`); parameters ``mass,
  viscous, coulomb, static, stribeck_velocity, offset``. It is linear in all but ``v_s``, and is
  fitted by nonlinear least squares (:func:`scipy.optimize.least_squares`) seeded by a grid over
  ``v_s`` on which the other parameters are the linear least-squares solution;
* ``asymmetric=True``: separate coefficients for ``xdot > 0`` and ``xdot < 0``
  (``viscous_pos, viscous_neg, coulomb_pos, coulomb_neg`` [, ``static_pos, static_neg``]). The
  friction at negative speed is ``viscous_neg * xdot - coulomb_neg``, so both Coulomb levels are
  positive numbers. There is no offset then: a constant is the difference of the two Coulomb
  columns and cannot be told apart from them (the benchmark's asymmetric model has none either).

The estimation, IDIM-LS (Gautier & Khalil 1990; Gautier 1997; Janot, Vandanjon & Gautier 2014):

1. the position is low-pass filtered without phase shift (:class:`Butterworth`: ``butter`` +
   ``sosfiltfilt``, 4th order, 100 Hz by default; or :class:`SavitzkyGolay`), and velocity and
   acceleration are central differences of the filtered position (``numpy.gradient``, twice);
2. ``trim`` samples are dropped at both ends (the transients of the zero-phase filter);
3. *parallel filtering and decimation*: every column of the regressor ``W`` and the force ``u``
   go through the same low-pass filter and are down-sampled by ``decimation``
   (:func:`scipy.signal.decimate`: order-8 Chebyshev I, zero phase, cut-off ``0.8 fs / (2 q)``).
   The filter is linear, so ``u = W theta`` still holds after it, but the force ripple and the
   un-modelled fast dynamics (structural modes, drive ripple) above the cut-off leave both sides;
4. ordinary least squares ``theta = argmin |u - W theta|^2`` (``numpy.linalg.lstsq``) with the
   standard errors of ``sigma^2 (W^T W)^-1``, ``sigma^2 = |r|^2 / (n - p)``.

The standard errors assume uncorrelated residuals. After the decimation the residuals of a real
record stay correlated (``residual_lag1_autocorr_`` is typically 0.5-0.9), so these standard
errors are optimistic: they are the benchmark's convention and comparable to its published
ones. ``cov_type="hac"`` gives heteroscedasticity- and autocorrelation-consistent (Newey-West)
standard errors instead, which are larger and more honest.

Choosing the filter and the decimation: the defaults are the EMPS benchmark's recipe
(Butterworth, 4th order, 100 Hz, i.e. five times the 20 Hz position-loop bandwidth; 50 samples
trimmed; decimation by 10 at 1 kHz, a 40 Hz parallel low-pass). The position filter must pass
the motion and stop the quantisation noise that double differentiation amplifies by
``omega^2``; the parallel decimation then removes from *both* sides what the rigid model cannot
explain (drive ripple, the flexible modes that the pulses excite), which the position filter
alone does not: on EMPS, dropping the decimation leaves the estimates within 1 % but triples
the cross-test error (datasets/emps/README.md). Keep the cut-off several times above the
loop bandwidth and below the Nyquist frequency of the record, and the decimated Nyquist
frequency above the bandwidth of the motion.

The recorded force sample ``u_k`` is, on a digital drive, a command held over
``[t_k, t_{k+1})`` while the centred derivatives describe the motion at ``t_k``: the force
leads by half a sample. ``hold="zoh"`` compares ``(u_{k-1} + u_k) / 2`` instead. The benchmark's
recipe does not (``hold="none"``, the default, which reproduces the published values); on EMPS
``hold="zoh"`` moves the viscous coefficient by +2 % and lowers the cross-test error from 6.0 %
to 4.5 %, in line with the output-error refinement, which treats the force as held.

Optional refinement for closed-loop records (``refine="output_error"``), the DIDIM method
(Gautier, Janot & Vandanjon 2013): the loop is simulated from its reference with the record's
controller (:class:`EMPSController`) and the current parameters, the regressor is rebuilt from
the *simulated*, noise-free motion (its mean velocity and acceleration over each sample
interval, the interval over which the command is held), and the measured force is regressed on
it again, with the same parallel decimation; repeated
until the parameters stop changing. At the fixed point the simulated controller output matches
the measured force in the least-squares sense, with no differentiation of measured positions.

The package, along the data flow (the public names are importable from here):

* :mod:`~sysid.identify.actuator.records`: :class:`ActuatorRecord`, :class:`EMPSController`,
  :func:`load_record` (``.csv`` / ``.mat`` readers and their checks, :class:`ColumnsError`);
* :mod:`~sysid.identify.actuator.filters`: the position filters :class:`Butterworth`,
  :class:`SavitzkyGolay` and the parallel decimation;
* :mod:`~sysid.identify.actuator.basis`: :func:`parameter_names`, :data:`PARAM_UNITS`, the
  regressor columns ``W`` and the stacked regression;
* :mod:`~sysid.identify.actuator.plant`: the plant's exact simulation, :func:`simulate_actuator`;
* :mod:`~sysid.identify.actuator.identifier`: the estimator :class:`ActuatorIdentifier`;
* :mod:`~sysid.identify.actuator.reference`: :data:`EMPS_REFERENCE`, :func:`relative_error`.

References
----------
* M. Gautier, W. Khalil, "Direct calculation of minimum set of inertial parameters of serial
  robots", IEEE Trans. Robotics and Automation 6(3), 1990.
* M. Gautier, "Dynamic identification of robots with power model", Proc. IEEE ICRA 1997
  (filtering and parallel decimation of the IDIM).
* M. Gautier, A. Janot, P.-O. Vandanjon, "A new closed-loop output error method for parameter
  identification of robot dynamics", IEEE Trans. Control Systems Technology 21(2), 2013 (DIDIM).
* A. Janot, P.-O. Vandanjon, M. Gautier, "A generic instrumental variable approach for
  industrial robot identification", IEEE Trans. Control Systems Technology 22(1), 2014.
* A. Janot, M. Gautier, M. Brunot, "Data set and reference models of EMPS", Workshop on
  Nonlinear System Identification Benchmarks, Eindhoven, 2019 (``datasets/emps/README.md``).
* R. W. Schafer, "What is a Savitzky-Golay filter?", IEEE Signal Processing Magazine 28(4), 2011.
* W. K. Newey, K. D. West, "A simple, positive semi-definite, heteroskedasticity and
  autocorrelation consistent covariance matrix", Econometrica 55(3), 1987.

Example
-------
>>> rec = load_record("datasets/emps/DATA_EMPS.mat")                    # doctest: +SKIP
>>> est = ActuatorIdentifier(friction="coulomb").fit(rec)               # doctest: +SKIP
>>> est.params_["mass"], est.std_["mass"]                               # doctest: +SKIP
(95.12..., 0.107...)
"""

from sysid._errors import NotFittedError
from sysid.identify.actuator.basis import PARAM_UNITS, parameter_names
from sysid.identify.actuator.filters import Butterworth, SavitzkyGolay
from sysid.identify.actuator.identifier import ActuatorIdentifier
from sysid.identify.actuator.plant import ActuatorSimulation, simulate_actuator
from sysid.identify.actuator.records import (DEFAULT_COLUMNS, MIN_SAMPLES, ActuatorRecord, ColumnsError, EMPSController,
                                             load_record)
from sysid.identify.actuator.reference import EMPS_REFERENCE, relative_error

__all__ = [
    "ActuatorRecord", "ColumnsError", "EMPSController", "ActuatorIdentifier", "ActuatorSimulation", "Butterworth",
    "SavitzkyGolay", "NotFittedError", "load_record", "simulate_actuator", "relative_error",
    "parameter_names", "PARAM_UNITS", "EMPS_REFERENCE", "DEFAULT_COLUMNS", "MIN_SAMPLES",
]
