"""Action frequency spectrum of a policy on a task (Appendix E, eqs. 11-15).

Input: the action sequence matrix M [N, K, T] (N parallel sequences, K action outputs, T time steps).
Output: P [K, F], the per-action magnitude spectrum averaged over the N sequences (eq. 14), and
d [F] = sum_k P[k] (the task-level spectrum that the paper plots), with F = floor(n / 2) + 1 (eq. 11)
for the fixed transform length n (the paper uses n = 100).

When T != n the transform follows numpy's ``rfft(x, n=n)`` (as the paper's "fixed transform length"
implies): a longer sequence is TRUNCATED to its first n steps, a shorter one is ZERO-PADDED at the end
to n steps. No mean removal and no window are applied (the paper mentions neither), so bin 0 holds
|sum_t M[t]| and a constant action c gives d_0 = n * c per action.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike


class ActionSpectrum(NamedTuple):
    """Per-action spectrum ``P`` [K, F] (eq. 14) and task-level spectrum ``d`` [F] (sum over K)."""

    P: np.ndarray
    d: np.ndarray


def action_spectrum(actions: ArrayLike, n: int = 100) -> ActionSpectrum:
    """Compute Appendix E's action frequency spectrum of M [N, K, T] with transform length ``n``.

    rFFT along time with length ``n`` (truncating or zero-padding, see the module docstring),
    magnitudes |M_hat| (eq. 13), mean over N (eq. 14) -> P [K, F], sum over K -> d [F]. Accepts numpy
    arrays or CPU tensors; computes in float64.
    """
    m = np.asarray(actions, dtype=np.float64)
    if m.ndim != 3:
        raise ValueError(f"actions must have shape [N, K, T], got shape {m.shape}")
    if m.shape[0] == 0 or m.shape[1] == 0:
        raise ValueError(f"actions needs at least one sequence and one action output, got shape {m.shape}")
    if n < 1:
        raise ValueError(f"transform length n must be >= 1, got {n}")
    magnitudes = np.abs(np.fft.rfft(m, n=n, axis=-1))  # [N, K, F], eqs. 12-13
    p = magnitudes.mean(axis=0)  # [K, F], eq. 14
    return ActionSpectrum(P=p, d=p.sum(axis=0))


def num_frequency_bins(n: int = 100) -> int:
    """Return F = floor(n / 2) + 1, the number of rFFT bins for transform length ``n`` (eq. 11)."""
    return n // 2 + 1


def frequency_axis(control_hz: float, n: int = 100) -> np.ndarray:
    """Return the frequency in Hz of each of the F bins for actions issued at ``control_hz``.

    Bin f is f * control_hz / n Hz, e.g. 50 Hz control with n = 100 gives bins 0, 0.5, ..., 25 Hz.
    """
    if control_hz <= 0:
        raise ValueError(f"control_hz must be > 0, got {control_hz}")
    return np.fft.rfftfreq(n, d=1.0 / control_hz)
