"""The launch in a recording: the first kink of the leg's rate, and the rate just before it.

The model's launch (docs/physics.md, "Hybrid states") is the first time the leg stops
accelerating once it moves: theta_ddot > 0 before, <= 0 after. After it the arm is alone, and
what it does depends on the rig: an arm several times lighter than arm + ball is stopped by its
line or an end stop within a millisecond or two, may bounce on the stop, swing on freely, or
decelerate gently. So the detector assumes little about the motion after the launch: that the
arm does not speed up at first, and decelerates at a constant rate for as long as the data say
so. Two steps (:func:`find_launch`):

1. **Kink detection** (:func:`kink_scores`): at every frame ``i`` and at each half-width ``W`` of
   ``scales_s`` (2, 4, 8 ms) a least-squares fit over frames ``i-W..i+W`` of::

       theta(s) = a + b s + c_- s_-^2 / 2 + c_+ s_+^2 / 2,   s = t - t_i,  s_- = min(s, 0), s_+ = max(s, 0)

   gives the jump ``J = c_+ - c_-`` of theta_ddot at ``t_i`` [rad/s^2] and its standard error
   ``sigma ||h_J||`` for white angle noise ``sigma`` (estimated from the data,
   :func:`sysid.data.preprocess.noise_std`); ``h_J`` is a row of the fit's pseudo-inverse, so ``J``,
   ``c_-`` and ``c_+`` and their z-scores are one correlation each per scale. A frame is a kink
   when ``J`` is significant (``z <= -z``) and at least ``min_jump_rad_s2``, the leg was
   accelerating before it (``c_-`` significantly > 0), is not accelerating after it (``c_+`` not
   significantly > 0), and moves (Savitzky-Golay rate >= ``min_rate_rad_s``). At each scale the
   first stretch of kink frames gives a candidate at its first local minimum of ``z``; the
   earliest candidate over the scales is the coarse launch. Short scales see the sharp kinks of
   full strokes, long ones the weak kinks of braked (mid-stroke) launches; a later, stronger
   kink (an impact on an end stop) does not pull the candidate. A slow creep, whose acceleration
   fades without a kink, is no launch.
2. **Two-segment fit** (:func:`knot_scan`): the frames of a fixed span ``[t_left, t_right]`` are
   fitted with a knot ``t_L`` scanned around the coarse launch::

       s < 0:   theta = theta_L + omega_L s + (theta_ddot = a polynomial of degree d),  >= 0 at both ends
       s >= 0:  theta = theta_L + omega_L s - g s^2 / 2,                                 g >= 0

   continuous in angle and rate at the knot: still accelerating before it, a constant
   deceleration after it. The span is the same for every knot of a scan, so that their
   residuals compare. Three scans:

   * *locate*: knots one frame apart over ``+-max(search_s, half the smoothing window, half the
     scale)`` with 3 post-launch frames beyond the last; the earliest knot within
     ``tie_sigmas2`` sigma^2 of the best (a free swing's rate hardly changes at the launch),
     refined 0.2 frames apart;
   * *an earlier kink*: a located kink can be an impact that a weak launch kink (an arm turning
     on slowly to its end stop) came before; if a knot up to the longest scale before it
     explains the frames up to it better than no knot by ``earlier_sigmas2`` sigma^2 (20), that
     knot is the launch, and the fits end before the impact;
   * *the rate*: knots a quarter frame apart over ``+-search_s``, re-centred on the best (up to
     three times), with a post-launch part of ``post_s`` (6 ms, 36 frames), or 24, 18, 12, 6 or
     3 frames, the longest whose residuals a constant deceleration explains (chi-square with the
     noise estimate, 3 standard deviations): a hard stop within a millisecond leaves few
     frames, a gentle deceleration or a free swing many. The launch (time, ``omega_L``,
     ``theta_L``) is the mean over the knots weighted by their likelihood
     ``exp(-(sse - sse_min) / (2 sigma^2))``: a sharp kink gives the best knot, a weak one
     (whose residuals hardly change over a few frames) does not hand its rate to the noise.

   Interpolated frames (the loader's fills of tracking gaps) do not enter the fit.

**Why 20 ms and a cubic theta_ddot before the launch.** The pre-launch acceleration is not
linear in time: on the virtual rig it peaks some 8 ms before the launch and falls ever faster
into it, by about a third within the last 5 ms (the spring's torque and the drag of the rotor
that the line pulls change quickly with the angle and the rate there). A linear theta_ddot over
8 ms misfits that curvature and reads ``omega_L`` high even without noise: +0.31 rad/s (gentle
deceleration) to +0.44 rad/s (1 ms hard stop) on the noise-free truth of the virtual rig, which,
with ~0.43 rad/s of noise, left 89-90 % of the hard stops within 1 rad/s. The fit's error on the noise-free truth (the
model's bias) and with the rig's noise (its spread), for a known knot and a 1 ms hard stop:
linear theta_ddot over 8 / 10 ms: +0.24 / +0.47 bias, 0.51 / 0.39 spread; quadratic over 12 /
16 ms: +0.07 / +0.27, 0.55 / 0.38; cubic over 20 / 24 ms: +0.03 / +0.16, 0.46 / 0.37; quartic
over 30 ms: 0.00, 0.41. A cubic over 20 ms (``pre_s``, ``pre_degree``) is nearly free of bias
with the least spread short of spans longer than many recordings' motion; a span cut short by
the onset (a braked launch moves for 3-12 ms) gets a lower degree (``d = pre_degree * span /
pre_s``, rounded, at least 1). The basis is the Bernstein one, so that the bounds are on
theta_ddot at the knot and at ``t_left``.

The bound-constrained least squares of a scan is exact and vectorised over the knots (the
unbounded parameters eliminated, the 8 active sets of the 3 bounded ones in one batched solve).

Measured on the virtual rig (2026-12-17; :mod:`sysid.synth`, 1.1e-3 rad of angle noise, the 40
full strokes per behaviour of ``tests/test_launch_detection.py``): full strokes within 1 rad/s of
the true launch rate for 97.5 % (gentle deceleration), 95 % (3 ms and 1 ms hard stops; a bounce
on the end stop at theta_max), 100 % (free swing), all within 2 rad/s; the error's mean and
standard deviation +0.13 / 0.41 (gentle), +0.18 / 0.48 (3 ms stop), +0.22 / 0.51 (1 ms stop),
+0.03 / 0.46 (bounce), +0.05 / 0.24 rad/s (free). On the same trajectories with 3 fresh draws of
white noise each (120 per case): 100 %, 99 %, 96 %, 98 % and 100 %. A bounce on a stop 0.1 rad
past the launch (the impact 1 ms after it) reads worse: 62 % within 1 rad/s, 97 % within 2.
Braked launches of 3-9 rad/s: all detected when the line stops the arm (gentle or hard stop),
97.5-100 % within 1 rad/s (82-88 % with a linear theta_ddot over 8 ms) and all within 2; a
braked arm that swings on freely has no kink, and 65 % are found. The
bundled datasets: 100 % (v1) and 99 % (v2) within 1 rad/s of their truth (with a linear
theta_ddot over 8 ms: 97 % and 98 %), median error 0.25 and 0.27 rad/s (0.40 and 0.34), mean
+0.09 rad/s (+0.35).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

__all__ = ["LaunchSettings", "kink_scores", "find_launch", "knot_scan"]


@dataclass(frozen=True)
class LaunchSettings:
    """Settings of :func:`find_launch` (module notes); :class:`sysid.data.preprocess.PreprocessConfig` holds them.

    Attributes
    ----------
    z : float
        Significance of a kink [standard errors].
    scales_s : tuple of float
        Half-widths of the kink fits [s].
    min_rate_rad_s : float
        Smallest Savitzky-Golay rate at a kink [rad/s].
    min_jump_rad_s2 : float
        Smallest drop of theta_ddot at a kink [rad/s^2].
    pre_s : float
        Pre-launch part of the two-segment fit [s] (cut at the motion's onset).
    pre_degree : int
        Degree of the pre-launch theta_ddot polynomial over a full ``pre_s`` (fewer over a shorter span).
    post_s : float
        Longest post-launch part of the two-segment fit [s].
    search_s : float
        Half-width of the knot scan around the coarse launch [s].
    tie_sigmas2 : float
        Knots of the locating scan whose residual is within this many sigma^2 of the best tie; the earliest wins.
    earlier_sigmas2 : float
        Drop of the residual [sigma^2] by which a knot before a located kink makes it the launch.
    """

    z: float = 8.0
    scales_s: tuple = (0.002, 0.004, 0.008)
    min_rate_rad_s: float = 1.0
    min_jump_rad_s2: float = 300.0
    pre_s: float = 0.020
    pre_degree: int = 3
    post_s: float = 0.006
    search_s: float = 0.001
    tie_sigmas2: float = 2.0
    earlier_sigmas2: float = 20.0

    def __post_init__(self) -> None:
        for name in ("z", "min_rate_rad_s", "min_jump_rad_s2", "pre_s", "post_s", "search_s", "tie_sigmas2",
                     "earlier_sigmas2"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v >= 0):
                raise ValueError(f"LaunchSettings: {name} must be a finite number >= 0, got {v!r}")
        if not (isinstance(self.pre_degree, int) and not isinstance(self.pre_degree, bool)
                and 1 <= self.pre_degree <= 5):
            raise ValueError(f"LaunchSettings: pre_degree must be an integer in 1..5, got {self.pre_degree!r}")
        if not self.scales_s or any(not (isinstance(v, (int, float)) and v > 0) for v in self.scales_s):
            raise ValueError(f"LaunchSettings: scales_s must be positive numbers, got {self.scales_s!r}")


@lru_cache(maxsize=32)
def _kink_filters(w: int) -> tuple:
    """Filters (length ``2w + 1``, in frames) giving ``J`` and theta_ddot after and before the knot, and their norms."""
    k = np.arange(-w, w + 1, dtype=float)
    A = np.stack([np.ones_like(k), k, 0.5 * np.minimum(k, 0.0) ** 2, 0.5 * np.maximum(k, 0.0) ** 2], axis=1)
    pinv = np.linalg.pinv(A)                                # (4, 2w+1)
    h_j = pinv[3] - pinv[2]
    return h_j, pinv[3], pinv[2], float(np.linalg.norm(h_j)), float(np.linalg.norm(pinv[3])), float(np.linalg.norm(pinv[2]))


def kink_scores(theta: np.ndarray, fps: float, noise: float,
                half_width_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Jump of theta_ddot at every frame, its z-score, and the z-scores of theta_ddot after and before it (step 1).

    Parameters
    ----------
    theta : ndarray, shape (N,)
        Angle [rad].
    fps : float
        Frame rate [1/s].
    noise : float
        Angle noise [rad] per frame (a floor of 1e-9 rad keeps noise-free data finite).
    half_width_s : float
        Half-width of the fit [s] (at least 4 frames).

    Returns
    -------
    jump : ndarray, shape (N,)
        ``J`` [rad/s^2] (NaN within a half-width of either end).
    z : ndarray, shape (N,)
        ``J / se(J)``.
    post_z, pre_z : ndarray, shape (N,)
        theta_ddot just after and just before the frame in units of their standard errors.
    """
    w = max(4, int(round(half_width_s * fps)))
    h_j, h_post, h_pre, n_j, n_post, n_pre = _kink_filters(w)
    sig = max(float(noise), 1e-9)
    jump, post, pre = (np.full(theta.shape, np.nan) for _ in range(3))
    if theta.size >= 2 * w + 1:
        # correlate: value at i = sum_k h[k] theta[i + k - w]
        jump[w:theta.size - w] = np.correlate(theta, h_j, mode="valid")
        post[w:theta.size - w] = np.correlate(theta, h_post, mode="valid") / (sig * n_post)
        pre[w:theta.size - w] = np.correlate(theta, h_pre, mode="valid") / (sig * n_pre)
    return jump * fps * fps, jump / (sig * n_j), post, pre


def _subsets(nb: int) -> np.ndarray:
    """All ``2^nb`` subsets of ``nb`` bounded parameters (True: free), shape ``(2^nb, nb)``."""
    return np.array([[(m >> j) & 1 for j in range(nb)] for m in range(1 << nb)], dtype=bool)


_SUBSETS3 = _subsets(3)


@lru_cache(maxsize=16)
def _bernstein_to_power(d: int) -> np.ndarray:
    """``M[j, k]``: the coefficient of ``v^k`` in the Bernstein polynomial ``C(d, j) v^j (1 - v)^(d - j)``."""
    M = np.zeros((d + 1, d + 1))
    for j in range(d + 1):
        for k in range(j, d + 1):
            M[j, k] = math.comb(d, j) * math.comb(d - j, k - j) * (-1.0) ** (k - j)
    return M


def knot_scan(t: np.ndarray, theta: np.ndarray, knots: np.ndarray, t_left: float, t_right: float,
              fps: float, degree: int = 3) -> dict:
    """Bounded two-segment fits of the frames in ``[t_left, t_right]`` with the knot at each of ``knots``.

    Parameters
    ----------
    t, theta : ndarray, shape (M,)
        Times [s] and angles [rad] of the usable frames.
    knots : ndarray, shape (G,)
        Knots [s] (a knot at or after ``t_right`` fits the frames with the pre-launch part alone).
    t_left, t_right : float
        The frames fitted [s] (the same for every knot, so that the residuals compare).
    fps : float
        Frame rate [1/s].
    degree : int
        Degree ``d`` of the pre-launch theta_ddot polynomial.

    Returns
    -------
    dict of ndarray, shape (G,)
        ``sse`` (all rows) and ``sse_post`` (the rows after the knot) [rad^2], ``n_post``, ``omega``
        [rad/s] and ``theta`` [rad] at the knot, ``acc_post`` [rad/s^2] (theta_ddot after it).

    Notes
    -----
    Model, with ``s = t - t_knot`` [s], ``T = t_knot - t_left`` and ``v = -s / T`` (0 at the knot,
    1 at ``t_left``)::

        s < 0:   theta_L + omega_L s + sum_j c_j B_j(s),   theta_ddot = sum_j c_j b_j(v),  c_0, c_d >= 0
        s >= 0:  theta_L + omega_L s - g s^2 / 2,                                          g >= 0

    ``b_j(v) = C(d, j) v^j (1 - v)^(d - j)`` is the Bernstein basis and ``B_j`` its double integral
    from the knot (zero value and slope there), so theta and theta_dot are continuous at the knot;
    ``c_0`` is theta_ddot just before the knot, ``c_d`` at ``t_left``. The bound-constrained least
    squares is solved exactly for every knot at once: the unbounded parameters are eliminated
    (Schur complement) and the 8 sets of bounded parameters held at zero are solved in one batch,
    keeping the feasible one with the largest drop of the residual.
    """
    knots = np.asarray(knots, dtype=float)
    G = knots.size
    sel = (t >= t_left - 1e-9) & (t <= t_right + 1e-9)
    ts, ys = t[sel], theta[sel]
    if ts.size < 8:
        inf = np.full(G, np.inf)
        return {"sse": inf, "sse_post": inf, "n_post": np.zeros(G), "omega": inf * np.nan, "theta": inf * np.nan,
                "acc_post": inf * np.nan}
    s = (ts[None, :] - knots[:, None]) * fps                          # (G, M) in frames: well-conditioned
    neg = s < 0
    Tf = np.maximum((knots - t_left) * fps, 1.0)[:, None]
    sn = np.where(neg, s, 0.0)
    i_ref = np.argmin(np.abs(s), axis=1)
    y_ref = ys[i_ref]
    y0 = ys[None, :] - y_ref[:, None]
    # rows of the design (G, P, M): theta_L, omega_L, the free c_1..c_(d-1); the bounded c_0, c_d, g
    P = degree + 4
    nu, nb = P - 3, 3
    A = np.empty((G, P, s.shape[1]))
    A[:, 0] = 1.0
    A[:, 1] = s
    # double integrals from the knot of v^k (v = -s / T): s^2 v^k / ((k + 1)(k + 2)); then of the Bernstein basis
    M = _bernstein_to_power(degree)
    v = -sn / Tf
    vk = 0.5 * sn * sn
    B = np.zeros((degree + 1,) + s.shape)
    for k in range(degree + 1):
        if k:
            vk = vk * v * (k / (k + 2))
        B += M[:, k, None, None] * vk[None]
    A[:, 2:2 + degree - 1] = B[1:degree].transpose(1, 0, 2)
    A[:, nu] = B[0]
    A[:, nu + 1] = B[degree]
    A[:, nu + 2] = np.where(neg, 0.0, -0.5 * s * s)
    AtA = A @ A.transpose(0, 2, 1)
    Aty = (A @ y0[..., None])[..., 0]
    AtA += (1e-12 * np.einsum("gii->g", AtA))[:, None, None] * np.eye(P)
    # eliminate the unbounded: minimise x' S x - 2 r' x over the bounded x >= 0
    Aub = AtA[:, :nu, nu:]
    K = np.linalg.solve(AtA[:, :nu, :nu], np.concatenate([Aub, Aty[:, :nu, None]], axis=2))   # (G, nu, nb + 1)
    AbuK = Aub.transpose(0, 2, 1) @ K
    S = AtA[:, nu:, nu:] - AbuK[:, :, :nb]
    r = Aty[:, nu:] - AbuK[:, :, nb]
    sub = _SUBSETS3                                                   # (8, 3): the bounded ones left free
    Ms = np.where(sub[:, None, :, None] & sub[:, None, None, :], S[None], 0.0) + (~sub)[:, None, :, None] * np.eye(nb)
    xb = np.linalg.solve(Ms, np.where(sub[:, None, :], r[None], 0.0)[..., None])[..., 0]   # (8, G, nb)
    xb = np.where(sub[:, None, :], xb, 0.0)
    gain = np.where(np.all(xb >= -1e-18, axis=2), np.sum(xb * r[None], axis=2), -np.inf)   # drop of the sse
    xb = xb[np.argmax(gain, axis=0), np.arange(G)]
    xu = K[:, :, nb] - (K[:, :, :nb] @ xb[..., None])[..., 0]
    coef = np.concatenate([xu, xb], axis=1)
    res = y0 - (coef[:, None, :] @ A)[:, 0, :]
    post = ~neg
    r2 = res * res
    return {"sse": r2.sum(axis=1), "sse_post": np.where(post, r2, 0.0).sum(axis=1),
            "n_post": post.sum(axis=1).astype(float), "omega": coef[:, 1] * fps, "theta": coef[:, 0] + y_ref,
            "acc_post": -coef[:, -1] * fps * fps}


def find_launch(t: np.ndarray, theta: np.ndarray, theta_dot: np.ndarray, i_onset: int, fps: float, noise: float,
                settings: LaunchSettings = LaunchSettings(),
                usable: "np.ndarray | None" = None, window_s: float = 0.004) -> tuple[float, float, float]:
    """Launch of a recording: ``(t_launch [s], omega_launch [rad/s], theta_launch [rad])``, NaN if none.

    Parameters
    ----------
    t, theta, theta_dot : ndarray, shape (N,)
        Time [s], angle [rad] and smoothed rate [rad/s].
    i_onset : int
        First frame of the motion (-1: none).
    fps : float
        Frame rate [1/s].
    noise : float
        Angle noise [rad] per frame.
    settings : LaunchSettings
    usable : ndarray of bool, shape (N,), optional
        Frames that enter the two-segment fit (default all; the loader's interpolated frames are
        best left out).
    """
    nan3 = (math.nan, math.nan, math.nan)
    if i_onset < 0:
        return nan3
    n = theta.size
    best = None                                            # (scale index, coarse frame)
    oks, zs = [], []
    for sc in settings.scales_s:
        jump, z, post, pre = kink_scores(theta, fps, noise, sc)
        ok = (z <= -settings.z) & (jump <= -settings.min_jump_rad_s2) & (post < 3.0) & (pre > 3.0) \
            & (theta_dot >= settings.min_rate_rad_s)
        ok[:i_onset] = False
        oks.append(ok)
        zs.append(z)
    for j, ok in enumerate(oks):
        idx = np.flatnonzero(ok)
        if idx.size == 0:
            continue
        i0 = int(idx[0])
        i1 = i0
        while i1 + 1 < n and ok[i1 + 1]:
            i1 += 1
        ic = _first_min(zs[j], i0, i1)
        if best is None or ic < best[1]:                   # the earliest located kink over the scales
            best = (j, ic)
    if best is None:
        return nan3
    j, ic = best
    use = np.ones(n, dtype=bool) if usable is None else np.asarray(usable, dtype=bool)
    tt, th = t[use], theta[use]
    dt = 1.0 / fps
    t_first = float(t[i_onset]) - 0.001
    sig2 = max(float(noise), 1e-9) ** 2
    # locate: knots 1 frame apart over +-reach with a short post-launch part (the earliest knot as
    # good as the best), then 0.2 frames apart
    t_c = float(t[ic])
    reach = max(settings.search_s, 0.5 * window_s, 0.5 * settings.scales_s[j])
    t_right = t_c + reach + 3 * dt
    t_left = max(t_c - reach - settings.pre_s, t_first)
    g = np.arange(max(t_c - reach, t_left + 6 * dt), min(t_c + reach, t_right - 1.5 * dt) + 1e-12, dt)
    if g.size == 0:
        return nan3
    d = _degree(t_c - t_left, settings)
    r = knot_scan(tt, th, g, t_left, t_right, fps, d)
    k = int(np.argmin(r["sse"]))
    k = int(np.flatnonzero(r["sse"] <= r["sse"][k] + settings.tie_sigmas2 * sig2)[0])
    g = g[k] + 0.2 * dt * np.arange(-4, 5)
    t_loc = float(g[int(np.argmin(knot_scan(tt, th, g, t_left, t_right, fps, d)["sse"]))])
    # an earlier, weaker kink that the located one (an impact on an end stop) hides: a knot up to
    # the longest scale before it that explains the frames up to it clearly better than none
    t_stop = math.inf
    back = max(settings.scales_s)
    t_s = t_loc - 4 * dt
    t_left = max(t_loc - back - settings.pre_s, t_first)
    g = np.arange(max(t_loc - back, t_left + 6 * dt), t_s - 3 * dt + 1e-12, dt)
    if g.size:
        d = _degree(g[0] - t_left, settings)
        r = knot_scan(tt, th, np.append(g, t_s + 0.5 * dt), t_left, t_s, fps, d)   # the last: no knot
        k = int(np.argmin(r["sse"][:-1]))
        if r["sse"][-1] - r["sse"][k] > settings.earlier_sigmas2 * sig2:
            g = g[k] + 0.2 * dt * np.arange(-4, 5)
            t_loc = float(g[int(np.argmin(knot_scan(tt, th, g, t_left, t_s, fps, d)["sse"]))])
            t_stop = t_s
    # the rate: knots 1/4 frame apart over +-search, the longest post-launch part that a constant
    # deceleration explains; the likelihood-weighted mean over the knots
    half = max(1, int(round(settings.search_s * fps)))
    steps = 0.25 * np.arange(-4 * half, 4 * half + 1)
    pick = None
    for P in _post_lengths(settings.post_s, fps)[::-1]:
        t_c = t_loc
        for _ in range(3):                                 # re-centred on the best knot
            t_right = min(t_c + P * dt, t_stop)
            t_left = max(t_c - half * dt - settings.pre_s, t_first)
            g = t_c + steps * dt
            g = g[(g >= t_left + 6 * dt) & (g <= t_right - 1.5 * dt)]
            if g.size == 0:
                break
            r = knot_scan(tt, th, g, t_left, t_right, fps, _degree(t_c - t_left, settings))
            k = int(np.argmin(r["sse"]))
            moved = abs(g[k] - t_c) > 1.5 * dt
            t_c = float(g[k])
            if not moved:
                break
        if g.size == 0 or not math.isfinite(r["sse"][k]):
            continue
        w = np.exp(-(r["sse"] - r["sse"][k]) / (2.0 * sig2))
        w /= w.sum()
        pick = (float(w @ g), float(w @ r["omega"]), float(w @ r["theta"]))
        npost = r["n_post"][k]
        if r["sse_post"][k] <= sig2 * (npost + 3.0 * math.sqrt(2.0 * max(npost, 1.0))):
            break
    return pick if pick is not None else nan3


def _degree(span: float, settings: LaunchSettings) -> int:
    """Degree of the pre-launch theta_ddot over ``span`` [s]: ``pre_degree`` over ``pre_s``, fewer (>= 1) over less."""
    d = settings.pre_degree
    return int(min(d, max(1, math.floor(d * span / settings.pre_s + 0.5))))


def _first_min(z: np.ndarray, i0: int, i1: int) -> int:
    """The first local minimum of ``z`` in ``[i0, i1]`` (the first kink, not a stronger one after it)."""
    i = i0
    while i < i1 and z[i + 1] <= z[i]:
        i += 1
    return i


def _post_lengths(post_s: float, fps: float) -> list[int]:
    """Post-launch lengths [frames] tried, shortest first: 3, 6, 12, 18, 24 and ``post_s``."""
    top = max(3, int(round(post_s * fps)))
    return [p for p in (3, 6, 12, 18, 24) if p < top] + [top]
