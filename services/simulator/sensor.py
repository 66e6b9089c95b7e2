"""The paper's RSSI sensor (SI4463 + Arduino Nano): reads many times per second, reports the MAXIMUM of each
1 s window at 1 Hz, linear over -120..-10 dBm in 0.5 dB steps; readings above the ceiling clip to it, and a window
whose maximum stays below the floor gives no reading (NaN).

Each read sees signal plus receiver noise (exponentially distributed power around `noise_dbm`), so a transmitter
out of range reads as noise, which mostly stays below the floor.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]


@dataclass(frozen=True)
class SensorModel:
    floor_dbm: float = -120.0
    ceiling_dbm: float = -10.0
    step_db: float = 0.5
    window_s: float = 1.0
    rate_hz: float = 1.0  # reports per second
    read_hz: float = 10.0  # raw reads per second inside a window
    noise_dbm: float = -127.0  # receiver noise power in the 12.5 kHz channel (kTB + noise figure)
    # a world family's receiver faults (worlds.py); the defaults are the paper's sensor
    agc_threshold_dbm: float | None = None  # at and above it the AGC's next gain stage reads agc_step_db off
    agc_step_db: float = 0.0
    dropout_fraction: float = 0.0  # share of reports lost (serial or radio dropouts), in bursts
    dropout_burst_s: float = 5.0  # the bursts' typical length, s
    dropout_seed: int = 0

    def to_dict(self) -> dict[str, float]:
        return {k: float(v) for k, v in asdict(self).items()}


def quantise(p_dbm: npt.ArrayLike, model: SensorModel) -> Array:
    """Round to the sensor's step, clip at the ceiling; below the floor -> NaN; an AGC step's offset at and above
    its threshold. Shape preserved."""
    p = np.asarray(p_dbm, dtype=float)
    if model.agc_threshold_dbm is not None:
        p = np.where(p >= model.agc_threshold_dbm, p + model.agc_step_db, p)
    q = np.round(p / model.step_db) * model.step_db
    q = np.minimum(q, model.ceiling_dbm)
    return np.where(q < model.floor_dbm, np.nan, q)


def add_noise(p_dbm: Array, model: SensorModel, rng: np.random.Generator) -> Array:
    """Signal plus thermal noise (exponential power, mean `noise_dbm`), in dBm; shape preserved."""
    return add_noise_of_draws(p_dbm, model, rng.exponential(1.0, p_dbm.shape))


def add_noise_of_draws(p_dbm: Array, model: SensorModel, exp_draws: Array) -> Array:
    """`add_noise` with its unit exponential draws given (the reads' shape)."""
    noise_mw = 10.0 ** (model.noise_dbm / 10.0) * exp_draws
    return np.asarray(10.0 * np.log10(10.0 ** (p_dbm / 10.0) + noise_mw), dtype=float)


def window_max(reads_dbm: Array, reads_per_window: int) -> Array:
    """(R, C) reads at a fixed rate -> (R // reads_per_window, C) per-window maxima (a trailing partial window
    is dropped: the sensor reports only at the end of a window)."""
    n_win = reads_dbm.shape[0] // reads_per_window
    blocks = reads_dbm[: n_win * reads_per_window].reshape(n_win, reads_per_window, *reads_dbm.shape[1:])
    return np.asarray(blocks.max(axis=1), dtype=float)


DROPOUT_FEATURES = 64


def dropped(report_t_s: npt.ArrayLike, model: SensorModel) -> npt.NDArray[np.bool_]:
    """Which reports (at times report_t_s s since the flight's start, shape any) are lost: where a stationary
    Gaussian process of time (exponential correlation over dropout_burst_s, seeded) exceeds the quantile that
    leaves dropout_fraction of the time lost. A pure function of the time, so every replay loses the same reports."""
    t = np.asarray(report_t_s, dtype=float)
    if model.dropout_fraction <= 0.0:
        return np.zeros(t.shape, dtype=bool)
    rng = np.random.default_rng(model.dropout_seed)
    omega = rng.standard_cauchy(DROPOUT_FEATURES) / model.dropout_burst_s  # the spectrum of exp(-|dt| / burst)
    phase = rng.uniform(0.0, 2.0 * np.pi, DROPOUT_FEATURES)
    g = np.cos(np.multiply.outer(t, omega) + phase).sum(axis=-1) * math.sqrt(2.0 / DROPOUT_FEATURES)
    from scipy.special import ndtri  # here: scipy.special takes 0.18 s to import

    return np.asarray(g > float(ndtri(1.0 - model.dropout_fraction)), dtype=bool)
