"""A seed's radio world read where an aircraft this project did not fly actually is (ArduPilot SITL, or hardware in
the loop): the same transmitters, shadowing fields, NLOS patches, antenna, two-ray and receiver terms as `rssiloc
simulate` builds for that scenario, seed and world family, evaluated at the positions and attitudes the autopilot
reports. No I/O.

Reads come one at a time at the scenario sensor's read rate (SensorModel.read_hz, 10 Hz for the paper's SI4463); a
window (read_hz * window_s reads) reports each channel's maximum, quantised (simulator/sensor.py), or nothing where a
dropout burst covers the window's end. Fading and noise are drawn read by read from the seed's fading stream, so the
same sequence of positions gives the same readings; the world (placement, fields) is the built-in simulator's own
for the seed, so truth and paired seeds mean what they mean there.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from rssiloc.services.runtime.geo.frame import LocalFrame
from rssiloc.services.simulator import sensor as S
from rssiloc.services.simulator.channel import ReceiverPoses, received_power_of_draws, shadowing_for
from rssiloc.services.simulator.scenarios import Scenario, Streams

Array = npt.NDArray[np.float64]
N_CHANNELS = 8


class RadioWorld:
    """The scenario's links for `seed`, read at (lat, lon, height above home, roll, pitch, yaw) one read at a time.

    `read(...)` takes one read and returns the window's report (8,) dBm (NaN: no reading) when that read closes a
    window, else None. Angles in radians (ATTITUDE's, NED); height in m above the scenario's home."""

    def __init__(self, scenario: Scenario, seed: int) -> None:
        st = Streams.from_seed(seed)
        self.scenario = scenario
        self.frame = LocalFrame(scenario.home[0], scenario.home[1])
        # one field per link, drawn in the order LiveFlight draws them: the seed's world is the simulator's
        self._links = [(link, shadowing_for(link, st.shadowing)) for link in scenario.links]
        self._fading = st.fading
        self.model = scenario.sensor
        self.per_window = max(1, round(self.model.read_hz * self.model.window_s))
        self.used = sorted(link.channel for link in scenario.links)
        self._window = np.full((self.per_window, N_CHANNELS), -np.inf)
        self._filled = 0
        self.windows = 0  # windows closed so far (their reports' index, 1-based once one closes)

    def read(self, lat: float, lon: float, h_m: float, roll: float, pitch: float, yaw: float) -> Array | None:
        x, y = self.frame.to_local(np.array([lat]), np.array([lon]))
        h, r, p, w = (np.array([v], dtype=float) for v in (h_m, roll, pitch, yaw))
        at = ReceiverPoses(x=x, y=y, h=h, roll=r, pitch=p, yaw=w)
        row = self._window[self._filled]
        for link, shadow in self._links:
            if link.fading == "none":
                re_n = im_n = np.zeros(1)
            else:
                re_n, im_n = self._fading.standard_normal(1), self._fading.standard_normal(1)
            power = received_power_of_draws(link, shadow, re_n, im_n, at)
            row[link.channel] = S.add_noise_of_draws(power, self.model, self._fading.exponential(1.0, 1))[0]
        self._filled += 1
        if self._filled < self.per_window:
            return None
        self._filled = 0
        self.windows += 1
        report = S.quantise(S.window_max(self._window, self.per_window), self.model)[0]
        self._window[:] = -np.inf
        report[[c for c in range(N_CHANNELS) if c not in self.used]] = np.nan
        if S.dropped(self.windows * self.model.window_s, self.model):
            report[:] = np.nan
        return np.asarray(report, dtype=float)
