"""The force sensor as a real one: bias, seeded noise, a sample delay and a first-order filter.

Per control sample the sensor reads the true contact force f_m (what the plant exerts), adds a
constant bias and white Gaussian noise of standard deviation sigma per axis, and hands the
controller that reading as it was ``delay`` samples ago, through a first-order low-pass filter

    y_k = y_{k-1} + alpha (u_{k-d} - y_{k-1}),   alpha = 1 - exp(-2 pi f_c dt),

the exact discretisation of 1 / (1 + s / (2 pi f_c)) for a held input. Before the first
sample the sensor has read that first sample (the robot rests at t < 0), so the filter and the
delay line start primed, without a transient of their own. The plant always feels the true
force; the records keep it too.

The noise comes from a generator of the loop's own (xorshift64*, Box-Muller), seeded by
``seed`` and carried in the loop's state, so that a run is reproducible from its scenario,
across windows and whatever else runs in other threads. With no sensor model (the default)
the controller reads f_m exactly, bit for bit as before.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from varigain.errors import ConfigError

#: Layout of the sensor's parameters (:meth:`Sensor.as_array`): on, alpha, delay [samples],
#: then sigma (m) and bias (m).
ON, ALPHA, DELAY, HEAD = 0, 1, 2, 3
#: Layout of its state: primed, ring index, then y (m) and the delay line ((delay + 1) m).
PRIMED, INDEX, STATE_HEAD = 0, 1, 2


@dataclass(frozen=True)
class Sensor:
    """A force sensor (module doc).

    ``noise`` sigma [N] and ``bias`` [N] per axis (a number: every axis), ``cutoff`` f_c [Hz]
    of its filter (None: no filter), ``delay`` [s] (a whole number of control periods once
    sampled), ``seed`` of its noise.
    """

    noise: object = 0.0
    bias: object = 0.0
    cutoff: float | None = None
    delay: float = 0.0
    seed: int = 0

    @property
    def ideal(self) -> bool:
        """True when the controller reads the true force exactly."""
        return (not np.any(np.asarray(self.noise, float)) and not np.any(
            np.asarray(self.bias, float)) and self.cutoff is None and self.delay == 0)  # fmt: skip

    def check(self, m: int, dt: float, horizon: float) -> None:
        """Clear errors naming the key: sizes, signs, the Nyquist frequency, the horizon."""
        for name in ("noise", "bias"):
            v = np.asarray(getattr(self, name), float).reshape(-1)
            if v.size not in (1, m) or not np.all(np.isfinite(v)):
                raise ConfigError(f"sensor.{name} must be {m} finite numbers [N] (or one for "
                                  f"every axis); got {v.tolist()}")  # fmt: skip
        if np.any(np.asarray(self.noise, float) < 0):
            raise ConfigError(f"sensor.noise is a standard deviation: >= 0 N; got {self.noise}")
        nyquist = 0.5 / dt
        if self.cutoff is not None and not (0 < self.cutoff < nyquist):
            raise ConfigError(
                f"sensor.cutoff must lie between 0 and the Nyquist frequency of the control "
                f"period, 1 / (2 x {dt:g} s) = {nyquist:g} Hz; got {self.cutoff!r} Hz"
            )
        if not (np.isfinite(self.delay) and 0 <= self.delay < horizon):
            raise ConfigError(f"sensor.delay must be >= 0 s and shorter than the horizon "
                              f"({horizon:g} s); got {self.delay!r} s")  # fmt: skip
        if not (isinstance(self.seed, int) and self.seed >= 0):
            raise ConfigError(f"sensor.seed must be a whole number >= 0; got {self.seed!r}")

    def samples(self, dt: float) -> int:
        """The delay in control periods (rounded)."""
        return int(round(self.delay / dt))

    def as_array(self, m: int, dt: float) -> np.ndarray:
        """(on, alpha, delay, sigma..., bias...) for the kernels."""
        alpha = 1.0 if self.cutoff is None else 1.0 - np.exp(-2 * np.pi * self.cutoff * dt)
        sigma = np.broadcast_to(np.asarray(self.noise, float).reshape(-1), (m,))
        bias = np.broadcast_to(np.asarray(self.bias, float).reshape(-1), (m,))
        head = [0.0 if self.ideal else 1.0, alpha, float(self.samples(dt))]
        return np.concatenate([head, sigma, bias])

    def initial_state(self, m: int, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """The filter and delay line (unprimed), and the generator's state from the seed."""
        return np.zeros(STATE_HEAD + m * (self.samples(dt) + 2)), np.array(
            [_splitmix64(self.seed)], dtype=np.uint64)  # fmt: skip


def _splitmix64(seed: int) -> int:
    """A well-mixed, non-zero 64-bit state from any seed (xorshift must not start at 0)."""
    z = (seed + 0x9E3779B97F4A7C15) % 2**64
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) % 2**64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) % 2**64
    return (z ^ (z >> 31)) or 1


@njit(cache=True, inline="always")
def _uniform(rng):
    """A uniform number in [0, 1) from the 53 high bits of xorshift64* (state in rng[0])."""
    x = rng[0]
    x ^= x >> np.uint64(12)
    x ^= x << np.uint64(25)
    x ^= x >> np.uint64(27)
    rng[0] = x
    return float((x * np.uint64(2685821657736338717)) >> np.uint64(11)) / 9007199254740992.0


@njit(cache=True, inline="always")
def normal(rng):
    """A standard normal number (Box-Muller, the cosine branch)."""
    u1 = 1.0 - _uniform(rng)  # in (0, 1]: log is finite
    u2 = _uniform(rng)
    return np.sqrt(-2.0 * np.log(u1)) * np.cos(2.0 * np.pi * u2)


@njit(cache=True, inline="always")
def read(params, state, rng, f, out):
    """:func:`sense`, with the ideal sensor's copy inline: the call costs the loop more than it.

    (Measured on the Panda: the out-of-line call of an ideal sensor took 3 % of its sample.)
    """
    if params[ON] == 0.0:
        for r in range(f.shape[0]):
            out[r] = f[r]
    else:
        sense(params, state, rng, f, out)


@njit(cache=True)
def sense(params, state, rng, f, out):
    """What the controller reads (into ``out``) when the true force is ``f`` (module doc)."""
    m = f.shape[0]
    if params[ON] == 0.0:
        for r in range(m):
            out[r] = f[r]
        return
    alpha, delay = params[ALPHA], int(params[DELAY])
    slots = delay + 1
    y = STATE_HEAD
    ring = STATE_HEAD + m
    idx = int(state[INDEX])
    for r in range(m):
        u = f[r] + params[HEAD + m + r]
        if params[HEAD + r] != 0.0:
            u += params[HEAD + r] * normal(rng)
        if state[PRIMED] == 0.0:
            for s in range(slots):
                state[ring + s * m + r] = u
            state[y + r] = u
        state[ring + idx * m + r] = u
    state[PRIMED] = 1.0
    old = (idx + 1) % slots  # the slot written `delay` samples ago (this one when delay = 0)
    for r in range(m):
        state[y + r] += alpha * (state[ring + old * m + r] - state[y + r])
        out[r] = state[y + r]
    state[INDEX] = float((idx + 1) % slots)
